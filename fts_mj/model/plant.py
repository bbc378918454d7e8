"""Plants: the arms' dynamics behind one interface, so controllers never know which.

A tick is ``prepare()`` (state and dynamics at the current time), ``state()``,
``dynamics()``, then ``apply(tau)`` (advance one step). For MuJoCo that is
``mj_step1`` -> read -> ``mj_step2``: M and C x' + G are those of the current state.
"""
from __future__ import annotations

import contextlib
import re
from typing import Protocol

import numpy as np

from fts_mj.model.scene import CompiledScene


class Plant(Protocol):
    """What a plant offers the loop: a tick is prepare(), state(), dynamics(), apply(tau)."""

    n_agents: int
    dt: float

    def reset(self, x: np.ndarray, xd: np.ndarray) -> None:
        """Set x, x' (N, 2) [rad], [rad/s]; the time goes back to 0."""

    def prepare(self) -> None:
        """Evaluate the current state's dynamics (before state() and dynamics())."""

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """x, x' (N, 2) [rad], [rad/s]."""

    def dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """M (N, 2, 2) and h = C x' + G (N, 2) at the current state."""

    def apply(self, tau: np.ndarray) -> None:
        """Apply torques τ (N, 2) [N m] and advance one step of dt [s]."""


def paper_gravity(x: np.ndarray, a4: float, a5: float, g: float) -> np.ndarray:
    """The printed G of (36): [a4 g sin q1, a5 g sin q2 cos q2], (N, 2)."""
    q1, q2 = x[..., 0], x[..., 1]
    return np.stack([a4 * g * np.sin(q1), a5 * g * np.sin(q2) * np.cos(q2)], axis=-1)


class MujocoPlant:
    """MuJoCo's arms. M from the sparse inertia (per-arm 2x2 blocks, no dense nv x nv),
    h from ``qfrc_bias``. gravity='paper' turns MuJoCo's gravity off (done in the scene)
    and applies the printed G as a generalized force, which is then part of h."""

    def __init__(self, scene: CompiledScene, *, gravity: str = "physical", paper=None):
        import mujoco

        self._mj = mujoco
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.n_agents = scene.n_agents
        self.dt = float(self.model.opt.timestep)
        self._qpos = scene.qpos_adr
        self._dof = scene.dof_adr
        self._act = scene.actuator_id.ravel()
        self._Midx = scene.M_index
        self._gravity = gravity
        self._paper = paper
        self._applied = np.zeros((self.n_agents, 2))
        # h = qfrc_bias, or qfrc_bias - qfrc_applied with the paper's gravity (filled in prepare)
        self._h = self.data.qfrc_bias if gravity != "paper" else np.zeros(self.model.nv)

    @property
    def time(self) -> float:
        """Simulated time [s] (MjData.time)."""
        return float(self.data.time)

    def reset(self, x: np.ndarray, xd: np.ndarray) -> None:
        """mj_resetData, then set x, x' (N, 2) [rad], [rad/s]."""
        self._mj.mj_resetData(self.model, self.data)
        self.data.qpos[self._qpos] = x
        self.data.qvel[self._dof] = xd

    def prepare(self) -> None:
        """mj_step1 at the current state; with gravity 'paper' also the printed G as qfrc_applied."""
        self._mj.mj_step1(self.model, self.data)
        if self._gravity == "paper":
            p = self._paper
            self._applied = -paper_gravity(self.data.qpos[self._qpos], p.a4, p.a5, p.g)
            self.data.qfrc_applied[self._dof] = self._applied
            self._h[:] = self.data.qfrc_bias
            self._h[self._dof] -= self._applied

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """x, x' (N, 2) [rad], [rad/s], read from MjData."""
        return self.data.qpos[self._qpos], self.data.qvel[self._dof]

    def dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """M (N, 2, 2) [kg m^2] and h = C x' + G (N, 2) [N m] of the last prepare()."""
        return self.data.M[self._Midx], self._h[self._dof]

    def buffers(self):
        """Flat views (qpos, qvel, sparse M, h) and where each arm sits in them, for the
        compiled controller to gather from without a copy per step."""
        d = self.data
        return d.qpos, d.qvel, d.M, self._h, self._qpos, self._dof, self._Midx

    def apply(self, tau: np.ndarray) -> None:
        """Set the motors to τ (N, 2) [N m] and finish the step (mj_step2)."""
        self.data.ctrl[self._act] = tau.ravel()
        self._mj.mj_step2(self.model, self.data)

    @contextlib.contextmanager
    def watch_warnings(self):
        """While the block runs, MuJoCo's warnings are collected in the yielded list instead of
        printed (MuJoCo would log each through absl, once per step of a blow-up); the previous
        handler is restored afterwards. The handler is process-wide, so runs in one process
        must not overlap (a sweep's runs are processes)."""
        mj = self._mj
        alarms: list[str] = []
        previous = mj.get_mju_user_warning()
        mj.set_mju_user_warning(alarms.append)
        try:
            yield alarms
        finally:
            mj.set_mju_user_warning(previous)

    def warning_error(self, message: str, t: float):
        """The DivergenceError for MuJoCo's warning ``message`` at time t [s], naming the agent
        and joint when the message names a DOF or an actuator of an arm."""
        from fts_mj.errors import DivergenceError

        text = message.split(". The simulation is unstable")[0].rstrip(".")
        where, agent = "", None
        m = re.search(r"at (DOF|ACTUATOR) (\d+)", message)
        if m:
            index = int(m.group(2))
            table = self._dof if m.group(1) == "DOF" else self.scene.actuator_id
            hit = np.argwhere(np.asarray(table) == index)
            if len(hit):
                agent, joint = int(hit[0][0]) + 1, int(hit[0][1]) + 1
                where = f" (agent {agent}, joint {joint}: {self.scene.joint_name(agent - 1, joint - 1)})"
        return DivergenceError(f"simulation diverged at t = {t:.4f} s: MuJoCo: {text}{where}; the run stops "
                               "there (MuJoCo would reset the state)", time=t, agent=agent, quantity="mujoco_warning")

    def warnings(self) -> list[str]:
        """MuJoCo warnings raised so far (name and count)."""
        out = []
        for k, w in enumerate(self.data.warning):
            if w.number:
                out.append(f"{self._mj.mjtWarning(k).name} (x{w.number})")
        return out
