"""One follower's controller of the paper's law, written plainly: the reference the compiled kernel must equal.

It runs as :class:`fts_mj.control.baselines.PaperLaw` on the per-agent law runtime
(:func:`fts_mj.control.runtime.paper_reference`), the one Python runtime of every law.

The agent sees only its own state (x_i, x_i', its M_i and C_i x_i' + G_i) and the messages the
gate delivered to it. A control tick has two exchanges, so that psi_i (17) uses the
neighbours' s_j of the same tick:

1. every node sends (x_j, x_j', vhat_j); the leader sends (x0, x0', x0');
2. every follower computes phi_i (16) and s_i (18) and sends s_i; the leader's s_0 is 0;
3. every follower computes psi_i (17), the torque (25) and advances its estimator (19).

With no message delivered (rest), phi_i = psi_i = 0 and the estimator is frozen.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fts_mj.control.implicit import solve_warm
from fts_mj.control.params import Discretization, LawParams, PhiDot
from fts_mj.control.sig import dsig, sig
from fts_mj.network.gate import Message


@dataclass(frozen=True)
class StatePayload:
    """Exchange 1's message: the sender's x (dof,) [rad], x' (dof,) [rad/s] and v̂ (dof,) [rad/s]."""

    x: np.ndarray  # (dof,) [rad]
    xd: np.ndarray  # (dof,) [rad/s]
    vhat: np.ndarray  # (dof,) velocity estimate; the leader sends its true velocity


@dataclass(frozen=True)
class SPayload:
    """Exchange 2's message: the sender's virtual error s (dof,) of (18)."""

    s: np.ndarray  # (dof,) virtual error (18); the leader's is 0


class FollowerAgent:
    """Follower ``agent_id``'s controller: its estimator state and what its last tick computed.

    ``weights`` are a_ij of G by sender (0 the leader), ``estimator_weights`` b_ij of G_B."""

    def __init__(self, agent_id: int, law: LawParams, *, weights: dict[int, float],
                 estimator_weights: dict[int, float], vhat0: np.ndarray):
        self.id = agent_id
        self.law = law
        self.weights = dict(weights)  # a_ij by sender (0 = leader)
        self.estimator_weights = dict(estimator_weights)  # b_ij by sender
        self.vhat = np.array(vhat0, dtype=float)
        self._prev_phi: np.ndarray | None = None  # phi of the previous tick, if it communicated
        # what the last tick computed, for logging and tests
        self.dof = k = len(self.vhat)  # joints per arm, from the estimate's length
        self.phi = np.zeros(k)
        self.phi_dot = np.zeros(k)
        self.s = np.zeros(k)
        self.psi = np.zeros(k)
        # the implicit law's last two roots of each equation (estimator, s, x) per joint, older
        # first: its solver's warm starts, as the kernel's work rows ROOTS on
        self._roots = np.zeros((3, k, 2))

    def virtual_error(self, x: np.ndarray, xd: np.ndarray, inbox: list[Message]) -> np.ndarray:
        """phi_i (16), phi_i' and s_i (18) from the delivered state messages."""
        law = self.law
        phi = np.zeros(self.dof)
        phi_dot = np.zeros(self.dof)
        self._est_sum = np.zeros(self.dof)
        self._est_weight = 0.0  # sum of the delivered b_ij, for the implicit estimator
        self._heard = False
        self._neighbours = []  # (a_ij, x_j, x'_j) delivered, for the implicit phi
        for m in inbox:
            p: StatePayload = m.payload
            a = self.weights.get(m.sender, 0.0)
            if a:
                self._heard = True
                self._neighbours.append((a, p.x, p.xd))
                dx, dv = x - p.x, xd - p.xd
                phi -= a * (law.k1 * dx + law.k2 * sig(dx, law.alpha, law.sig_delta))
                phi_dot -= a * (law.k1 * dv + law.k2 * dsig(dx, law.alpha, law.sig_delta, law.phi_dot_floor) * dv)
            b = self.estimator_weights.get(m.sender, 0.0)
            if b:
                self._est_sum += b * (self.vhat - p.vhat)
                self._est_weight += b
        if law.phi_dot == PhiDot.BACKWARD:
            # one-sided difference; phi jumps when communication resumes, so the first
            # tick of an interval has no usable previous value
            phi_dot = (phi - self._prev_phi) / law.dt if (self._heard and self._prev_phi is not None) else np.zeros(self.dof)
        self._prev_phi = phi.copy() if self._heard else None
        self.phi, self.phi_dot = phi, phi_dot
        self._x = np.array(x, dtype=float)  # own position, for the implicit phi
        self.s = xd - self.vhat - phi
        return self.s

    def torque(self, xd: np.ndarray, M: np.ndarray, h: np.ndarray, inbox: list[Message]) -> np.ndarray:
        """psi_i (17), tau_i (25) [N m] (dof,), then one Euler step of the estimator (19).

        ``xd`` (dof,) [rad/s], ``M`` (dof, dof) and ``h`` = C ẋ + G (dof,) at the current state.
        Under ``controller.discretization = "implicit"``: :meth:`implicit_torque`."""
        law = self.law
        if law.discretization == Discretization.IMPLICIT:
            return self.implicit_torque(xd, M, h, inbox)
        psi = np.zeros(self.dof)
        for m in inbox:
            a = self.weights.get(m.sender, 0.0)
            if a:
                ds = self.s - m.payload.s
                psi -= a * (law.k3 * ds + law.k4 * sig(ds, law.alpha, law.sig_delta))
        self.psi = psi
        v = psi + self.phi_dot + law.y * self.phi - law.a * self.s - law.y * (xd - self.vhat)
        tau = M @ v + h
        self.vhat = self.vhat - law.dt * law.y1 * sig(self._est_sum, law.u, law.estimator_sig_delta)
        return tau


    def implicit_torque(self, xd: np.ndarray, M: np.ndarray, h: np.ndarray, inbox: list[Message]) -> np.ndarray:
        """tau_i (25) [N m] (dof,) by backward Euler (docs/discretization.md), then v̂ ← v̂⁺.

        Per joint, with the neighbours' values held: the estimate v̂⁺ solves (19) at v̂⁺, the
        virtual error s⁺ solves ``s⁺ = s + dt (psi(s⁺) - (a + y) s⁺) - (v̂⁺ - v̂)``, and the next
        position x⁺ = x + dt x'⁺ solves ``x'⁺ = v̂⁺ + s⁺ + phi(x⁺)`` with the neighbours at
        x_j + dt x'_j; the torque is the one that gives that x'⁺. Arguments as :meth:`torque`."""
        law, dt = self.law, self.law.dt
        one = np.ones(1)
        a_s = np.array([self.weights.get(m.sender, 0.0) for m in inbox])
        s_j = np.array([m.payload.s for m in inbox]).reshape(len(inbox), self.dof)
        s_j, a_s = s_j[a_s > 0], a_s[a_s > 0]
        a_x = np.array([a for a, _, _ in self._neighbours])
        vnext, psi, phi_next, v = (np.zeros(self.dof) for _ in range(4))
        for c in range(self.dof):
            rate = 0.0
            if self._est_weight > 0.0:
                W = solve_warm(1.0, one * (dt * law.y1 * self._est_weight), np.zeros(1), 1, law.u,
                               law.estimator_sig_delta, self._est_sum[c], self._roots[0, c])
                rate = -law.y1 * sig(W, law.u, law.estimator_sig_delta)
            dvh = dt * rate
            vnext[c] = self.vhat[c] + dvh
            # s⁺ - s_i, with offsets s_j - s_i
            o_s = s_j[:, c] - self.s[c]
            rhs = -dvh - dt * (law.a + law.y) * self.s[c] + dt * law.k3 * float(np.sum(a_s * o_s))
            ds = solve_warm(1.0 + dt * (law.a + law.y + law.k3 * a_s.sum()), dt * law.k4 * a_s, o_s, len(a_s),
                            law.alpha, law.sig_delta, rhs, self._roots[1, c])
            psi[c] = -np.sum(a_s * (law.k3 * (ds - o_s) + law.k4 * sig(ds - o_s, law.alpha, law.sig_delta)))
            # eta = x⁺ - x_i - dt x'_i, with offsets x_j + dt x'_j - (x_i + dt x'_i)
            dx = np.array([self._x[c] - xj[c] for _, xj, _ in self._neighbours])
            dv = np.array([xdj[c] - xd[c] for _, _, xdj in self._neighbours])
            o_x = dt * dv - dx
            # dt (ds + dv̂ - phi_i + k1 sum_j a_ij o_j) with the O(1) k1 (x_j - x_i) parts cancelled
            rhs = dt * (ds + dvh + float(np.sum(a_x * (law.k2 * sig(dx, law.alpha, law.sig_delta) + dt * law.k1 * dv))))
            eta = solve_warm(1.0 + dt * law.k1 * a_x.sum(), dt * law.k2 * a_x, o_x, len(a_x), law.alpha,
                             law.sig_delta, rhs, self._roots[2, c])
            phi_next[c] = -np.sum(a_x * (law.k1 * (eta - o_x) + law.k2 * sig(eta - o_x, law.alpha, law.sig_delta)))
            v[c] = eta / (dt * dt)
        self.psi = psi
        self.phi_dot = (phi_next - self.phi) / dt  # the increment of phi the step applies
        self.vhat = vnext
        return M @ v + h
