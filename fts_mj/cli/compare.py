"""fts-mj compare: laws side by side over varied values and seeds (a sweep with a law axis)."""
from __future__ import annotations

from pathlib import Path

from fts_mj.cli import add_figure_args, add_grid_args, add_scenario_args


def add_parser(sub, name):
    """The `fts-mj compare` subcommand's arguments."""
    p = sub.add_parser(name, help="run several laws over varied values and seeds; compare.csv, compare.md, "
                                  "compare.png")
    add_scenario_args(p)
    p.add_argument("--laws", required=True, metavar="LAW[,LAW...]",
                   help="laws to compare, each a controller.law: paper, linear, mei_ren_ma, FILE.py:CLASS or "
                        "MODULE:CLASS")
    add_grid_args(p, vary_help="a scenario key over count values from a to b, or over listed values (repeatable; "
                               "the first is the figure's x axis)")
    p.add_argument("--no-plots", action="store_true", help="skip compare.png")
    add_figure_args(p, dpi=110)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    import math

    from fts_mj.errors import ScenarioError
    from fts_mj.runfolder import FolderLock, handle_sigterm
    from fts_mj.scenario import load_scenario, parse_override
    from fts_mj.atomic import check_replaceable
    from fts_mj.studies.compare import CSV, FIGURE, TABLE, parse_laws, plan_compare, write_compare
    from fts_mj.studies.sweep import MAX_RUNS, parse_vary, run_sweep

    handle_sigterm()
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"--workers must be >= 1, got {args.workers}")
    if not args.tail > 0:
        raise ScenarioError(f"--tail must be a positive number of seconds, got {args.tail}")
    laws = parse_laws(args.laws)
    varies = [parse_vary(v) for v in args.vary]
    if any(v.key == "controller.law" for v in varies):
        raise ScenarioError("give the laws with --laws, not --vary controller.law")
    runs = len(laws) * math.prod(len(v.values) for v in varies) * max(args.seeds, 1)
    if runs > MAX_RUNS:
        raise ScenarioError(f"the comparison would make {runs} runs, more than the {MAX_RUNS} allowed")
    overrides = dict(parse_override(s) for s in args.overrides)
    overrides.update({v.key: v.values[0] for v in varies})  # valid on its own, as in fts-mj sweep
    base = load_scenario(args.config, overrides)
    axes, specs = plan_compare(base, laws, varies, args.seeds)
    out = Path(args.out)
    with FolderLock(out):
        for name in (CSV, TABLE, FIGURE):  # a link or FIFO there: refused before the runs, not after
            check_replaceable(out / name)
        result = run_sweep(specs, out, dask=args.dask, workers=args.workers, tail=args.tail)
        written = write_compare(result, axes, plots=not args.no_plots, formats=args.figure_formats, dpi=args.dpi)
    failed = sum(1 for s in specs if result.records[s.key].get("error"))
    print(f"{len(specs)} runs ({len(laws)} laws): {result.reused} found in {out / 'runs'}, {result.computed} computed"
          + (f"; {failed} failed (see the error column of compare.csv)" if failed else ""))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
