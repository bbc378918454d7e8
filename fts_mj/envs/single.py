"""fts_mj.envs.SingleArmEnv: one learning arm among followers that run a law (Gymnasium)."""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from fts_mj.envs.core import SyncCore
from fts_mj.envs.parallel import Frames, action_space, observation_space
from fts_mj.envs.policies import LawPolicy
from fts_mj.errors import ScenarioError


class SingleArmEnv(gym.Env):
    """Follower ``arm`` (1..N) of ``scenario`` learns; the others run ``law`` (a
    ``controller.law`` value: "paper", the default, "linear", "mei_ren_ma" or "path.py:Class").

    Observation, action and reward are the learning arm's of :class:`~fts_mj.envs.SyncParallelEnv`
    (its measured state and what its channel delivered; torques (dof,) [N m]; minus its
    tracking error by default). The learning arm's messages are the law's: its estimate v̂ and
    its s are computed by the law from its own state, so its neighbours run the law unchanged,
    and only its torque is the action. Truncated at ``sim.t_final``, terminated on divergence."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, scenario=None, *, arm: int = 1, law: str | None = None, reward=None,
                 render_mode: str | None = None, width: int = 640, height: int = 480):
        core = SyncCore(scenario, reward=reward)
        if law is not None:
            core = SyncCore(core.scenario.replace(controller={"law": law}), reward=reward)
        if not isinstance(arm, (int, np.integer)) or not 1 <= arm <= core.n:
            raise ScenarioError(f"arm={arm!r}: the learning arm is a follower, 1..{core.n}")
        if render_mode not in (None, "rgb_array"):
            raise ScenarioError(f"render_mode={render_mode!r}: use None or 'rgb_array'")
        self.core, self.arm, self.render_mode = core, int(arm) - 1, render_mode
        self.scenario = core.scenario
        self.policy = LawPolicy(core)
        self.observation_space = observation_space(core.slots(core._setup(core.seed))[1], core.dof)
        self.action_space = action_space(core.torque_bound)
        self._view = None
        self.width, self.height = width, height

    def _obs(self) -> dict:
        return {key: v[self.arm] for key, v in self.core.observe().items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start at t = 0 (``seed`` replaces sim.seed); returns (observation, info)."""
        super().reset(seed=seed)
        self.core.reset(seed)
        return self._obs(), {"t": 0.0}

    def step(self, action):
        """The learning arm's torques (dof,) [N m] to the next tick, the others' from the law;
        returns (observation, reward, terminated, truncated, info)."""
        core = self.core
        tau = self.policy.torques()
        tau[self.arm] = np.asarray(action, dtype=float).reshape(core.dof)
        core.step(tau)
        info = {"t": core.k * core.p.cfg.dt}
        if core.error is not None:
            info["error"] = str(core.error)
        return (self._obs(), float(core.rewards()[self.arm]), core.error is not None, core.truncated, info)

    def trajectory(self):
        """The episode so far as a :class:`~fts_mj.trajectory.Trajectory`."""
        return self.core.trajectory()

    def render(self):
        """The current state as the video draws it, (height, width, 3) uint8."""
        if self.render_mode is None:
            return None
        if self._view is None:
            self._view = Frames(self.core, self.width, self.height)
        return self._view.render()

    def close(self):
        """Release the renderer."""
        self.core.close()
        if self._view is not None:
            self._view.close()
            self._view = None
