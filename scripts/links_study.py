"""Networks as they are: the paper's scenario under packet loss, delay, per-link schedules and held data.

For each case and seed (``sim.seed`` draws the losses, the uniform delays and the generated
schedules; the initial state is the paper's), the position settling time [s] (None: not settled
within metrics.tol_position to the end) and the residual (largest position error over the last
second [rad]); then the mean over the seeds that settled. Four studies:

* ``loss``: settling time against ``links.loss_rate``, Bernoulli against Gilbert-Elliott (mean
  burst ``--burst`` messages) at equal mean loss, on the paper's global schedule;
* ``delay``: settling time against the delay: constant (drop and hold) and uniform in [0, d]
  (drop), on the paper's global schedule;
* ``schedules``: a generated global schedule against per-link ones at the same target rest
  ratio ε (``schedule.rest_ratio``; no other rest), with each run's measured mean rest fraction
  of the links;
* ``stale``: drop against hold, on the paper's schedule, under loss, delay and per-link schedules.

Runs with a delay or hold use the per-agent reference runtime (about 10 s per 15 s run); the
others the compiled kernel (about 1 s). Prints markdown tables and writes the figure
``runs/links_study.png`` (the committed docs/links_study.png is replaced by hand, after review).

    python scripts/links_study.py --quick            # one seed, fewer points: a few minutes
    python scripts/links_study.py                    # 3 seeds, the paper's 15 s: about 10 minutes
        [--seeds 0,1,2] [--t-final 15] [--burst 5] [--workers 2] [--only loss,delay,...] [--figure PATH]
"""
from __future__ import annotations

import argparse
import json
import math
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ("loss", "delay", "schedules", "stale")


def measure(over: dict) -> dict:
    """One run of the paper's scenario with ``over``: settling [s] or None, residual over the
    last second [rad], the links' mean rest fraction (1 - mean delivered), the controller path."""
    import fts_mj
    from fts_mj.errors import DivergenceError, FtsMjError

    scenario = fts_mj.load_scenario(None, over)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fts_mj.TheoryWarning)
            warnings.simplefilter("ignore", fts_mj.ReferencePathWarning)
            r = fts_mj.simulate(scenario)
    except DivergenceError as exc:
        return {"settling": None, "residual": math.inf, "error": str(exc)}
    except FtsMjError as exc:  # e.g. a generated schedule this seed cannot meet
        return {"settling": None, "residual": math.nan, "error": str(exc)}
    tr = r.trajectory
    tail = tr.t >= tr.t[-1] - 1.0
    return {"settling": r.metrics["settling_time_position"], "residual": float(tr.position_error[tail].max()),
            "rest_fraction": float(1.0 - tr.delivered.mean()), "path": r.metrics["controller_path"],
            "error": None}


def cases(a) -> list[tuple[str, str, float, str, dict]]:
    """(study, series, x, label, overrides without the seed) of every planned case."""
    out = []
    if "loss" in a.only:
        for rate in a.rates:
            if rate == 0:
                for series in ("Bernoulli", "Gilbert-Elliott"):
                    out.append(("loss", series, 0.0, "loss 0", {}))
                continue
            out.append(("loss", "Bernoulli", rate, f"loss {rate:g} bernoulli",
                        {"links.loss": "bernoulli", "links.loss_rate": rate}))
            out.append(("loss", "Gilbert-Elliott", rate, f"loss {rate:g} gilbert_elliott (burst {a.burst:g})",
                        {"links.loss": "gilbert_elliott", "links.loss_rate": rate, "links.burst_length": a.burst}))
    if "delay" in a.only:
        for d in a.delays:
            ms = f"{d * 1e3:g} ms"
            if d == 0:
                for series in ("constant, drop", "uniform [0, d], drop"):
                    out.append(("delay", series, 0.0, "no delay", {}))
                out.append(("delay", "constant, hold", 0.0, "no delay, hold", {"links.stale": "hold"}))
                continue
            const = {"links.delay": "constant", "links.delay_min": d}
            out.append(("delay", "constant, drop", d, f"constant {ms}, drop", const))
            out.append(("delay", "constant, hold", d, f"constant {ms}, hold", {**const, "links.stale": "hold"}))
            out.append(("delay", "uniform [0, d], drop", d, f"uniform [0, {ms}], drop",
                        {"links.delay": "uniform", "links.delay_min": 0.0, "links.delay_max": d}))
    if "schedules" in a.only:
        for eps in a.rest_ratios:
            base = {"schedule.rest_ratio": eps, "schedule.rest_intervals": []}
            out.append(("schedules", "global", eps, f"global generated, ε {eps:g}", base))
            out.append(("schedules", "per_link", eps, f"per_link generated, ε {eps:g}",
                        {**base, "links.schedule": "per_link"}))
    if "stale" in a.only:
        variants = [("paper's schedule", {}),
                    (f"Gilbert-Elliott 0.3 (burst {a.burst:g})",
                     {"links.loss": "gilbert_elliott", "links.loss_rate": 0.3, "links.burst_length": a.burst}),
                    ("Bernoulli 0.5", {"links.loss": "bernoulli", "links.loss_rate": 0.5}),
                    ("constant delay 20 ms", {"links.delay": "constant", "links.delay_min": 0.02}),
                    ("per_link ε 0.3", {"schedule.rest_ratio": 0.3, "schedule.rest_intervals": [],
                                         "links.schedule": "per_link"})]
        for x, (name, over) in enumerate(variants):
            for stale in ("drop", "hold"):
                out.append(("stale", stale, float(x), f"{name}, {stale}", {**over, "links.stale": stale}))
    return out


def seeded(over: dict) -> bool:
    """Whether sim.seed changes the run (losses, uniform delays, generated schedules)."""
    return (over.get("links.loss", "none") != "none" or over.get("links.delay") == "uniform"
            or "schedule.rest_ratio" in over)


def fmt(v) -> str:
    return "never" if v is None else f"{v:.3f}"


def summary(runs: list[dict]) -> tuple[float | None, int, int]:
    """(mean settling of the settled runs or None, settled, runs)."""
    settled = [r["settling"] for r in runs if r["settling"] is not None]
    return (float(np.mean(settled)) if settled else None), len(settled), len(runs)


def figure(results: list[dict], path: Path, tol: float) -> None:
    """2 x 2 panels, one per study: mean settling over seeds (markers: each seed; a triangle at
    the top: no seed settled); the delay panel shows the residual instead (log scale, the
    tolerance dashed), since beyond a few ms nothing settles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    titles = {"loss": "packet loss (global schedule)", "delay": "delivery delay (global schedule)",
              "schedules": "global vs per-link generated schedules", "stale": "drop vs hold"}
    xlabels = {"loss": "loss rate per message", "delay": "delay d [ms]", "schedules": "target rest ratio ε",
               "stale": ""}
    t_final = max((r["t_final"] for r in results), default=15.0)
    for ax, study in zip(axes.ravel(), STUDIES):
        rows = [r for r in results if r["study"] == study]
        ax.set_title(titles[study], fontsize=10)
        if not rows:
            ax.set_axis_off()
            continue
        series = list(dict.fromkeys(r["series"] for r in rows))
        labels = list(dict.fromkeys(r["variant"] for r in rows)) if study == "stale" else None
        width = 0.38
        for k, name in enumerate(series):
            pts = [r for r in rows if r["series"] == name]
            xs = sorted({r["x"] for r in pts})
            scale = 1e3 if study == "delay" else 1.0
            means, nevers = [], []
            for x in xs:
                m, _, _ = summary([r for r in pts if r["x"] == x])
                means.append(np.nan if m is None else m)
                if m is None:
                    nevers.append(x)
            if study == "delay":
                res = [np.mean([r["residual"] for r in pts if r["x"] == x]) for x in xs]
                line, = ax.semilogy(np.array(xs) * scale, res, "o-", label=name, alpha=0.8)
                for r in pts:
                    ax.plot(r["x"] * scale, r["residual"], ".", color=line.get_color(), alpha=0.4)
                continue
            if study == "stale":
                pos = np.array(xs) + (k - 0.5) * width
                ax.bar(pos, np.nan_to_num(means, nan=0.0), width, label=name)
                for x in nevers:
                    ax.plot(x + (k - 0.5) * width, t_final, "v", color="k")
            else:
                line, = ax.plot(np.array(xs) * scale, means, "o-", label=name)
                for r in pts:
                    if r["settling"] is not None:
                        ax.plot(r["x"] * scale, r["settling"], ".", color=line.get_color(), alpha=0.4)
                if nevers:
                    ax.plot(np.array(nevers) * scale, [t_final] * len(nevers), "v", color=line.get_color(),
                            markersize=9, label=f"{name}: never settles")
        if study == "stale":
            ax.set_xticks(range(len(labels)))
            ax.set_xticklabels([s.replace(" (", "\n(") for s in labels], fontsize=7, rotation=20)
        ax.set_xlabel(xlabels[study])
        if study == "delay":
            ax.axhline(tol, ls="--", color="k", lw=1, label=f"tolerance {tol:g} rad")
            ax.set_ylabel("residual: max position error, last second [rad]")
            ax.set_title(titles[study] + ": residual", fontsize=10)
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7)
            continue
        ax.set_ylabel(f"position settling time [s] (tol {tol:g} rad)")
        ax.set_ylim(0, t_final * 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("The paper's scenario on networks as they are (mean over seeds; ▼: no seed settled by t_final)",
                 fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed and fewer points (a few minutes)")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds (default 0,1,2; --quick: 0)")
    ap.add_argument("--t-final", type=float, default=15.0)
    ap.add_argument("--burst", type=float, default=5.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default=",".join(STUDIES), help=f"studies to run, of {', '.join(STUDIES)}")
    ap.add_argument("--figure", default="runs/links_study.png",
                    help="the figure (default runs/links_study.png: never the committed docs/ copy)")
    ap.add_argument("--json", default=None, help="also write every run's numbers here")
    ap.add_argument("--from-json", default=None, help="redraw the figure from a --json file, running nothing")
    ap.add_argument("--delays", dest="delays_arg", default=None, help="comma-separated delays [s] instead of the mode's")
    a = ap.parse_args(argv)
    if a.from_json:
        figure(json.loads(Path(a.from_json).read_text()), Path(a.figure), 1e-2)
        print(f"wrote {a.figure}")
        return
    a.only = [s for s in a.only.split(",") if s]
    seeds = [int(v) for v in (a.seeds or ("0" if a.quick else "0,1,2")).split(",")]
    if a.quick:
        a.rates, a.delays, a.rest_ratios = [0, 0.3, 0.6], [0, 0.01, 0.05], [0.3, 0.7]
    else:
        a.rates = [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
        a.delays = [0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1]
        a.rest_ratios = [0.1, 0.3, 0.5, 0.6, 0.7, 0.8]
    if a.delays_arg:
        a.delays = [float(v) for v in a.delays_arg.split(",")]
    plan = cases(a)
    jobs, keys = [], []
    for study, series, x, label, over in plan:
        for s in (seeds if seeded(over) else seeds[:1]):
            keys.append((study, series, x, label, s))
            jobs.append({**over, "sim.t_final": a.t_final, "sim.seed": s})
    unique = list(dict.fromkeys(json.dumps(j, sort_keys=True) for j in jobs))  # "no delay" appears in 3 series
    print(f"# {len(plan)} cases, {len(unique)} runs of {a.t_final:g} s on {a.workers} workers; seeds {seeds}", flush=True)
    with ProcessPoolExecutor(a.workers) as pool:
        done = dict(zip(unique, pool.map(measure, [json.loads(u) for u in unique])))
    results = []
    for (study, series, x, label, s), job in zip(keys, jobs):
        r = done[json.dumps(job, sort_keys=True)]
        variant = label.rsplit(", ", 1)[0] if study == "stale" else None
        results.append({"study": study, "series": series, "x": x, "label": label, "seed": s, "variant": variant,
                        "t_final": a.t_final, **r})
    tol = 1e-2
    for study in a.only:
        rows = [r for r in results if r["study"] == study]
        print(f"\n## {study}: position settling [s] (residual over the last second [rad])")
        extra = " | links' rest fraction" if study == "schedules" else ""
        print("case | runs | mean settling (settled/runs)" + extra)
        for label in dict.fromkeys(r["label"] for r in rows):
            rs = [r for r in rows if r["label"] == label]
            m, k, n = summary(rs)
            per = ", ".join(f"{fmt(r['settling'])} ({r['residual']:.1e})" for r in rs)
            rest = (" | " + ", ".join(f"{r.get('rest_fraction', math.nan):.3f}" for r in rs)) if extra else ""
            print(f"{label} | {per} | {fmt(m)} ({k}/{n}){rest}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    figure(results, Path(a.figure), tol)
    print(f"\nwrote {a.figure}")


if __name__ == "__main__":
    main()
