"""Where the threaded tick pays: the law's tick and the closed loop per arm-step [us], serial
(``tick``) against threaded (``tick_parallel``), on rings of N arms, side by side in one process.

    python scripts/bench_parallel_tick.py [--sizes 16 32 64 128 256 512 1024] [--repeats 5]

Prints one JSON object: per N the serial and threaded figures, their ratio, and the smallest N
from which the threaded closed loop is faster. (A run makes this choice itself, per machine:
fts_mj.control.compiled.threaded, on free cores only, on a clear win; each row says what it would
choose here: cores_free and probe_says_threaded.) Each figure is the best of ``repeats`` interleaved measurements; on a shared
machine, say how loaded it was (the load average is printed).
"""
from __future__ import annotations

import argparse
import json
import os
import time
import warnings

from numba import get_num_threads, njit

from fts_mj import fused
from fts_mj.control import compiled
from fts_mj.control.compiled import tick, tick_parallel
from fts_mj.scenario import load_scenario
from fts_mj.simulation import run, setup
from fts_mj.studies.bench import ring_scenario, tick_args


@njit
def _serial(count, src, net, dl, ring, x0, xd0, P, work, heard, log):
    for _ in range(count):
        tick(src, net, dl, ring, x0, xd0, P, work, heard, log, -1)


@njit
def _threaded(count, src, net, dl, ring, x0, xd0, P, work, heard, log):
    for _ in range(count):
        tick_parallel(src, net, dl, ring, x0, xd0, P, work, heard, log, -1)


def _closed(st, parallel: bool) -> float:
    """The closed loop's us/step with the threaded tick forced on or off."""
    keep = fused.threaded
    fused.threaded = lambda n, probe=None: parallel
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = run(st)
    finally:
        fused.threaded = keep
    return r.wall_time_s / r.steps_done * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 64, 128, 256, 512, 1024])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--t-final", type=float, default=0.2, help="run length [s] of the closed-loop figure")
    a = ap.parse_args()
    paper = load_scenario()
    out = {"threads": get_num_threads(), "cpus": os.cpu_count(), "load_before": os.getloadavg()[0], "sizes": {}}
    for n in a.sizes:
        st = setup(ring_scenario(paper, n, a.t_final))
        args = tick_args(st)
        ticks = max(20, 20000 // n)
        _serial(1, *args)
        _threaded(1, *args)
        _closed(st, False)
        _closed(st, True)
        law = {"serial": [], "threaded": []}
        loop = {"serial": [], "threaded": []}
        for _ in range(a.repeats):
            for name, f in (("serial", _serial), ("threaded", _threaded)):
                t0 = time.perf_counter()
                f(ticks, *args)
                law[name].append((time.perf_counter() - t0) / ticks * 1e6 / n)
            loop["serial"].append(_closed(st, False) / n)
            loop["threaded"].append(_closed(st, True) / n)
        row = {f"law_{k}_us_per_arm": min(v) for k, v in law.items()}
        row.update({f"closed_{k}_us_per_arm_step": min(v) for k, v in loop.items()})
        row["closed_threaded_over_serial"] = row["closed_threaded_us_per_arm_step"] / row["closed_serial_us_per_arm_step"]
        # what a run's automatic choice would make here and now (fts_mj.control.compiled.threaded)
        row["cores_free"] = compiled.cores_free(get_num_threads())
        row["probe_says_threaded"] = compiled._threaded_is_faster((*args, -1))
        out["sizes"][str(n)] = row
        print(n, json.dumps(row), flush=True)
    faster = [int(n) for n, r in out["sizes"].items() if r["closed_threaded_over_serial"] < 1.0]
    out["threaded_faster_from"] = min(faster) if faster else None
    out["load_after"] = os.getloadavg()[0]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
