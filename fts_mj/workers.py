"""How many worker processes this process may use: its CPU affinity, which os.cpu_count()
ignores (a container or `taskset` gives fewer cores than the machine has)."""
from __future__ import annotations

import os


def usable_cores() -> int:
    """Cores this process may run on (>= 1): the default size of a sweep's pool, and the most
    a video renders with (more processes than cores only queue for them)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def others_running(samples: int = 5, gap_s: float = 0.002) -> int | None:
    """How many other threads the machine runs right now: the median of ``samples`` reads,
    ``gap_s`` [s] apart, of the running count in Linux's ``/proc/loadavg`` (which counts the
    reading thread too: taken off), None where there is no such file. Unlike the load average,
    which lags a minute, it does not count a job that has just ended (the ``pip install`` before
    the README's first command)."""
    import time

    counts = []
    for k in range(samples):
        try:
            with open("/proc/loadavg", encoding="ascii") as f:
                counts.append(int(f.read().split()[3].split("/")[0]))
        except (OSError, ValueError, IndexError):
            return None
        if k + 1 < samples:
            time.sleep(gap_s)
    return max(sorted(counts)[len(counts) // 2] - 1, 0)
