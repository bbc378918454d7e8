"""Metrics of a run: settling times, final errors, the network's figures."""
from __future__ import annotations

import math

import numpy as np

from fts_mj.trajectory import Trajectory


def settling_time(t: np.ndarray, err: np.ndarray, tol: float) -> float | None:
    """First time after which ``err`` stays within ``tol`` to the end; None when never.

    ``err`` is judged on the logged steps: a run whose last logged error exceeds ``tol``
    has not settled."""
    if len(err) == 0:
        return None
    above = np.flatnonzero(~(err <= tol))  # NaN counts as outside
    if len(above) == 0:
        return float(t[0])
    last = above[-1]
    return None if last + 1 >= len(t) else float(t[last + 1])


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def compute_metrics(scenario, traj: Trajectory, setup, *, wall_time_s: float, steps_done: int, theory=None,
                    constraint_peak=None, compile_s: float = 0.0) -> dict:
    """metrics.json of a run. ``wall_time_s`` [s]: the loop alone; ``compile_s`` [s]: numba's
    compile of the loop (or its load from numba's cache), kept apart (``Run.compile_s``).
    ``constraint_peak`` (N,) [N m]: the plant's largest |qfrc_constraint| per arm over every
    step (``Run.constraint_peak``), None if not tracked."""
    m = scenario.metrics
    sched = setup.schedule
    l1, l2 = scenario.theory.l1, scenario.theory.l2
    pos, vel, est = traj.position_error, traj.velocity_error, traj.estimator_error
    last = lambda a: _finite(a[-1]) if len(a) else None  # noqa: E731
    return {
        "n_agents": scenario.network.n_agents,
        "dt": scenario.sim.dt,
        "t_final": scenario.sim.t_final,
        "steps": int(steps_done),
        "logged_steps": len(traj),
        "wall_time_s": wall_time_s,
        "steps_per_second": steps_done / wall_time_s if wall_time_s > 0 else None,
        "compile_s": compile_s,
        "lambda_min_H": setup.graph.lambda_min_H,
        "lambda_min_H_B": setup.estimator_graph.lambda_min_H,
        "rest_intervals": [list(r) for r in sched.rest],
        "rest_ratios": sched.rest_ratios,
        "rest_ratio_max": sched.rest_ratio_max,
        "rho": sched.rho,
        "mu": sched.mu,
        "epsilon_tolerable": l1 / (l1 + l2),
        "tolerance_position": m.tol_position,
        "tolerance_velocity": m.tol_velocity,
        "tolerance_estimator": m.tol_estimator,
        "settling_time_position": settling_time(traj.t, pos, m.tol_position),
        "settling_time_velocity": settling_time(traj.t, vel, m.tol_velocity),
        "settling_time_estimator": settling_time(traj.t, est, m.tol_estimator),
        "final_position_error": last(pos),
        "final_velocity_error": last(vel),
        "final_estimator_error": last(est),
        "estimator": bool(len(traj) == 0 or np.isfinite(traj.vhat[-1]).any()),  # False: the law has no v̂
        "max_abs_torque": _finite(np.abs(traj.tau).max()) if len(traj) else None,
        "dof": int(traj.x.shape[2]),
        "max_abs_torque_per_joint": (np.abs(traj.tau).max(axis=(0, 1)).tolist() if len(traj) else None),
        **constraint_metrics(setup, traj, constraint_peak),
        **saturation_metrics(scenario, traj),
        "peak_memory_mb": peak_memory_mb(),
        **theory_metrics(scenario, setup, theory),
        **link_metrics(setup),
    }


def _longest_false_run(up: np.ndarray) -> int:
    """Length of the longest run of False in the 1-D bool ``up``."""
    from fts_mj.network.links import bursts

    b = bursts(~up)
    return int(b.max()) if len(b) else 0


def link_metrics(setup) -> dict:
    """Per-link figures of a [links] run (empty for the paper's gate): for each undirected link
    "i-j" (0 the leader) the delivered fraction of its message slots (both exchanges), the longest
    outage [s] (no state delivered), the measured loss rate (lost among the slots its schedules let
    through), the mean burst length [messages] of its loss process, and the largest rest ratio of
    the schedule it follows (the global one combined with its own: LinkGate.effective_schedule); ``rest_ratio_max_per_link`` is the worst of these (the global one if none).

    With a delay or held data (a :class:`~fts_mj.network.channel.Channel`) also, over every tick
    and both exchanges: ``used_fraction`` (some message's data in use), ``arrived_fraction`` (a new
    one arrived and was used), ``discarded`` (messages that got through but arrived after a newer
    one, or during a rest), and ``mean_age_s``, ``max_age_s`` [s] of the data in use."""
    from fts_mj.network.links import LinkGate, bursts

    channel = setup.gate if hasattr(setup.gate, "link_gate") else None
    gate = setup.gate.link_gate if channel is not None else setup.gate
    if not isinstance(gate, LinkGate):
        return {}
    ages = channel.age_table() if channel is not None else None
    per = {}
    for e, (i, j) in enumerate(gate.links):
        lost, up = gate.lost[:, e, :].reshape(-1), np.repeat(gate.up[:, e], 2)
        b = bursts(lost)
        per[f"{i}-{j}"] = {
            "delivered_fraction": float(gate.table[:, e, :].mean()),
            "longest_outage_s": _longest_false_run(gate.table[:, e, 0]) * gate.dt,
            "measured_loss_rate": float(lost[up].mean()) if up.any() else None,
            "mean_burst_length": float(b.mean()) if len(b) else 0.0,
            "longest_burst": int(b.max()) if len(b) else 0,
            "rest_ratio_max": gate.effective_schedule((i, j)).rest_ratio_max,  # global and own rests together
        }
        if channel is not None:
            a = ages[:, e, :]
            used = np.isfinite(a)
            per[f"{i}-{j}"].update({
                "used_fraction": float(used.mean()),
                "arrived_fraction": float(channel.fresh[:, e, :].mean()),
                "discarded": int(gate.table[:, e, :].sum() - channel.fresh[:, e, :].sum()),
                "mean_age_s": float(a[used].mean()) if used.any() else None,
                "max_age_s": float(a[used].max()) if used.any() else None,
            })
    worst = max((v["rest_ratio_max"] for v in per.values()), default=gate.schedule.rest_ratio_max)
    return {"links": per, "rest_ratio_max_per_link": worst}


def theory_report(scenario, setup):
    """The paper's bounds and conditions for this run (fts_mj.analysis.theory; nothing simulated)."""
    from fts_mj.analysis.theory import analyse

    return analyse(scenario, graph=setup.graph, estimator_graph=setup.estimator_graph, schedule=setup.schedule,
                   initial=(setup.x_init, setup.xd_init, setup.vhat_init))


SINE_LEADER_NOTE = ("leader.kind = 'sine': the leader's velocity varies in time, but the paper's estimator (19) and "
                    "Theorems 1-2 assume a constant velocity Q; the estimator now tracks a moving target, outside "
                    "the theory (the bounds below are evaluated at t = 0 and prove nothing)")


def theory_warnings(th, scenario=None) -> list[str]:
    """Legal runs the paper's theory does not cover: worth a warning, not an error. The theory
    (Theorems 1-2) is about the paper's law: a run of another law (``controller.law``) gets none."""
    if scenario is not None and scenario.controller.law != "paper":
        return []
    out = []
    if scenario is not None and scenario.leader.kind == "sine":
        out.append(SINE_LEADER_NOTE)
    if not th.conditions_c1_c4_hold:
        out.append(f"Theorem 2's conditions fail for these gains with l1 = {th.l1:g}, l2 = {th.l2:g} "
                   f"(no constant Gamma meets them; lambda_min(H) = {th.lambda_min_H:.5f}): "
                   "the paper guarantees nothing for this run")
    if scenario is not None and scenario.links.schedule == "per_link":
        out.append("links.schedule = 'per_link': Theorem 2 is stated for one global schedule; each link resting on "
                   "its own is outside it (metrics report the worst per-link rest ratio)")
    if scenario is not None and scenario.links.rest_intervals:
        out.append("links.rest_intervals: Theorem 2 is stated for one global schedule; links resting on their own "
                   "are outside it (metrics report the worst per-link rest ratio)")
    if scenario is not None and scenario.links.delay != "none":
        out.append(f"links.delay = {scenario.links.delay!r}: Theorem 2 assumes every message is used at the tick it "
                   "is sent; delayed data is outside it")
    if scenario is not None and scenario.links.stale == "hold":
        out.append("links.stale = 'hold': Theorem 2 makes the coupling terms vanish during rest; held (stale) data "
                   "keeps them on and is outside it")
    if scenario is not None and scenario.links.loss != "none" and scenario.links.loss_rate > 0:
        out.append(f"links.loss = {scenario.links.loss!r} at rate {scenario.links.loss_rate:g}: Theorem 2 assumes every "
                   "message is delivered while the schedule communicates; lost messages are outside it")
    if th.epsilon >= th.epsilon_tolerable:
        out.append(f"the schedule's maximum rest ratio {th.epsilon:.4f} exceeds the tolerable "
                   f"l1/(l1+l2) = {th.epsilon_tolerable:.4f} of Theorem 2")
    return out


def theory_metrics(scenario, setup, th=None) -> dict:
    """Theory part of the metrics: bounds T1, T, best T [s] (None if not finite), largest ε, verdict, warnings."""
    th = th if th is not None else theory_report(scenario, setup)
    return {"bound_T1": _finite(th.bound_T1), "bound_T": _finite(th.bound_T),
            "bound_T_best": _finite(th.bound_T_best),
            "epsilon_max_feasible": th.epsilon_max_feasible,
            "theorem2_conditions_hold": th.theorem2_conditions_hold,
            "warnings": theory_warnings(th, scenario)}


def peak_memory_mb() -> float:
    """Peak resident memory of this process so far [MiB] (Linux reports KiB)."""
    import resource
    import sys

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024 * 1024) if sys.platform == "darwin" else rss / 1024


def joint_limit_hits(setup, traj: Trajectory) -> list[int] | None:
    """Per agent, the number of logged steps at which some joint of its arm sits at or beyond
    one of its limits (MuJoCo's limit constraint is active there: margin 0). None when the
    arms have no limited joint or the plant is not MuJoCo's scene."""
    scene = getattr(setup, "scene", None)
    if scene is None or not len(traj):
        return None
    m = scene.model
    jid = scene.layout.joint_id
    limited = m.jnt_limited[jid].astype(bool)  # (N, dof)
    if not limited.any():
        return None
    lo, hi = m.jnt_range[jid, 0], m.jnt_range[jid, 1]  # (N, dof)
    at = limited & ((traj.x <= lo + m.jnt_margin[jid]) | (traj.x >= hi - m.jnt_margin[jid]))  # (rows, N, dof)
    return at.any(axis=2).sum(axis=0).astype(int).tolist()


def saturation_metrics(scenario, traj: Trajectory) -> dict:
    """With ``actuator.torque_limit`` set: ``torque_saturated_fraction``, the fraction of logged
    steps at which some joint's commanded |τ| exceeded its limit, ``max_abs_torque_command``
    [N m], the largest command, and ``torque_saturated_joints``, per joint (dof,) the fraction
    of logged steps it saturated on some arm. Empty without a limit (the paper's run)."""
    from fts_mj.model.scene import torque_limits

    if scenario.actuator.torque_limit is None or traj.tau_command is None or not len(traj):
        return {}
    lim = torque_limits(scenario, traj.dof)
    over = np.abs(traj.tau_command) > lim  # (rows, N, dof)
    return {"torque_limit": lim.tolist(),
            "torque_saturated_fraction": float(over.any(axis=(1, 2)).mean()),
            "torque_saturated_joints": over.any(axis=1).mean(axis=0).tolist(),
            "max_abs_torque_command": _finite(np.abs(traj.tau_command).max())}


def constraint_metrics(setup, traj: Trajectory, constraint_peak) -> dict:
    """Forces the law does not model: joint-limit hits per agent (logged steps) and the
    largest constraint force per agent [N m] (friction loss, limits, contacts)."""
    return {"joint_limit_hits": joint_limit_hits(setup, traj),
            "max_constraint_force": None if constraint_peak is None else [float(v) for v in constraint_peak]}


def summarize(metrics: dict) -> str:
    """Four lines for a terminal: size and speed, the network, settling times, final errors."""
    def f(v, unit=""):
        return "never" if v is None else (f"{v:.3f}{unit}" if isinstance(v, float) else str(v))

    lines = [
        f"{metrics['n_agents']} arms, {metrics['steps']} steps of {metrics['dt']:g} s "
        f"in {metrics['wall_time_s']:.2f} s wall ({metrics['steps_per_second']:.0f} steps/s)"
        + (f", {metrics['compile_s']:.1f} s compiling first" if metrics.get("compile_s", 0.0) >= 0.05 else ""),
        f"network: lambda_min(H) = {metrics['lambda_min_H']:.5f}; rest ratio max = {metrics['rest_ratio_max']:.3f} "
        f"(tolerable {metrics['epsilon_tolerable']:.4f}); rho = {metrics['rho']:.3f} s, mu = {metrics['mu']:.3f} s",
        "settling (to tolerance):  position {} (<= {:g} rad), velocity {} (<= {:g} rad/s), estimator {} (<= {:g} rad/s)".format(
            f(metrics["settling_time_position"], " s"), metrics["tolerance_position"],
            f(metrics["settling_time_velocity"], " s"), metrics["tolerance_velocity"],
            f(metrics["settling_time_estimator"], " s"), metrics["tolerance_estimator"]),
        "final errors: position {:.3e} rad, velocity {:.3e} rad/s, estimator {:.3e} rad/s; max |tau| {:.1f} N m".format(
            metrics["final_position_error"] or 0.0, metrics["final_velocity_error"] or 0.0,
            metrics["final_estimator_error"] or 0.0, metrics["max_abs_torque"] or 0.0),
    ]
    if metrics.get("rest_ratio_max_per_link") is not None and metrics.get("links"):
        # per-link schedules: the global schedule's ratio alone would hide the links' own rests
        lines[1] += f"; per link: worst rest ratio {metrics['rest_ratio_max_per_link']:.3f}"
    if metrics.get("estimator") is False:  # a law without v̂: its estimator figures mean nothing
        lines[2] = lines[2].rsplit(", estimator", 1)[0] + ", estimator: none (the law has no v̂)"
        lines[3] = lines[3].replace(", estimator 0.000e+00 rad/s", "")
    return "\n".join(lines)
