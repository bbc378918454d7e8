"""Chattering against dt: the exact law explicit, with a boundary layer, and implicit.

The study behind the chattering results page. It runs the paper's 15 s scenario (its schedule
ends at 6.3 s, so the last 3 s are all communication) for each control/physics step dt and each
treatment of sig (:data:`TREATMENTS`):

* ``explicit``: the law as printed, exact sig (``controller.sig_delta = 0``);
* ``boundary layer δ = 0.01``: explicit with ``controller.sig_delta = 0.01`` on (16), (17);
* ``implicit``: ``controller.discretization = "implicit"``, exact sig (docs/discretization.md);

and measures over the last 3 s (:func:`measure`) the velocity residual, the estimator's, the
total variation of τ per second and the largest |τ|, with the position settling time and the
run's wall time; then what the implicit law's residual is made of at 1 ms run to 25 s
(:func:`orbit`), and both laws where the implicit one's prediction is poor (:func:`elsewhere`).
:func:`compute` returns all of it, JSON-ready; ``python -m fts_mj.studies.numbers --write --only
chattering --out DIR`` stores it with the spans the pages quote, ``python scripts/chattering.py``
prints it.
"""
from __future__ import annotations

import time
import warnings

import numpy as np

TREATMENTS = {
    "explicit": {},
    "boundary layer δ = 0.01": {"controller.sig_delta": 0.01},
    "implicit": {"controller.discretization": "implicit"},
}
DTS = (0.25e-3, 0.5e-3, 1e-3, 2e-3, 4e-3)  # [s]
TAIL = 3.0  # [s] the window the residuals are taken over
ORBIT_T_FINAL = 25.0  # [s] the implicit law's long run
ORBIT_TIMES = (11.0, 15.0, 20.0)  # [s] where its velocity error is read (and at its end)


def measure(scenario) -> dict:
    """The residuals of one run over its last :data:`TAIL` seconds: velocity_residual
    (max |ẋ_i − ẋ0| over agents, joints, steps) [rad/s], position_residual [rad],
    estimator_residual (|v̂_i − ẋ0|) [rad/s], final_velocity_error [rad/s], tau_variation_per_s
    (Σ over steps of |τ(k+1) − τ(k)| over TAIL, worst agent and joint) [N·m/s],
    tail_max_abs_torque [N·m], settling_time_position [s] or None, wall_s [s]; a run that
    stopped gives {"error": its one-line message}."""
    from fts_mj.api import simulate
    from fts_mj.errors import FtsMjError, TheoryWarning

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TheoryWarning)
            r = simulate(scenario)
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


def orbit(base, dt: float = 1e-3, t_final: float = ORBIT_T_FINAL) -> dict:
    """What is left of the implicit law's residual: a run to ``t_final`` [s] at ``dt`` [s].
    Returns the velocity error [rad/s] at :data:`ORBIT_TIMES` and at the last step (``at``: a
    list of [t, error]), how many of the last TAIL/dt steps x_1 − x_2 changes sign at
    (``flips``, the most over joints, of ``steps``) and the largest |x_1 − x_2| there [rad]."""
    from fts_mj.api import simulate
    from fts_mj.errors import TheoryWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TheoryWarning)
        tr = simulate(base.replace({"controller.discretization": "implicit", "sim.dt": dt,
                                           "sim.t_final": t_final})).trajectory
    win = tr.t >= tr.t[-1] - TAIL
    d = tr.x[win, 0, :] - tr.x[win, 1, :]
    flips = int((np.diff(np.sign(d), axis=0) != 0).sum(axis=0).max())
    at = [[t, float(tr.velocity_error[np.searchsorted(tr.t, t - 1e-9)])] for t in (*ORBIT_TIMES, t_final - dt)]
    return {"dt": dt, "t_final": t_final, "at": at, "flips": flips, "steps": int(round(TAIL / dt)),
            "amplitude": float(np.abs(d).max())}


ELSEWHERE = (  # (name, base config, overrides): where the held-neighbour prediction is poor
    ("random16", None, {"network.n_agents": 16, "network.topology": "random", "network.pins": "first 2",
                        "initial.x": "random", "initial.xd": "random", "sim.seed": 3}),
    ("jaco", "jaco", {}),
)


def elsewhere() -> dict:
    """Explicit against implicit on :data:`ELSEWHERE`: name -> discretization -> position
    settling [s] or None and final position error [rad]; for the random graph also its degrees."""
    from fts_mj.api import simulate
    from fts_mj.errors import TheoryWarning
    from fts_mj.scenario import load_scenario
    from fts_mj.simulation import setup

    out = {}
    for name, config, over in ELSEWHERE:
        base = load_scenario(config).replace(over)
        out[name] = {}
        for disc in ("explicit", "implicit"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TheoryWarning)
                m = simulate(base.replace({"controller.discretization": disc})).metrics
            out[name][disc] = {"settling": m["settling_time_position"], "final": m["final_position_error"]}
        if name == "random16":
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TheoryWarning)
                e = setup(base).graph.edges
            follower = e.send != 0  # the leader's pins are not neighbours
            deg = np.bincount(e.recv[follower], minlength=base.network.n_agents + 1)[1:]
            out[name]["degrees"] = [int(deg.min()), int(deg.max())]
    return out


def compute(base=None, dts=DTS) -> dict:
    """The whole study on ``base`` (default: the paper's scenario): {"dts": [...], "runs":
    {treatment: [measure(...) per dt]}, "orbit": orbit(...), "elsewhere": elsewhere()}."""
    from fts_mj.scenario import load_scenario

    base = load_scenario() if base is None else base
    runs = {name: [measure(base.replace({**over, "sim.dt": dt})) for dt in dts] for name, over in TREATMENTS.items()}
    return {"dts": list(dts), "tail_s": TAIL, "runs": runs, "orbit": orbit(base), "elsewhere": elsewhere()}


ROWS = (("velocity residual [rad/s]", "velocity_residual", "{:.1e}"),
        ("estimator residual [rad/s]", "estimator_residual", "{:.1e}"),
        ("TV(τ) [N·m/s]", "tau_variation_per_s", "{:.3g}"),
        ("max \\|τ\\| [N·m]", "tail_max_abs_torque", "{:.1f}"),
        ("position settling [s]", "settling_time_position", "{:.2f}"),
        ("run time [s]", "wall_s", "{:.1f}"))


def table(data: dict, rows=ROWS) -> str:
    """The Markdown table of :func:`compute`'s runs: one line per treatment and figure of ``rows``
    ((label, key, format)), one column per dt."""
    dts = data["dts"]
    lines = ["| | " + " | ".join(f"dt = {dt * 1e3:g} ms" for dt in dts) + " |", "|---|" + "---|" * len(dts)]
    for name, res in data["runs"].items():
        for label, key, fmt in rows:
            cells = []
            for m in res:
                v = m.get(key)
                cells.append("diverged" if "error" in m else ("never" if v is None else fmt.format(v)))
            lines.append(f"| {name}: {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(data: dict, path: str) -> None:
    """Three log-log panels against dt: velocity residual, TV(τ), max |τ| (last 3 s)."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dts = data["dts"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    panels = (("velocity_residual", "velocity residual, last 3 s [rad/s]"),
              ("tau_variation_per_s", "total variation of τ per s, last 3 s [N·m/s]"),
              ("tail_max_abs_torque", "max |τ|, last 3 s [N·m]"))
    for ax, (key, label) in zip(axes, panels):
        for (name, res), marker in zip(data["runs"].items(), "osd"):
            xs = [dt * 1e3 for dt, m in zip(dts, res) if "error" not in m]
            ys = [max(m[key], 1e-17) for m in res if "error" not in m]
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
    from fts_mj.analysis.figures import save_figure

    save_figure(fig, path, formats=(str(path).rsplit(".", 1)[-1],), dpi=110)  # complete or not at all
