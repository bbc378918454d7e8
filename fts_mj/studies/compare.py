"""Laws side by side: the same scenarios, varied values and seeds, one law after another.

A comparison is a sweep (:mod:`fts_mj.studies.sweep`) with ``controller.law`` as its first
axis: planned, run on a local pool or a Dask cluster and resumed from ``OUT/runs`` exactly like
one. Each law is resolved and its parameters checked before any run. A law from a file is
keyed by the file's content too (a comment in the run's TOML), so editing the file recomputes
its runs. Outputs: ``compare.csv`` (one row per run), ``compare.md`` (medians per law and value)
and ``compare.png`` (settling time and RMS torque against the first varied key, one curve
per law, min-max over seeds).
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

from fts_mj.errors import LawError
from fts_mj.studies.sweep import (ROBUSTNESS_PREFIX, RunSpec, SweepResult, Vary, _stats, plan, results_rows,
                                  scenario_key)

LAW_KEY = "controller.law"
CSV = "compare.csv"
TABLE = "compare.md"
FIGURE = "compare.png"
# the metrics of compare.csv, after law, the varied values and the seed
COLUMNS = ("settling_time_position", "settling_time_velocity", "settling_time_estimator",
           "final_position_error", "final_velocity_error", "tail_velocity_error", "max_abs_torque",
           "tail_max_abs_torque", "rms_torque",
           "rest_ratio_max", "rest_fraction", "complete", "error")


def parse_laws(text: str) -> tuple[str, ...]:
    """``"paper,linear,mei_ren_ma"`` -> the law names, each once (``LawError`` if empty or repeated)."""
    laws = tuple(s.strip() for s in str(text).split(",") if s.strip())
    if not laws:
        raise LawError(f"--laws {text!r}: give one or more laws, e.g. paper,linear,mei_ren_ma")
    if len(set(laws)) != len(laws):
        raise LawError(f"--laws {text!r} names a law twice")
    return laws


def check_laws(base, laws) -> None:
    """Resolve every law and check the base scenario's ``[controller.params]`` and
    ``controller.discretization`` against each (one-line :class:`LawError` naming
    ``controller.law``), before anything runs."""
    from fts_mj.control.law import bind_params, check_discretization, resolve_law

    for law in laws:
        check_discretization(resolve_law(law), law, base.controller.discretization)
        if law == "paper":  # the paper's law reads [gains]; it takes no parameters
            if len(base.controller.params):
                raise LawError(f"controller.params {dict(base.controller.params)} are not parameters of "
                               "controller.law = 'paper' (it reads [gains]); compare laws that take the same "
                               "parameters, or leave [controller.params] empty")
            continue
        bind_params(resolve_law(law), base.controller.params, f"controller.law = {law!r}")


def plan_compare(base, laws, varies: list[Vary], seeds: int = 1) -> tuple[list[Vary], list[RunSpec]]:
    """The comparison's axes (``controller.law`` first, then ``varies``) and its runs, planned by
    :func:`fts_mj.studies.sweep.plan`; a law from a file has its content's hash in its runs' keys."""
    check_laws(base, laws)
    axes = [Vary(LAW_KEY, tuple(laws)), *varies]
    specs = plan(base, axes, seeds)
    digests = {law: _file_digest(law) for law in laws}
    out = []
    for spec in specs:
        digest = digests.get(spec.values[0])
        if digest is not None:
            toml = f"# law file sha256 {digest}\n{spec.toml}"
            spec = dataclasses.replace(spec, toml=toml, key=scenario_key(toml))
        out.append(spec)
    return axes, out


def _file_digest(law: str) -> str | None:
    """The SHA-256 of a FILE.py:CLASS law's file (None for a shipped law or a module)."""
    source = law.rpartition(":")[0]
    if not (source.endswith(".py") or "/" in source):
        return None
    return hashlib.sha256(Path(source).read_bytes()).hexdigest()[:20]


def compare_rows(result: SweepResult, axes: list[Vary]) -> list[dict]:
    """One dict per planned run: ``law``, the varied values, ``seed``, ``t_final`` [s], then :data:`COLUMNS`;
    laws in the order given, then values and seeds sorted."""
    rows = []
    for r in results_rows(result, axes):
        row = {"law": r[LAW_KEY], **{v.key: r[v.key] for v in axes[1:]}, "seed": r["seed"], "t_final": r["t_final"]}
        metrics = result.records[r["run"]].get("metrics", {})
        row.update({c: r[c] if c in r else metrics.get(c) for c in COLUMNS})
        row.update({c: v for c, v in r.items() if c.startswith(ROBUSTNESS_PREFIX)})  # one per requirement
        rows.append(row)
    order = {law: k for k, law in enumerate(axes[0].values)}  # the order of --laws, not alphabetical
    return sorted(rows, key=lambda r: order[r["law"]])  # stable: values and seeds stay sorted


def median_table(rows: list[dict], axes: list[Vary]) -> str:
    """compare.md: per law and varied value, the runs, how many completed and settled, and the
    medians over seeds of the settling times [s], final errors, largest and RMS torque [N m]. A run
    that never settled counts as +inf in a median ("never")."""
    keys = [v.key for v in axes[1:]]
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["law"], *(repr(row[k]) for k in keys)), []).append(row)
    head = ["law", *keys, "runs", "complete", "settled", "settling position [s]", "settling velocity [s]",
            "final position error [rad]", "final velocity error [rad/s]", "max abs torque [N m]",
            "rms torque [N m]"]
    lines = ["# Laws compared: medians over seeds", "",
             "Each cell is the median over the seeds of one law at one value; a run that never settled (or "
             "diverged) counts as never.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (law, *_), grp in groups.items():
        vals = [str(grp[0][k]) for k in keys]
        settled = sum(r["settling_time_position"] is not None for r in grp)
        cells = [law, *vals, str(len(grp)), str(sum(bool(r["complete"]) for r in grp)), str(settled)]
        for col, fmt in (("settling_time_position", "{:.3f}"), ("settling_time_velocity", "{:.3f}"),
                         ("final_position_error", "{:.2e}"), ("final_velocity_error", "{:.2e}"),
                         ("max_abs_torque", "{:.1f}"), ("rms_torque", "{:.2f}")):
            med = _stats([r[col] for r in grp])[0]
            cells.append("never" if col.startswith("settling") and not math.isfinite(med) else
                         "-" if not math.isfinite(med) else fmt.format(med))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def compare_figure(rows: list[dict], axes: list[Vary], path: Path, *, formats=("png",), dpi: int = 110):
    """compare.png: settling time of the position error [s] (left) and the RMS torque [N m]
    (right) against the first varied key, one curve per law (and per value of any further
    varied key): median over seeds, min-max shaded; runs whose median never settles are marked
    at the top. Returns the paths written."""
    import matplotlib
    import numpy as np

    from fts_mj.analysis.figures import new_figure, outside_legend, save_figure
    from fts_mj.scenario import axis_label
    from fts_mj.studies.sweep import _seeds_text

    if not rows:
        return []
    key = axes[1].key
    numeric = all(isinstance(r[key], (int, float)) and not isinstance(r[key], bool) for r in rows)
    cats = list(dict.fromkeys(repr(r[key]) for r in rows))
    xpos = (lambda v: float(v)) if numeric else (lambda v: float(cats.index(repr(v))))
    series: dict[tuple, dict] = {}
    for r in rows:
        label = (r["law"], *((v.key, r[v.key]) for v in axes[2:]))
        series.setdefault(label, {}).setdefault(repr(r[key]), (r[key], []))[1].append(r)
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    fig = new_figure(figsize=(11, 4.4))
    ax_t, ax_tau = fig.subplots(1, 2)
    t_end = max(float(r["t_final"]) for r in rows)
    for n, (label, points) in enumerate(series.items()):
        col = colours[n % len(colours)]
        name = law_label(label[0]) + "".join(f", {axis_label(k).split(' [')[0]} = {v}" for k, v in label[1:])
        pts = list(points.values())
        xs = np.array([xpos(p[0]) for p in pts])
        for ax, metric, style in ((ax_t, "settling_time_position", "-o"), (ax_tau, "rms_torque", "-s")):
            st = np.array([_stats([r[metric] for r in p[1]]) for p in pts])
            med = np.where(np.isfinite(st[:, 0]), st[:, 0], np.nan)
            ax.plot(xs, med, style, color=col, ms=4, label=name)
            ax.fill_between(xs, st[:, 1], st[:, 2], color=col, alpha=0.15, lw=0)
        never = np.array([not math.isfinite(_stats([r["settling_time_position"] for r in p[1]])[0]) for p in pts])
        if never.any():
            ax_t.plot(xs[never], np.full(never.sum(), t_end), "x", color=col, ms=8, mew=2, clip_on=False)
    ax_t.axhline(t_end, color="0.5", lw=1)
    ax_t.set_ylabel("settling time of the position error [s]")
    ax_t.set_title(f"grey line: end of the run ({t_end:g} s); x: the median run never settles", fontsize=8)
    ax_tau.set_ylabel("RMS torque over the run, joints and arms [N m]")
    for ax in (ax_t, ax_tau):
        ax.set_xlabel(axis_label(key))
        if not numeric:
            ax.set_xticks(range(len(cats)), cats)
        ax.grid(True, which="both", alpha=0.3)
    outside_legend(ax_tau, fontsize=8)
    fig.suptitle(f"laws compared: median and min-max over {_seeds_text(rows)}", fontsize=10)
    return save_figure(fig, path, formats=formats, dpi=dpi)


def law_label(law: str) -> str:
    """A law's name for legends: a FILE.py:CLASS law as file name and class (no folders)."""
    source, sep, cls = law.rpartition(":")
    return f"{Path(source).name}:{cls}" if sep and (source.endswith(".py") or "/" in source) else law


def write_compare(result: SweepResult, axes: list[Vary], *, plots: bool = True, formats=("png",),
                  dpi: int = 110) -> list[Path]:
    """Write compare.csv, compare.md and (with ``plots``) compare.png into the sweep's folder;
    returns their paths."""
    from fts_mj.atomic import write_text
    from fts_mj.studies.sweep import results_csv

    rows = compare_rows(result, axes)
    out = result.out
    write_text(out / CSV, results_csv(rows))
    write_text(out / TABLE, median_table(rows, axes))
    written = [out / CSV, out / TABLE]
    if plots:
        written += compare_figure(rows, axes, out / FIGURE, formats=formats, dpi=dpi)
    return written
