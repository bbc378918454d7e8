#!/usr/bin/env python
"""Print the README's tables of the paper's scenario (results and φ̇ treatments) from fresh runs.

The exact-sig law is not Lipschitz, so velocity settling times and torque peaks move with
rounding (a different arm layout, implementation or machine shifts them by a few ms / N·m);
position and estimator settling are robust. Rerun this after a change and paste its output.

    python scripts/readme_numbers.py
"""
import warnings

import numpy as np

import fts_mj

TREATMENTS = [
    ("analytic, floor 1e-3 (default)", {}),
    ("analytic, floor 1e-6", {"controller.phi_dot_floor": 1e-6}),
    ("analytic, floor 1e-2", {"controller.phi_dot_floor": 1e-2}),
    ("backward difference", {"controller.phi_dot": "backward"}),
    ("boundary layer δ = 1e-2 (analytic φ̇)", {"controller.sig_delta": 1e-2}),
]


def settle(v):
    return "never" if v is None else f"{v:.2f} s"


def main():
    warnings.simplefilter("ignore", fts_mj.TheoryWarning)
    base = fts_mj.load_scenario()
    print("| treatment | position settles (1e-2 rad) | velocity settles (1e-2 rad/s) | velocity error after 12 s | max \\|τ\\| after 12 s | max \\|τ\\| |")
    print("|---|---|---|---|---|---|")
    for name, over in TREATMENTS:
        r = fts_mj.simulate(base.replace(over))
        m, tr = r.metrics, r.trajectory
        late = tr.t > 12.0
        print(f"| {name} | {settle(m['settling_time_position'])} | {settle(m['settling_time_velocity'])} | "
              f"{tr.velocity_error[late].max():.2g} rad/s | {np.abs(tr.tau[late]).max():.1f} N·m | {m['max_abs_torque']:.0f} N·m |")
    m = fts_mj.simulate(base).metrics
    print()
    print(f"paper's scenario: estimator {settle(m['settling_time_estimator'])} (T1 = {m['bound_T1']:.1f} s), "
          f"position {settle(m['settling_time_position'])}, velocity {settle(m['settling_time_velocity'])}; "
          f"final {m['final_position_error']:.2g} rad, {m['final_velocity_error']:.2g} rad/s, "
          f"{m['final_estimator_error']:.2g} rad/s; max |tau| {m['max_abs_torque']:.0f} N·m; "
          f"{m['wall_time_s']:.2f} s wall ({m['steps_per_second']:.0f} steps/s)")


if __name__ == "__main__":
    main()
