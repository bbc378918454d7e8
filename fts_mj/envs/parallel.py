"""fts_mj.envs.SyncParallelEnv: the scenario's followers as the agents of a PettingZoo ParallelEnv."""
from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from fts_mj.envs.core import SyncCore
from fts_mj.errors import ScenarioError


def agent_names(n: int) -> list[str]:
    """The agents' names, ``arm_1`` .. ``arm_N`` (follower i of the paper is ``arm_i``)."""
    return [f"arm_{i + 1}" for i in range(n)]


def observation_space(n_slots: int, dof: int) -> spaces.Dict:
    """One follower's observation (see :mod:`fts_mj.envs.core`): ``state`` (2, dof), ``payload``
    (S, 2, dof), ``in_use`` and ``fresh`` (S,) int8 in {0, 1}, ``age`` (S,) [s] >= 0."""
    f = np.float64
    return spaces.Dict({
        "state": spaces.Box(-np.inf, np.inf, (2, dof), f),
        "payload": spaces.Box(-np.inf, np.inf, (n_slots, 2, dof), f),
        "in_use": spaces.Box(0, 1, (n_slots,), np.int8),
        "fresh": spaces.Box(0, 1, (n_slots,), np.int8),
        "age": spaces.Box(0.0, np.inf, (n_slots,), f),
    })


def action_space(bound: np.ndarray) -> spaces.Box:
    """Joint torques (dof,) [N m] within ±``bound`` (actuator.torque_limit, else sim.max_torque)."""
    return spaces.Box(-bound, bound, (len(bound),), np.float64)


class Frames:
    """The video's renderer (:class:`fts_mj.media.render.SceneRenderer`) on an environment's
    episode: :meth:`render` draws its last logged state, as ``fts-mj snapshot`` would."""

    def __init__(self, core: SyncCore, width: int, height: int):
        self.core, self.width, self.height, self._r = core, width, height, None

    def render(self) -> np.ndarray:
        """(height, width, 3) uint8: the arms, the leader's ghost, the links and the HUD."""
        from fts_mj.media.render import SceneRenderer, graph_links
        from fts_mj.media.video import frame_states

        traj = self.core.trajectory()
        if self._r is None:
            self._r = SceneRenderer(self.core.scenario, links=graph_links(traj), width=self.width, height=self.height)
        return self._r.render(frame_states(self.core.scenario, traj, [traj.t[-1]], links=self._r.links)[0])

    def close(self) -> None:
        """Release the renderer's GL context."""
        if self._r is not None:
            self._r.close()
            self._r = None


class SyncParallelEnv(ParallelEnv):
    """A PettingZoo ParallelEnv: one agent per follower of ``scenario`` (a Scenario, a TOML
    path or a shipped name; None: the paper's Section 4), one step per control tick.

    - observation: the agent's measured state and what its channel delivered this tick from the
      leader (slot 0) and each neighbour in G (:mod:`fts_mj.envs.core`);
    - action: joint torques (dof,) [N m] in a Box bounded by ``actuator.torque_limit`` or
      ``sim.max_torque``; the actuator clips and holds them to the next tick as in a run;
    - reward: ``reward(x, xd, x0, xd0, tau) -> (N,)`` at the tick the step ends on, by default
      minus each follower's tracking error ‖x_i − x0‖₂ [rad]
      (:func:`~fts_mj.envs.core.tracking_reward`);
    - truncation at ``sim.t_final``; termination of every agent when the run diverges
      (a torque not finite or above ``sim.max_torque``, a non-finite state, a MuJoCo warning),
      the :class:`~fts_mj.errors.DivergenceError`'s message in ``infos[agent]["error"]``;
    - ``reset(seed=...)`` replaces ``sim.seed``: the same seed and actions give bitwise the
      same observations;
    - ``render_mode="rgb_array"``: :meth:`render` returns the video's frame (H, W, 3) uint8.

    :meth:`trajectory` is the episode's log as :func:`fts_mj.simulation.run` would return it."""

    metadata = {"name": "fts_mj_sync_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, scenario=None, *, reward=None, render_mode: str | None = None, width: int = 640,
                 height: int = 480):
        if render_mode not in (None, "rgb_array"):
            raise ScenarioError(f"render_mode={render_mode!r}: use None or 'rgb_array'")
        self.core = SyncCore(scenario, reward=reward)
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.width, self.height = width, height
        self._renderer = None
        self.possible_agents = agent_names(self.core.n)
        self.agents: list[str] = []
        self._obs_space = {a: observation_space(self.core.slots(self.core._setup(self.core.seed))[1], self.core.dof)
                           for a in self.possible_agents}
        self._act_space = {a: action_space(self.core.torque_bound) for a in self.possible_agents}

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        """The observation space of ``agent`` (the same object every call)."""
        return self._obs_space[agent]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        """The action space of ``agent``: torques (dof,) [N m] (the same object every call)."""
        return self._act_space[agent]

    def _observations(self) -> dict:
        """Each live agent's observation: its row of the core's arrays (views of arrays fresh at
        every step, so an observation kept by the caller is not overwritten by the next step)."""
        o = self.core.observe()
        return {a: {"state": st, "payload": pl, "in_use": u, "fresh": f, "age": g}  # iterating gives the rows' views
                for a, st, pl, u, f, g in zip(self.agents, o["state"], o["payload"], o["in_use"], o["fresh"], o["age"])}

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start at t = 0 (``seed`` replaces sim.seed; None keeps the last); returns
        (observations, infos)."""
        self.core.reset(seed)
        if self.core.n_slots != self._obs_space[self.possible_agents[0]]["payload"].shape[0]:
            raise ScenarioError("reset(seed=...) drew a graph with another largest in-degree than the env's first "
                                "seed (network.topology random): keep one seed per env for a random graph")
        self.agents = list(self.possible_agents)
        obs = self._observations()
        t = self.core.k * self.core.p.cfg.dt
        return obs, {a: {"t": t} for a in self.agents}

    def step(self, actions: dict):
        """Apply every live agent's torques to the next control tick; returns (observations,
        rewards, terminations, truncations, infos), each keyed by the agents live before it."""
        live = self.agents  # every agent while the episode runs (they end together)
        if not live:
            raise ScenarioError("step() on an ended episode: call reset()")
        core = self.core
        try:
            tau = np.array([actions[a] for a in live], dtype=float)
        except KeyError:
            missing = [a for a in live if a not in actions]
            raise ScenarioError(f"step() got no action for {', '.join(missing)}: every live agent acts each step") \
                from None
        except ValueError:
            tau = np.zeros(0)
        if tau.shape != (core.n, core.dof):
            shapes = {a: np.shape(actions[a]) for a in live}
            raise ScenarioError(f"step() actions of shapes {shapes}: each agent's torques are ({core.dof},) [N m]")
        core.step(tau)
        obs = self._observations()
        rewards = dict(zip(live, core.rewards().tolist()))
        t = core.k * core.p.cfg.dt
        if not core.done:
            false = dict.fromkeys(live, False)
            return obs, rewards, false, dict(false), {a: {"t": t} for a in live}
        term = dict.fromkeys(live, core.error is not None)
        trunc = dict.fromkeys(live, core.truncated)
        info = {"t": t} if core.error is None else {"t": t, "error": str(core.error)}
        infos = {a: dict(info) for a in live}
        self.agents = []
        return obs, rewards, term, trunc, infos

    def trajectory(self):
        """The episode so far as a :class:`~fts_mj.trajectory.Trajectory` (what ``fts-mj run``
        logs for the same torques)."""
        return self.core.trajectory()

    def render(self):
        """The current state as the video draws it, (height, width, 3) uint8; None without
        ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = Frames(self.core, self.width, self.height)
        return self._renderer.render()

    def close(self):
        """Release the renderer and MuJoCo's warning handler (held while an episode runs)."""
        self.core.close()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
