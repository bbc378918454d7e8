"""The laws shipped with the testbed, on the public interface (:mod:`fts_mj.control.law`).

- :class:`PaperLaw` (``controller.law = "paper"``): the paper's (16)-(19), (25) in the message
  form. Its arithmetic is :class:`fts_mj.control.reference.FollowerAgent`'s; it is the per-agent
  reference (``controller.implementation = "reference"``), the independent check of the
  compiled kernel :mod:`fts_mj.control.compiled`, which the paper's compiled run uses.
- :class:`LinearLaw` (``"linear"``): the same structure with every sig(z)^α and sig(z)^u
  replaced by z (α = u = 1): asymptotic (exponential), not finite-time. Array form.
- :class:`MeiRenMa` (``"mei_ren_ma"``): the leader-following sliding-variable law of Mei, Ren and
  Ma (IEEE TAC 56(6):1415-1421, 2011), case (i), a leader of constant velocity. Array form.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from fts_mj.control.law import ArrayLaw, Exchange, Law, Param, State
from fts_mj.control.params import LawParams, PhiDot
from fts_mj.control.reference import FollowerAgent, SPayload, StatePayload


class PaperLaw(Law):
    """The paper's law (16)-(19), (25) on the public interface; gains from the scenario's [gains]
    and [controller] (sig_delta, phi_dot...), no [controller.params].

    Two exchanges per tick: (x_j, ẋ_j, v̂_j) over G and G_B (the leader sends x0, ẋ0, ẋ0), then
    s_j over G (the leader's s_0 = 0), so that ψ_i (17) uses this tick's s_j. With no message
    (rest) φ_i = ψ_i = 0 and the estimator is frozen. Source: the paper (docs/paper.md)."""

    exchanges = (Exchange("G+G_B", "state x, ẋ, v̂"), Exchange("G", "virtual error s"))
    name = "paper"
    discretizations = ("explicit", "implicit")  # FollowerAgent and the kernel implement both

    @classmethod
    def law_params(cls, scenario) -> LawParams:
        """The kernel's constants for this law from ``scenario``."""
        return LawParams.from_scenario(scenario)

    def setup(self) -> None:
        """One :class:`FollowerAgent` holds the estimator and does the arithmetic, with the
        scenario's constants (or those the runtime was given as ``p.law``)."""
        a = self.agent
        law = getattr(self.p, "law", None)
        law = self.law_params(a.scenario) if law is None else law
        self.core = FollowerAgent(a.id, law, weights=dict(a.weights),
                                  estimator_weights=dict(a.estimator_weights), vhat0=a.vhat0)

    vhat = property(lambda self: self.core.vhat, doc="(dof,) [rad/s] the estimate v̂_i of (19)")
    phi = property(lambda self: self.core.phi, doc="(dof,) φ_i of (16)")
    phi_dot = property(lambda self: self.core.phi_dot, doc="(dof,) φ̇_i of (25)")
    psi = property(lambda self: self.core.psi, doc="(dof,) ψ_i of (17)")
    s = property(lambda self: self.core.s, doc="(dof,) s_i of (18)")

    def send(self, exchange: int, state: State, inbox):
        """Exchange 0: (x_i, ẋ_i, v̂_i); exchange 1: s_i of (18) from exchange 0's messages."""
        if exchange == 0:
            return StatePayload(np.array(state.x), np.array(state.xd), self.core.vhat.copy())
        self.core.virtual_error(state.x, state.xd, inbox[0])
        return SPayload(self.core.s.copy())

    @classmethod
    def leader_send(cls, exchange, t, x0, xd0, params):
        """(x0, ẋ0, ẋ0) in exchange 0 (its velocity in place of an estimate), s_0 = 0 in exchange 1."""
        if exchange == 0:
            return StatePayload(np.array(x0), np.array(xd0), np.array(xd0))
        return SPayload(np.zeros(len(x0)))

    def torque(self, state: State, inbox):
        """τ_i (25) [N m] (dof,) from exchange 1's s_j; advances the estimator (19) by one step."""
        return self.core.torque(state.xd, state.M, state.h, inbox[1])


# memory rows and payload fields of LinearLaw
L_VHAT, L_PHI, L_PHI_DOT, L_S, L_PSI, L_PREV_PHI, L_HEARD = range(7)
F_X, F_XD, F_VHAT = range(3)


class LinearLaw(ArrayLaw):
    """``linear``: the paper's structure (16)-(19), (25) with every sig(z)^α and sig(z)^u replaced
    by its argument z, i.e. α = u = 1 with the scenario's gains: φ_i = −Σ a_ij (k1 + k2)(x_i − x_j),
    ψ_i = −Σ a_ij (k3 + k4)(s_i − s_j), dv̂_i/dt = −y1 Σ b_ij (v̂_i − v̂_j). Linear, so asymptotic
    (exponential) instead of finite-time. Source: the paper's law (docs/paper.md) with its
    fractional powers removed, i.e. linear leader-following consensus with a distributed velocity
    estimator of the leader (Hong, Hu and Gao, Automatica 42(7):1177-1182, 2006).

    The arithmetic, operation for operation, of the paper's kernel with α = u = 1 (sig(z)^1 = z
    exactly), so that it gives the numbers the kernel gave it; ``controller.phi_dot =
    "backward"`` differences φ as the kernel does."""

    name = "linear"
    exchanges = (Exchange("G+G_B", "state x, ẋ, v̂", payload=("x", "xd", "vhat")),
                 Exchange("G", "virtual error s", payload=("s",)))
    memory = ("vhat", "phi", "phi_dot", "s", "psi", "prev_phi", "heard")

    @classmethod
    def constants(cls, scenario, p) -> SimpleNamespace:
        """The scenario's gains (its [gains]), the control period dt [s] and whether φ̇ is a backward difference."""
        lp = LawParams.from_scenario(scenario)
        return SimpleNamespace(k1=lp.k1, k2=lp.k2, k3=lp.k3, k4=lp.k4, a=lp.a, y=lp.y, y1=lp.y1, dt=lp.dt,
                               backward=lp.phi_dot == PhiDot.BACKWARD)

    @classmethod
    def initial(cls, agent, p) -> np.ndarray:
        """v̂ starts at initial.vhat, the rest at zero."""
        m = np.zeros((len(cls.memory), agent.dof))
        m[L_VHAT] = agent.vhat0
        return m

    @staticmethod
    def send(k, me, mem, inbox, p, out):
        """Exchange 0: (x_i, ẋ_i, v̂_i); exchange 1: s_i of (18) from exchange 0's data."""
        if k == 0:
            out[F_X] = me.x
            out[F_XD] = me.xd
            out[F_VHAT] = mem[L_VHAT]
            return
        m = inbox[0]
        heard = False
        for c in range(me.x.shape[0]):
            phi = 0.0
            phid = 0.0
            for d in range(m.a.shape[0]):
                w = m.a[d]
                if m.used[d] and w > 0.0:
                    heard = True
                    dx = me.x[c] - m.payload[d, F_X, c]
                    dv = me.xd[c] - m.payload[d, F_XD, c]
                    phi -= w * (p.k1 * dx + p.k2 * dx)
                    phid -= w * (p.k1 * dv + p.k2 * dv)
            mem[L_PHI, c] = phi
            if p.backward:
                phid = (phi - mem[L_PREV_PHI, c]) / p.dt
            mem[L_PHI_DOT, c] = phid
            mem[L_S, c] = me.xd[c] - mem[L_VHAT, c] - phi
            out[0, c] = mem[L_S, c]
        if p.backward:  # φ jumps when communication resumes: no difference across a silence
            if not (heard and mem[L_HEARD, 0] > 0.0):
                mem[L_PHI_DOT] = 0.0
            mem[L_PREV_PHI] = mem[L_PHI]
            mem[L_HEARD] = 1.0 if heard else 0.0

    @staticmethod
    def torque(me, mem, inbox, p):
        """τ_i (25) [N m] (dof,) from exchange 1's s_j; then one Euler step of the estimator (19)."""
        m0, m1 = inbox[0], inbox[1]
        dof = me.x.shape[0]
        v = np.empty(dof)
        for c in range(dof):
            psi = 0.0
            for d in range(m1.a.shape[0]):
                w = m1.a[d]
                if m1.used[d] and w > 0.0:
                    ds = mem[L_S, c] - m1.payload[d, 0, c]
                    psi -= w * (p.k3 * ds + p.k4 * ds)
            mem[L_PSI, c] = psi
            z = 0.0
            for d in range(m0.b.shape[0]):
                b = m0.b[d]
                if m0.used[d] and b > 0.0:
                    z += b * (mem[L_VHAT, c] - m0.payload[d, F_VHAT, c])
            vh = mem[L_VHAT, c]
            v[c] = psi + mem[L_PHI_DOT, c] + p.y * mem[L_PHI, c] - p.a * mem[L_S, c] - p.y * (me.xd[c] - vh)
            mem[L_VHAT, c] = vh - p.dt * p.y1 * z
        tau = np.empty(dof)
        for r in range(dof):  # M_i v + h_i summed in column order, as the kernel sums it
            t = me.M[r, 0] * v[0]
            for c in range(1, dof):
                t += me.M[r, c] * v[c]
            tau[r] = t + me.h[r]
        return tau


# memory rows of MeiRenMa
M_VHAT, M_S, M_XR_DOT = range(3)


class MeiRenMa(ArrayLaw):
    """``mei_ren_ma``: the sliding-variable tracking law of Mei, Ren and Ma, "Distributed
    coordinated tracking with a dynamic leader for multiple Euler-Lagrange systems", IEEE TAC
    56(6):1415-1421, 2011, in its case (i), a leader of constant velocity (the paper's ẋ0 = Q).

    Follower i estimates the leader's velocity, dv̂_i/dt = −γ Σ_j b_ij (v̂_i − v̂_j) (j = 0: the
    leader's ẋ0), and builds a reference velocity from its neighbours' errors,
    ẋ_ri = v̂_i − α Σ_j a_ij (x_i − x_j), ẍ_ri = dv̂_i/dt − α Σ_j a_ij (ẋ_i − ẋ_j), and the sliding
    variable s_i = ẋ_i − ẋ_ri. Torque: τ_i = M_i (ẍ_ri − k s_i) + h_i, so M_i ṡ_i = −k M_i s_i.

    The variant: the note's adaptive term Y_i θ̂_i = M q̈_r + C q̇_r + G becomes the testbed's
    known model M ẍ_r + h (a controller is given M_i and h_i = C_i ẋ_i + G_i, not C_i), with gain
    K_i = k M_i; this needs only what the gate delivers in one exchange per tick: x_j, ẋ_j, v̂_j
    of neighbours in G and G_B (case (ii)'s sliding-mode estimator needs a bound on the leader's
    acceleration and chatters at a 1 ms period). With no message (rest) the neighbour terms vanish,
    v̂_i is frozen and ẋ_i is driven to v̂_i. Defaults match the paper's k1 (α), y1 (γ), a + y (k)."""

    exchanges = (Exchange("G+G_B", "state x, ẋ, v̂", payload=("x", "xd", "vhat")),)
    name = "mei_ren_ma"
    params = {"alpha": Param(8.0, "gain on neighbours' position errors in ẋ_r [1/s]", low=0.0),
              "gamma": Param(1.2, "gain of the leader-velocity estimator [1/s]", low=0.0),
              "k": Param(1.7, "decay rate of the sliding variable s [1/s]", low=0.0)}
    memory = ("vhat", "s", "xr_dot")
    log = ("xr_dot",)

    @classmethod
    def initial(cls, agent, p) -> np.ndarray:
        """The estimate starts at initial.vhat; s and ẋ_r at zero."""
        m = np.zeros((len(cls.memory), agent.dof))
        m[M_VHAT] = agent.vhat0
        return m

    @staticmethod
    def send(k, me, mem, inbox, p, out):
        """x_i, ẋ_i and v̂_i, to neighbours of G and G_B (the leader sends x0, ẋ0, ẋ0)."""
        out[F_X] = me.x
        out[F_XD] = me.xd
        out[F_VHAT] = mem[M_VHAT]

    @staticmethod
    def torque(me, mem, inbox, p):
        """τ_i = M_i (ẍ_ri − k s_i) + h_i [N m]; then one Euler step of the estimator. Written per
        joint (compiled, every temporary array is an allocation; this way a tick has two, and
        M_i w is summed in column order, without a BLAS call)."""
        m = inbox[0]
        dof = me.x.shape[0]
        w = np.empty(dof)  # ẍ_ri − k s_i
        for c in range(dof):
            ex = 0.0  # Σ a_ij (x_i − x_j)
            ev = 0.0  # Σ a_ij (ẋ_i − ẋ_j)
            est = 0.0  # Σ b_ij (v̂_i − v̂_j)
            for d in range(m.used.shape[0]):
                if m.used[d]:
                    ex += m.a[d] * (me.x[c] - m.payload[d, F_X, c])
                    ev += m.a[d] * (me.xd[c] - m.payload[d, F_XD, c])
                    est += m.b[d] * (mem[M_VHAT, c] - m.payload[d, F_VHAT, c])
            vhat_rate = -p.gamma * est
            mem[M_XR_DOT, c] = mem[M_VHAT, c] - p.alpha * ex
            mem[M_S, c] = me.xd[c] - mem[M_XR_DOT, c]
            w[c] = (vhat_rate - p.alpha * ev) - p.k * mem[M_S, c]
            mem[M_VHAT, c] = mem[M_VHAT, c] + me.dt * vhat_rate
        tau = np.empty(dof)
        for r in range(dof):  # M_i w + h_i: a small matrix product through BLAS costs more than the tick's law
            t = me.M[r, 0] * w[0]
            for c in range(1, dof):
                t += me.M[r, c] * w[c]
            tau[r] = t + me.h[r]
        return tau
