"""Chattering against dt: the exact law explicit, with a boundary layer, and implicit.

Runs the paper's 15 s scenario (its schedule ends at 6.3 s, so the last 3 s are all
communication) for each control/physics step dt and each treatment of sig:

* ``explicit``: the law as printed, exact sig (``controller.sig_delta = 0``);
* ``boundary layer``: explicit with ``controller.sig_delta = 0.01`` on (16), (17);
* ``implicit``: ``controller.discretization = "implicit"``, exact sig (docs/discretization.md);

and prints a Markdown table of, over the last 3 s:

* the velocity residual: the largest |ẋ_i − ẋ0| over agents, joints and steps [rad/s], and
  the estimator's, |v̂_i − ẋ0| [rad/s];
* the total variation of τ per second: sum over the steps of |τ(k+1) − τ(k)|, divided by 3 s,
  for the worst agent and joint [N·m/s];
* the largest |τ| [N·m];

plus the position settling time [s] and the run's wall time [s]; then, for the implicit law at
1 ms run to 25 s, what its residual is made of (see :func:`orbit`), and both laws where the
implicit one's prediction is poor (:func:`elsewhere`). With ``--figure PATH`` it draws the
first three against dt.

    python scripts/chattering.py [--dts 0.25,0.5,1,2,4] [--figure runs/chattering.png] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

import fts_mj
from fts_mj.errors import FtsMjError

TREATMENTS = {
    "explicit": {},
    "boundary layer δ = 0.01": {"controller.sig_delta": 0.01},
    "implicit": {"controller.discretization": "implicit"},
}
TAIL = 3.0  # [s] the window the residuals are taken over


def measure(scenario) -> dict:
    """The residuals of one run over its last TAIL seconds (see the module docstring)."""
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fts_mj.TheoryWarning)
            r = fts_mj.simulate(scenario)
    except FtsMjError as exc:
        return {"error": str(exc)}
    tr = r.trajectory
    win = tr.t >= tr.t[-1] - TAIL
    tau = tr.tau[win]
    return {"velocity_residual": float(tr.velocity_error[win].max()),
            "position_residual": float(tr.position_error[win].max()),
            "estimator_residual": float(tr.estimator_error[win].max()),
            "final_velocity_error": r.metrics["final_velocity_error"],
            "tau_variation_per_s": float(np.abs(np.diff(tau, axis=0)).sum(axis=0).max() / TAIL),
            "tail_max_abs_torque": float(np.abs(tau).max()),
            "settling_time_position": r.metrics["settling_time_position"],
            "wall_s": time.perf_counter() - t0}


def table(results: dict, dts: list[float]) -> str:
    """The Markdown table of ``results[name][dt]``."""
    head = "| | " + " | ".join(f"dt = {dt * 1e3:g} ms" for dt in dts) + " |"
    lines = [head, "|---|" + "---|" * len(dts)]
    rows = (("velocity residual [rad/s]", "velocity_residual", "{:.1e}"),
            ("estimator residual [rad/s]", "estimator_residual", "{:.1e}"),
            ("TV(τ) [N·m/s]", "tau_variation_per_s", "{:.3g}"),
            ("max \\|τ\\| [N·m]", "tail_max_abs_torque", "{:.1f}"),
            ("position settling [s]", "settling_time_position", "{:.2f}"),
            ("run time [s]", "wall_s", "{:.1f}"))
    for name, res in results.items():
        for label, key, fmt in rows:
            cells = []
            for dt in dts:
                m = res[dt]
                v = m.get(key)
                cells.append("diverged" if "error" in m else ("never" if v is None else fmt.format(v)))
            lines.append(f"| {name}: {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(results: dict, dts: list[float], path: str) -> None:
    """Three log-log panels against dt: velocity residual, TV(τ), max |τ| (last 3 s)."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    panels = (("velocity_residual", "velocity residual, last 3 s [rad/s]"),
              ("tau_variation_per_s", "total variation of τ per s, last 3 s [N·m/s]"),
              ("tail_max_abs_torque", "max |τ|, last 3 s [N·m]"))
    for ax, (key, label) in zip(axes, panels):
        for (name, res), marker in zip(results.items(), "osd"):
            xs = [dt * 1e3 for dt in dts if "error" not in res[dt]]
            ys = [max(res[dt][key], 1e-17) for dt in dts if "error" not in res[dt]]
            ax.loglog(xs, ys, marker + "-", label=name)
        ax.set_xticks([dt * 1e3 for dt in dts])
        ax.set_xticklabels([f"{dt * 1e3:g}" for dt in dts])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("dt [ms]")
        ax.set_title(label, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Paper's scenario, exact law: chattering against dt (floored at 1e-17 for the log axis)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def orbit(base, dt: float = 1e-3, t_final: float = 25.0) -> str:
    """What is left of the implicit law's residual: a run to ``t_final`` [s] at ``dt`` [s], the
    velocity error at a few times and how often x_1 - x_2 changes sign over the last 3 s."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fts_mj.TheoryWarning)
        tr = fts_mj.simulate(base.replace({"controller.discretization": "implicit", "sim.dt": dt,
                                           "sim.t_final": t_final})).trajectory
    win = tr.t >= tr.t[-1] - TAIL
    d = tr.x[win, 0, :] - tr.x[win, 1, :]
    flips = int((np.diff(np.sign(d), axis=0) != 0).sum(axis=0).max())
    at = [(t, tr.velocity_error[np.searchsorted(tr.t, t - 1e-9)]) for t in (11.0, 15.0, 20.0, t_final - dt)]
    return (f"implicit, dt = {dt * 1e3:g} ms, {t_final:g} s: velocity error "
            + ", ".join(f"{e:.3g} rad/s at {t:g} s" for t, e in at)
            + f"; x_1 - x_2 changes sign {flips} times in the last {int(round(TAIL / dt))} steps, "
            f"|x_1 - x_2| up to {np.abs(d).max():.2g} rad")


def elsewhere() -> list[str]:
    """Explicit against implicit where the held-neighbour prediction is poor: 16 arms on a
    random graph (degrees 3-9, two pins) and the four Jacos (friction loss the law does not
    cancel): position settling [s] and final position error [rad]."""
    cases = (("16 arms, random graph, seed 3", None,
              {"network.n_agents": 16, "network.topology": "random", "network.pins": "first 2",
               "initial.x": "random", "initial.xd": "random", "sim.seed": 3}),
             ("four Jacos", "jaco", {}))
    out = []
    for name, config, over in cases:
        base = fts_mj.load_scenario(config)
        cells = []
        for disc in ("explicit", "implicit"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", fts_mj.TheoryWarning)
                m = fts_mj.simulate(base.replace({**over, "controller.discretization": disc})).metrics
            st = m["settling_time_position"]
            cells.append(f"{disc}: settles {'never' if st is None else f'{st:.2f} s'}, "
                         f"final position error {m['final_position_error']:.2g} rad")
        out.append(f"{name}: " + "; ".join(cells))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dts", default="0.25,0.5,1,2,4", help="steps [ms], comma-separated")
    ap.add_argument("--figure", default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    dts = [float(v) * 1e-3 for v in a.dts.split(",")]
    base = fts_mj.load_scenario()
    results: dict = {}
    for name, over in TREATMENTS.items():
        results[name] = {}
        for dt in dts:
            results[name][dt] = m = measure(base.replace({**over, "sim.dt": dt}))
            print(f"# {name}, dt = {dt * 1e3:g} ms: " + json.dumps(m), flush=True)
    print(table(results, dts))
    print(orbit(base))
    for line in elsewhere():
        print(line)
    if a.figure:
        figure(results, dts, a.figure)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({n: {str(dt): m for dt, m in r.items()} for n, r in results.items()}, f, indent=1)


if __name__ == "__main__":
    main()
