"""The laws shipped with the testbed, on the public interface (:mod:`fts_mj.control.law`).

- :class:`PaperLaw` (``controller.law = "paper"``): the paper's (16)-(19), (25). Its arithmetic is
  :class:`fts_mj.control.reference.FollowerAgent`'s, its fast path the compiled kernel; the run
  loop's ``"paper"`` uses those two directly, so the paper's run is unchanged, and this class is
  the same law through the public interface (tested to 1e-12 per tick).
- :class:`LinearLaw` (``"linear"``): the same structure with every sig(z)^α and sig(z)^u
  replaced by z (α = u = 1): asymptotic (exponential), not finite-time.
- :class:`MeiRenMa` (``"mei_ren_ma"``): the leader-following sliding-variable law of Mei, Ren and
  Ma (IEEE TAC 56(6):1415-1421, 2011), case (i), a leader of constant velocity.
"""
from __future__ import annotations

import numpy as np

from fts_mj.control.law import Exchange, Law, Param, State
from fts_mj.control.params import LawParams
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
        """One :class:`FollowerAgent` holds the estimator and does the arithmetic."""
        a = self.agent
        self.core = FollowerAgent(a.id, self.law_params(a.scenario), weights=dict(a.weights),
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

    @classmethod
    def fast_path(cls, scenario, params, edges, estimator_edges, vhat0):
        """The compiled kernel (:class:`fts_mj.control.compiled.CompiledFollowers`) with these constants;
        None for a subclass that changes what the law computes or logs (its own Python code must
        run, not the kernel), so only a subclass that changes :meth:`law_params` keeps it."""
        from fts_mj.control.compiled import CompiledFollowers

        def owner(name: str) -> type:  # the class whose definition of ``name`` cls uses
            return next(k for k in cls.__mro__ if name in k.__dict__)

        if cls.log or any(owner(name) not in PaperLaw.__mro__ for name in ("setup", "send", "torque", "leader_send")):
            return None
        return CompiledFollowers(cls.law_params(scenario), edges, estimator_edges, vhat0)


class LinearLaw(PaperLaw):
    """``linear``: the paper's structure (16)-(19), (25) with every sig(z)^α and sig(z)^u replaced
    by its argument z, i.e. α = u = 1 with the scenario's gains: φ_i = −Σ a_ij (k1 + k2)(x_i − x_j),
    ψ_i = −Σ a_ij (k3 + k4)(s_i − s_j), dv̂_i/dt = −y1 Σ b_ij (v̂_i − v̂_j). Linear, so asymptotic
    (exponential) instead of finite-time. Source: the paper's law (docs/paper.md) with its
    fractional powers removed, i.e. linear leader-following consensus with a distributed velocity
    estimator of the leader (Hong, Hu and Gao, Automatica 42(7):1177-1182, 2006)."""

    name = "linear"

    @classmethod
    def law_params(cls, scenario) -> LawParams:
        """The scenario's constants with α = u = 1 (sig(z)^1 = z exactly, d sig/dz = 1)."""
        return LawParams.from_scenario(scenario)._replace(alpha=1.0, u=1.0)


class MeiRenMa(Law):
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

    exchanges = (Exchange("G+G_B", "state x, ẋ, v̂"),)
    name = "mei_ren_ma"
    params = {"alpha": Param(8.0, "gain on neighbours' position errors in ẋ_r [1/s]", low=0.0),
              "gamma": Param(1.2, "gain of the leader-velocity estimator [1/s]", low=0.0),
              "k": Param(1.7, "decay rate of the sliding variable s [1/s]", low=0.0)}
    log = ("xr_dot",)

    def setup(self) -> None:
        """The estimate starts at initial.vhat."""
        self.vhat = np.array(self.agent.vhat0, dtype=float)
        self.s = np.zeros(self.agent.dof)
        self.xr_dot = np.zeros(self.agent.dof)

    def send(self, exchange, state, inbox):
        """x_i, ẋ_i and v̂_i, to neighbours of G and G_B."""
        return {"x": state.x, "xd": state.xd, "vhat": self.vhat}

    @classmethod
    def leader_send(cls, exchange, t, x0, xd0, params):
        """x0, ẋ0, and ẋ0 in place of an estimate."""
        return {"x": x0, "xd": xd0, "vhat": xd0}

    def torque(self, state, inbox):
        """τ_i = M_i (ẍ_ri − k s_i) + h_i [N m]; then one Euler step of the estimator."""
        p, a = self.p, self.agent
        ex = np.zeros(a.dof)  # Σ a_ij (x_i − x_j)
        ev = np.zeros(a.dof)  # Σ a_ij (ẋ_i − ẋ_j)
        est = np.zeros(a.dof)  # Σ b_ij (v̂_i − v̂_j)
        for m in inbox[0]:
            w, b = a.weights.get(m.sender, 0.0), a.estimator_weights.get(m.sender, 0.0)
            ex += w * (state.x - m.payload["x"])
            ev += w * (state.xd - m.payload["xd"])
            est += b * (self.vhat - m.payload["vhat"])
        vhat_rate = -p.gamma * est
        self.xr_dot = self.vhat - p.alpha * ex
        xr_ddot = vhat_rate - p.alpha * ev
        self.s = state.xd - self.xr_dot
        tau = state.M @ (xr_ddot - p.k * self.s) + state.h
        self.vhat = self.vhat + state.dt * vhat_rate
        return tau
