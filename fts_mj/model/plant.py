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

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source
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
        """x, x' (N, dof) [rad], [rad/s]."""

    def dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """M (N, dof, dof) and h = C x' + G (N, dof) at the current state."""

    def apply(self, tau: np.ndarray) -> None:
        """Apply torques τ (N, 2) [N m] and advance one step of dt [s]."""


def paper_gravity(x: np.ndarray, a4: float, a5: float, g: float) -> np.ndarray:
    """The printed G of (36): [a4 g sin q1, a5 g sin q2 cos q2], (N, 2)."""
    q1, q2 = x[..., 0], x[..., 1]
    return np.stack([a4 * g * np.sin(q1), a5 * g * np.sin(q2) * np.cos(q2)], axis=-1)


@njit(cache=True)
def printed_gravity(qpos, qidx, didx, pg, forces, h):
    """The printed-gravity stage after ``mj_step1`` (``plant.gravity = "paper"``, 2R arms): each
    arm's -G of (36) at its angles into ``qfrc_applied``, and h = qfrc_bias + G (minus
    qfrc_passive). ``pg`` = (a4, a5, g); ``forces`` = (qfrc_applied, qfrc_bias, qfrc_passive,
    subtract_passive); qidx, didx (N, 2) the arms' entries; ``h`` (nv,) written in place. The
    same arithmetic, in the same order, as :func:`paper_gravity` evaluated with numpy."""
    applied, bias, passive, subtract = forces
    a4, a5, g = pg
    for j in range(h.shape[0]):
        h[j] = bias[j]
    for i in range(qidx.shape[0]):
        q1, q2 = qpos[qidx[i, 0]], qpos[qidx[i, 1]]
        g1 = -(a4 * g * np.sin(q1))
        g2 = -(a5 * g * np.sin(q2) * np.cos(q2))
        applied[didx[i, 0]] = g1
        applied[didx[i, 1]] = g2
        h[didx[i, 0]] -= g1
        h[didx[i, 1]] -= g2
    if subtract:
        for j in range(h.shape[0]):
            h[j] -= passive[j]


@njit(cache=True)
def _track_peak(qfrc, dof, peak):
    """peak[i] = max(peak[i], max_c |qfrc[dof[i, c]]|): one compiled call a step (numpy's
    four small calls cost ~10 us a step on the Jaco scene)."""
    for i in range(dof.shape[0]):
        for c in range(dof.shape[1]):
            v = abs(qfrc[dof[i, c]])
            if v > peak[i]:
                peak[i] = v


class MujocoPlant:
    """MuJoCo's arms. M from the sparse inertia (per-arm dof x dof blocks, no dense nv x nv,
    armature included), h from ``qfrc_bias`` (``compensate="bias"``) or ``qfrc_bias -
    qfrc_passive`` (``"bias+passive"``: joint damping and springs cancelled too). Torques
    are joint torques [N m]; each motor gets ctrl = tau / gear. gravity='paper' (2R arm
    only) turns MuJoCo's gravity off (done in the scene) and applies the printed G as a
    generalized force, which is then part of h.

    Friction loss, joint limits and contacts are constraints the law does not see; the
    largest |qfrc_constraint| on each arm's joints is kept in :attr:`constraint_peak`."""

    def __init__(self, scene: CompiledScene, *, gravity: str = "physical", paper=None,
                 compensate: str = "bias"):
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
        self._passive = compensate == "bias+passive"
        # the printed G's constants (a4, a5, g) and the arms' indices, for printed_gravity
        self.printed = (float(paper.a4), float(paper.a5), float(paper.g)) if gravity == "paper" else (0.0, 0.0, 0.0)
        self._qidx64 = np.ascontiguousarray(self._qpos, dtype=np.int64)
        self._didx64 = np.ascontiguousarray(self._dof, dtype=np.int64)
        # h = qfrc_bias (a view: nothing to copy), or a buffer filled in prepare with
        # qfrc_bias - qfrc_passive and / or minus the paper's applied gravity
        self._h = self.data.qfrc_bias if (gravity != "paper" and not self._passive) else np.zeros(self.model.nv)
        gear = np.asarray(scene.gear, dtype=float).ravel()
        self._gear = None if np.all(gear == 1.0) else gear  # ctrl = tau / gear
        m = self.model
        # constraints exist only with limits, friction loss or contacts; the paper's arm has none
        self._track = bool(m.jnt_limited.any() or m.dof_frictionloss.any()
                           or ((m.geom_contype != 0) | (m.geom_conaffinity != 0)).any())
        self.constraint_peak = np.zeros(self.n_agents)  # (N,) max |qfrc_constraint| on the arm's joints [N m]

    @property
    def time(self) -> float:
        """Simulated time [s] (MjData.time)."""
        return float(self.data.time)

    def reset(self, x: np.ndarray, xd: np.ndarray) -> None:
        """mj_resetData, then set x, x' (N, 2) [rad], [rad/s]."""
        self._mj.mj_resetData(self.model, self.data)
        self.constraint_peak[:] = 0.0
        self.data.qpos[self._qpos] = x
        self.data.qvel[self._dof] = xd

    def prepare(self) -> None:
        """mj_step1 at the current state; with gravity 'paper' also the printed G as qfrc_applied."""
        self._mj.mj_step1(self.model, self.data)
        if self._gravity == "paper":
            d = self.data
            printed_gravity(d.qpos, self._qidx64, self._didx64, self.printed,
                            (d.qfrc_applied, d.qfrc_bias, d.qfrc_passive, self._passive), self._h)
        elif self._passive:
            np.subtract(self.data.qfrc_bias, self.data.qfrc_passive, out=self._h)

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

    def applied_torque(self) -> np.ndarray:
        """Joint torques (N, dof) [N m] the motors delivered in the last step: actuator_force
        times gear, after MuJoCo's forcerange (``actuator.torque_limit``) has clipped them."""
        gear = np.asarray(self.scene.gear, dtype=float)
        return self.data.actuator_force[self.scene.actuator_id] * gear

    def apply(self, tau: np.ndarray) -> None:
        """Joint torques ``tau`` (N, dof) [N m] -> each motor's ctrl = tau / gear; one step."""
        self.data.ctrl[self._act] = tau.ravel() if self._gear is None else tau.ravel() / self._gear
        self._mj.mj_step2(self.model, self.data)
        if self._track:  # qfrc_constraint of the step just taken
            _track_peak(self.data.qfrc_constraint, self._dof, self.constraint_peak)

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


class NominalModel:
    """``controller.model = "nominal"``: the controller's M and h from a separately compiled,
    unperturbed copy of the scene (no plant.payload, mass_scale, joint_damping, frictionloss),
    with its own MjData. ``dynamics(x, xd)`` copies the (measured) state in and evaluates it
    exactly as the plant evaluates its own (:class:`MujocoPlant` prepare and dynamics)."""

    def __init__(self, scene: CompiledScene, *, gravity: str = "physical", paper=None, compensate: str = "bias"):
        self.copy = MujocoPlant(scene, gravity=gravity, paper=paper, compensate=compensate)
        self.n_agents = scene.n_agents

    def pose_map(self, plant: "MujocoPlant") -> tuple[np.ndarray, np.ndarray] | None:
        """(body map (nbody,), joint map (njnt,)) [int64 indices into ``plant``'s bodies and
        joints], when this copy's body and joint poses at a state equal ``plant``'s at the same
        state, so that they can be copied from the plant instead of computed again
        (``mj_kinematics``, a third of :func:`~fts_mj.model.native.dynamics_terms` for the paper's
        arms); else None.

        They are equal when every body and joint of the copy is the plant's of the same name, with
        the same parent, joint type, qpos address and local frames (``body_pos``, ``body_quat``,
        ``body_ipos``, ``body_iquat``, ``jnt_pos``, ``jnt_axis``, ``qpos0``), bit for bit: then
        ``mj_kinematics`` does the same arithmetic on the same numbers. The plant's extra bodies
        (a payload) hang below and change no pose above them. Not with mocap bodies or sleeping
        (their poses are not the state's), nor with a fluid (``mj_passive`` would read geom
        poses, which are not copied)."""
        mj = self.copy._mj
        a, b = self.copy.model, plant.model
        if a.nmocap or b.nmocap or a.opt.density or a.opt.viscosity or a.opt.enableflags & mj.mjtEnableBit.mjENBL_SLEEP:
            return None

        def index(m, kind) -> dict[str, int]:  # the named ones: an unnamed body or joint of the copy gets no map
            n = m.nbody if kind == mj.mjtObj.mjOBJ_BODY else m.njnt
            return {name: i for i in range(n) if (name := mj.mj_id2name(m, kind, i))}

        same = lambda x, y: x.shape == y.shape and x.tobytes() == y.tobytes()  # noqa: E731 (bitwise)
        bodies, joints = index(b, mj.mjtObj.mjOBJ_BODY), index(b, mj.mjtObj.mjOBJ_JOINT)
        bmap = np.zeros(a.nbody, dtype=np.int64)
        for i in range(1, a.nbody):
            j = bodies.get(mj.mj_id2name(a, mj.mjtObj.mjOBJ_BODY, i) or "")
            if j is None or bmap[a.body_parentid[i]] != b.body_parentid[j] or a.body_jntnum[i] != b.body_jntnum[j]:
                return None
            if not all(same(getattr(a, f)[i], getattr(b, f)[j]) for f in ("body_pos", "body_quat", "body_ipos",
                                                                            "body_iquat")):
                return None
            bmap[i] = j
        jmap = np.zeros(a.njnt, dtype=np.int64)
        for i in range(a.njnt):
            j = joints.get(mj.mj_id2name(a, mj.mjtObj.mjOBJ_JOINT, i) or "")
            if j is None or bmap[a.jnt_bodyid[i]] != b.jnt_bodyid[j] or a.jnt_type[i] != b.jnt_type[j]:
                return None
            qa, qb = a.jnt_qposadr[i], b.jnt_qposadr[j]
            width = {0: 7, 1: 4}.get(int(a.jnt_type[i]), 1)
            if not (same(a.jnt_pos[i], b.jnt_pos[j]) and same(a.jnt_axis[i], b.jnt_axis[j])
                    and same(a.qpos0[qa:qa + width], b.qpos0[qb:qb + width])):
                return None
            mine = self.copy._qpos.ravel() == qa  # its place among the arms' joints: the stage writes its qpos
            if not mine.any() or not np.array_equal(mine, plant._qpos.ravel() == qb):
                return None
            jmap[i] = j
        return bmap, jmap

    def dynamics(self, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """M (N, dof, dof) [kg m^2] and h (N, dof) [N m] of the nominal arms at x, x' (N, dof).

        M, qfrc_bias and qfrc_passive come from :func:`fts_mj.model.native.dynamics_terms` (what
        mj_step1 computes of them, bit for bit, without collision and constraints: the same the
        fused loop calls); with the printed gravity, from the copy's own prepare()."""
        c = self.copy
        d = c.data
        d.qpos[c._qpos] = x
        d.qvel[c._dof] = xd
        if c._gravity == "paper":
            c.prepare()
        else:
            from fts_mj.model.native import addresses, dynamics_terms

            dynamics_terms(*addresses(c.model, d), d.qfrc_bias, c._passive)
            if c._passive:
                np.subtract(d.qfrc_bias, d.qfrc_passive, out=c._h)
        return c.dynamics()
