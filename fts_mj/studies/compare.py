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
from collections.abc import Mapping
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


def law_labels(laws, labels: Mapping[str, str] | None = None) -> tuple[tuple[str, str], ...]:
    """(label, law) for each law in ``laws`` (each a controller.law); ``labels`` maps a law to the
    label the user gave (``--label``). Without one, the class's own ``name`` attribute, else the
    law as written (a file law as FILE.py:CLASS, no folders). Two laws may not share a label."""
    from fts_mj.control.law import resolve_law

    given = dict(labels or {})
    out = []
    for spec in laws:
        label = given.get(spec)
        if label is None:
            cls = resolve_law(spec)
            label = vars(cls).get("name") or law_label(spec)  # a subclass does not inherit its parent's name
        out.append((str(label), spec))
    names = [lb for lb, _ in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise LawError(f"two laws are labelled {dup[0]!r}; give each its own with --label NAME=LAW")
    return tuple(out)


def compare_rows(result: SweepResult, axes: list[Vary], labels: dict[str, str] | None = None) -> list[dict]:
    """One dict per planned run: ``law`` (its label: ``labels[law]``, else :func:`law_labels`),
    ``case`` (when the study names cases), the varied values, ``seed``, ``t_final`` [s], then
    :data:`COLUMNS` (and ``trajectory`` with --keep); laws in the order given, then cases, values
    and seeds."""
    labels = {**{spec: lb for lb, spec in law_labels(axes[0].values)}, **(labels or {})}
    rows = []
    for r in results_rows(result, axes):
        spec = r[LAW_KEY]
        row = {"law": labels.get(spec, law_label(spec)), **({"case": r["case"]} if "case" in r else {}),
               **{v.key: r[v.key] for v in axes[1:]}, "seed": r["seed"], "t_final": r["t_final"]}
        metrics = result.records[r["run"]].get("metrics", {})
        row.update({c: r[c] if c in r else metrics.get(c) for c in COLUMNS})
        row.update({c: v for c, v in r.items() if c.startswith(ROBUSTNESS_PREFIX)})  # one per requirement
        if "trajectory" in r:
            row["trajectory"] = r["trajectory"]
        rows.append((spec, row))
    order = {law: k for k, law in enumerate(axes[0].values)}  # the order of --laws, not alphabetical
    return [row for _, row in sorted(rows, key=lambda sr: order[sr[0]])]  # stable: cases, values, seeds stay


def median_table(rows: list[dict], axes: list[Vary]) -> str:
    """compare.md: per law and varied value, the runs, how many completed and settled, and the
    medians over seeds of the settling times [s], final errors, largest and RMS torque [N m]. A run
    that never settled counts as +inf in a median ("never")."""
    keys = (["case"] if rows and "case" in rows[0] else []) + [v.key for v in axes[1:]]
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
    """compare.png: settling time of the position error [s] and the RMS torque [N m] against the
    first varied key, one curve per law and case (and value of any further varied key), drawn by
    :func:`fts_mj.analysis.plots.study_figure`. Returns the paths written."""
    from fts_mj.analysis.plots import save_paper_figure, study_figure

    if not rows:
        return []
    fig = study_figure(rows, axes[1].key, metrics=("settling_time_position", "rms_torque"),
                       by=("law", "case", *(v.key for v in axes[2:])))
    return save_paper_figure(fig, path, formats=formats, dpi=dpi)


def law_label(law: str) -> str:
    """A law's name for legends: a FILE.py:CLASS law as file name and class (no folders)."""
    source, sep, cls = law.rpartition(":")
    return f"{Path(source).name}:{cls}" if sep and (source.endswith(".py") or "/" in source) else law


def write_compare(result: SweepResult, axes: list[Vary], *, plots: bool = True, formats=("png",),
                  dpi: int = 110, labels: dict[str, str] | None = None) -> list[Path]:
    """Write compare.csv, compare.md and (with ``plots``) compare.png into the sweep's folder;
    ``labels`` maps a law to its display name. Returns their paths."""
    from fts_mj.atomic import write_text
    from fts_mj.studies.sweep import results_csv

    rows = compare_rows(result, axes, labels)
    out = result.out
    write_text(out / CSV, results_csv(rows))
    write_text(out / TABLE, median_table(rows, axes))
    written = [out / CSV, out / TABLE]
    if plots:
        written += compare_figure(rows, axes, out / FIGURE, formats=formats, dpi=dpi)
    return written
