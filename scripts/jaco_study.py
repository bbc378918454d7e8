"""Four Kinova Jacos under the paper's law: print the figures of fts_mj/studies/jaco.py.

    python scripts/jaco_study.py [--frame FRAME.png]

--frame writes one video frame of the run (needs off-screen OpenGL)."""
from __future__ import annotations

import argparse

from fts_mj.studies.jaco import compute


def _row(name, d) -> str:
    f = lambda v: "never" if v is None else f"{v:.3f} s"  # noqa: E731
    return (f"  {name:<26} settling x {f(d['settle_x'])}, x' {f(d['settle_xd'])}, v̂ {f(d['settle_vhat'])}; "
            f"final |e| {d['final_e']:.2e} rad, last-1 s max |e| {d['last_1s_e']:.2e} rad, "
            f"final |e_v| {d['final_ev']:.2e} rad/s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frame", help="write one video frame of the run (PNG) here")
    ap.add_argument("--frame-time", type=float, default=8.0, help="time of that frame [s] (default 8)")
    args = ap.parse_args()
    d = compute()
    jaco = d["scenario"]
    print(f"four Jacos, {jaco.sim.t_final:g} s at dt = {jaco.sim.dt:g} s, gains k1..k4 = {jaco.gains.k1:g}, "
          f"{jaco.gains.k2:g}, {jaco.gains.k3:g}, {jaco.gains.k4:g}")
    print("1. compensation of h")
    print(_row("compensate = bias", d["bias"]))
    print(_row("compensate = bias+passive", d["passive"]))
    print("2. friction loss (2 N m on joints 1-3, 1 N m on 4-6) is a constraint the law does not see")
    print(_row("friction loss zeroed", d["frictionless"]))
    print(_row("with friction loss", d["passive"]))
    print("3. torques and constraints (compensate = bias)")
    print(f"  max |tau| per joint [N m]: {', '.join(f'{p:.0f}' for p in d['tau_peak'])} (largest at t = "
          f"{d['tau_peak_time']:.3f} s)")
    print(f"  after t = 1 s: {', '.join(f'{p:.1f}' for p in d['tau_peak_after_1s'])} N m; RMS over the run "
          f"{d['tau_rms']:.2f} N m")
    print(f"  joint-limit hits (logged steps) per arm: {d['limit_hits']}; largest constraint force per arm "
          f"[N m]: {', '.join(f'{v:.3f}' for v in d['constraint_force'])}")
    (a, b), (c, e) = d["x_span"][1], d["x_span"][2]
    lim = d["limits"]
    print(f"  joint 2 stays in [{a:.3f}, {b:.3f}] rad (limits [{lim[1][0]:.3f}, {lim[1][1]:.3f}]), joint 3 in "
          f"[{c:.3f}, {e:.3f}] (limits [{lim[2][0]:.3f}, {lim[2][1]:.3f}])")
    print("4. a sine leader (time-varying velocity: outside the theory)")
    for sn in d["sines"]:
        print(f"  amplitude {sn['amplitude']:g} rad, {sn['frequency']:g} Hz on every joint (leader speed up to "
              f"{sn['speed']:.2f} rad/s, acceleration {sn['acceleration']:.2f} rad/s^2):")
        print(f"    estimator |v̂ - ẋ0| max over t >= 7 s {sn['est_late']:.2e} rad/s, final {sn['est_final']:.2e} "
              f"rad/s; position |x - x0| max over t >= 7 s {sn['pos_late']:.2e} rad, final {sn['pos_final']:.2e} rad")
    print("5. speed")
    print(f"  {d['us_run']:.1f} us per step of the run (physics + law + logging) against {d['us_raw']:.1f} us of raw "
          f"mj_step of the same scene replaying the run's torques ({d['us_run'] / d['us_raw']:.2f}x)")
    if args.frame:
        from fts_mj.media.video import snapshot

        snapshot(jaco, d["run"].trajectory, args.frame_time, args.frame)
        print(f"wrote {args.frame}")


if __name__ == "__main__":
    main()
