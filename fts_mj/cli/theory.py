"""fts-mj theory: the paper's conditions and bounds for a scenario (a table, or --json)."""
from __future__ import annotations

import json

from fts_mj.cli import add_scenario_args, scenario_from_args


def add_parser(sub, name):
    """The `fts-mj theory` subcommand's arguments."""
    p = sub.add_parser(name, help="Lemma 2.2, Theorem 2's conditions and the bounds T1, T for a scenario")
    add_scenario_args(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--v0", choices=("disagreement", "error"), default="disagreement",
                   help="the variable V0 of (21) is evaluated on (default: the estimator's disagreement)")
    p.set_defaults(func=main)


def _f(v, fmt=".5g", unit=""):
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:{fmt}}{unit}"


def table(r) -> str:
    """A TheoryReport as aligned text: one row per figure, name then value."""
    rows = [
        ("lambda_min(H)", _f(r.lambda_min_H, ".5f")),
        ("lambda_min(H_B)", _f(r.lambda_min_H_B, ".5f")),
        ("Lemma 2.2: F = diag", ", ".join(f"{v:.4g}" for v in r.F)),
        ("Lemma 2.2: lambda_min(U), U = FH + H'F", _f(r.lambda_min_U, ".5f")),
        ("Theorem 1: F_B = diag", ", ".join(f"{v:.4g}" for v in r.F_B)),
        ("Theorem 1: lambda_min(U_B)", _f(r.lambda_min_U_B, ".5f")),
        ("l1, l2", f"{r.l1:g}, {r.l2:g}"),
        ("C1  Gamma <= 2 k1 lambda - l1", _f(r.gamma_c1_high)),
        ("C2  Gamma >= 1/(2 k3 lambda + 2(a+y) - l1)", _f(r.gamma_c2_low)),
        ("C3  Gamma >= 1/(l2 + 2(a+y))", _f(r.gamma_c3_low)),
        ("C4  Gamma <= l2", _f(r.gamma_c4_high)),
        ("C1-C4 feasible: Gamma in", f"[{r.gamma_low:.5g}, {r.gamma_high:.5g}]" if r.conditions_c1_c4_hold
         else f"none (needs {r.gamma_low:.5g} <= Gamma <= {r.gamma_high:.5g})"),
        ("epsilon (schedule's largest cycle rest ratio)", _f(r.epsilon, ".5f")),
        ("epsilon tolerable l1/(l1+l2)", _f(r.epsilon_tolerable, ".5f")),
        ("C5  l1 - (l1+l2) epsilon > 0", f"{r.condition_c5_margin:.5g} ({'holds' if r.condition_c5_margin > 0 else 'fails'})"),
        ("Theorem 2's conditions hold", _f(r.theorem2_conditions_hold)),
        ("largest epsilon any (Gamma, l1, l2) admits", _f(r.epsilon_max_feasible, ".5f")
         + (f"  (l1 = {r.epsilon_max_l1:.4g}, l2 = Gamma = {r.epsilon_max_l2:.4g})" if r.epsilon_max_l1 else "")),
        (f"V0(0) of (21) on the {r.v0_variable}", _f(r.V0_estimator)),
        ("c1", _f(r.c1)),
        ("T1 (Theorem 1)", _f(r.bound_T1, ".4g", " s")),
        ("V(0) = e'e + s's", _f(r.V_initial)),
        ("k_bar", _f(r.k_bar)),
        ("T (26) with l1, l2", _f(r.bound_T, ".4g", " s")),
        ("T (26), best feasible (Gamma, l1, l2)", _f(r.bound_T_best, ".4g", " s")
         + (f"  (l1 = {r.bound_T_best_l1:.4g}, l2 = {r.bound_T_best_l2:.4g})" if r.bound_T_best is not None else "")),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.analysis.theory import READINGS, analyse

    scenario = scenario_from_args(args)
    report = analyse(scenario, v0_variable=args.v0)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2, allow_nan=False))
        return 0
    print(table(report))
    print("\nreadings (docs/paper.md):")
    for k, v in READINGS.items():
        print(f"  {k}: {v}")
    return 0
