"""Where the README's first command without its video (`fts-mj run --no-video`) spends its
time, phase by phase, in this process: wall and CPU seconds [s] of the imports, the set-up
(scene, graph, schedule, theory), numba's compile or cache load, the loop, the metrics, the
trajectory file and each of the three figures.

    python scripts/first_run_profile.py [--in-process] [--repeats 3]
    NUMBA_CACHE_DIR=$(mktemp -d) python scripts/first_run_profile.py   # cold: numba compiles

As the CLI does, the figures are drawn by a worker forked first of all
(:mod:`fts_mj.analysis.figure_worker`): its phase is the wait for them once the trajectory
file is written, and the worker's own CPU seconds are not in this process's. With
``--in-process`` they are drawn here, as the run draws them without a worker
(:func:`fts_mj.analysis.plots.paper_figures`, after matplotlib's import, timed apart).

Prints one JSON object. CPU seconds hold on a loaded machine where wall seconds do not: quote
both, with the load average it prints. For a function-level view of one phase:
``python -m cProfile -s cumtime -m fts_mj -q run --no-video --out /tmp/p`` and
``python -X importtime -m fts_mj -q run --no-video --out /tmp/p 2> imports.txt``.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

T0 = (time.perf_counter(), time.process_time())


def _lap(phases: dict, name: str, t: list) -> None:
    w, c = time.perf_counter(), time.process_time()
    phases[name] = {"wall_s": w - t[0], "cpu_s": c - t[1]}
    t[:] = [w, c]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1, help="with --in-process: figures drawn this many times; the "
                    "best is kept")
    ap.add_argument("--in-process", action="store_true", help="draw the figures in this process, not in the worker")
    a = ap.parse_args()
    phases: dict = {}
    t = list(T0)
    worker = None
    if not a.in_process:
        from fts_mj.analysis.figure_worker import FigureWorker

        worker = FigureWorker.start()
        _lap(phases, "fork the figure worker", t)
    import numpy  # noqa: F401

    _lap(phases, "import numpy", t)
    import mujoco  # noqa: F401

    _lap(phases, "import mujoco", t)
    import numba  # noqa: F401

    _lap(phases, "import numba", t)
    from fts_mj.api import simulate
    from fts_mj.scenario import load_scenario

    _lap(phases, "import fts_mj (api, its numba functions)", t)
    from fts_mj.analysis import theory
    from fts_mj.analysis.metrics import compute_metrics
    from fts_mj.simulation import run, setup

    sc = load_scenario()
    st = setup(sc)
    _lap(phases, "setup (scene, graph, schedule)", t)
    rep = theory.analyse(sc, graph=st.graph, estimator_graph=st.estimator_graph, schedule=st.schedule,
                         initial=(st.x_init, st.xd_init, st.vhat_init))
    _lap(phases, "theory", t)
    r = run(st)
    w, c = time.perf_counter(), time.process_time()
    phases["compile or cache load (Run.compile_s)"] = {"wall_s": r.compile_s}
    phases["loop (Run.wall_time_s)"] = {"wall_s": r.wall_time_s}
    phases["run() in all"] = {"wall_s": w - t[0], "cpu_s": c - t[1]}
    t[:] = [w, c]
    m = compute_metrics(sc, r.trajectory, st, wall_time_s=r.wall_time_s, steps_done=r.steps_done, theory=rep,
                        constraint_peak=r.constraint_peak)
    _lap(phases, "metrics", t)
    with tempfile.TemporaryDirectory() as tmp:
        if worker is not None:  # first, as fts_mj.outputs.write_outputs does: it draws while the rest is written
            worker.submit(r.trajectory, m["rest_intervals"], tmp, dpi=120)
        r.trajectory.save(Path(tmp) / "trajectory.npz")
        _lap(phases, "trajectory.npz", t)
        if worker is not None:
            worker.result()
            _lap(phases, "figures: the wait for the worker after trajectory.npz", t)
            worker.close()
            total = {"wall_s": time.perf_counter() - T0[0], "cpu_s": time.process_time() - T0[1]}
            print(json.dumps({"numba_cache": os.environ.get("NUMBA_CACHE_DIR"), "load_average": os.getloadavg()[0],
                              "cpus": os.cpu_count(), "figures": "worker", "phases": phases,
                              "total_in_this_process": total}, indent=1))
            return
        import matplotlib  # noqa: F401
        from matplotlib.figure import Figure  # noqa: F401

        _lap(phases, "import matplotlib", t)
        from fts_mj.analysis.plots import paper_figures

        best = None
        for _ in range(a.repeats):  # as the run draws them: the three on one canvas
            t1 = [time.perf_counter(), time.process_time()]
            paper_figures(r.trajectory, m["rest_intervals"], tmp, dpi=120)
            drawn = {}
            _lap(drawn, "figures", t1)
            if best is None or drawn["figures"]["wall_s"] < best["wall_s"]:
                best = drawn["figures"]
        phases["figures: the three drawn and written (paper_figures)"] = best
        t[:] = [time.perf_counter(), time.process_time()]
    total = {"wall_s": time.perf_counter() - T0[0], "cpu_s": time.process_time() - T0[1]}
    del simulate
    print(json.dumps({"numba_cache": os.environ.get("NUMBA_CACHE_DIR"), "load_average": os.getloadavg()[0],
                      "cpus": os.cpu_count(), "figures": "in-process", "phases": phases,
                      "total_in_this_process": total}, indent=1))


if __name__ == "__main__":
    main()
