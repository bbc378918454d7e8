"""fts-mj plot: figures for a paper from run folders, kept trajectories and study tables."""
from __future__ import annotations

from pathlib import Path


def add_parser(sub, name):
    """The `fts-mj plot` subcommand's arguments."""
    p = sub.add_parser(name, help="paper figures (serif, IEEE column widths, PDF): time series of a run, a study's "
                                  "metrics against its varied key, torque summaries")
    p.add_argument("kind", choices=("series", "study", "torque"),
                   help="series: a logged array against time, rest shaded; study: metrics of a study table against "
                        "a varied key, per law and case; torque: a run's largest and RMS torque per arm and joint "
                        "(of a study: against its varied key)")
    p.add_argument("source", metavar="SOURCE",
                   help="a run folder (fts-mj run), a kept trajectory runs/<key>.npz, or a study folder (its "
                        "compare.csv or results.csv) or table")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="the figure; its suffix (.pdf, .png, .svg) picks the format (several: --figure-format)")
    p.add_argument("--width", default="single", metavar="single|double|INCHES",
                   help="single (3.5 in, IEEE one column; default) or double (7.16 in) or a width in inches")
    p.add_argument("--height", type=float, metavar="INCHES", help="figure height (default: from the panels)")
    p.add_argument("--array", default="x", help="series: the logged array (x, xd, vhat, tau, phi, psi, s, a law's "
                                                "law_<name>, position_error, velocity_error, estimator_error)")
    p.add_argument("--agents", type=_ints, metavar="I[,I...]", help="series, torque: arms to draw, 1-based (default all)")
    p.add_argument("--joints", type=_ints, metavar="J[,J...]", help="series: joints to draw, 1-based (default all)")
    p.add_argument("--x", dest="x_key", metavar="KEY", help="study: the varied key on the x axis (default: the first)")
    p.add_argument("--metrics", metavar="COL[,COL...]",
                   help="study: the table columns to draw, one panel each (default settling_time_position,"
                        "tail_velocity_error; torque: max_abs_torque,rms_torque)")
    p.add_argument("--figure-format", dest="figure_formats", metavar="FMT[,FMT]",
                   help="write these formats too (png, pdf, svg), beside --out")
    p.add_argument("--dpi", type=int, default=300, help="resolution of raster formats (default 300)")
    p.set_defaults(func=main)


def _ints(text: str) -> list[int]:
    import argparse

    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 1-based numbers such as 1,3; got {text!r}") from None


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.analysis.figures import FORMATS, parse_formats
    from fts_mj.analysis.plots import save_paper_figure
    from fts_mj.errors import OutputError

    out = Path(args.out)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise OutputError(f"--out {str(out)!r}: the suffix picks the format, one of {', '.join(FORMATS)}")
    formats = (fmt, *(f for f in (parse_formats(args.figure_formats) if args.figure_formats else ()) if f != fmt))
    width = _width_arg(args.width)
    source = Path(args.source)
    if not source.exists():
        raise OutputError(f"SOURCE {str(source)!r} does not exist")
    table = _table_of(source)
    if args.kind == "study" or (args.kind == "torque" and table is not None):
        fig = _study(args, source, table, width)
    else:
        fig = _run(args, source, width)
    for p in save_paper_figure(fig, out, formats=formats, dpi=args.dpi):
        print(f"wrote {p}")
    return 0


def _width_arg(text: str):
    from fts_mj.errors import OutputError

    if text in ("single", "double"):
        return text
    try:
        w = float(text)
    except ValueError:
        w = -1.0
    if not w > 0:
        raise OutputError(f"--width {text!r}: give single (3.5 in), double (7.16 in) or a width in inches")
    return w


def _table_of(source: Path) -> Path | None:
    """The study table ``source`` names (a CSV, or a folder's compare.csv / results.csv), else None."""
    if source.is_file() and source.suffix == ".csv":
        return source
    for name in ("compare.csv", "results.csv"):
        if (source / name).is_file():
            return source / name
    return None


def _study(args, source: Path, table: Path | None, width):
    import pandas as pd

    from fts_mj.analysis.plots import study_figure
    from fts_mj.errors import OutputError

    if table is None:
        raise OutputError(f"SOURCE {str(source)!r} holds no study table (compare.csv or results.csv); "
                          "give a study folder (fts-mj study/compare/sweep --out)")
    df = pd.read_csv(table)
    varied = [c for c in df.columns if "." in c]  # scenario keys are dotted; the metrics are not
    x = args.x_key or (varied[0] if varied else None)
    if x is None or x not in df.columns:
        raise OutputError(f"--x {x!r}: the table's varied keys are {', '.join(varied) or 'none'}")
    default = ("max_abs_torque", "rms_torque") if args.kind == "torque" else ("settling_time_position",
                                                                             "tail_velocity_error")
    metrics = tuple(m.strip() for m in args.metrics.split(",")) if args.metrics else default
    by = ("law", "case", *(k for k in varied if k != x))
    return study_figure(df, x, metrics=metrics, by=by, width=width, height=args.height)


def _run(args, source: Path, width):
    import json

    from fts_mj.analysis.plots import series_figure, torque_figure
    from fts_mj.errors import OutputError
    from fts_mj.trajectory import Trajectory

    if source.is_dir():
        npz, meta = source / "trajectory.npz", source / "metrics.json"
    elif source.suffix == ".npz":
        npz, meta = source, source.with_suffix(".json")  # a kept trajectory beside its record
    else:
        raise OutputError(f"SOURCE {str(source)!r}: give a run folder, a trajectory .npz or a study folder")
    traj = Trajectory.load(npz)
    rest = []
    try:
        data = json.loads(meta.read_text())
        rest = data.get("rest_intervals") or data.get("metrics", {}).get("rest_intervals") or []
    except (OSError, ValueError):
        pass  # no metrics beside it: drawn without the rest intervals
    if args.kind == "torque":
        return torque_figure(traj, agents=args.agents, width=width, height=args.height)
    return series_figure(traj, args.array, rest, agents=args.agents, joints=args.joints, width=width,
                         height=args.height)
