"""Random aperiodic schedules with a target maximum rest ratio ε, shortest communication ρ and
longest cycle μ (Definition 2.2, Assumption 2.3), drawn from a seed.

A schedule is a run of cycles [t_m, t_{m+1}), each communication c_m then rest r_m, filling
[0, t_final] (what is left after the last cycle, shorter than ρ, is communication). Every cycle
obeys c_m ≥ ρ, c_m + r_m ≤ μ and r_m / (c_m + r_m) ≤ ε, and two cycles attain the targets:
one of length μ with rest ratio ε, one with communication ρ. Their positions among the
cycles, and every other cycle, are random.

"Exactly" is in floating point as :class:`fts_mj.network.schedule.Schedule` measures it from the
interval end points: the one-sided bounds (ratio ≤ ε, communication ≥ ρ, cycle ≤ μ) are
never broken, not even by one ulp (end points are nudged by ulps until they hold), and the
attained values equal their targets to a few ulps of the end points (|ρ − min c_m| and
|μ − max cycle| ≤ 64 ulp(t_final), |ε − max ratio| ≤ 128 ulp(t_final) / μ: ~1e-14 relative
for the paper's 15 s runs).

With ``dt`` given (what a scenario does, ``sim.dt``) the schedule lives on the time grid: every
end point is a whole number of steps ``k * dt`` and no communication or rest interval is shorter
than one step, so the gate, sampled once a step, sees every interval. The bounds are then met in
whole steps (communication >= ceil(rho / dt) steps, cycle <= floor(mu / dt) steps, rest <=
floor(eps * cycle) steps), i.e. as measured to the rounding of ``k * dt`` (1e-9 relative), and the
targets are attained to within one step (|rho - min c_m| < dt, |mu - max cycle| < dt, and
eps - max ratio < 2 / floor(mu / dt): one step from the rest, one
when rho is at its largest (1 - eps) mu).
"""
from __future__ import annotations

import math

import numpy as np

from fts_mj.errors import ScheduleError
from fts_mj.network.schedule import Schedule, schedule_from_intervals

# Defaults when rho / mu are not given, shaped on the paper's Section 4 schedule, whose
# longest cycle is 2 s and whose shortest communication is a tenth of that.
DEFAULT_MU = 2.0  # [s]
DEFAULT_RHO_FRACTION = 0.1  # rho = this * mu (capped at (1 - eps) mu, the largest allowed)
_NUDGE_LIMIT = 64  # ulp steps tried when fixing an end point


def default_targets(rest_ratio: float, rho: float | None, mu: float | None) -> tuple[float, float]:
    """(rho, mu) with the defaults filled in."""
    if mu is None:
        mu = DEFAULT_MU if rho is None else max(rho / DEFAULT_RHO_FRACTION, rho / (1.0 - rest_ratio))
    if rho is None:
        rho = min(DEFAULT_RHO_FRACTION, 1.0 - rest_ratio) * mu
    return rho, mu


def generate_schedule(*, rest_ratio: float, rho: float | None = None, mu: float | None = None,
                      t_final: float, seed: int = 0, dt: float | None = None) -> Schedule:
    """A random schedule on [0, t_final] whose largest cycle rest ratio is ``rest_ratio``,
    shortest communication ``rho`` and longest cycle ``mu`` [s] (defaults: module constants).

    ``dt`` [s]: the control step; when given, every interval end is a whole step ``k * dt`` and
    every interval lasts at least one step (see the module docstring for the guarantees).

    ``rest_ratio = 0`` is continuous communication (no rest at all; rho, mu must be unset).
    Raises :class:`ScheduleError` when the targets cannot all be met."""
    eps = float(rest_ratio)
    if not (math.isfinite(eps) and 0.0 <= eps < 1.0):
        raise ScheduleError(f"schedule.rest_ratio must lie in [0, 1), got {rest_ratio!r}")
    if eps == 0.0:
        if rho is not None or mu is not None:
            raise ScheduleError("schedule.rest_ratio = 0 is continuous communication: there are no cycles, "
                                "so schedule.rho and schedule.mu must be unset")
        return Schedule((), float(t_final))
    for name, v in (("schedule.rho", rho), ("schedule.mu", mu)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ScheduleError(f"{name} must be a positive number of seconds, got {v!r}")
    rho, mu = default_targets(eps, rho, mu)
    if not rho < mu:
        raise ScheduleError(f"schedule.rho ({rho:g} s) must be shorter than schedule.mu ({mu:g} s) (Assumption 2.3)")
    if rho > (1.0 - eps) * mu:
        raise ScheduleError(
            f"schedule.rest_ratio = {eps:g} needs a cycle of at least rho / (1 - eps) = {rho / (1 - eps):g} s, "
            f"longer than schedule.mu = {mu:g} s: lower rho or the rest ratio, or raise mu")
    rng = np.random.default_rng([int(seed), 0x5C4ED])  # own stream: the seed also draws other things
    if dt is not None:
        return _on_grid(rng, eps=eps, rho=rho, mu=mu, t_final=float(t_final), dt=float(dt))

    # the two cycles that attain the targets: (communication, length, kind)
    special = [((1.0 - eps) * mu, mu, "eps_mu")]
    if rho < (1.0 - eps) * mu:  # otherwise the first cycle already has communication rho
        top = min(mu, rho / (1.0 - eps))
        special.append((rho, float(rng.uniform(rho + 0.5 * (top - rho), top)), "rho"))
    need = sum(length for _, length, _ in special)
    if need > t_final:
        raise ScheduleError(
            f"sim.t_final = {t_final:g} s is too short for the generated schedule: the cycles attaining "
            f"rest ratio {eps:g}, rho = {rho:g} s and mu = {mu:g} s need {need:g} s")

    cycles = [(c, length, kind) for c, length, kind in special]
    left = t_final - need
    while True:  # random cycles until the next one would not fit
        length = float(rng.uniform(rho, mu))
        if length > left or length <= rho:
            break
        c = float(rng.uniform(max(rho, (1.0 - eps) * length), length))
        if c >= length:
            continue
        cycles.append((c, length, "random"))
        left -= length
    if left > rho:
        # the time left becomes one more (shorter) cycle, so that the run does not end in a long
        # stretch of free communication that would flatter every high rest ratio
        cycles.append((float(rng.uniform(max(rho, (1.0 - eps) * left), left)), left, "random"))
    order = rng.permutation(len(cycles))
    cycles = [cycles[k] for k in order]

    rest, t = [], 0.0
    for c, length, kind in cycles:
        s, e = _end_points(t, c, length, kind, eps, rho, mu)
        if e > t_final:  # rounding at the very end of the run: cut the last ulps of rest
            e = t_final
        rest.append((s, e))
        t = e
    return schedule_from_intervals(rest, t_final)


def _end_points(t: float, c: float, length: float, kind: str, eps: float, rho: float, mu: float):
    """(s, e) of a cycle starting at t, nudged by ulps so that the bounds hold as measured."""
    s = t + c
    e = t + length
    if kind == "rho":
        s = _closest(lambda v: v - t, s, rho)
    if kind == "eps_mu":
        e = _closest(lambda v: v - t, e, mu)
        s = _closest(lambda v: (e - v) / (e - t), s, eps)
    for _ in range(_NUDGE_LIMIT):  # communication >= rho: move s later
        if s - t >= rho:
            break
        s = math.nextafter(s, math.inf)
    for _ in range(_NUDGE_LIMIT):  # cycle <= mu and ratio <= eps: move e earlier
        if e - t <= mu and (e - s) / (e - t) <= eps:
            break
        e = math.nextafter(e, -math.inf)
    if not (s - t >= rho and e - t <= mu and (e - s) / (e - t) <= eps and e > s):
        raise ScheduleError(  # pragma: no cover - only with absurd magnitudes (t_final ~ 1e15 rho)
            f"cannot represent a cycle at t = {t:g} s with rho = {rho:g} s in floating point")
    return s, e


def _closest(measure, start: float, target: float) -> float:
    """The float near ``start`` (within a few ulps) whose measure is closest to ``target``."""
    best, best_err = start, abs(measure(start) - target)
    for direction in (math.inf, -math.inf):
        v = start
        for _ in range(8):
            v = math.nextafter(v, direction)
            err = abs(measure(v) - target)
            if err < best_err:
                best, best_err = v, err
    return best


_GRID_TOL = 1e-9  # relative: rho / dt = 200.00000000000003 is 200 steps, not 201


def _on_grid(rng, *, eps: float, rho: float, mu: float, t_final: float, dt: float) -> Schedule:
    """The generator in whole steps of dt: the same construction as in continuous time (two
    cycles attaining the targets, random cycles, the time left as a last shorter cycle), with
    every length an integer number of steps and every interval at least one step."""
    if not (math.isfinite(dt) and dt > 0):
        raise ScheduleError(f"sim.dt must be a positive number of seconds, got {dt!r}")
    n = round(t_final / dt)
    if n < 1 or abs(n - t_final / dt) > 1e-6 * max(1.0, n):
        raise ScheduleError(f"sim.t_final = {t_final!r} s is not a whole number of steps of sim.dt = {dt!r} s")
    rho_k = max(1, math.ceil(rho / dt * (1 - _GRID_TOL)))  # communication >= rho
    mu_k = math.floor(mu / dt * (1 + _GRID_TOL))  # cycle <= mu

    def max_rest(length: int) -> int:  # rest steps with ratio <= eps
        return math.floor(eps * length * (1 + _GRID_TOL))

    if mu_k < rho_k + 1 or max_rest(mu_k) < 1:
        raise ScheduleError(
            f"on the time grid of sim.dt = {dt!r} s, schedule.mu = {mu!r} s with rest ratio {eps!r} leaves "
            f"{max(0, max_rest(mu_k))} step(s) of rest and schedule.rho = {rho!r} s needs {rho_k} steps of "
            f"communication: a rest interval needs at least one step; raise mu or the rest ratio, or lower sim.dt")
    # the cycle attaining (eps, mu): mu_k steps, as much rest as the ratio allows, comm >= rho_k
    r = min(max_rest(mu_k), mu_k - rho_k)
    special = [(mu_k - r, mu_k)]
    if mu_k - r > rho_k:  # else the first cycle already has communication rho_k
        # the cycle attaining rho: rho_k steps of communication, then rest with ratio <= eps
        top = min(mu_k, math.floor(rho_k / (1.0 - eps) * (1 + _GRID_TOL)))
        while top > rho_k and max_rest(top) < top - rho_k:
            top -= 1
        if top < rho_k + 1:
            raise ScheduleError(
                f"on the time grid of sim.dt = {dt!r} s, a cycle with schedule.rho = {rho!r} s "
                f"({rho_k} steps) of communication cannot rest one step with rest ratio <= {eps!r}: "
                f"raise rho or the rest ratio, or lower sim.dt")
        lo = rho_k + 1 + (top - rho_k - 1) // 2  # the upper half, as in continuous time
        special.append((rho_k, int(rng.integers(lo, top + 1))))
    need = sum(length for _, length in special)
    if need > n:
        raise ScheduleError(
            f"sim.t_final = {t_final:g} s is too short for the generated schedule: the cycles attaining "
            f"rest ratio {eps:g}, rho = {rho:g} s and mu = {mu:g} s need {need * dt:g} s")

    def comm_range(length: int) -> tuple[int, int]:  # allowed communication steps of a cycle
        return max(rho_k, length - max_rest(length)), length - 1

    cycles = list(special)
    left = n - need
    while True:  # random cycles until the next one would not fit
        length = int(rng.integers(rho_k + 1, mu_k + 1))
        if length > left:
            break
        c_lo, c_hi = comm_range(length)
        if c_lo > c_hi:  # too short to rest one step at this ratio: draw another
            continue
        cycles.append((int(rng.integers(c_lo, c_hi + 1)), length))
        left -= length
    if left > rho_k:
        c_lo, c_hi = comm_range(left)
        if c_lo <= c_hi:  # the time left becomes one more (shorter) cycle, as in continuous time
            cycles.append((int(rng.integers(c_lo, c_hi + 1)), left))
    order = rng.permutation(len(cycles))
    rest, k = [], 0
    for j in order:
        c, length = cycles[j]
        e = k + length
        rest.append(((k + c) * dt, t_final if e == n else e * dt))
        k = e
    return schedule_from_intervals(rest, t_final)
