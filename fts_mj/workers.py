"""How many worker processes this process may use: its CPU affinity, which os.cpu_count()
ignores (a container or `taskset` gives fewer cores than the machine has)."""
from __future__ import annotations

import os


def usable_cores() -> int:
    """Cores this process may run on (>= 1): the default size of a sweep's pool, and the most
    a video renders with (more processes than cores only queue for them)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
