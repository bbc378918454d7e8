"""fts-mj check: a scenario's requirements ([[requirements]]) judged on a run, as an exit status.

Exit 0 when every requirement holds (robustness > 0), 1 when one fails (or the run diverged),
2 on a bad scenario or formula: a physics test a CI job can run as it is."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from fts_mj.cli import add_scenario_args, scenario_from_args


def add_parser(sub, name):
    """The `fts-mj check` subcommand's arguments."""
    p = sub.add_parser(name, help="judge a scenario's requirements on a run; exit 0 if all hold, 1 if one fails",
                       description="Simulate the scenario (or read a finished run with --from) and judge each of "
                                   "its [[requirements]], and those given with --require, by its robustness: "
                                   "> 0 holds. Exit status 0: all hold; 1: one fails or the run diverged; "
                                   "2: a bad scenario, formula or folder.")
    add_scenario_args(p)
    p.add_argument("--from", dest="run_dir", metavar="RUN_DIR",
                   help="judge the run in this folder (written by 'fts-mj run') instead of simulating")
    p.add_argument("--require", action="append", default=[], metavar="'NAME: FORMULA'",
                   help="add a requirement, e.g. 'sync: always[8, end] (e_x <= 0.01)' (repeatable; one named like "
                        "a scenario's replaces it)")
    p.add_argument("--json", action="store_true", help="print {name: robustness} as JSON instead of the table")
    p.set_defaults(func=main)


def parse_require(text: str) -> dict:
    """``--require 'NAME: FORMULA'`` as {"name": NAME, "formula": FORMULA}."""
    from fts_mj.errors import RequirementError

    name, sep, formula = text.partition(":")
    if not sep or not name.strip() or not formula.strip():
        raise RequirementError(f"--require expects 'NAME: FORMULA' (e.g. 'sync: always[8, end] (e_x <= 0.01)'), "
                               f"got {text!r}")
    return {"name": name.strip(), "formula": formula.strip()}


def with_requirements(scenario, texts):
    """``scenario`` with the ``--require`` entries added (one of the same name replaced)."""
    if not texts:
        return scenario
    extra = [parse_require(t) for t in texts]
    names = {r["name"] for r in extra}
    kept = [{"name": r.name, "formula": r.formula} for r in scenario.requirements if r.name not in names]
    return scenario.replace({"requirements": kept + extra})


def judged(args):
    """(scenario, robustness by name, why the run failed or None) for --from or a fresh run."""
    from fts_mj.analysis.requirements import evaluate
    from fts_mj.errors import DivergenceError, OutputError, ScenarioError
    from fts_mj.scenario import load_scenario

    if args.run_dir is not None:
        if args.config or args.overrides:
            raise ScenarioError("--from takes the run's own scenario.toml; leave out --config and --set")
        from fts_mj.trajectory import Trajectory

        run = Path(args.run_dir)
        missing = [f for f in ("trajectory.npz", "scenario.toml", "metrics.json") if not (run / f).is_file()]
        if missing:
            raise OutputError(f"--from {str(run)!r} lacks {', '.join(missing)}: give a folder written by 'fts-mj run'")
        scenario = with_requirements(load_scenario(run / "scenario.toml"), args.require)
        metrics = json.loads((run / "metrics.json").read_text())
        if not metrics.get("complete", False):
            return scenario, {r.name: None for r in scenario.requirements}, metrics.get("error") or "incomplete run"
        return scenario, evaluate(scenario, Trajectory.load(run / "trajectory.npz")), None
    from fts_mj.api import simulate

    scenario = with_requirements(scenario_from_args(args), args.require)
    if not scenario.requirements:  # before a simulation that could judge nothing
        raise ScenarioError("no requirements to check: add [[requirements]] (name, formula) to the scenario, or "
                            "--require 'NAME: FORMULA'")
    print(f"simulating {scenario.sim.t_final:g} s ...", file=sys.stderr)
    try:
        return scenario, simulate(scenario).requirements, None
    except DivergenceError as exc:
        return scenario, {r.name: None for r in scenario.requirements}, f"the run diverged: {exc}"


def main(args) -> int:
    """Run the subcommand; returns the exit status (0 all hold, 1 one fails)."""
    from fts_mj.analysis.requirements import holds
    from fts_mj.errors import ScenarioError

    scenario, rob, failure = judged(args)
    if not scenario.requirements:
        raise ScenarioError(f"no requirements to check in {args.run_dir}/scenario.toml: add --require 'NAME: FORMULA'")
    ok = holds(rob)
    if args.json:
        print(json.dumps(rob, indent=1))
    else:
        width = max(len(r.name) for r in scenario.requirements)
        for r in scenario.requirements:
            v = rob[r.name]
            value = "not judged" if v is None else f"{v:+.4e}"
            print(f"{'PASS' if ok[r.name] else 'FAIL'}  {r.name:<{width}}  robustness {value:>11}  {r.formula}")
        if failure:
            print(failure)
        n_fail = sum(not v for v in ok.values())
        print(f"{len(ok)} requirement(s): {len(ok) - n_fail} hold, {n_fail} fail")
    return 0 if all(ok.values()) and failure is None else 1
