"""Networks as they are: the paper's scenario under packet loss and per-link schedules.

Prints, for each case and seed (``sim.seed`` draws the losses and the schedules; the initial
state is the paper's), the position settling time [s] (None: not settled within
metrics.tol_position to the end) and the residual (largest position error over the last
second, [rad]), then the mean over seeds:

* settling time against ``links.loss_rate``, Bernoulli against Gilbert-Elliott (mean burst
  ``--burst`` messages) at equal mean loss, on the paper's global schedule;
* a generated global schedule against per-link ones at the same ``schedule.rest_ratio``.

    python scripts/links_study.py [--rates 0,0.1,0.2,0.3,0.4,0.5] [--seeds 0,1,2] [--burst 5]
        [--rest-ratio 0.3] [--t-final 15]
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

import fts_mj
from fts_mj.errors import DivergenceError


def measure(scenario) -> tuple[float | None, float]:
    """(position settling time [s] or None, largest position error over the last second [rad])."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fts_mj.TheoryWarning)
            r = fts_mj.simulate(scenario)
    except DivergenceError:
        return None, float("inf")
    tr = r.trajectory
    tail = tr.t >= tr.t[-1] - 1.0
    return r.metrics["settling_time_position"], float(tr.position_error[tail].max())


def fmt(v) -> str:
    return "never" if v is None else f"{v:.3f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="0,0.1,0.2,0.3,0.4,0.5")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--burst", type=float, default=5.0)
    ap.add_argument("--rest-ratio", type=float, default=0.3)
    ap.add_argument("--t-final", type=float, default=15.0)
    a = ap.parse_args(argv)
    rates = [float(v) for v in a.rates.split(",")]
    seeds = [int(v) for v in a.seeds.split(",")]
    base = fts_mj.load_scenario(None, {"sim.t_final": a.t_final})
    print(f"# settling time of the position [s] (residual over the last second [rad]); seeds {seeds}")
    print("case | " + " | ".join(f"seed {s}" for s in seeds) + " | mean settling (settled runs)")
    cases = []
    for rate in rates:
        for model in (("bernoulli", "gilbert_elliott") if rate > 0 else ("none",)):
            over = {"links.loss": model, "links.loss_rate": rate}
            if model == "gilbert_elliott":
                over["links.burst_length"] = a.burst
            name = f"loss {rate:g} {model}" + (f" (burst {a.burst:g})" if model == "gilbert_elliott" else "")
            cases.append((name, over))
    eps = a.rest_ratio
    cases.append((f"global generated, rest ratio {eps:g}", {"schedule.rest_ratio": eps}))
    cases.append((f"per_link generated, rest ratio {eps:g}", {"schedule.rest_ratio": eps, "links.schedule": "per_link",
                                                               "schedule.rest_intervals": []}))
    for name, over in cases:
        out = [measure(base.replace({**over, "sim.seed": s})) for s in seeds]
        settled = [t for t, _ in out if t is not None]
        mean = f"{np.mean(settled):.3f} ({len(settled)}/{len(out)})" if settled else f"never (0/{len(out)})"
        print(f"{name} | " + " | ".join(f"{fmt(t)} ({res:.1e})" for t, res in out) + f" | {mean}", flush=True)


if __name__ == "__main__":
    main()
