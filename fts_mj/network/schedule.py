"""Aperiodically intermittent communication (Definition 2.2, Assumption 2.3).

Communication on [t_m, s_m), rest on [s_m, t_{m+1}), with t_0 = 0. A cycle is
[t_m, t_{m+1}); its rest ratio is (t_{m+1} - s_m) / (t_{m+1} - t_m).
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fts_mj.errors import ScheduleError


@dataclass(frozen=True, eq=False)
class Schedule:
    """Rest intervals [s_m, t_{m+1}) [s] of a run of length t_final [s]; communication elsewhere."""

    rest: tuple[tuple[float, float], ...]  # sorted, disjoint [s_m, t_{m+1})
    t_final: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "_starts", [s for s, _ in self.rest])

    def communicating(self, t: float) -> bool:
        """Whether t [s] lies outside every rest interval."""
        k = bisect.bisect_right(self._starts, t) - 1
        return not (k >= 0 and t < self.rest[k][1])

    @cached_property
    def cycles(self) -> list[tuple[float, float, float]]:
        """(t_m, s_m, t_{m+1}) for each complete cycle (one per rest interval)."""
        out, t_m = [], 0.0
        for s, e in self.rest:
            out.append((t_m, s, e))
            t_m = e
        return out

    @property
    def rest_ratios(self) -> list[float]:
        """Rest ratio (t_{m+1} − s_m)/(t_{m+1} − t_m) of each complete cycle."""
        return [(e - s) / (e - t) for t, s, e in self.cycles]

    @property
    def rest_ratio_max(self) -> float:
        """The finite-schedule stand-in for the limsup epsilon: the largest cycle ratio."""
        return max(self.rest_ratios, default=0.0)

    @property
    def rho(self) -> float:
        """Shortest communication interval s_m - t_m over complete cycles."""
        return min((s - t for t, s, _ in self.cycles), default=self.t_final)

    @property
    def mu(self) -> float:
        """Longest cycle t_{m+1} - t_m."""
        return max((e - t for t, _, e in self.cycles), default=self.t_final)

    def summary(self) -> dict:
        """Rest intervals [s], rest ratios, their max, ρ and μ [s] as a JSON-ready dict."""
        return {"rest_intervals": [list(r) for r in self.rest], "rest_ratios": self.rest_ratios,
                "rest_ratio_max": self.rest_ratio_max, "rho": self.rho, "mu": self.mu}


def _fmt(x: float) -> str:
    """A time as the shortest text that reads back as the same float: two different end
    points never print alike (``:g`` would print 0.5 and 0.5000001 both as 0.5)."""
    return repr(float(x))


def schedule_from_intervals(intervals, t_final: float, *, clip: bool = True,
                            dt: float | None = None, name: str = "schedule.rest_intervals") -> Schedule:
    """Validate a list of rest intervals (each [start, end], seconds) into a Schedule.

    ``clip`` (the default): an interval reaching past ``t_final`` is cut there, one starting at
    or after it is dropped; ``clip=False`` refuses both. ``dt`` [s]: an interval the cut leaves
    shorter than one step is dropped too (no step of the run would fall inside it). ``name``: the
    key the errors name."""
    rest = []
    prev_end = 0.0
    for k, pair in enumerate(intervals):
        s, e = float(pair[0]), float(pair[1])
        where = f"{name}[{k}] = [{_fmt(s)}, {_fmt(e)}]"
        if not (np.isfinite(s) and np.isfinite(e)):
            raise ScheduleError(f"{where} must be finite")
        if e <= s:
            raise ScheduleError(f"{where} is empty or reversed: each interval needs start < end")
        if s <= 0.0 and k == 0:
            raise ScheduleError(f"{where} starts at or before 0; a run opens with communication (t_0 = 0), so start > 0")
        if k > 0 and s < prev_end:
            raise ScheduleError(f"{where} overlaps or precedes the previous interval ending at {_fmt(prev_end)}: intervals must be sorted and disjoint")
        if k > 0 and s == prev_end:
            raise ScheduleError(f"{where} touches the previous interval: a communication interval between them must be non-empty")
        if e > t_final:
            if not clip:
                raise ScheduleError(f"{where} reaches past the end of the run (sim.t_final = {_fmt(t_final)}); "
                                    "drop it, or leave schedule.clip_to_run = true (the default) to cut it there")
            if s >= t_final:
                break  # wholly past the end: this one and every later one are dropped
            e = t_final
            if dt is not None and e - s < dt * (1 - 1e-9):
                break  # a sliver shorter than one step: no step starts in it, drop it
        rest.append((s, e))
        prev_end = e
    return Schedule(tuple(rest), float(t_final))
