"""fts-mj falsify: search a space of scenarios for the run that breaks a requirement."""
from __future__ import annotations

from pathlib import Path

from fts_mj.cli import add_figure_args, add_scenario_args


def add_parser(sub, name):
    """The `fts-mj falsify` subcommand's arguments."""
    from fts_mj.studies.falsify import SPACES

    p = sub.add_parser(name, help="search rest schedules, losses, delays, initial states... for the run of lowest "
                                  "robustness of a requirement (random search and CMA-ES)",
                       description="Minimise a requirement's robustness over a search space, with uniform random "
                                   "search and CMA-ES at the same budget and seed. Writes OUT/best.toml (the "
                                   "run of lowest robustness, a scenario 'fts-mj run --config' reproduces bit "
                                   "for bit), best_<optimiser>.toml, trace.csv, trace.png and summary.json; "
                                   "OUT/runs holds each run, so a killed search run again resumes.")
    add_scenario_args(p)
    p.add_argument("--require", action="append", default=[], metavar="'NAME: FORMULA'",
                   help="add a requirement, e.g. 'sync: eventually[0, 10] always (e_x <= 0.01)' (repeatable)")
    p.add_argument("--requirement", metavar="NAME", help="the requirement to falsify (default: the only one)")
    p.add_argument("--space", action="append", required=True, choices=SPACES,
                   help="what to search (repeatable: searched together): rest schedules of the paper's class, "
                        "loss (link outage windows), delay (constant), initial (angles), payload, leader (velocity)")
    g = p.add_argument_group("rest schedules (--space rest)")
    g.add_argument("--eps", type=float, help="largest rest ratio of every cycle")
    g.add_argument("--rho", type=float, help="shortest communication [s] (default: 0.1 mu, at most (1 - eps) mu)")
    g.add_argument("--mu", type=float, help="longest cycle [s] (default: 2)")
    g.add_argument("--cycles", type=int, default=2,
                   help="cycles searched, repeated in turn to the end of the run (default 2; 1: periodic)")
    g = p.add_argument_group("other spaces")
    g.add_argument("--loss-count", type=int, default=4, help="outage windows (--space loss; default 4)")
    g.add_argument("--loss-rate", type=float, default=0.1,
                   help="largest lost share of link-time (--space loss; default 0.1)")
    g.add_argument("--delay", default="0:0.1", metavar="LOW:HIGH", help="constant delay range [s] (default 0:0.1)")
    g.add_argument("--initial", default="0:2.5", metavar="LOW:HIGH", help="initial angle range [rad] (default 0:2.5)")
    g.add_argument("--payload", default="0:2", metavar="LOW:HIGH", help="payload range per arm [kg] (default 0:2)")
    g.add_argument("--leader", default="0.1:0.5", metavar="LOW:HIGH",
                   help="leader velocity range per joint [rad/s] (default 0.1:0.5)")
    p.add_argument("--optimizer", default="random,cma", help="optimisers, any of random, cma (default: both)")
    p.add_argument("--budget", type=int, default=300, help="runs per optimiser (default 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of both optimisers (default 0)")
    p.add_argument("--out", required=True, help="output folder; its runs/ holds finished runs, so a rerun resumes")
    p.add_argument("--dask", metavar="ADDRESS", help="run on this Dask scheduler (e.g. tcp://host:8786)")
    p.add_argument("--workers", type=int, help="runs at once (default: all cores, or the cluster's threads)")
    add_figure_args(p, dpi=110)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns 0 (a search that found no violation is a result too)."""
    from fts_mj.cli import scenario_from_args
    from fts_mj.cli.check import with_requirements
    from fts_mj.errors import ScenarioError
    from fts_mj.runfolder import FolderLock, handle_sigterm
    from fts_mj.studies.falsify import OPTIMISERS, build_space, falsify, summary, write_search

    handle_sigterm()
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"--workers must be >= 1, got {args.workers}")
    optimisers = tuple(dict.fromkeys(s.strip() for s in args.optimizer.split(",") if s.strip()))
    bad = [o for o in optimisers if o not in OPTIMISERS]
    if bad or not optimisers:
        raise ScenarioError(f"--optimizer {args.optimizer!r}: choose from {', '.join(OPTIMISERS)}")
    base = with_requirements(scenario_from_args(args), args.require)
    space = build_space(base, args.space, eps=args.eps, rho=args.rho, mu=args.mu, cycles=args.cycles,
                        loss_count=args.loss_count, loss_rate=args.loss_rate, delay=args.delay, initial=args.initial,
                        payload=args.payload, leader=args.leader)
    out = Path(args.out)
    with FolderLock(out):
        search = falsify(base, space, args.requirement, out, optimisers=optimisers, budget=args.budget,
                         seed=args.seed, workers=args.workers, dask=args.dask)
        written = write_search(search, out, formats=args.figure_formats, dpi=args.dpi)
    s = summary(search)
    print(f"falsifying {s['requirement']!r}: {s['formula']}")
    for name, o in s["optimisers"].items():
        best = "diverged" if o["best_diverged"] else f"{o['best_robustness']:+.4e}"
        first = "none" if o["first_violation"] is None else f"at evaluation {o['first_violation']}"
        print(f"  {name:<6} best robustness {best} (evaluation {o['best_evaluation']} of {o['evaluations']}); "
              f"first violation {first}")
    b = s["best"]
    print(f"best case: {out / 'best.toml'} ({'violates' if b['violates'] else 'holds'}; reproduce: "
          f"fts-mj run --config {out / 'best.toml'}, fts-mj check --config {out / 'best.toml'})")
    print(f"{s['runs_computed']} runs computed, {s['runs_reused']} found in {out / 'runs'}; wrote "
          + ", ".join(str(p) for p in written))
    return 0
