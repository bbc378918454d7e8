"""fts-mj warmup: compile the fused loop into numba's cache, so the first real run does not."""
from __future__ import annotations

import json

from fts_mj.cli import add_scenario_args, scenario_from_args


def add_parser(sub, name):
    """The `fts-mj warmup` subcommand's arguments."""
    p = sub.add_parser(name, help="compile the fused loop into numba's cache (for a Docker image, CI or cluster "
                                  "workers), so that the first run does not spend its time compiling",
                       description="Run the scenario (default: the paper's) for 10 steps, which compiles the fused "
                                   "loop of the stages it uses into numba's cache (NUMBA_CACHE_DIR, else the "
                                   "package's __pycache__ folders); --all also compiles one scenario per optional "
                                   "stage (implicit law, sensors, nominal model, delay or held data, printed "
                                   "gravity) and a compiled plug-in law's chunk (mei_ren_ma). Prints what it "
                                   "compiled and how long each took.")
    add_scenario_args(p)
    p.add_argument("--all", action="store_true", help="also every optional stage of the compiled step")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.studies.warmup import VARIANTS, cache_dir, warmup

    scenario = scenario_from_args(args)
    label = "the scenario" if (args.config or args.overrides) else "paper's run"
    todo = [(label, scenario)]
    if args.all:
        todo += [(name, scenario.replace(over)) for name, over in VARIANTS if over]
    rows = warmup(todo)
    if args.json:
        print(json.dumps({"cache": cache_dir(), "rows": rows}, indent=2))
        return 0
    for r in rows:
        stages = ", ".join(r["stages"]) if r["stages"] else ("none" if r["stages"] is not None else "-")
        print(f"{r['name']:<20} {r['loop']:<6} stages: {stages:<28} compile {r['compile_s']:6.2f} s "
              f"(with setup {r['total_s']:.2f} s)")
    print(f"cache: {cache_dir()}")
    return 0
