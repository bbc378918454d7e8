"""fts-mj study: a study written as one TOML file (laws, cases, varied keys, seeds), resumable."""
from __future__ import annotations

from fts_mj.cli import add_figure_args


def add_parser(sub, name):
    """The `fts-mj study` subcommand's arguments."""
    p = sub.add_parser(name, help="run a study file (laws, cases, varied keys, seeds): its table, compare.md and "
                                  "figures; a rerun resumes")
    p.add_argument("file", metavar="FILE", help="the study file (TOML; see docs/studies.md)")
    p.add_argument("--out", required=True, help="output folder; its runs/ holds finished runs, so a rerun resumes")
    p.add_argument("--dask", metavar="ADDRESS", help="run on this Dask scheduler (e.g. tcp://host:8786)")
    p.add_argument("--workers", type=int, help="runs at once (default: all cores, or the cluster's threads)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    add_figure_args(p, dpi=110)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from pathlib import Path

    from fts_mj.cli import report_study
    from fts_mj.studies.study import load_study

    return report_study(args, load_study(args.file), study_text=Path(args.file).read_text())
