"""One follower's controller, written plainly: the reference the batch fast path must equal.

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

from fts_mj.network.gate import LEADER, Message
from fts_mj.control.params import Law
from fts_mj.control.sig import dsig, sig


@dataclass(frozen=True)
class StatePayload:
    x: np.ndarray  # (2,) [rad]
    xd: np.ndarray  # (2,) [rad/s]
    vhat: np.ndarray  # (2,) velocity estimate; the leader sends its true velocity


@dataclass(frozen=True)
class SPayload:
    s: np.ndarray  # (2,) virtual error (18); the leader's is 0


class FollowerAgent:
    def __init__(self, agent_id: int, law: Law, *, weights: dict[int, float],
                 estimator_weights: dict[int, float], vhat0: np.ndarray):
        self.id = agent_id
        self.law = law
        self.weights = dict(weights)  # a_ij by sender (0 = leader)
        self.estimator_weights = dict(estimator_weights)  # b_ij by sender
        self.vhat = np.array(vhat0, dtype=float)
        self._prev_phi: np.ndarray | None = None  # phi of the previous tick, if it communicated
        # what the last tick computed, for logging and tests
        self.phi = np.zeros(2)
        self.phi_dot = np.zeros(2)
        self.s = np.zeros(2)
        self.psi = np.zeros(2)

    @property
    def contacts(self) -> set[int]:
        """Nodes this agent listens to (G and G_B neighbours)."""
        return set(self.weights) | set(self.estimator_weights)

    def state_message(self, receiver: int, t: float, x: np.ndarray, xd: np.ndarray) -> Message:
        return Message(self.id, receiver, t, StatePayload(np.array(x), np.array(xd), self.vhat.copy()))

    def virtual_error(self, x: np.ndarray, xd: np.ndarray, inbox: list[Message]) -> np.ndarray:
        """phi_i (16), phi_i' and s_i (18) from the delivered state messages."""
        law = self.law
        phi = np.zeros(2)
        phi_dot = np.zeros(2)
        self._est_sum = np.zeros(2)
        self._heard = False
        for m in inbox:
            p: StatePayload = m.payload
            a = self.weights.get(m.sender, 0.0)
            if a:
                self._heard = True
                dx, dv = x - p.x, xd - p.xd
                phi -= a * (law.k1 * dx + law.k2 * sig(dx, law.alpha, law.sig_delta))
                phi_dot -= a * (law.k1 * dv + law.k2 * dsig(dx, law.alpha, law.sig_delta, law.phi_dot_floor) * dv)
            b = self.estimator_weights.get(m.sender, 0.0)
            if b:
                self._est_sum += b * (self.vhat - p.vhat)
        if law.phi_dot == "backward":
            # one-sided difference; phi jumps when communication resumes, so the first
            # tick of an interval has no usable previous value
            phi_dot = (phi - self._prev_phi) / law.dt if (self._heard and self._prev_phi is not None) else np.zeros(2)
        self._prev_phi = phi.copy() if self._heard else None
        self.phi, self.phi_dot = phi, phi_dot
        self.s = xd - self.vhat - phi
        return self.s

    def s_message(self, receiver: int, t: float) -> Message:
        return Message(self.id, receiver, t, SPayload(self.s.copy()))

    def torque(self, xd: np.ndarray, M: np.ndarray, h: np.ndarray, inbox: list[Message]) -> np.ndarray:
        """psi_i (17), tau_i (25), then one Euler step of the estimator (19)."""
        law = self.law
        psi = np.zeros(2)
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


def leader_state_message(receiver: int, t: float, x0: np.ndarray, xd0: np.ndarray) -> Message:
    return Message(LEADER, receiver, t, StatePayload(np.array(x0), np.array(xd0), np.array(xd0)))


def leader_s_message(receiver: int, t: float) -> Message:
    return Message(LEADER, receiver, t, SPayload(np.zeros(2)))
