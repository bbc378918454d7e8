"""Analytic two-link models (M, C, G in closed form) and a plant that integrates them.

Two models, one interface (``dynamics(x, xd) -> (M (N, 2, 2), h = C x' + G (N, 2))``), so a
controller or a plant can use either without knowing which:

- ``consistent``: the rigid-body model of the MJCF arm. Its coefficients (masses, centre-of-
  mass offsets, inertias about the hinge axis, link length, gravity) are read from the
  compiled ``MjModel`` of each arm, never copied; C is the Christoffel matrix of that M.
  G follows ``plant.gravity``: physical (the masses under ``opt.gravity``), none, or the
  paper's printed G of (36), so it always matches what the MuJoCo plant applies.
- ``paper``: the printed (34)-(36) literally, C as printed in (35), coefficients from the
  ``[paper_model]`` section. Always the printed G (it is the paper's model, whole).

:class:`AnalyticPlant` integrates either one with MuJoCo's Euler step (semi-implicit:
``qvel += dt * qacc``, then ``qpos += dt * qvel``), so that with the consistent model it
reproduces the MuJoCo plant to rounding error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fts_mj.errors import ModelError, ScenarioError
from fts_mj.model.plant import paper_gravity

KINDS = ("consistent", "paper")


@dataclass(frozen=True)
class ArmParameters:
    """A planar 2R arm in the plane normal to its (parallel) hinge axes, per arm (N,) arrays.

    M = [[A + 2 B cos(q2 + d2), D + B cos(q2 + d2)], [D + B cos(q2 + d2), D]] + armature, with
    A = I1 + m1 r1^2 + m2 L^2 + D, B = m2 L r2, D = I2 + m2 r2^2 (angles offset by the
    reference pose); gravity potential from the COM positions in the plane.
    """

    m1: np.ndarray  # [kg]
    m2: np.ndarray
    I1: np.ndarray  # [kg m^2] COM inertia about the hinge axis
    I2: np.ndarray
    r1: np.ndarray  # [m] shoulder -> COM of link 1 (in the plane)
    th1: np.ndarray  # [rad] its angle in link 1's frame at q = qpos0
    L: np.ndarray  # [m] shoulder -> elbow
    beta: np.ndarray  # [rad] its angle
    r2: np.ndarray  # [m] elbow -> COM of link 2
    th2: np.ndarray  # [rad] its angle in link 2's frame at q = qpos0
    g: np.ndarray  # (N, 2) gravity [m/s^2] in the plane basis (u, w) of each arm
    q0: np.ndarray  # (N, 2) reference angles qpos0
    armature: np.ndarray  # (N, 2) [kg m^2] added to M's diagonal, as MuJoCo does

    @property
    def A(self):
        """A = I1 + m1 r1² + m2 L² + D, (N,) [kg m^2]."""
        return self.I1 + self.m1 * self.r1**2 + self.m2 * self.L**2 + self.D

    @property
    def B(self):
        """B = m2 L r2, (N,) [kg m^2]."""
        return self.m2 * self.L * self.r2

    @property
    def D(self):
        """D = I2 + m2 r2², (N,) [kg m^2]."""
        return self.I2 + self.m2 * self.r2**2

    @property
    def gravity_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(m1 lc1 + m2 l1, m2 lc2) [kg m]: the coefficients of cos q1 and cos(q1 + q2)
        in the physical G when the COMs lie on the links (what the paper's a4, a5 would be)."""
        return self.m1 * self.r1 + self.m2 * self.L, self.m2 * self.r2


def arm_parameters(scene) -> ArmParameters:
    """Read each arm's planar parameters from the compiled scene (``CompiledScene``).

    Kinematics are evaluated at the reference pose ``qpos0`` in world coordinates, so the
    arms may be mounted anywhere and with any orientation; the two hinges must be parallel
    and nothing else may move with the arm (its subtree mass is that of its two links).
    """
    import mujoco

    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    link1, link2 = scene.body_ids("link1"), scene.body_ids("link2")
    n = scene.n_agents
    out = {k: np.zeros(n) for k in ("m1", "m2", "I1", "I2", "r1", "th1", "L", "beta", "r2", "th2")}
    g = np.zeros((n, 2))
    q0 = np.zeros((n, 2))
    arm = np.zeros((n, 2))
    for i in range(n):
        b1, b2 = int(link1[i]), int(link2[i])
        if b1 < 0 or b2 < 0:
            raise ModelError("the analytic model needs bodies named 'link1' and 'link2' in every arm")
        j1, j2 = int(m.body_jntadr[b1]), int(m.body_jntadr[b2])
        if m.body_jntnum[b1] != 1 or m.body_jntnum[b2] != 1 or m.jnt_type[j1] != mujoco.mjtJoint.mjJNT_HINGE \
                or m.jnt_type[j2] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ModelError(f"arm{i + 1}: the analytic model needs exactly one hinge on link1 and on link2")
        a = d.xaxis[j1].copy()
        if np.linalg.norm(np.cross(a, d.xaxis[j2])) > 1e-12 or a @ d.xaxis[j2] < 0:
            raise ModelError(f"arm{i + 1}: the analytic model is planar; the shoulder and elbow axes must be parallel")
        mass1, mass2 = float(m.body_mass[b1]), float(m.body_mass[b2])
        if abs(m.body_subtreemass[b1] - mass1 - mass2) > 1e-12 * max(1.0, mass1 + mass2):
            raise ModelError(f"arm{i + 1}: link1's subtree carries mass outside link1 and link2; "
                             "the analytic model has two bodies only")
        # plane basis: u along the link-1 direction projected on the plane, w = a x u
        s, e = d.xanchor[j1], d.xanchor[j2]
        ref = _perp(e - s, a)
        if np.linalg.norm(ref) < 1e-12:
            ref = _perp(d.xmat[b1].reshape(3, 3)[:, 0], a)
        u = ref / np.linalg.norm(ref)
        w = np.cross(a, u)

        def polar(v):
            return float(np.hypot(v @ u, v @ w)), float(np.arctan2(v @ w, v @ u))

        out["L"][i], out["beta"][i] = polar(e - s)
        out["r1"][i], out["th1"][i] = polar(d.xipos[b1] - s)
        out["r2"][i], out["th2"][i] = polar(d.xipos[b2] - e)
        out["m1"][i], out["m2"][i] = mass1, mass2
        for key, b in (("I1", b1), ("I2", b2)):
            R = d.ximat[b].reshape(3, 3)
            out[key][i] = float(a @ (R @ np.diag(m.body_inertia[b]) @ R.T) @ a)
        g[i] = m.opt.gravity @ u, m.opt.gravity @ w
        q0[i] = m.qpos0[m.jnt_qposadr[j1]], m.qpos0[m.jnt_qposadr[j2]]
        arm[i] = m.dof_armature[m.jnt_dofadr[j1]], m.dof_armature[m.jnt_dofadr[j2]]
    return ArmParameters(**out, g=g, q0=q0, armature=arm)


def _perp(v, a):
    return v - (v @ a) * a


class ConsistentModel:
    """M of the MJCF arm, its Christoffel C, and G per ``gravity`` (physical/none/paper)."""

    name = "consistent"

    def __init__(self, params: ArmParameters, *, gravity: str = "physical", paper=None):
        if gravity not in ("physical", "none", "paper"):
            raise ScenarioError(f"gravity {gravity!r} is not one of 'physical', 'none', 'paper'")
        self.p = params
        self.gravity = gravity
        self.paper = paper
        self.n_agents = len(params.m1)

    def _phase(self, x):
        # angle between link 1's elbow direction and link 2's COM direction
        p = self.p
        return x[..., 1] - p.q0[:, 1] + p.th2 - p.beta

    def M(self, x: np.ndarray) -> np.ndarray:
        """M(x) (..., N, 2, 2) [kg m^2], armature included, at angles x (..., N, 2) [rad]."""
        p = self.p
        c = p.B * np.cos(self._phase(x))
        M = np.empty(x.shape[:-1] + (2, 2))
        M[..., 0, 0] = p.A + 2 * c + p.armature[:, 0]
        M[..., 0, 1] = M[..., 1, 0] = p.D + c
        M[..., 1, 1] = p.D + p.armature[:, 1]
        return M

    def C(self, x: np.ndarray, xd: np.ndarray) -> np.ndarray:
        """Christoffel matrix: h = B sin(phase), C = [[-h q2', -h (q1' + q2')], [h q1', 0]]."""
        h = self.p.B * np.sin(self._phase(x))
        C = np.zeros(x.shape[:-1] + (2, 2))
        C[..., 0, 0] = -h * xd[..., 1]
        C[..., 0, 1] = -h * (xd[..., 0] + xd[..., 1])
        C[..., 1, 0] = h * xd[..., 0]
        return C

    def G(self, x: np.ndarray) -> np.ndarray:
        """G(x) (..., N, 2) [N m] per ``gravity``: physical, none (zeros) or the printed (36)."""
        if self.gravity == "paper":
            pm = self.paper
            return paper_gravity(x, pm.a4, pm.a5, pm.g)
        p = self.p
        if self.gravity == "none":
            return np.zeros(x.shape)
        a1 = x[..., 0] - p.q0[:, 0]
        a12 = a1 + x[..., 1] - p.q0[:, 1]
        # G = dV/dq with V = -sum m g . p_com; d/dq of a planar point r e^{i th} is r i e^{i th}
        gu, gw = p.g[:, 0], p.g[:, 1]

        def dV(r, th):
            return -r * (-gu * np.sin(th) + gw * np.cos(th))

        G2 = p.m2 * dV(p.r2, a12 + p.th2)
        G1 = p.m1 * dV(p.r1, a1 + p.th1) + p.m2 * dV(p.L, a1 + p.beta) + G2
        return np.stack([G1, G2], axis=-1)

    def dynamics(self, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M (..., N, 2, 2) [kg m^2], h = C x' + G (..., N, 2) [N m]) at x, x' (..., N, 2)."""
        return self.M(x), np.einsum("...ij,...j->...i", self.C(x, xd), xd) + self.G(x)


class PaperModel:
    """The printed (34)-(36): M, C as printed in (35) (not the Christoffel matrix of M), G."""

    name = "paper"

    def __init__(self, paper, n_agents: int):
        self.pm = paper
        self.n_agents = n_agents

    def M(self, x: np.ndarray) -> np.ndarray:
        """The printed M(x) (34), (..., 2, 2) [kg m^2], at angles x (..., 2) [rad]."""
        a1, a2, a3 = self.pm.a1, self.pm.a2, self.pm.a3
        c = np.cos(x[..., 1])
        M = np.empty(x.shape[:-1] + (2, 2))
        M[..., 0, 0] = a1 + a2 + 4 * a3 * c
        M[..., 0, 1] = M[..., 1, 0] = a2 + 2 * a3 * c
        M[..., 1, 1] = a2
        return M

    def C(self, x: np.ndarray, xd: np.ndarray) -> np.ndarray:
        """(35) as printed: [[-2 a3 q2' sin q2, -a3 q2' sin q2], [-a3 q2' sin q2, 0]]."""
        k = self.pm.a3 * xd[..., 1] * np.sin(x[..., 1])
        C = np.zeros(x.shape[:-1] + (2, 2))
        C[..., 0, 0] = -2 * k
        C[..., 0, 1] = C[..., 1, 0] = -k
        return C

    def G(self, x: np.ndarray) -> np.ndarray:
        """The printed G(x) (36), (..., 2) [N m]."""
        return paper_gravity(x, self.pm.a4, self.pm.a5, self.pm.g)

    def dynamics(self, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M (..., 2, 2) [kg m^2], h = C x' + G (..., 2) [N m]) of (34)-(36) at x, x' (..., 2)."""
        return self.M(x), np.einsum("...ij,...j->...i", self.C(x, xd), xd) + self.G(x)


def make_dynamics_model(kind: str, scenario, scene=None):
    """The controller's (or a plant's) analytic model: kind 'consistent' or 'paper'."""
    if kind == "consistent":
        if scene is None:
            from fts_mj.model.scene import compile_scene

            scene = compile_scene(scenario)
        return ConsistentModel(arm_parameters(scene), gravity=scenario.plant.gravity, paper=scenario.paper_model)
    if kind == "paper":
        return PaperModel(scenario.paper_model, scenario.network.n_agents)
    raise ScenarioError(f"analytic model {kind!r} is not one of {', '.join(map(repr, KINDS))}")


class AnalyticPlant:
    """An analytic model integrated with MuJoCo's Euler step (see the module docstring).

    Same protocol as :class:`fts_mj.model.plant.MujocoPlant`: ``prepare`` evaluates M, h at the
    current state, ``apply(tau)`` solves M qacc = tau - h and advances one step.
    """

    def __init__(self, model, *, dt: float, torque_limit: np.ndarray | None = None):
        self.model = model
        self.torque_limit = torque_limit  # (dof,) [N m] or None: tau is clipped to it, as MuJoCo's forcerange does
        self._applied = None
        self.n_agents = model.n_agents
        self.dt = float(dt)
        self.time = 0.0
        self._x = np.zeros((self.n_agents, 2))
        self._xd = np.zeros((self.n_agents, 2))
        self._M = self._h = None

    def reset(self, x: np.ndarray, xd: np.ndarray) -> None:
        """Set x, x' (N, 2) [rad], [rad/s] and the time to 0."""
        self._x = np.array(x, dtype=float).reshape(self.n_agents, 2)
        self._xd = np.array(xd, dtype=float).reshape(self.n_agents, 2)
        self.time = 0.0
        self._M = self._h = None

    def prepare(self) -> None:
        """Evaluate M and h = C x' + G at the current state."""
        self._M, self._h = self.model.dynamics(self._x, self._xd)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """x, x' (N, 2) [rad], [rad/s]; apply() replaces them, never changes them in place."""
        return self._x, self._xd

    def dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """M (N, 2, 2) [kg m^2] and h = C x' + G (N, 2) [N m] of the last prepare() (None after apply)."""
        return self._M, self._h

    def acceleration(self, tau: np.ndarray) -> np.ndarray:
        """x'' = M⁻¹ (τ − h), (N, 2) [rad/s^2], for torques τ (N, 2) [N m] (M, h of prepare())."""
        return np.linalg.solve(self._M, (np.asarray(tau) - self._h)[..., None])[..., 0]

    def apply(self, tau: np.ndarray) -> None:
        """Apply torques τ (N, 2) [N m] for one semi-implicit Euler step of dt (prepares first if needed)."""
        if self._M is None:
            self.prepare()
        if self.torque_limit is not None:
            tau = np.clip(tau, -self.torque_limit, self.torque_limit)
        self._applied = np.array(tau, dtype=float)
        qacc = self.acceleration(tau)
        # MuJoCo's Euler: velocity first, then position with the new velocity (new arrays,
        # so states handed out by state() are not changed under the caller's feet)
        self._xd = self._xd + self.dt * qacc
        self._x = self._x + self.dt * self._xd
        self.time += self.dt
        self._M = self._h = None


    def applied_torque(self) -> np.ndarray:
        """Joint torques (N, 2) [N m] of the last apply(), after the torque limit."""
        return self._applied


def make_analytic_plant(scenario, scene=None) -> AnalyticPlant:
    """plant.kind 'analytic' (the consistent model of the MJCF arm) or 'paper' (printed)."""
    kind = scenario.plant.kind
    if kind not in ("analytic", "paper"):
        raise ScenarioError(f"plant.kind {kind!r} is not an analytic plant ('analytic' or 'paper')")
    if kind == "analytic":
        if scene is None:
            from fts_mj.model.scene import compile_scene

            scene = compile_scene(scenario)
        _check_rigid(scene)
        model = make_dynamics_model("consistent", scenario, scene)
    else:
        model = make_dynamics_model("paper", scenario, scene)
    from fts_mj.model.scene import torque_limits

    return AnalyticPlant(model, dt=scenario.sim.dt, torque_limit=torque_limits(scenario, 2))


def _check_rigid(scene) -> None:
    """The analytic plant has rigid-body terms only: refuse a model with passive forces,
    limits or friction that the MuJoCo plant would apply and it would not."""
    m = scene.model
    dofs = scene.dof_adr.ravel()
    jnts = m.dof_jntid[dofs]
    bad = [name for name, arr in (("damping", m.dof_damping[dofs]), ("frictionloss", m.dof_frictionloss[dofs]),
                                  ("stiffness", m.jnt_stiffness[jnts]), ("limited", m.jnt_limited[jnts]))
           if np.any(arr != 0)]
    if bad:
        raise ModelError(f"the analytic plant models rigid-body terms only; the arm's joints have {', '.join(bad)} "
                         "(set them to 0 in the MJCF or use plant.kind='mujoco')")
