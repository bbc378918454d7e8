"""All followers' controllers at once, as arrays: the fast path.

The arithmetic is :class:`fts_mj.control.reference.FollowerAgent`'s, agent by agent: row i of every
array is follower i + 1, and its torque depends only on its own state and on the links
the gate reports delivered to it (``mask``). Neighbour sums run over the edge list
(``np.add.reduceat`` on links sorted by receiver), so a tick costs O(N + E).
"""
from __future__ import annotations

import numpy as np

from fts_mj.network.graph import EdgeList
from fts_mj.control.params import Law
from fts_mj.control.sig import dsig, sig


class BatchFollowers:
    def __init__(self, law: Law, edges: EdgeList, estimator_edges: EdgeList, vhat0: np.ndarray):
        self.law = law
        self.edges = edges
        self.est_edges = estimator_edges
        n = edges.n
        self.vhat = np.array(vhat0, dtype=float).reshape(n, 2)
        # stacked node arrays, row 0 the leader, rows 1..N the followers (reused every tick)
        self._X = np.zeros((n + 1, 2))
        self._V = np.zeros((n + 1, 2))
        self._S = np.zeros((n + 1, 2))
        self._VH = np.zeros((n + 1, 2))
        self._prev_phi = np.zeros((n, 2))
        self._prev_heard = np.zeros(n, dtype=bool)
        self.phi = np.zeros((n, 2))
        self.phi_dot = np.zeros((n, 2))
        self.s = np.zeros((n, 2))
        self.psi = np.zeros((n, 2))

    def _sum(self, edges: EdgeList, values: np.ndarray) -> np.ndarray:
        return np.add.reduceat(values, edges.starts, axis=0)

    def torque(self, x, xd, M, h, x0, xd0, mask, est_mask) -> np.ndarray:
        """Torques (N, 2) for states x, xd (N, 2), M (N, 2, 2), h = C x' + G (N, 2), the
        leader's x0, xd0 (2,), and per-link delivery masks of G and G_B (E,), (E_B,)."""
        law, e, eb = self.law, self.edges, self.est_edges
        X, V, S, VH = self._X, self._V, self._S, self._VH
        X[0], X[1:] = x0, x
        V[0], V[1:] = xd0, xd
        w = e.weight * mask  # a_ij where the link delivered, else 0
        w2 = w[:, None]
        dx = X[e.recv] - X[e.send]
        dv = V[e.recv] - V[e.send]
        phi = -self._sum(e, w2 * (law.k1 * dx + law.k2 * sig(dx, law.alpha, law.sig_delta)))
        heard = self._sum(e, w) > 0
        if law.phi_dot == "analytic":
            phi_dot = -self._sum(e, w2 * (law.k1 * dv + law.k2 * dsig(dx, law.alpha, law.sig_delta, law.phi_dot_floor) * dv))
        else:
            ok = (heard & self._prev_heard)[:, None]
            phi_dot = np.where(ok, (phi - self._prev_phi) / law.dt, 0.0)
            self._prev_phi = phi
            self._prev_heard = heard
        s = xd - self.vhat - phi
        S[1:] = s  # S[0] stays 0: the leader's s_0
        ds = S[e.recv] - S[e.send]
        psi = -self._sum(e, w2 * (law.k3 * ds + law.k4 * sig(ds, law.alpha, law.sig_delta)))
        rate = self.estimator_rate(self.vhat, xd0, est_mask)
        v = psi + phi_dot + law.y * phi - law.a * s - law.y * (xd - self.vhat)
        tau = np.einsum("nij,nj->ni", M, v) + h
        self.vhat = self.vhat + law.dt * rate
        self.phi, self.phi_dot, self.s, self.psi = phi, phi_dot, s, psi
        return tau

    def estimator_rate(self, vhat, xd0, est_mask) -> np.ndarray:
        """d vhat / dt of (19), (N, 2), from the delivered estimates of G_B's links."""
        law, eb, VH = self.law, self.est_edges, self._VH
        VH[0], VH[1:] = xd0, vhat
        wb = (eb.weight * est_mask)[:, None]
        z = self._sum(eb, wb * (VH[eb.recv] - VH[eb.send]))
        return -law.y1 * sig(z, law.u, law.estimator_sig_delta)
