"""A scenario's schedule: the rest intervals it lists, or one generated from its targets.

Kept apart from :mod:`fts_mj.network.schedule` (the Schedule type) and
:mod:`fts_mj.network.generator` (which builds Schedules), so that neither imports the other's
caller: the three form a line, not a cycle.
"""
from __future__ import annotations

from fts_mj.errors import ScheduleError
from fts_mj.network.generator import generate_schedule
from fts_mj.network.schedule import Schedule, schedule_from_intervals


def build_schedule(cfg, *, t_final: float, seed: int = 0, dt: float) -> Schedule:
    """The schedule of a ``ScheduleConfig``: its listed intervals (cut at ``t_final`` [s] unless
    ``cfg.clip_to_run`` is false), or one generated on the time grid of ``dt`` [s]."""
    if cfg.rest_ratio is None:
        if cfg.rho is not None or cfg.mu is not None:
            raise ScheduleError("schedule.rho and schedule.mu are only read with schedule.rest_ratio set (a generated schedule)")
        return schedule_from_intervals(cfg.rest_intervals, t_final, clip=cfg.clip_to_run, dt=dt)
    return generate_schedule(rest_ratio=cfg.rest_ratio, rho=cfg.rho, mu=cfg.mu, t_final=t_final, seed=seed, dt=dt)
