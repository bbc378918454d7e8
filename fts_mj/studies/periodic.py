"""Periodic rest schedules: the cycle of period P whose last ε·P seconds rest, repeated to the end."""
from __future__ import annotations


def periodic(eps: float, period: float, t_final: float) -> list[list[float]]:
    """Rest intervals ``[[start, end], ...]`` [s] of cycles of ``period`` [s] that each rest for
    their last ``eps * period`` (rest ratio ``eps`` in [0, 1)), up to ``t_final`` [s] (the last one
    cut there); ends rounded to 1e-12 s so that they print as typed."""
    out, t = [], 0.0
    while t + (1 - eps) * period < t_final:
        s = t + (1 - eps) * period
        out.append([round(s, 12), round(min(t + period, t_final), 12)])
        t += period
    return out
