"""fts-mj bench: the benchmark figures as one JSON object (the work is fts_mj.studies.bench)."""
from __future__ import annotations

import json

from fts_mj.studies.bench import run_benchmark


def add_parser(sub, name):
    """The `fts-mj bench` subcommand's arguments."""
    p = sub.add_parser(name, help="benchmark fts-mj against raw MuJoCo stepping and scipy's RK45")
    p.add_argument("--repeats", type=int, default=3, help="measurements per figure (the best is kept)")
    p.add_argument("--quick", action="store_true", help="short horizons, for a smoke test")
    p.add_argument("--scipy-timeout", type=float, default=600.0, help="stop the RK45 baseline after this many seconds")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    import warnings

    from fts_mj.errors import ScenarioError, TheoryWarning

    if args.repeats < 1:
        raise ScenarioError(f"--repeats must be at least 1 (the figures are medians of that many), got {args.repeats}")
    if not args.scipy_timeout > 0:
        raise ScenarioError(f"--scipy-timeout must be a positive number of seconds, got {args.scipy_timeout}")
    warnings.simplefilter("ignore", TheoryWarning)  # the scaling rings are outside Theorem 2; not news here
    print(json.dumps(run_benchmark(repeats=args.repeats, quick=args.quick,
                                   scipy_timeout_s=args.scipy_timeout), indent=2))
    return 0
