"""The files of one run: what ``fts-mj run`` (and scripts) write for a :class:`~fts_mj.api.Result`."""
from __future__ import annotations

from pathlib import Path

from fts_mj.analysis.plots import paper_figures
from fts_mj.atomic import write_json, write_text


def write_outputs(out: Path, result, *, figures: bool = True, csv: bool = False, formats=("png",),
                  dpi: int = 120, worker=None) -> list[Path]:
    """Write a run's files into the folder ``out``: trajectory.npz, metrics.json, the paper's
    figures (Figs. 3-5, in ``formats`` at ``dpi``; skipped with ``figures=False`` or an empty
    trajectory), trajectory.csv with ``csv=True``, and scenario.toml last. Each file is written
    atomically; :class:`fts_mj.runfolder.RunFolder` publishes the set. ``worker``: a started
    :class:`~fts_mj.analysis.figure_worker.FigureWorker`, which draws the figures while this
    process writes the other files (the same files; None: drawn here). Returns the paths."""

    out.mkdir(parents=True, exist_ok=True)
    draw = figures and len(result.trajectory) > 0
    if draw and worker is not None:  # first, so that the worker draws while the rest is written
        worker.submit(result.trajectory, result.metrics["rest_intervals"], out, formats=formats, dpi=dpi)
    result.trajectory.save(out / "trajectory.npz")
    write_json(out / "metrics.json", result.metrics)
    written = [out / "trajectory.npz", out / "metrics.json"]
    if csv:
        result.trajectory.save(out / "trajectory.csv")
        written.append(out / "trajectory.csv")
    if draw:
        written += (worker.result() if worker is not None else
                    paper_figures(result.trajectory, result.metrics["rest_intervals"], out, formats=formats, dpi=dpi))
    write_text(out / "scenario.toml", result.scenario.to_toml())
    written.append(out / "scenario.toml")
    return written
