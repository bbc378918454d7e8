"""fts-mj sweep: a scenario varied over values and seeds, on a local pool or a Dask cluster."""
from __future__ import annotations

from pathlib import Path

from fts_mj.cli import add_figure_args, add_grid_args, add_scenario_args


def add_parser(sub, name):
    """The `fts-mj sweep` subcommand's arguments."""
    p = sub.add_parser(name, help="run a scenario over varied values and seeds; results.csv and plots")
    add_scenario_args(p)
    add_grid_args(p, vary_help="a scenario key over count values from a to b, or over listed values (repeatable: "
                               "the sweep is their product; the first is the plots' x axis)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures settling_time and residual")
    add_figure_args(p, dpi=110)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    import math

    from fts_mj.errors import ScenarioError
    from fts_mj.runfolder import FolderLock, handle_sigterm
    from fts_mj.scenario import load_scenario, parse_override
    from fts_mj.atomic import check_replaceable
    from fts_mj.studies.sweep import MAX_RUNS, RESULTS, parse_vary, plan, run_sweep, write_results

    handle_sigterm()  # like Ctrl-C: the pool's workers are ended, finished runs stay on disk
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"--workers must be >= 1, got {args.workers}")
    if not args.tail > 0:
        raise ScenarioError(f"--tail must be a positive number of seconds, got {args.tail}")
    varies = [parse_vary(v) for v in args.vary]
    runs = math.prod(len(v.values) for v in varies) * max(args.seeds, 1)
    if runs > MAX_RUNS:  # before planning: plan() resolves and validates every run
        raise ScenarioError(f"the sweep would make {runs} runs ({' x '.join(str(len(v.values)) for v in varies)} values"
                            f" x {args.seeds} seeds), more than the {MAX_RUNS} allowed")
    # the base scenario takes each varied key's first value, so that --set schedule.rho=...
    # with --vary schedule.rest_ratio=... is valid on its own (plan() then sets every value)
    overrides = dict(parse_override(s) for s in args.overrides)
    overrides.update({v.key: v.values[0] for v in varies})
    base = load_scenario(args.config, overrides)
    specs = plan(base, varies, args.seeds)
    out = Path(args.out)
    with FolderLock(out):  # one sweep per folder: two would compute the same runs twice
        check_replaceable(out / RESULTS)  # a link or FIFO there: refused before the runs, not after
        result = run_sweep(specs, out, dask=args.dask, workers=args.workers, tail=args.tail)
        written = write_results(result, varies, plots=not args.no_plots,
                                formats=args.figure_formats, dpi=args.dpi)
    unique = len({s.key for s in specs})
    print(f"{len(specs)} runs ({unique} distinct scenarios): {result.reused} found in {out / 'runs'}, "
          f"{result.computed} computed")
    failed = [s for s in specs if result.records[s.key].get("error")]
    if failed:  # each failed run is a row of results.csv naming its values, seed and error
        print(f"{len(failed)} of {len(specs)} runs failed (see the error column of results.csv), e.g. "
              f"{_named(varies, failed[0])}: {result.records[failed[0].key]['error']}")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _named(varies, spec) -> str:
    return ", ".join(f"{v.key}={val}" for v, val in zip(varies, spec.values)) + f", seed {spec.seed}"
