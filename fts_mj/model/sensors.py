"""What the controller measures of its arm: noisy, quantised angles and velocities.

Off by default (the paper's law reads exact states). :class:`Sensors` turns the true state
at a control tick into the measured one. Noise is Gaussian and counter-based: each agent has
its own Philox stream keyed by (``sim.seed``, agent), drawn once per control tick, so the same
seed gives the same noise whatever else the run does.
"""
from __future__ import annotations

import math

import numpy as np

# a fixed word in the Philox key: the sensor streams differ from anything else seeded by sim.seed
_SENSOR_STREAM = 0x5E5502


def sensors_on(scenario) -> bool:
    """True when any [sensor] key departs from exact measurement."""
    s = scenario.sensor
    return (s.position_noise > 0 or s.velocity_noise > 0 or s.encoder_resolution > 0 or s.velocity != "true"
            or s.velocity_cutoff is not None)


class Sensors:
    """Measured x, ẋ (N, dof) [rad], [rad/s] from the true ones, once per control tick of
    ``period`` [s].

    Angles: x + N(0, position_noise²), then rounded to whole multiples of encoder_resolution
    (when > 0). Velocities: ``velocity = "true"``: ẋ + N(0, velocity_noise²); ``"difference"``:
    (measured x - previous measured x) / period + noise, where the first tick's "previous"
    sample is x(0) - ẋ(0) period (the sensor starts knowing the initial velocity). With
    ``velocity_cutoff`` fc [Hz] the velocity then passes a first-order low-pass filter,
    discretised exactly at the period: v_f += (1 - exp(-2 pi fc period)) (v - v_f), starting at
    the first tick's value."""

    def __init__(self, scenario, n_agents: int, dof: int, period: float):
        s = scenario.sensor
        self.sigma_x, self.sigma_v, self.res = s.position_noise, s.velocity_noise, s.encoder_resolution
        self.mode, self.period = s.velocity, float(period)
        self.gain = None if s.velocity_cutoff is None else 1.0 - math.exp(-2 * math.pi * s.velocity_cutoff * period)
        seed = int(scenario.sim.seed)
        self.rngs = [np.random.Generator(np.random.Philox(key=np.array([seed, (_SENSOR_STREAM << 20) + i],
                                                                        dtype=np.uint64)))
                     for i in range(n_agents)]
        self.n, self.dof = n_agents, dof
        self._prev = None  # previous measured angles (N, dof), for "difference"
        self._vf = None  # filter state (N, dof)
        self.x = np.zeros((n_agents, dof))  # the last measurement
        self.xd = np.zeros((n_agents, dof))

    def measure(self, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measured (x, ẋ) (N, dof) for the true ``x``, ``xd`` (N, dof) at this tick."""
        noise = np.stack([g.standard_normal((2, self.dof)) for g in self.rngs])  # (N, 2, dof): one draw per tick
        xm = np.asarray(x, dtype=float) + self.sigma_x * noise[:, 0]
        if self.res > 0:
            xm = self.res * np.round(xm / self.res)
        if self.mode == "difference":
            prev = self._prev if self._prev is not None else self._quantise(np.asarray(x) - np.asarray(xd) * self.period)
            v = (xm - prev) / self.period
        else:
            v = np.array(xd, dtype=float)
        v = v + self.sigma_v * noise[:, 1]
        if self.gain is not None:
            self._vf = v.copy() if self._vf is None else self._vf + self.gain * (v - self._vf)
            v = self._vf.copy()
        self._prev = xm
        self.x, self.xd = xm, v
        return xm, v

    def _quantise(self, x: np.ndarray) -> np.ndarray:
        return self.res * np.round(x / self.res) if self.res > 0 else x
