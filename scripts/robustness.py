#!/usr/bin/env python
"""The paper's scenario with one assumption of its law broken at a time (issue 14): the
figures of the README's "Robustness" section.

    python scripts/robustness.py [--figure docs/robustness.png] [--t-final 15]

Factors (each alone, everything else the paper's): actuator.torque_limit; sensor.position_noise
(seeds 0, 1, 2); sensor.encoder_resolution; control.period (1, 2, 5, 10, 20 ms); plant.payload
(0 to 1 kg, with controller.model = "nominal", so the law does not know it); plant.frictionloss
and plant.joint_damping (not compensated). For each run it prints the position settling time
(metrics.tol_position) and the residual: the largest position error over the last second
[rad]. Synchronization counts as lost when the position never settles (or the run diverges).
"""
from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

import fts_mj
from fts_mj.errors import DivergenceError

TWO_PI = 2 * math.pi
FACTORS = {  # key -> (values, extra overrides, seeds, x-axis label)
    "actuator.torque_limit": ([math.inf, 200.0, 50.0, 20.0, 10.0, 5.0, 2.0], {}, (0,), "torque limit [N m]"),
    "sensor.position_noise": ([0.0, 1e-5, 1e-4, 1e-3, 1e-2], {}, (0, 1, 2), "position noise [rad]"),
    "sensor.encoder_resolution": ([0.0, TWO_PI / 2**16, TWO_PI / 2**14, TWO_PI / 2**12, TWO_PI / 2**10], {}, (0,),
                                  "encoder resolution [rad]"),
    "control.period": ([1e-3, 2e-3, 5e-3, 1e-2, 2e-2], {}, (0,), "control period [s]"),
    "plant.payload": ([0.0, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0], {"controller.model": "nominal"}, (0,), "payload [kg] (nominal model)"),
    "plant.frictionloss": ([0.0, 0.01, 0.05, 0.1, 0.5], {}, (0,), "friction loss [N m]"),
    "plant.joint_damping": ([0.0, 0.01, 0.05, 0.1, 0.5], {}, (0,), "joint damping [N m s/rad]"),
}


def one(base, key: str, value: float, extra: dict, seed: int) -> dict:
    """Settling time [s] (None: never), residual [rad] (max position error over the last 1 s),
    saturated fraction; diverged runs say where."""
    over = {**extra, "sim.seed": seed}
    if not (key == "actuator.torque_limit" and math.isinf(value)):
        over[key] = value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fts_mj.TheoryWarning)
        try:
            r = fts_mj.simulate(base.replace(over))
        except DivergenceError as exc:
            return {"settling": None, "residual": math.inf, "note": f"diverged at {exc.time:.2f} s"}
    tr = r.trajectory
    last = tr.t >= tr.t[-1] - 1.0
    sat = r.metrics.get("torque_saturated_fraction")
    return {"settling": r.metrics["settling_time_position"], "residual": float(tr.position_error[last].max()),
            "note": "" if sat is None else f"saturated {100 * sat:.1f}% of steps"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", default=None, help="write the figure there (e.g. docs/robustness.png)")
    ap.add_argument("--t-final", type=float, default=15.0, help="run length [s] (the paper's 15 s by default)")
    args = ap.parse_args()
    from fts_mj.cli import one_line_warnings

    one_line_warnings("robustness.py")  # each warning once, one line, no source path
    base = fts_mj.load_scenario().replace({"sim.t_final": args.t_final})
    tol = base.metrics.tol_position
    results = {}
    print(f"{'factor':28s} {'value':>12s} {'seed':>4s} {'settling [s]':>12s} {'residual [rad]':>15s}  note")
    for key, (values, extra, seeds, _) in FACTORS.items():
        rows = []
        for v in values:
            for seed in seeds:
                out = one(base, key, v, extra, seed)
                rows.append((v, seed, out))
                st = "never" if out["settling"] is None else f"{out['settling']:.3f}"
                print(f"{key:28s} {v:12.4g} {seed:4d} {st:>12s} {out['residual']:15.3e}  {out['note']}", flush=True)
        results[key] = rows
    print("\nwhere synchronization is lost (position never within "
          f"{tol:g} rad to the end, or divergence):")
    for key, rows in results.items():
        lost = sorted({v for v, _, o in rows if o["settling"] is None})
        kept = sorted({v for v, _, o in rows if o["settling"] is not None})
        print(f"  {key}: settles at {', '.join(f'{v:.4g}' for v in kept) or 'none'}; "
              f"never at {', '.join(f'{v:.4g}' for v in lost) or 'none'}")
    if args.figure:
        figure(results, args.figure, tol)


def figure(results: dict, path: str, tol: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(results)
    fig, axes = plt.subplots(2, math.ceil(len(keys) / 2), figsize=(4.9 * math.ceil(len(keys) / 2), 6.6))
    for ax, key in zip(axes.ravel(), keys):
        rows = results[key]
        vals = sorted({v for v, _, _ in rows})
        xs = np.arange(len(vals))
        label = FACTORS[key][3]
        settle = [[o["settling"] for v2, _, o in rows if v2 == v] for v in vals]
        resid = [[o["residual"] for v2, _, o in rows if v2 == v] for v in vals]
        s_mean = [np.mean([s for s in ss if s is not None]) if all(s is not None for s in ss) else np.nan
                  for ss in settle]
        r_max = [max(rr) for rr in resid]
        ax.plot(xs, s_mean, "o-", color="tab:blue", label="settling time")
        for x, ss in zip(xs, settle):
            if any(s is None for s in ss):
                ax.plot([x], [0.5], "x", color="tab:red", ms=9)
        ax.set_ylabel("position settling [s]", color="tab:blue")
        ax.set_ylim(0, 16)
        ax2 = ax.twinx()
        ax2.semilogy(xs, np.minimum(r_max, 1e3), "s--", color="tab:orange", label="residual")
        ax2.axhline(tol, color="grey", lw=0.8, ls=":")
        ax2.set_ylabel("residual, last 1 s [rad]", color="tab:orange")
        ax.set_xticks(xs)
        ax.set_xticklabels(["off" if math.isinf(v) else f"{v:.3g}" for v in vals], rotation=35, fontsize=8)
        ax.set_xlabel(label)
    for ax in axes.ravel()[len(keys):]:
        ax.axis("off")
    fig.suptitle("The paper's scenario, one broken assumption at a time (x: never settles; dotted: tolerance)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"figure written to {path}")


if __name__ == "__main__":
    main()
