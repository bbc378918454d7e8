"""fts-mj bench: the benchmark figures as one JSON object (the work is fts_mj.studies.bench)."""
from __future__ import annotations

import json


def add_parser(sub, name):
    """The `fts-mj bench` subcommand's arguments."""
    p = sub.add_parser(name, help="benchmark fts-mj against raw MuJoCo stepping and scipy's RK45",
                       description="Benchmark the closed loop against MuJoCo's own stepping (paper's scene, rings of "
                                   "4 to 1024 arms, the Jaco), the paper's video (frames/s, tuned and reference "
                                   "renderer), the sweep pool's efficiency, scipy's RK45 and peak "
                                   "memory; prints one JSON object. A full run takes a few minutes on 2 cores "
                                   "(--quick: about a minute).")
    p.add_argument("--repeats", type=int, default=None,
                   help="measurements per figure, interleaved; the best is kept (default: 3; 1 with --first-run, "
                        "whose cold run compiles everything)")
    p.add_argument("--quick", action="store_true", help="short horizons, for a smoke test")
    p.add_argument("--scipy-timeout", type=float, default=600.0,
                   help="stop the RK45 baseline after this many seconds (default: 600)")
    p.add_argument("--features", action="store_true",
                   help="only the feature table: per-step time of the paper's run with one realistic feature on "
                        "(loss, implicit law, nominal model, sensors, plug-in laws, delay, held data, printed "
                        "gravity), relative to the plain paper run, side by side")
    p.add_argument("--envs", action="store_true",
                   help="only the environments' figures: fts_mj.envs.SyncParallelEnv steps per second with 4 arms, "
                        "the per-step cost of the physics and of the rest, the share outside the physics")
    p.add_argument("--profile", action="store_true",
                   help="only the per-step profile: where a closed-loop step's time goes (MuJoCo's mj_step1 and "
                        "mj_step2 against its whole mj_step on the same motion, the law's tick and its powers, the "
                        "channel, the log, the actuator, the loop) for the paper's scenario, a ring of 1024 arms and "
                        "the four Jacos, and the bound on closed / native they give")
    p.add_argument("--first-run", action="store_true",
                   help="only the first run: `fts-mj run --no-video` in a fresh process with an empty numba cache "
                        "(cold), again with that cache (warm), and `fts-mj warmup`: wall and CPU seconds, and the "
                        "run's compile_s")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    import warnings

    from fts_mj.errors import ScenarioError, TheoryWarning

    if args.repeats is None:
        args.repeats = 1 if args.first_run else 3
    if args.repeats < 1:
        raise ScenarioError(f"--repeats must be at least 1 (each figure is the best of that many), got {args.repeats}")
    if not args.scipy_timeout > 0:
        raise ScenarioError(f"--scipy-timeout must be a positive number of seconds, got {args.scipy_timeout}")
    warnings.simplefilter("ignore", TheoryWarning)  # the scaling rings are outside Theorem 2; not news here
    if args.envs:
        from fts_mj.studies.bench import env_benchmark

        print(json.dumps(env_benchmark(repeats=args.repeats, ticks=1000 if args.quick else 3000), indent=2))
        return 0
    if args.profile:
        from fts_mj.studies.profile import profile_cases

        print(json.dumps(profile_cases(repeats=args.repeats, quick=args.quick), indent=2))
        return 0
    if args.first_run:
        from fts_mj.studies.bench import first_run

        print(json.dumps(first_run(repeats=args.repeats), indent=2))
        return 0
    if args.features:
        from fts_mj.studies.bench import feature_table

        print(json.dumps(feature_table(repeats=max(args.repeats, 2), t_final=1.0 if args.quick else 3.0), indent=2))
        return 0
    from fts_mj.studies.bench import run_benchmark

    print(json.dumps(run_benchmark(repeats=args.repeats, quick=args.quick,
                                   scipy_timeout_s=args.scipy_timeout), indent=2))
    return 0
