"""fts-mj dynamics: audit the paper's printed model against MuJoCo, Pinocchio and the
consistent analytic model; write report.md, report.json, states.npz and figures."""
from __future__ import annotations

from pathlib import Path

from fts_mj.cli import add_figure_args, add_scenario_args, scenario_from_args

MIN_STATES = 1  # the report uses >= 1000 (the default); fewer only for quick checks
# the most: every state's M, C q', G are kept for each model compared (and each is a MuJoCo
# and a Pinocchio call); 1e11 asked numpy for 1.46 TiB at once
MAX_STATES = 1_000_000


def add_parser(sub, name):
    """The `fts-mj dynamics` subcommand's arguments."""
    p = sub.add_parser(name, help="compare M, C x', G of MuJoCo, Pinocchio, the consistent and the printed model")
    add_scenario_args(p)
    p.add_argument("--out", default="runs/dynamics", help="output folder (default: runs/dynamics)")
    p.add_argument("--states", type=int, default=1000, help="number of random states (default: 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random states (default: 0)")
    p.add_argument("--no-closed-loop", action="store_true",
                   help="skip the trajectory comparison and the mismatch runs (term tables only)")
    add_figure_args(p, dpi=110)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.studies.dynamics import compute_report, write_report
    from fts_mj.errors import OutputError, ScenarioError

    if not MIN_STATES <= args.states <= MAX_STATES:
        raise ScenarioError(f"--states must be from {MIN_STATES} to {MAX_STATES}, got {args.states}")
    if args.seed < 0:
        raise ScenarioError(f"--seed must be a non-negative integer, got {args.seed}")
    scenario = scenario_from_args(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {str(out)!r} exists and is not a folder")
    rep = compute_report(scenario, n_states=args.states, seed=args.seed, closed_loop=not args.no_closed_loop)
    write_report(rep, scenario, out, formats=args.figure_formats, dpi=args.dpi)
    d = rep["differences"]
    print(f"{args.states} states: MuJoCo-Pinocchio max |dM| {d['mujoco-pinocchio']['M']['max']:.1e}, "
          f"|dCq'| {d['mujoco-pinocchio']['Cqd']['max']:.1e}, |dG| {d['mujoco-pinocchio']['G']['max']:.1e}")
    if "analytic" in rep:
        k = rep["property_2_2"]["mujoco"]
        print(f"Property 2.2 over the joint ranges: k_m {k['k_m']:.4g}, k_M {k['k_M']:.4g} kg m^2, k_g {k['k_g']:.4g} N m")
        print(f"note: {rep['analytic']}")
        print(f"report in {out}/report.md")
        return 0
    print(f"printed model vs MuJoCo: max |dM| {d['mujoco-paper']['M']['max']:.3g}, "
          f"|dCq'| {d['mujoco-paper']['Cqd']['max']:.3g} N m, |dG| {d['mujoco-paper']['G']['max']:.3g} N m")
    if "trajectory" in rep:
        ts = rep["trajectory"]["separation_time_s"]
        print(f"MuJoCo vs analytic plant: separate by {rep['trajectory']['threshold_rad']:g} rad at "
              f"{'never' if ts is None else f'{ts:.3f} s'}")
        for name, s in rep["mismatch"].items():
            st = s["settling_time_position"]
            print(f"  {name}: position settling {'never' if st is None else f'{st:.3f} s'}, "
                  f"final error {s['final_position_error']:.3g} rad, max |tau| {s['max_abs_torque']:.3g} N m")
    print(f"report in {out}/report.md")
    return 0
