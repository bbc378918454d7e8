"""The run's requirements ([[requirements]]): its signals, and each formula's robustness.

The signals (:func:`fts_mj.scenario.requirement_signals` names them) are sampled every
``metrics.requirement_step`` seconds (a whole number of logged steps, at least one), each
sample the largest value up to the next one and held until then, and the formulas are
monitored by :mod:`fts_mj.stl` (rtamt). Sampling is what keeps a monitor cheap beside a run
(rtamt's dense-time monitor costs ~0.1 ms a sample in Python); set the step to ``sim.dt`` to
judge every step.
"""
from __future__ import annotations

import math

import numpy as np

from fts_mj import stl
from fts_mj.errors import RequirementError
from fts_mj.trajectory import Trajectory


def stride(scenario) -> int:
    """Logged steps between two requirement samples: ``metrics.requirement_step`` over the
    logged interval ``sim.dt * sim.log_every``, rounded, at least 1."""
    logged = scenario.sim.dt * scenario.sim.log_every
    return max(1, int(round(scenario.metrics.requirement_step / logged)))


def signals(scenario, traj: Trajectory, names, schedule=None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times (n,) [s] and the signals ``names`` (each (n,)) of a run, one sample every
    :func:`stride` logged steps (the last logged step always included). Errors, torques and the
    saturation fraction take the largest value of the logged steps from their sample to the
    next, so that a requirement ``e <= c`` never misses a peak between samples; ``schedule_up``
    is the state at the sample's time. ``schedule``: the run's global schedule (built from the
    scenario when not given)."""
    n = len(traj)
    idx = np.arange(0, n, stride(scenario))
    if n and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    t = traj.t[idx]
    x0, xd0 = traj.x0[:, None, :], traj.xd0[:, None, :]
    per = {}

    def binned(arr: np.ndarray) -> np.ndarray:  # the largest value of each sample's bin [t_k, t_k+1)
        return np.maximum.reduceat(arr, idx, axis=0)

    def agents(kind: str) -> np.ndarray:  # (n, N): max over joints per agent and bin
        if kind not in per:
            arr = {"e_x": lambda: np.abs(traj.x - x0), "e_v": lambda: np.abs(traj.xd - xd0),
                   "e_vhat": lambda: np.abs(traj.vhat - xd0), "tau": lambda: np.abs(traj.tau)}[kind]()
            per[kind] = binned(arr.max(axis=2))
        return per[kind]

    out = {}
    for name in names:
        if name == "schedule_up":
            if schedule is None:
                from fts_mj.network.build import run_schedule

                schedule = run_schedule(scenario)  # the global schedule the run used
            out[name] = schedule.communicating_at(t).astype(float)
        elif name == "sat":
            from fts_mj.model.scene import torque_limits

            if scenario.actuator.torque_limit is None or traj.tau_command is None:
                out[name] = np.zeros(len(idx))
            else:
                lim = torque_limits(scenario, traj.dof)
                out[name] = binned((np.abs(traj.tau_command) > lim).mean(axis=(1, 2)))
        else:
            kind, _, agent = name.rpartition("_") if name[-1].isdigit() else (name, "", "")
            a = agents(kind)
            out[name] = a.max(axis=1) if not agent else a[:, int(agent) - 1]
    return t, out


def evaluate(scenario, traj: Trajectory, schedule=None) -> dict[str, float | None]:
    """Robustness of each of ``scenario.requirements`` on ``traj`` (name -> value, > 0 holds,
    < 0 fails, in the unit of its signals; None when it cannot be judged: a NaN signal, e.g.
    e_vhat of a law without an estimator). Empty without requirements."""
    if not scenario.requirements or not len(traj):
        return {r.name: None for r in scenario.requirements}
    from fts_mj.scenario import requirement_signals

    known = requirement_signals(scenario.network.n_agents)
    used = {r.name: stl.check(r.name, r.formula, known, scenario.sim.t_final) for r in scenario.requirements}
    t, sig = signals(scenario, traj, sorted({v for u in used.values() for v in u}), schedule)
    out = {}
    for r in scenario.requirements:
        if any(not np.isfinite(sig[v]).all() for v in used[r.name]):
            bad = next(v for v in used[r.name] if not np.isfinite(sig[v]).all())
            if bad.startswith("e_vhat") and not np.isfinite(traj.vhat).any():
                raise RequirementError(f"requirement {r.name!r} uses {bad}, but controller.law = "
                                       f"{scenario.controller.law!r} has no velocity estimate v̂")
            out[r.name] = None
            continue
        rob = stl.robustness(r.name, r.formula, t, sig, scenario.sim.t_final)
        out[r.name] = rob if math.isfinite(rob) else None
    return out


def holds(robustness: dict[str, float | None]) -> dict[str, bool]:
    """Per requirement: holds (robustness > 0). A robustness of exactly 0 is on the boundary
    and counts as failing, as does one that could not be judged (None)."""
    return {k: v is not None and v > 0 for k, v in robustness.items()}
