"""The paper's scenario with one assumption of its law broken at a time: the study behind the
robustness results page.

    python scripts/robustness.py [--figure runs/robustness.png] [--t-final 15]   (prints the runs)
    python -m fts_mj.studies.numbers --write --only robustness --out DIR    (DIR/robustness.json)

Factors (each alone, everything else the paper's): actuator.torque_limit; sensor.position_noise
(seeds 0, 1, 2); sensor.encoder_resolution; control.period (1, 2, 5, 10, 20 ms); plant.payload
(0 to 1 kg, with controller.model = "nominal", so the law does not know it); plant.frictionloss
and plant.joint_damping (not compensated). For each run it prints the position settling time
(metrics.tol_position) and the residual: the largest position error over the last second
[rad]. Synchronization counts as lost when the position never settles (or the run diverges).
:data:`VARIANTS` are two payload runs beside the factors: without gravity, and with a law that
reads the payload (controller.model = "plant").
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from fts_mj.api import simulate
from fts_mj.errors import TheoryWarning
from fts_mj.analysis.figures import save_figure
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
        warnings.simplefilter("ignore", TheoryWarning)
        try:
            r = simulate(base.replace(over))
        except DivergenceError as exc:
            return {"settling": None, "residual": math.inf, "saturated": None, "note": f"diverged at {exc.time:.2f} s"}
    tr = r.trajectory
    last = tr.t >= tr.t[-1] - 1.0
    sat = r.metrics.get("torque_saturated_fraction")
    return {"settling": r.metrics["settling_time_position"], "residual": float(tr.position_error[last].max()),
            "saturated": sat, "note": "" if sat is None else f"saturated {100 * sat:.1f}% of steps"}


# runs beside the factors: why a payload breaks synchronization (name -> key, value, overrides)
VARIANTS = {
    "payload, no gravity": ("plant.payload", 0.05, {"controller.model": "nominal", "plant.gravity": "none"}),
    "payload, read by the law": ("plant.payload", 1.0, {"controller.model": "plant"}),
}


def compute(base) -> dict:
    """factor key -> [(value, seed, one(...)), ...] over :data:`FACTORS`, on ``base``."""
    return {key: [(v, seed, one(base, key, v, extra, seed)) for v in values for seed in seeds]
            for key, (values, extra, seeds, _) in FACTORS.items()}


def compute_variants(base) -> dict:
    """variant name -> one(...) of each of :data:`VARIANTS` (seed 0), on ``base``."""
    return {name: one(base, key, v, extra, 0) for name, (key, v, extra) in VARIANTS.items()}


def figure(results: dict, path: str, tol: float) -> None:
    """Settling time and residual against each factor's values (results of :func:`compute`), to ``path``."""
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
    save_figure(fig, path, formats=(Path(path).suffix.lstrip(".") or "png",), dpi=110)
    print(f"figure written to {path}")
