"""fts-mj sweep: a scenario varied over values, cases and seeds, on a local pool or a Dask cluster."""
from __future__ import annotations

from fts_mj.cli import add_figure_args, add_grid_args, add_scenario_args, add_study_args


def add_parser(sub, name):
    """The `fts-mj sweep` subcommand's arguments."""
    p = sub.add_parser(name, help="run a scenario over varied values, cases and seeds; results.csv and plots")
    add_scenario_args(p)
    add_grid_args(p, vary_help="a scenario key over count values from a to b, or over listed values (repeatable: "
                               "the sweep is their product; the first is the plots' x axis)")
    add_study_args(p)
    p.add_argument("--no-plots", action="store_true", help="skip the figures settling_time and residual")
    add_figure_args(p, dpi=110)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.cli import report_study, study_from_args

    return report_study(args, study_from_args(args, laws=None))
