"""The virtual leader's trajectories, the kinds of :data:`fts_mj.parts.LEADER` (``leader.kind``).

A leader is built as ``cls(leader_config, dof)`` from the scenario's [leader] section; it
keeps ``x0``, ``xd0`` (dof,) [rad, rad/s], which :meth:`at` fills in place (the arrays the
Python loop's controller reads), and :meth:`series` gives both at many times (the fused loop's
chunk, the video). ``keys``: the [leader] keys it reads, one value per joint each, which
:func:`fts_mj.simulation.Leader` checks against the arm's dof before building it.
"""
from __future__ import annotations

import numpy as np


class RampLeader:
    """``leader.kind = "ramp"``: the paper's (3), x0 = position + velocity t, ẋ0 = Q constant."""

    keys = ("position", "velocity")

    def __init__(self, cfg, dof: int):
        self.p0, self.Q = np.array(cfg.position, dtype=float), np.array(cfg.velocity, dtype=float)
        self.x0 = np.zeros(dof)
        self.xd0 = self.Q.copy()

    def at(self, t: float) -> None:
        """Set :attr:`x0`, :attr:`xd0` to the leader's state at t [s] (in place)."""
        self.x0[:] = self.p0 + self.Q * t

    def series(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x0, ẋ0 at the times ``t`` (rows,) [s]: each (rows, dof)."""
        return self.p0 + np.outer(t, self.Q), np.tile(self.Q, (len(t), 1))


class SineLeader:
    """``leader.kind = "sine"``: x0 = offset + amplitude sin(2 pi frequency t + phase) per joint,
    frequency [Hz]: a time-varying leader velocity, outside the paper's theory."""

    keys = ("offset", "amplitude", "frequency", "phase")

    def __init__(self, cfg, dof: int):
        self.off, self.amp = np.array(cfg.offset, dtype=float), np.array(cfg.amplitude, dtype=float)
        self.w, self.ph = 2 * np.pi * np.array(cfg.frequency, dtype=float), np.array(cfg.phase, dtype=float)
        self.x0 = np.zeros(dof)
        self.xd0 = np.zeros(dof)

    def at(self, t: float) -> None:
        """Set :attr:`x0`, :attr:`xd0` to the leader's state at t [s] (in place)."""
        arg = self.w * t + self.ph
        self.x0[:] = self.off + self.amp * np.sin(arg)
        self.xd0[:] = self.amp * self.w * np.cos(arg)

    def series(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x0, ẋ0 at the times ``t`` (rows,) [s]: each (rows, dof)."""
        arg = np.outer(t, self.w) + self.ph
        return self.off + self.amp * np.sin(arg), self.amp * self.w * np.cos(arg)
