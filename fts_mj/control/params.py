"""The constants of the control law (16)-(19), (25), gathered from a scenario.

One named record for both paths: the per-agent reference reads it as attributes, and the
compiled kernel receives the same record (numba passes a NamedTuple by value, fields by
name). No default lives here: every value comes from the scenario schema.
"""
from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple


class PhiDot(IntEnum):
    """How φ̇_i of (25) is obtained (``controller.phi_dot``)."""

    ANALYTIC = 0  # the one-sided derivative of (16), |z|^(α-1) floored at phi_dot_floor
    BACKWARD = 1  # (φ(t) − φ(t − dt)) / dt; zero on the first tick of a communication interval

    @classmethod
    def parse(cls, name: str) -> "PhiDot":
        """The member named ``name`` ("analytic" or "backward", any case)."""
        return cls[name.upper()]


class Discretization(IntEnum):
    """How the sig terms of (16), (17), (19) are sampled (``controller.discretization``)."""

    EXPLICIT = 0  # forward Euler: every term at the current sample (the paper's law as written)
    IMPLICIT = 1  # backward Euler of the terms an agent owns, neighbours held (docs/discretization.md)

    @classmethod
    def parse(cls, name: str) -> "Discretization":
        """The member named ``name`` ("explicit" or "implicit", any case)."""
        return cls[name.upper()]


class LawParams(NamedTuple):
    """Gains and options of the paper's law, as the scenario sets them."""

    k1: float  # (16): linear gain on x_i − x_j
    k2: float  # (16): gain on sig(x_i − x_j)^α
    k3: float  # (17): linear gain on s_i − s_j
    k4: float  # (17): gain on sig(s_i − s_j)^α
    a: float  # (25): gain on s_i
    y: float  # (25): gain on φ_i and on ẋ_i − v̂_i
    y1: float  # (19): estimator gain
    u: float  # (19): estimator exponent, in (0, 1)
    alpha: float  # (16), (17): exponent, in (0, 1)
    sig_delta: float  # boundary layer of sig in (16), (17); 0 = the exact law
    estimator_sig_delta: float  # boundary layer of sig in (19); 0 = exact
    phi_dot: int  # a PhiDot value
    phi_dot_floor: float  # floor on |z| in the analytic φ̇
    discretization: int  # a Discretization value
    dt: float  # [s] control period: the estimator's Euler step and the backward difference

    @classmethod
    def from_scenario(cls, scenario) -> "LawParams":
        """The law's constants from the scenario's [gains], [controller] and the control period
        (control.period, or sim.dt when it is "step")."""
        g, c = scenario.gains, scenario.controller
        period = scenario.sim.dt if scenario.control.period is None else scenario.control.period
        return cls(k1=g.k1, k2=g.k2, k3=g.k3, k4=g.k4, a=g.a, y=g.y, y1=g.y1, u=g.u, alpha=g.alpha,
                   sig_delta=c.sig_delta, estimator_sig_delta=c.estimator_sig_delta,
                   phi_dot=int(PhiDot.parse(c.phi_dot)), phi_dot_floor=c.phi_dot_floor,
                   discretization=int(Discretization.parse(c.discretization)), dt=period)
