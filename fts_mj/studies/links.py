"""Networks as they are: the paper's scenario under packet loss, delay, per-link schedules and held data.

The study behind the networks results page. For each case and seed (``sim.seed`` draws the
losses, the uniform delays and the generated schedules; the initial state is the paper's), one
run of the paper's scenario measured by :func:`measure`: the position settling time [s] (None:
not settled within ``metrics.tol_position`` to the end) and the residual (largest position error
over the last second [rad]), with what the links did. Four studies:

* ``loss``: settling time against ``links.loss_rate``, Bernoulli against Gilbert-Elliott (mean
  burst ``burst`` messages) at equal mean loss, on the paper's global schedule;
* ``delay``: settling time against the delay: constant (drop and hold) and uniform in [0, d]
  (drop), on the paper's global schedule;
* ``schedules``: a generated global schedule against per-link ones at the same target rest
  ratio ε (``schedule.rest_ratio``; no other rest), with each run's measured mean rest fraction
  of the links;
* ``stale``: drop against hold, on the paper's schedule, under loss, delay and per-link schedules.

:func:`compute` returns one row per (case, seed), JSON-ready;
``python -m fts_mj.studies.numbers --write --only links --out DIR`` stores them with the spans
the pages quote, and ``python scripts/links_study.py`` prints them as tables.
"""
from __future__ import annotations

import json
import math
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

STUDIES = ("loss", "delay", "schedules", "stale")
RATES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
DELAYS = (0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)  # [s]
REST_RATIOS = (0.1, 0.3, 0.5, 0.6, 0.7, 0.8)
QUICK = {"rates": (0.0, 0.3, 0.6), "delays": (0.0, 0.01, 0.05), "rest_ratios": (0.3, 0.7)}
SEEDS = (0, 1, 2)
BURST = 5.0  # [messages] the Gilbert-Elliott mean burst
TAIL = 1.0  # [s] the window of the residual


def measure(over: dict) -> dict:
    """One run of the paper's scenario with ``over``.

    Returns settling [s] or None, residual (max position error over the last :data:`TAIL` s)
    [rad], the links' mean rest fraction (1 - mean delivered), the controller path, the wall
    time [s], each follower's final position error (max over joints) [rad] as ``lag``, how much
    the position error moves over the last second [rad] (``drift``), the largest velocity error
    there [rad/s] (``chatter``) and, with a delay, the share of the messages that got through
    but were discarded (arrived after a newer one) as ``discarded_share``."""
    from fts_mj.api import simulate
    from fts_mj.errors import DivergenceError, FtsMjError, ReferencePathWarning, TheoryWarning
    from fts_mj.scenario import load_scenario

    t0 = time.perf_counter()
    try:
        scenario = load_scenario(None, over)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TheoryWarning)
            warnings.simplefilter("ignore", ReferencePathWarning)
            r = simulate(scenario)
    except DivergenceError as exc:
        return {"settling": None, "residual": math.inf, "error": str(exc)}
    except FtsMjError as exc:  # e.g. a generated schedule this seed cannot meet
        return {"settling": None, "residual": math.nan, "error": str(exc)}
    wall = time.perf_counter() - t0
    tr = r.trajectory
    tail = tr.t >= tr.t[-1] - TAIL
    pe = tr.position_error[tail]
    links = r.metrics.get("links") or {}
    steps = r.metrics["steps"]
    got = sum(v["delivered_fraction"] * 2 * steps for v in links.values())
    disc = sum(v.get("discarded", 0) for v in links.values())
    lag = np.abs(tr.x[-1] - tr.x0[-1][None, :]).max(axis=1)
    return {"settling": r.metrics["settling_time_position"], "residual": float(pe.max()),
            "rest_fraction": float(1.0 - tr.delivered.mean()), "path": r.metrics["controller_path"],
            "wall_s": wall, "lag": [float(v) for v in lag], "drift": float(abs(pe[-1] - pe[0])),
            "chatter": float(tr.velocity_error[tail].max()),
            "discarded_share": (disc / got) if got and any("discarded" in v for v in links.values()) else None,
            "error": None}


def cases(*, only=STUDIES, rates=RATES, delays=DELAYS, rest_ratios=REST_RATIOS,
          burst: float = BURST) -> list[tuple[str, str, float, str, dict]]:
    """(study, series, x, label, overrides without the seed) of every planned case."""
    out = []
    if "loss" in only:
        for rate in rates:
            if rate == 0:
                for series in ("Bernoulli", "Gilbert-Elliott"):
                    out.append(("loss", series, 0.0, "loss 0", {}))
                continue
            out.append(("loss", "Bernoulli", rate, f"loss {rate:g} bernoulli",
                        {"links.loss": "bernoulli", "links.loss_rate": rate}))
            out.append(("loss", "Gilbert-Elliott", rate, f"loss {rate:g} gilbert_elliott (burst {burst:g})",
                        {"links.loss": "gilbert_elliott", "links.loss_rate": rate, "links.burst_length": burst}))
    if "delay" in only:
        for d in delays:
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
    if "schedules" in only:
        for eps in rest_ratios:
            base = {"schedule.rest_ratio": eps, "schedule.rest_intervals": []}
            out.append(("schedules", "global", eps, f"global generated, ε {eps:g}", base))
            out.append(("schedules", "per_link", eps, f"per_link generated, ε {eps:g}",
                        {**base, "links.schedule": "per_link"}))
    if "stale" in only:
        for x, (name, over) in enumerate(stale_variants(burst)):
            for stale in ("drop", "hold"):
                out.append(("stale", stale, float(x), f"{name}, {stale}", {**over, "links.stale": stale}))
    return out


def stale_variants(burst: float = BURST) -> list[tuple[str, dict]]:
    """(name, overrides) of the drop-against-hold cases."""
    return [("the paper's schedule", {}),
            (f"Gilbert-Elliott 0.3 (burst {burst:g})",
             {"links.loss": "gilbert_elliott", "links.loss_rate": 0.3, "links.burst_length": burst}),
            ("Bernoulli 0.5", {"links.loss": "bernoulli", "links.loss_rate": 0.5}),
            ("constant delay 20 ms", {"links.delay": "constant", "links.delay_min": 0.02}),
            ("per_link, ε = 0.3", {"schedule.rest_ratio": 0.3, "schedule.rest_intervals": [],
                                   "links.schedule": "per_link"})]


def seeded(over: dict) -> bool:
    """Whether sim.seed changes the run (losses, uniform delays, generated schedules)."""
    return (over.get("links.loss", "none") != "none" or over.get("links.delay") == "uniform"
            or "schedule.rest_ratio" in over)


def compute(*, seeds=SEEDS, t_final: float = 15.0, burst: float = BURST, only=STUDIES, quick: bool = False,
            workers: int = 2, delays=None) -> list[dict]:
    """Every planned (case, seed) run, measured on a pool of ``workers`` processes: one row each
    with study, series, x (the varied value: rate, delay [s], ε, or the stale case's index),
    label, seed, variant (the stale case's name), t_final [s] and :func:`measure`'s figures.
    A run shared by several series (the lossless one) is run once."""
    grid = dict(QUICK) if quick else {"rates": RATES, "delays": DELAYS, "rest_ratios": REST_RATIOS}
    if delays is not None:
        grid["delays"] = tuple(delays)
    plan = cases(only=only, burst=burst, **grid)
    jobs, keys = [], []
    for study, series, x, label, over in plan:
        for s in (seeds if seeded(over) else seeds[:1]):
            keys.append((study, series, x, label, s))
            jobs.append({**over, "sim.t_final": t_final, "sim.seed": s})
    unique = list(dict.fromkeys(json.dumps(j, sort_keys=True) for j in jobs))  # "no delay" is in 3 series
    with ProcessPoolExecutor(workers) as pool:
        done = dict(zip(unique, pool.map(measure, [json.loads(u) for u in unique])))
    rows = []
    for (study, series, x, label, s), job in zip(keys, jobs):
        r = done[json.dumps(job, sort_keys=True)]
        variant = label.rsplit(", ", 1)[0] if study == "stale" else None
        rows.append({"study": study, "series": series, "x": x, "label": label, "seed": s, "variant": variant,
                     "t_final": t_final, **r})
    return rows


def summary(runs: list[dict]) -> tuple[float | None, int, int]:
    """(mean settling [s] of the settled runs or None, settled, runs)."""
    settled = [r["settling"] for r in runs if r["settling"] is not None]
    return (float(np.mean(settled)) if settled else None), len(settled), len(runs)


def select(rows: list[dict], study: str, series: str | None = None, x: float | None = None) -> list[dict]:
    """The rows of ``study`` (and ``series``, and value ``x``, compared to 1e-12)."""
    return [r for r in rows if r["study"] == study and (series is None or r["series"] == series)
            and (x is None or abs(r["x"] - x) < 1e-12)]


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
    from fts_mj.analysis.figures import save_figure

    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, formats=(path.suffix.lstrip(".") or "png",), dpi=100)  # complete or not at all
    plt.close(fig)
