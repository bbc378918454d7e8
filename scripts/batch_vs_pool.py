#!/usr/bin/env python
"""mujoco.batch.Batch (threads, one model) against the sweep's process pool, for runs that
share a model: prints one JSON object.

Measured on the paper's 4-arm scene, ``--sims`` simulations:

* ``batch_free_us_per_sim_step``: Batch.step(nstep=S) on 1 and on all threads, constant
  controls (physics only: the best Batch can do);
* ``batch_closed_us_per_sim_step``: Batch.step(nstep=1, stage=mjSTAGE_VEL) once per step, the
  least a closed loop needs when the law runs outside MuJoCo (the law itself not counted);
* ``fused_us_per_step`` of one process (the closed loop, law included) and
  ``pool_efficiency``: runs/s of the process pool on all workers over workers x one worker.

Usage: python scripts/batch_vs_pool.py [--sims 8] [--steps 4000]
"""
import argparse
import json
import os
import sys
import time
import warnings


def main(argv=None) -> int:
    """Measure and print the JSON object; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sims", type=int, default=8, help="simulations in the batch")
    ap.add_argument("--steps", type=int, default=4000, help="steps per measurement")
    ap.add_argument("--repeats", type=int, default=3, help="measurements per figure (the best is kept)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    import mujoco
    import mujoco.batch as mb

    import fts_mj
    from fts_mj.simulation import run, setup
    from fts_mj.studies.bench import _cpus, _short, sweep_efficiency

    paper = fts_mj.load_scenario()
    st = setup(_short(paper, args.steps * paper.sim.dt))
    m = st.plant.model
    cores = _cpus()
    out = {"cpus": cores, "sims": args.sims, "steps": args.steps, "batch_free_us_per_sim_step": {},
           "batch_closed_us_per_sim_step": {}}
    for threads in sorted({1, cores}):
        free, closed = [], []
        for _ in range(args.repeats):
            b = mb.Batch(m, args.sims, nthread=threads, persistent=True)
            b.bind("ctrl")[:] = 0.1
            t0 = time.perf_counter()
            b.step(nstep=args.steps)
            free.append((time.perf_counter() - t0) / (args.sims * args.steps) * 1e6)
            t0 = time.perf_counter()
            for _ in range(args.steps // 4):
                b.step(nstep=1, stage=mujoco.mjtStage.mjSTAGE_VEL)
            closed.append((time.perf_counter() - t0) / (args.sims * (args.steps // 4)) * 1e6)
        out["batch_free_us_per_sim_step"][str(threads)] = min(free)
        out["batch_closed_us_per_sim_step"][str(threads)] = min(closed)
    out["fused_us_per_step"] = min(run(st).wall_time_s / args.steps * 1e6 for _ in range(args.repeats))
    one, eff = (sweep_efficiency(_short(paper, 2.0), runs=4 * cores, workers=k) for k in (1, cores))
    out["pool_efficiency"] = eff["efficiency"]  # the runs' loop time / (wall time x workers)
    out["pool_runs_per_s"] = {"1": one["runs"] / one["wall_s"], str(cores): eff["runs"] / eff["wall_s"]}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    sys.exit(main())
