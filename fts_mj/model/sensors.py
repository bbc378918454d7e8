"""What the controller measures of its arm: noisy, quantised angles and velocities.

Off by default (the paper's law reads exact states). :class:`Sensors` turns the true state
at a control tick into the measured one. Noise is Gaussian and counter-based: each agent has
its own Philox stream keyed by (``sim.seed``, agent), drawn once per control tick, so the same
seed gives the same noise whatever else the run does.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source

# a fixed word in the Philox key: the sensor streams differ from anything else seeded by sim.seed
_SENSOR_STREAM = 0x5E5502


def sensors_on(scenario) -> bool:
    """True when any [sensor] key departs from exact measurement."""
    s = scenario.sensor
    return (s.position_noise > 0 or s.velocity_noise > 0 or s.encoder_resolution > 0 or s.velocity != "true"
            or s.velocity_cutoff is not None)


class SensorModel(NamedTuple):
    """The sensor part's constants: noise ``sigma_x`` [rad], ``sigma_v`` [rad/s], encoder
    resolution ``res`` [rad] (0: none), ``difference`` (velocity from differenced angles),
    ``period`` [s] between ticks, ``gain`` of the low-pass filter and ``filtered``."""

    sigma_x: float
    sigma_v: float
    res: float
    difference: bool
    period: float
    gain: float
    filtered: bool


class SensorState(NamedTuple):
    """The sensor part's state: the last measurement ``xm``, ``vm`` (N * dof,) flat [rad],
    [rad/s], the previous measured angles ``prev`` and the filter ``vf`` (N, dof), and
    ``ticks[0]`` the ticks measured so far."""

    xm: np.ndarray
    vm: np.ndarray
    prev: np.ndarray
    vf: np.ndarray
    ticks: np.ndarray


@njit(cache=True)
def sense(j, true, noise, sm, ss):
    """The sensor stage: measure the true state ``true`` = (xs, vs, qidx, didx) with the noise
    ``noise[j]`` (N, 2, dof) of this tick (standard normals: angle, velocity) into ``ss.xm``,
    ``ss.vm`` (see :class:`Sensors` for the model)."""
    xs, vs, qidx, didx = true
    n, dof = qidx.shape[0], qidx.shape[1]
    first = ss.ticks[0] == 0
    res = sm.res
    for i in range(n):
        for c in range(dof):
            xt = xs[qidx[i, c]]
            vt = vs[didx[i, c]]
            xm = xt + sm.sigma_x * noise[j, i, 0, c]
            if res > 0:
                xm = res * np.rint(xm / res)
            if sm.difference:
                if first:  # the sensor starts knowing the initial velocity
                    p = xt - vt * sm.period
                    if res > 0:
                        p = res * np.rint(p / res)
                else:
                    p = ss.prev[i, c]
                v = (xm - p) / sm.period
            else:
                v = vt
            v = v + sm.sigma_v * noise[j, i, 1, c]
            if sm.filtered:
                if first:
                    ss.vf[i, c] = v
                else:
                    ss.vf[i, c] = ss.vf[i, c] + sm.gain * (v - ss.vf[i, c])
                v = ss.vf[i, c]
            ss.prev[i, c] = xm
            ss.xm[i * dof + c] = xm
            ss.vm[i * dof + c] = v
    ss.ticks[0] += 1


class Sensors:
    """Measured x, ẋ (N, dof) [rad], [rad/s] from the true ones, once per control tick of
    ``period`` [s].

    Angles: x + N(0, position_noise²), then rounded to whole multiples of encoder_resolution
    (when > 0). Velocities: ``velocity = "true"``: ẋ + N(0, velocity_noise²); ``"difference"``:
    (measured x - previous measured x) / period + noise, where the first tick's "previous"
    sample is x(0) - ẋ(0) period (the sensor starts knowing the initial velocity). With
    ``velocity_cutoff`` fc [Hz] the velocity then passes a first-order low-pass filter,
    discretised exactly at the period: v_f += (1 - exp(-2 pi fc period)) (v - v_f), starting at
    the first tick's value.

    The noise of tick m is the m-th (2, dof) draw of the agent's stream (:meth:`draw` gives
    the next ticks' at once); :func:`sense` is the one body of the model, which the Python
    loop calls through :meth:`measure` and the fused loop calls compiled."""

    def __init__(self, scenario, n_agents: int, dof: int, period: float):
        s = scenario.sensor
        gain = None if s.velocity_cutoff is None else 1.0 - math.exp(-2 * math.pi * s.velocity_cutoff * period)
        self.model = SensorModel(float(s.position_noise), float(s.velocity_noise), float(s.encoder_resolution),
                                 s.velocity == "difference", float(period), 0.0 if gain is None else gain,
                                 gain is not None)
        seed = int(scenario.sim.seed)
        self.rngs = [np.random.Generator(np.random.Philox(key=np.array([seed, (_SENSOR_STREAM << 20) + i],
                                                                        dtype=np.uint64)))
                     for i in range(n_agents)]
        self.n, self.dof = n_agents, dof
        self.state = SensorState(np.zeros(n_agents * dof), np.zeros(n_agents * dof), np.zeros((n_agents, dof)),
                                 np.zeros((n_agents, dof)), np.zeros(1, dtype=np.int64))
        self._eye = np.arange(n_agents * dof, dtype=np.int64).reshape(n_agents, dof)

    def draw(self, ticks: int) -> np.ndarray:
        """The standard normals of the next ``ticks`` ticks, (ticks, N, 2, dof): agent i's stream
        read in order, so any split into calls gives the same numbers."""
        return np.ascontiguousarray(np.stack([g.standard_normal((ticks, 2, self.dof)) for g in self.rngs], axis=1))

    @property
    def x(self) -> np.ndarray:
        """The last measured angles (N, dof) [rad] (a copy)."""
        return self.state.xm.reshape(self.n, self.dof).copy()

    @property
    def xd(self) -> np.ndarray:
        """The last measured velocities (N, dof) [rad/s] (a copy)."""
        return self.state.vm.reshape(self.n, self.dof).copy()

    def measure(self, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measured (x, ẋ) (N, dof) for the true ``x``, ``xd`` (N, dof) at this tick."""
        true = (np.ascontiguousarray(x, dtype=float).reshape(-1), np.ascontiguousarray(xd, dtype=float).reshape(-1),
                self._eye, self._eye)
        sense(0, true, self.draw(1), self.model, self.state)
        return self.x, self.xd
