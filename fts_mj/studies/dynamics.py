"""The dynamics audit: MuJoCo, Pinocchio, the consistent analytic model and the paper's
printed (34)-(36), compared term by term, then in closed loop.

Everything here is computed from the scenario and the MJCF; nothing is copied. The sections:
term differences over seeded random states, Property 2.1 (skew symmetry of M' - 2C) and the
Christoffel test of each C, Property 2.2's constants, why the printed gravity coefficients
cannot belong to the MJCF arm, the MuJoCo-vs-analytic trajectory comparison and the model
mismatch experiment (controller on the printed model, plant MuJoCo).
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from fts_mj.atomic import atomic_path, write_json, write_text
from fts_mj.analysis.figures import new_figure, outside_legend

SOURCES = ("mujoco", "pinocchio", "consistent", "paper")
TERMS = ("M", "Cqd", "G")
Q_RANGE = (-math.pi, math.pi)  # [rad] sampled joint angles
QD_RANGE = (-3.0, 3.0)  # [rad/s] sampled joint velocities (the paper's runs stay below ~3)
SEPARATION = 1e-3  # [rad] trajectories "separate" when max |x_mujoco - x_analytic| exceeds this
FD_STEP = 1e-6  # central finite-difference step for M' and dM/dq


def sample_states(n: int, seed: int, lo=None, hi=None) -> tuple[np.ndarray, np.ndarray]:
    """n seeded states of one arm: x uniform in [lo, hi] per joint (default Q_RANGE for the
    paper's 2 joints), x' uniform in QD_RANGE, each (n, dof)."""
    rng = np.random.default_rng(seed)
    if lo is None:
        return rng.uniform(*Q_RANGE, size=(n, 2)), rng.uniform(*QD_RANGE, size=(n, 2))
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return rng.uniform(lo, hi, size=(n, len(lo))), rng.uniform(*QD_RANGE, size=(n, len(lo)))


def joint_ranges(scene) -> tuple[np.ndarray, np.ndarray]:
    """(dof,) low and high joint angles [rad] of agent 1's arm: its limits where it has
    them, Q_RANGE elsewhere (what Property 2.2's constants are sampled over)."""
    m, jid = scene.model, scene.layout.joint_id[0]
    lim = m.jnt_limited[jid].astype(bool)
    return (np.where(lim, m.jnt_range[jid, 0], Q_RANGE[0]), np.where(lim, m.jnt_range[jid, 1], Q_RANGE[1]))


def _batches(a: np.ndarray, n_agents: int) -> np.ndarray:
    """(n, dof) states -> (B, n_agents, dof): state k goes to arm k % n_agents of batch k // n_agents
    (the last batch padded by repeating state 0), so every arm of the scene is exercised."""
    b = -(-len(a) // n_agents)
    pad = np.concatenate([a, np.repeat(a[:1], b * n_agents - len(a), axis=0)])
    return pad.reshape(b, n_agents, a.shape[-1])


def _unbatch(a: np.ndarray, n: int) -> np.ndarray:
    return a.reshape((-1,) + a.shape[2:])[:n]


def mujoco_terms(scenario, scene, x, xd):
    """MuJoCo's M (mj_fullM), C x' (qfrc_bias minus its value at x' = 0) and G (qfrc_bias at
    x' = 0, through mj_forward; plus the printed G when plant.gravity = 'paper', as the
    MuJoCo plant applies it), for states (n, dof); M includes the armature."""
    import mujoco

    from fts_mj.model.plant import paper_gravity

    m = scene.model
    d = mujoco.MjData(m)
    n, N = len(x), scene.n_agents
    X, XD = _batches(x, N), _batches(xd, N)
    M = np.zeros(X.shape + (X.shape[-1],))
    Cqd = np.zeros(X.shape)
    G = np.zeros(X.shape)
    full = np.zeros((m.nv, m.nv))
    dof = scene.dof_adr
    for b in range(len(X)):
        d.qpos[scene.qpos_adr] = X[b]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        G[b] = d.qfrc_bias[dof]
        mujoco.mj_fullM(m, d, full)
        M[b] = full[dof[:, :, None], dof[:, None, :]]
        d.qvel[dof] = XD[b]
        mujoco.mj_forward(m, d)
        Cqd[b] = d.qfrc_bias[dof] - G[b]
    if scenario.plant.gravity == "paper":
        p = scenario.paper_model
        G = G + paper_gravity(X, p.a4, p.a5, p.g)
    return _unbatch(M, n), _unbatch(Cqd, n), _unbatch(G, n)


def pinocchio_terms(oracle, x, xd):
    """Pinocchio's M (n, 2, 2), C x' (n, 2), G (n, 2) for states x, x' (n, 2)."""
    n, N = len(x), oracle.n_agents
    X, XD = _batches(x, N), _batches(xd, N)
    out = [oracle.terms(X[b], XD[b]) for b in range(len(X))]
    return tuple(_unbatch(np.stack([o[k] for o in out]), n) for k in range(3))


def model_terms(model, x, xd):
    """M, C x', G of an analytic model (one per arm: states batched over the arms)."""
    n, N = len(x), model.n_agents
    X, XD = _batches(x, N), _batches(xd, N)
    M, C, G = model.M(X), model.C(X, XD), model.G(X)
    return _unbatch(M, n), _unbatch(np.einsum("...ij,...j->...i", C, XD), n), _unbatch(G, n)


def all_terms(scenario, scene, x, xd) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """{source: (M (n, 2, 2), C x' (n, 2), G (n, 2))} for the four sources."""
    from fts_mj.model.analytic import make_dynamics_model
    from fts_mj.model.oracle import oracle_for_scenario

    return {
        "mujoco": mujoco_terms(scenario, scene, x, xd),
        "pinocchio": pinocchio_terms(oracle_for_scenario(scenario, scene), x, xd),
        "consistent": model_terms(make_dynamics_model("consistent", scenario, scene), x, xd),
        "paper": model_terms(make_dynamics_model("paper", scenario, scene), x, xd),
    }


def pair_differences(terms: dict) -> dict:
    """{"a-b": {term: {"max": max |a - b|, "rms": RMS over entries and states}}} for every pair."""
    out = {}
    for a, b in itertools.combinations(SOURCES, 2):
        out[f"{a}-{b}"] = {}
        for k, term in enumerate(TERMS):
            diff = terms[a][k] - terms[b][k]
            out[f"{a}-{b}"][term] = {"max": float(np.abs(diff).max()), "rms": float(np.sqrt(np.mean(diff**2)))}
    return out


def _batched(model, x):
    return _batches(x, model.n_agents)


def property_2_1(model, x, xd) -> dict:
    """Skew symmetry of N = M' - 2C (M' by a central difference of M along x') and the
    Christoffel test: is C x' the Coriolis/centripetal vector of M, sum_jk Gamma_ijk x'_j x'_k
    with Gamma_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2 (dM/dq by central differences)?
    A C can pass the first and fail the second: the property does not fix C."""
    n = len(x)
    X, XD = _batched(model, x), _batched(model, xd)
    h = FD_STEP
    Mdot = (model.M(X + h * XD) - model.M(X - h * XD)) / (2 * h)
    C = model.C(X, XD)
    Nm = Mdot - 2 * C
    sym = _unbatch(Nm + np.swapaxes(Nm, -1, -2), n) / 2
    quad = _unbatch(np.einsum("...i,...ij,...j->...", XD, Nm, XD), n)
    dM = np.stack([(model.M(X + h * e) - model.M(X - h * e)) / (2 * h) for e in np.eye(2)], axis=-1)  # [..,i,j,k]
    gamma = 0.5 * (dM + np.swapaxes(dM, -1, -2) - np.moveaxis(dM, -1, -3))  # Gamma_ijk
    christoffel = np.einsum("...ijk,...j,...k->...i", gamma, XD, XD)
    cqd = np.einsum("...ij,...j->...i", C, XD)
    resid = _unbatch(cqd - christoffel, n)
    work = _unbatch(np.einsum("...i,...i->...", XD, cqd - christoffel), n)
    scale = float(np.abs(_unbatch(christoffel, n)).max())
    return {
        "max_abs_symmetric_part": float(np.abs(sym).max()),  # 0 when M' - 2C is skew
        "max_abs_xdT_N_xd": float(np.abs(quad).max()),
        "max_abs_N": float(np.abs(_unbatch(Nm, n)).max()),  # 0 means C = M'/2 (degenerate)
        "skew_symmetric": bool(np.abs(sym).max() <= 1e-6 * max(1.0, float(np.abs(Mdot).max()))),
        "christoffel_max_abs_residual": float(np.abs(resid).max()),
        "christoffel_scale": scale,  # max |Christoffel vector|, for scale
        "christoffel_consistent": bool(np.abs(resid).max() <= 1e-6 * max(1.0, scale)),
        "residual_max_abs_power": float(np.abs(work).max()),  # x'^T (C x' - Christoffel): 0 = workless
    }


def property_2_2(M, C, G, xd) -> dict:
    """k_m = min lambda_min(M), k_M = max lambda_max(M), k_c = max ||C||_2 / ||x'||,
    k_g = max ||G|| over the state set (C may be None: k_c omitted)."""
    eig = np.linalg.eigvalsh(M)
    out = {"k_m": float(eig[:, 0].min()), "k_M": float(eig[:, -1].max()), "k_g": float(np.linalg.norm(G, axis=-1).max())}
    if C is not None:
        speed = np.linalg.norm(xd, axis=-1)
        ok = speed > 1e-9
        out["k_c"] = float((np.linalg.norm(C[ok], ord=2, axis=(-2, -1)) / speed[ok]).max())
    return out


def gravity_realisability(scenario, params) -> dict:
    """Why a4, a5 cannot be realised with a1-a3 (docs/paper.md), against the MJCF's coefficients.

    a5 = m2 lc2 and a2 = m2 lc2^2 + I2 >= a5 lc2 give lc2 <= a2 / a5; 2 a3 = m2 l1 lc2 = a5 l1
    gives l1 = 2 a3 / a5; so m1 lc1 + m2 l1 >= m2 l1 = 2 a3 / lc2 >= 2 a3 a5 / a2, which must
    equal a4."""
    p = scenario.paper_model
    g1, g2 = params.gravity_coefficients
    return {
        "paper_a4": p.a4, "paper_a5": p.a5,
        "mjcf_m1_lc1_plus_m2_l1": float(g1[0]), "mjcf_m2_lc2": float(g2[0]),
        "mjcf_a1": float((params.A - params.D)[0]), "mjcf_a2": float(params.D[0]), "mjcf_a3": float(params.B[0] / 2),
        "lc2_max_for_a5": p.a2 / p.a5,
        "l1_forced_by_a5": 2 * p.a3 / p.a5,
        "m2_min_for_a5": p.a5**2 / p.a2,
        "m1_lc1_plus_m2_l1_min_for_a5": 2 * p.a3 * p.a5 / p.a2,
        "realisable": bool(2 * p.a3 * p.a5 / p.a2 <= p.a4),
    }


# -- closed loop ---------------------------------------------------------------------------

def _run(scenario):
    """simulate(), keeping the partial result of a diverged run. The study compares models on
    purpose (the printed gravity, analytic controller models), so the fused loop's notice that
    such a run takes the Python loop is not shown; metrics["loop_note"] keeps it."""
    import warnings

    from fts_mj.errors import DivergenceError
    from fts_mj.api import simulate
    from fts_mj.fused import FusedLoopWarning

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FusedLoopWarning)
            return simulate(scenario)
    except DivergenceError as exc:
        return exc.result


def trajectory_comparison(scenario) -> dict:
    """The same controller, scenario and step on the MuJoCo plant and the analytic plant."""
    a = _run(scenario.replace({"plant.kind": "mujoco"}))
    b = _run(scenario.replace({"plant.kind": "analytic"}))
    k = min(len(a.trajectory), len(b.trajectory))
    t = a.trajectory.t[:k]
    dx = np.abs(a.trajectory.x[:k] - b.trajectory.x[:k]).max(axis=(1, 2))
    dv = np.abs(a.trajectory.xd[:k] - b.trajectory.xd[:k]).max(axis=(1, 2))
    above = np.flatnonzero(dx > SEPARATION)
    first_nonzero = np.flatnonzero(dx > 0)
    return {
        "t": t, "dx": dx, "dv": dv,
        "summary": {
            "threshold_rad": SEPARATION,
            "separation_time_s": float(t[above[0]]) if len(above) else None,
            "first_difference_time_s": float(t[first_nonzero[0]]) if len(first_nonzero) else None,
            "max_position_difference_rad": float(dx.max()),
            "max_velocity_difference_rad_s": float(dv.max()),
            "final_position_difference_rad": float(dx[-1]),
            "t_final_s": float(t[-1]) if k else 0.0,
            "both_complete": bool(a.complete and b.complete),
        },
    }


MISMATCH_CASES = {
    # name: (plant.gravity, controller.model)
    "matched": ("physical", "plant"),
    "printed model": ("physical", "paper"),
    "matched, printed G in plant": ("paper", "plant"),
    "printed model, printed G in plant": ("paper", "paper"),
}


def _case_summary(res) -> dict:
    tr, m = res.trajectory, res.metrics
    tail = tr.t >= tr.t[-1] - 1.0 if len(tr) else np.zeros(0, bool)
    keys = ("settling_time_position", "settling_time_velocity", "settling_time_estimator",
            "final_position_error", "final_velocity_error", "max_abs_torque", "complete")
    out = {k: m.get(k) for k in keys}
    out["last_1s_max_position_error"] = float(tr.position_error[tail].max()) if tail.any() else None
    out["last_1s_max_velocity_error"] = float(tr.velocity_error[tail].max()) if tail.any() else None
    out["rms_torque"] = float(np.sqrt(np.mean(tr.tau**2))) if len(tr) else None
    return out


def mismatch(scenario) -> dict:
    """The controller on the printed (34)-(36) against the matched controller, MuJoCo plant;
    with the plant's own gravity, and with the printed G applied in the plant (which leaves
    only M and C of the printed model wrong: M is exact, so only C (35) differs)."""
    runs = {}
    for name, (grav, model) in MISMATCH_CASES.items():
        runs[name] = _run(scenario.replace({"plant.kind": "mujoco", "plant.gravity": grav, "controller.model": model}))
    return {"runs": runs, "summary": {k: _case_summary(r) for k, r in runs.items()}}


# -- figures -------------------------------------------------------------------------------

def _save(fig, path: Path, formats, dpi) -> Path:
    """Write ``fig`` in ``formats`` and PNG, which report.md embeds; return the PNG's path."""
    from fts_mj.analysis.figures import save_figure

    save_figure(fig, path, formats=tuple(dict.fromkeys(("png", *formats))), dpi=dpi)
    return path


def plot_terms(x, terms, path: Path, *, formats=("png",), dpi: int = 110) -> Path:
    """|difference to MuJoCo| of each term against q2, printed and consistent models."""
    fig = new_figure(figsize=(13, 4))
    axes = fig.subplots(1, 3)
    order = np.argsort(x[:, 1])
    floor = 1e-17
    for ax, k, term in zip(axes, range(3), ("M (max entry)", "C x' (max entry)", "G (max entry)")):
        for src, style in (("paper", "C3."), ("consistent", "C0."), ("pinocchio", "C2.")):
            diff = np.abs(terms[src][k] - terms["mujoco"][k]).reshape(len(x), -1).max(axis=1)
            ax.semilogy(x[order, 1], np.maximum(diff[order], floor), style, ms=2.5, label=f"{src} - MuJoCo")
        ax.set_xlabel("$q_2$ [rad]")
        ax.set_title(f"|difference| of {term}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"absolute difference (floored at {floor:g})")
    handles, labels = axes[0].get_legend_handles_labels()  # below the panels: it covers no data
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8, markerscale=3)
    return _save(fig, path, formats, dpi)


def plot_trajectory_difference(cmp: dict, rest, path: Path, *, formats=("png",), dpi: int = 110) -> Path:
    """Figure: max |x_MuJoCo − x_analytic| [rad] and its x' [rad/s] over t, rest shaded; returns the PNG's path."""
    from fts_mj.analysis.plots import shade_rest

    fig = new_figure(figsize=(10.5, 4))  # wider: the legend sits beside the axes
    ax = fig.subplots()
    shade_rest(ax, rest)
    ax.semilogy(cmp["t"], np.maximum(cmp["dx"], 1e-17), label="max |x_MuJoCo - x_analytic| [rad]")
    ax.semilogy(cmp["t"], np.maximum(cmp["dv"], 1e-17), lw=0.8, label="max |x'_MuJoCo - x'_analytic| [rad/s]")
    ax.axhline(SEPARATION, color="k", ls="--", lw=1, label=f"{SEPARATION:g} rad")
    ts = cmp["summary"]["separation_time_s"]
    if ts is not None:
        ax.axvline(ts, color="C3", lw=1, label=f"separation at {ts:.3f} s")
    ax.set_xlabel("time $t$ [s]")
    ax.set_title("Same controller on the MuJoCo plant and on the consistent analytic plant")
    ax.grid(alpha=0.3)
    outside_legend(ax)
    return _save(fig, path, formats, dpi)


def plot_mismatch(mm: dict, rest, path: Path, *, formats=("png",), dpi: int = 110) -> Path:
    """Figure: position, velocity errors and max |τ| of each mismatch run over t; returns the PNG's path."""
    from fts_mj.analysis.plots import shade_rest

    fig = new_figure(figsize=(10.5, 9))  # wider: the legend sits beside the axes
    axes = fig.subplots(3, 1, sharex=True)
    for ax in axes:
        shade_rest(ax, rest, label=False)
    for k, (name, r) in enumerate(mm["runs"].items()):
        tr = r.trajectory
        style = dict(color=f"C{k}", lw=2.4 - 0.5 * k, label=name)  # wider first: matched curves overlap
        axes[0].semilogy(tr.t, np.maximum(tr.position_error, 1e-12), **style)
        axes[1].semilogy(tr.t, np.maximum(tr.velocity_error, 1e-12), **style)
        axes[2].semilogy(tr.t, np.maximum(np.abs(tr.tau).max(axis=(1, 2)), 1e-12), **style)
    axes[0].set_ylabel("max |x_i - x_0| [rad]")
    axes[1].set_ylabel("max |x'_i - x'_0| [rad/s]")
    axes[2].set_ylabel("max |tau| [N m]")
    axes[2].set_xlabel("time $t$ [s]")
    axes[0].set_title("Model mismatch: controller on the printed (34)-(36), plant MuJoCo")
    outside_legend(axes[0])
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path, formats, dpi)


# -- the report ----------------------------------------------------------------------------

ANALYTIC_ONLY_2R = ("the consistent analytic model, the printed (34)-(36), Property 2.1 of the analytic C, the "
                    "gravity realisability and the closed-loop comparisons exist only for the paper's planar 2R arm; "
                    "for this arm the report compares MuJoCo with Pinocchio and estimates Property 2.2's constants")


def compute_arm_report(scenario, scene, *, n_states: int = 1000, seed: int = 0) -> dict:
    """The report for any arm (any dof): MuJoCo against Pinocchio on the same compiled tree
    (M with armature, C x', G) at states sampled inside the joint ranges, and Property 2.2's
    k_m, k_M, k_g of MuJoCo's M and G over them."""
    from fts_mj.model.oracle import oracle_for_scenario

    lo, hi = joint_ranges(scene)
    x, xd = sample_states(n_states, seed, lo, hi)
    mj = mujoco_terms(scenario, scene, x, xd)
    pin = pinocchio_terms(oracle_for_scenario(scenario, scene), x, xd)
    diff = {t: {"max": float(np.abs(mj[k] - pin[k]).max()), "rms": float(np.sqrt(np.mean((mj[k] - pin[k]) ** 2)))}
            for k, t in enumerate(TERMS)}
    m = scene.model
    return {
        "states": {"count": n_states, "seed": seed, "q_low_rad": lo.tolist(), "q_high_rad": hi.tolist(),
                   "qd_range_rad_s": list(QD_RANGE), "arms": scene.n_agents, "dof": scene.dof,
                   "joints": list(scene.layout.joint_names), "gravity": scenario.plant.gravity,
                   "mujoco_gravity": [float(v) for v in m.opt.gravity]},
        "analytic": ANALYTIC_ONLY_2R,
        "differences": {"mujoco-pinocchio": diff},
        "scale": {t: float(np.abs(mj[k]).max()) for k, t in enumerate(TERMS)},
        "property_2_2": {"mujoco": property_2_2(mj[0], None, mj[2], xd)},
        "armature": m.dof_armature[scene.dof_adr[0]].tolist(),
        "damping": m.dof_damping[scene.dof_adr[0]].tolist(),
        "frictionloss": m.dof_frictionloss[scene.dof_adr[0]].tolist(),
        "_x": x, "_xd": xd, "_terms": {"mujoco": mj, "pinocchio": pin},
    }


def arm_markdown(rep: dict) -> str:
    """report.md of :func:`compute_arm_report`."""
    st, d, sc, p = rep["states"], rep["differences"]["mujoco-pinocchio"], rep["scale"], rep["property_2_2"]["mujoco"]
    rng = ", ".join(f"{j} [{a:.3g}, {b:.3g}]" for j, a, b in zip(st["joints"], st["q_low_rad"], st["q_high_rad"]))
    return "\n".join([
        "# MuJoCo against Pinocchio on this arm", "",
        f"{st['count']} random states (seed {st['seed']}) of a {st['dof']}-joint arm, spread over the {st['arms']} arms "
        f"of the scene; q uniform inside the joint ranges ({rng} rad), q' uniform in [{QD_RANGE[0]:g}, {QD_RANGE[1]:g}] "
        f"rad/s; gravity '{st['gravity']}'. Pinocchio runs its own CRBA / RNEA on the compiled kinematic tree; "
        "MuJoCo's armature is added to its M.", "",
        f"Note: {rep['analytic']}.", "",
        "| term | max abs difference | RMS | max abs MuJoCo term |", "|---|---|---|---|",
        *[f"| {t} | {_fmt(d[t]['max'])} | {_fmt(d[t]['rms'])} | {_fmt(sc[t])} |" for t in TERMS], "",
        "## Property 2.2 constants (MuJoCo's M, armature included, over the sampled joint ranges)", "",
        f"k_m = {_fmt(p['k_m'])} kg m^2, k_M = {_fmt(p['k_M'])} kg m^2, k_g = {_fmt(p['k_g'])} N m "
        "(MuJoCo gives C q', not C: no k_c).", "",
        f"Armature {rep['armature']} kg m^2, damping {rep['damping']} N m s/rad, friction loss {rep['frictionloss']} N m "
        "per joint: the law cancels M and C q' + G; damping only with plant.compensate = 'bias+passive'; friction "
        "loss, limits and contacts are constraints it does not see.", ""])


def compute_report(scenario, *, n_states: int = 1000, seed: int = 0, closed_loop: bool = True) -> dict:
    """Everything the report says, as plain numbers (plus arrays under keys starting with '_').
    For an arm that is not the planar 2R arm, :func:`compute_arm_report`."""
    from fts_mj.model.analytic import arm_parameters, make_dynamics_model
    from fts_mj.model.scene import compile_scene

    scene = compile_scene(scenario)
    if scene.dof != 2:
        return compute_arm_report(scenario, scene, n_states=n_states, seed=seed)
    x, xd = sample_states(n_states, seed)
    terms = all_terms(scenario, scene, x, xd)
    cons = make_dynamics_model("consistent", scenario, scene)
    paper = make_dynamics_model("paper", scenario, scene)
    X, XD = _batches(x, cons.n_agents), _batches(xd, cons.n_agents)
    rep = {
        "states": {"count": n_states, "seed": seed, "q_range_rad": list(Q_RANGE), "qd_range_rad_s": list(QD_RANGE),
                   "arms": scene.n_agents, "gravity": scenario.plant.gravity,
                   "mujoco_gravity": [float(v) for v in scene.model.opt.gravity]},
        "differences": pair_differences(terms),
        "scale": {t: float(np.abs(terms["mujoco"][k]).max()) for k, t in enumerate(TERMS)},
        "property_2_1": {"consistent": property_2_1(cons, x, xd), "paper": property_2_1(paper, x, xd)},
        "property_2_2": {
            "mujoco": property_2_2(terms["mujoco"][0], None, terms["mujoco"][2], xd),
            "consistent": property_2_2(terms["consistent"][0], _unbatch(cons.C(X, XD), n_states), terms["consistent"][2], xd),
            "paper": property_2_2(terms["paper"][0], _unbatch(paper.C(X, XD), n_states), terms["paper"][2], xd),
        },
        "gravity": gravity_realisability(scenario, arm_parameters(scene)),
        "_x": x, "_xd": xd, "_terms": terms,
    }
    if closed_loop:
        rep["_trajectory"] = trajectory_comparison(scenario)
        rep["trajectory"] = rep["_trajectory"]["summary"]
        rep["_mismatch"] = mismatch(scenario)
        rep["mismatch"] = rep["_mismatch"]["summary"]
        rep["closed_loop"] = {"t_final_s": scenario.sim.t_final, "dt_s": scenario.sim.dt}
    return rep


def _fmt(v) -> str:
    if v is None:
        return "never"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}" if (v == 0 or 1e-3 <= abs(v) < 1e4) else f"{v:.2e}"
    return str(v)


def markdown(rep: dict) -> str:
    """report.md's text from a :func:`compute_report` report."""
    st = rep["states"]
    L = ["# Analytic versus simulated dynamics", "",
         f"{st['count']} random states of one arm (seed {st['seed']}), q uniform in [-pi, pi], q' uniform in "
         f"[{QD_RANGE[0]:g}, {QD_RANGE[1]:g}] rad/s, spread over the {st['arms']} arms of the scene; gravity "
         f"'{st['gravity']}' (MuJoCo opt.gravity = {st['mujoco_gravity']}). Sources: MuJoCo (mj_fullM, "
         "qfrc_bias), Pinocchio (CRBA, RNEA) on the same MJCF, the consistent analytic model (read from the MjModel, "
         "Christoffel C), the paper's printed (34)-(36).", "",
         "## Term differences (absolute; max and RMS over entries and states)", "",
         "| pair | M max | M RMS | C q' max | C q' RMS | G max | G RMS |", "|---|---|---|---|---|---|---|"]
    for pair, d in rep["differences"].items():
        L.append(f"| {pair} | " + " | ".join(f"{_fmt(d[t]['max'])} | {_fmt(d[t]['rms'])}" for t in TERMS) + " |")
    sc = rep["scale"]
    L += ["", f"Scale (max |MuJoCo term|): M {_fmt(sc['M'])} kg m^2, C q' {_fmt(sc['Cqd'])} N m, G {_fmt(sc['G'])} N m.", "",
          "## Property 2.1 and the Christoffel test", "",
          "N = M' - 2C, M' by central differences along q'. Property 2.1 asks N to be skew-symmetric. "
          "The Christoffel test asks C q' to equal sum_jk Gamma_ijk q'_j q'_k of the model's own M.", "",
          "| C of | max abs sym(N) | max abs N | skew? | max abs (C q' - Christoffel) | Christoffel? | max abs q'.(C q' - Christoffel) |",
          "|---|---|---|---|---|---|---|"]
    for name, p in rep["property_2_1"].items():
        L.append(f"| {name} | {_fmt(p['max_abs_symmetric_part'])} | {_fmt(p['max_abs_N'])} | {_fmt(p['skew_symmetric'])} | "
                 f"{_fmt(p['christoffel_max_abs_residual'])} | {_fmt(p['christoffel_consistent'])} | "
                 f"{_fmt(p['residual_max_abs_power'])} |")
    pp = rep["property_2_1"]["paper"]
    if pp["skew_symmetric"] and not pp["christoffel_consistent"]:
        L += ["", "The printed C (35) is M'/2 (N vanishes), so it satisfies Property 2.1 trivially; it is not the "
              "Coriolis matrix of (34): its C q' misses the Christoffel vector by up to "
              f"{_fmt(pp['christoffel_max_abs_residual'])} N m. The missing force does no work (last column), so the "
              "printed model still conserves energy, but its motion is not that of any arm with inertia (34)."]
    L += ["", "## Property 2.2 constants (over the state set)", "",
          "| model | k_m | k_M | k_c | k_g |", "|---|---|---|---|---|"]
    for name, p in rep["property_2_2"].items():
        L.append(f"| {name} | {_fmt(p['k_m'])} | {_fmt(p['k_M'])} | {_fmt(p['k_c']) if 'k_c' in p else 'n/a'} | {_fmt(p['k_g'])} |")
    L += ["", "k_m is the smallest, k_M the largest eigenvalue of M seen; k_c = max ||C||_2 / ||q'||; "
          "k_g = max ||G||. MuJoCo gives C q', not C, so it has no k_c."]
    g = rep["gravity"]
    L += ["", "## Why a4, a5 cannot be realised with a1-a3", "",
          f"The MJCF arm reproduces a1-a3 (read back: a1 = {_fmt(g['mjcf_a1'])}, a2 = {_fmt(g['mjcf_a2'])}, "
          f"a3 = {_fmt(g['mjcf_a3'])}); its gravity coefficients are m1 lc1 + m2 l1 = {_fmt(g['mjcf_m1_lc1_plus_m2_l1'])} kg m "
          f"and m2 lc2 = {_fmt(g['mjcf_m2_lc2'])} kg m, against the printed a4 = {_fmt(g['paper_a4'])}, a5 = {_fmt(g['paper_a5'])}.",
          "", f"Realising a5 = m2 lc2 needs lc2 <= a2/a5 = {_fmt(g['lc2_max_for_a5'])} m (I2 = a2 - m2 lc2^2 >= 0), "
          f"then 2 a3 = m2 l1 lc2 forces l1 = 2 a3 / a5 = {_fmt(g['l1_forced_by_a5'])} m and m2 >= a5^2/a2 = "
          f"{_fmt(g['m2_min_for_a5'])} kg, so m1 lc1 + m2 l1 >= 2 a3 a5 / a2 = {_fmt(g['m1_lc1_plus_m2_l1_min_for_a5'])} kg m "
          f"{'<=' if g['realisable'] else '>'} a4 = {_fmt(g['paper_a4'])}: "
          f"{'realisable' if g['realisable'] else 'not realisable'}. The printed form is not that of any rigid 2R arm "
          "either: G2 of such an arm depends on q1 + q2, the printed a5 g sin q2 cos q2 on q2 alone."]
    if "trajectory" in rep:
        t, cl = rep["trajectory"], rep["closed_loop"]
        L += ["", "## Trajectories: MuJoCo plant vs consistent analytic plant", "",
              f"Same scenario, controller and step (dt = {cl['dt_s']:g} s, {cl['t_final_s']:g} s), MuJoCo's Euler step "
              "reproduced in the analytic plant.", "",
              f"- first non-zero difference at {_fmt(t['first_difference_time_s'])} s",
              f"- separation by {t['threshold_rad']:g} rad at {_fmt(t['separation_time_s'])} s",
              f"- largest position difference {_fmt(t['max_position_difference_rad'])} rad, velocity "
              f"{_fmt(t['max_velocity_difference_rad_s'])} rad/s; at the end {_fmt(t['final_position_difference_rad'])} rad",
              "", "![difference](trajectory_difference.png)", "",
              "## Model mismatch: controller on the printed model, plant MuJoCo", "",
              "| case | settling x [s] | settling x' [s] | final max abs e [rad] | last 1 s max abs e [rad] | "
              "last 1 s max abs e_v [rad/s] | max abs tau [N m] | RMS tau [N m] |", "|---|---|---|---|---|---|---|---|"]
        for name, s in rep["mismatch"].items():
            L.append(f"| {name} | {_fmt(s['settling_time_position'])} | {_fmt(s['settling_time_velocity'])} | "
                     f"{_fmt(s['final_position_error'])} | {_fmt(s['last_1s_max_position_error'])} | "
                     f"{_fmt(s['last_1s_max_velocity_error'])} | {_fmt(s['max_abs_torque'])} | {_fmt(s['rms_torque'])} |")
        L += ["", "'printed G in plant' applies the printed (36) in MuJoCo (gravity off), so the printed model's G is "
              "right and its M is exact: only C (35) is wrong there.", "", "![mismatch](mismatch.png)"]
    L += ["", "![terms](terms_vs_q2.png)", ""]
    return "\n".join(L)


def _write_states(rep: dict, out: Path) -> None:
    """``out/states.npz``: the sampled states x, xd (n, dof) and every source's M, C x', G at them."""
    with atomic_path(out / "states.npz") as tmp:
        with open(tmp, "wb") as fh:
            arrays = {"x": rep["_x"], "xd": rep["_xd"]}
            for src, tr in rep["_terms"].items():
                arrays.update({f"{src}_{t}": tr[k] for k, t in enumerate(TERMS)})
            np.savez_compressed(fh, **arrays)


def write_report(rep: dict, scenario, out, *, formats=("png",), dpi: int = 110) -> list[Path]:
    """Write report.md, report.json, states.npz, scenario.toml and the figures (PNG, which
    report.md embeds, plus any other of ``formats``) into ``out``."""
    fo = {"formats": tuple(formats), "dpi": dpi}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if "analytic" in rep:  # any arm: MuJoCo against Pinocchio only, no analytic figures
        _write_states(rep, out)
        write_json(out / "report.json", {k: v for k, v in rep.items() if not k.startswith("_")})
        write_text(out / "report.md", arm_markdown(rep))
        write_text(out / "scenario.toml", scenario.to_toml())
        return [out / "states.npz", out / "report.json", out / "report.md", out / "scenario.toml"]
    written = [plot_terms(rep["_x"], rep["_terms"], out / "terms_vs_q2.png", **fo)]
    from fts_mj.network.build import run_schedule

    rest = [list(r) for r in run_schedule(scenario).rest]  # the global schedule the closed loop ran
    if "_trajectory" in rep:
        written.append(plot_trajectory_difference(rep["_trajectory"], rest, out / "trajectory_difference.png", **fo))
        written.append(plot_mismatch(rep["_mismatch"], rest, out / "mismatch.png", **fo))
    else:  # a report without closed loop must not sit beside an older run's closed-loop figures
        for stale in ("trajectory_difference", "mismatch"):
            for fmt in ("png", "pdf", "svg"):
                (out / f"{stale}.{fmt}").unlink(missing_ok=True)
    _write_states(rep, out)
    written.append(out / "states.npz")
    write_json(out / "report.json", {k: v for k, v in rep.items() if not k.startswith("_")})
    write_text(out / "report.md", markdown(rep))
    write_text(out / "scenario.toml", scenario.to_toml())
    return written + [out / "report.json", out / "report.md", out / "scenario.toml"]
