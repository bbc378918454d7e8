"""The constants of the control law (16)-(19), (25), gathered from a scenario."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Law:
    k1: float
    k2: float
    k3: float
    k4: float
    a: float
    y: float
    y1: float
    u: float
    alpha: float
    sig_delta: float  # boundary layer on sig of (16), (17) (0: exact)
    estimator_sig_delta: float  # boundary layer on sig of (19)
    phi_dot: str  # "analytic" | "backward"
    phi_dot_floor: float
    dt: float  # control period [s] (estimator integration, backward difference)

    @classmethod
    def from_scenario(cls, scenario) -> "Law":
        g, c = scenario.gains, scenario.controller
        return cls(k1=g.k1, k2=g.k2, k3=g.k3, k4=g.k4, a=g.a, y=g.y, y1=g.y1, u=g.u, alpha=g.alpha,
                   sig_delta=c.sig_delta, estimator_sig_delta=c.estimator_sig_delta, phi_dot=c.phi_dot, phi_dot_floor=c.phi_dot_floor,
                   dt=scenario.sim.dt)
