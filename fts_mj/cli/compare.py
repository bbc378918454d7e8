"""fts-mj compare: laws side by side over varied values, cases and seeds (a sweep with a law axis)."""
from __future__ import annotations

from fts_mj.cli import add_figure_args, add_grid_args, add_scenario_args, add_study_args


def add_parser(sub, name):
    """The `fts-mj compare` subcommand's arguments."""
    p = sub.add_parser(name, help="run several laws over varied values, cases and seeds; compare.csv, compare.md, "
                                  "compare.png")
    add_scenario_args(p)
    p.add_argument("--laws", metavar="LAW[,LAW...]",
                   help="laws to compare, each a controller.law: paper, linear, mei_ren_ma, FILE.py:CLASS or "
                        "MODULE:CLASS (a law given only with --label is compared too)")
    p.add_argument("--label", action="append", default=[], metavar="NAME=LAW",
                   help="the name a law has in compare.csv and the legends (default: the class's `name`, "
                        "else the law as written); repeatable")
    add_grid_args(p, vary_help="a scenario key over count values from a to b, or over listed values (repeatable; "
                               "the first is the figure's x axis)")
    add_study_args(p)
    p.add_argument("--no-plots", action="store_true", help="skip compare.png")
    add_figure_args(p, dpi=110)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.cli import report_study, study_from_args
    from fts_mj.errors import LawError
    from fts_mj.studies.compare import parse_laws
    from fts_mj.studies.study import law_labels, parse_label

    labels = dict(parse_label(t)[::-1] for t in args.label)
    laws = list(parse_laws(args.laws)) if args.laws else []
    laws += [s for s in labels if s not in laws]
    if not laws:
        raise LawError("give the laws to compare with --laws (e.g. --laws paper,linear) or --label NAME=LAW")
    return report_study(args, study_from_args(args, laws=law_labels(laws, labels)))
