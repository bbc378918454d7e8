"""Benchmark: fts-mj against MuJoCo's own stepping and against an adaptive ODE solver.

Prints one JSON object (see :func:`run_benchmark`). Ratios are measured side by side in
one process, interleaved and repeated, because shared machines are noisy: each figure is
the median of ``repeats`` measurements.
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time

import numpy as np


def _short(scenario, t_final: float, **over):
    return scenario.replace({"sim.t_final": t_final, "schedule.clip_to_run": True, **over})


def raw_us_per_step(scenario, steps: int) -> float:
    """mj_step1 + mj_step2 with constant controls on the scenario's scene [us/step]."""
    import mujoco

    from fts_mj.model.scene import compile_scene

    m = compile_scene(scenario).model
    d = mujoco.MjData(m)
    d.ctrl[:] = 0.1
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step1(m, d)
        mujoco.mj_step2(m, d)
    return (time.perf_counter() - t0) / steps * 1e6


def closed_us_per_step(scenario) -> float:
    """The full closed loop (controller, gate, logging) [us/step], loop only (no setup)."""
    from fts_mj.api import simulate

    r = simulate(scenario)
    return r.metrics["wall_time_s"] / r.metrics["steps"] * 1e6


def ring_scenario(base, n: int, t_final: float):
    """``base`` on a ring of ``n`` arms with random initial states, ``t_final`` [s] long."""
    return _short(base, t_final, **{"network.n_agents": n, "network.topology": "ring",
                                    "initial.x": "random", "initial.xd": "random"})


def scipy_rk45_seconds(scenario, t_final: float, timeout_s: float) -> tuple[float, bool, int]:
    """Wall time of solve_ivp(RK45, rtol 1e-6, atol 1e-8) on the consistent analytic model
    with the same control law in continuous time (estimator as an ODE state).
    Returns (seconds, finished, right-hand-side evaluations)."""
    from scipy.integrate import solve_ivp

    from fts_mj.control.compiled import CompiledFollowers
    from fts_mj.control.params import Discretization, LawParams
    from fts_mj.model.analytic import make_dynamics_model
    from fts_mj.simulation import initial_state, setup

    st = setup(scenario)
    model = make_dynamics_model("consistent", scenario, None)
    n = scenario.network.n_agents
    # the continuous-time law is the same whatever controller.discretization samples it with
    law = LawParams.from_scenario(scenario)._replace(discretization=int(Discretization.EXPLICIT))
    ctrl = CompiledFollowers(law, st.graph.edges, st.estimator_graph.edges, np.zeros((n, 2)))
    Q, p0 = np.array(scenario.leader.velocity), np.array(scenario.leader.position)
    e, eb = st.graph.edges, st.estimator_graph.edges
    t_start = time.perf_counter()
    calls = [0]

    class _Timeout(Exception):
        pass

    def rhs(t, y):
        calls[0] += 1
        if calls[0] % 1000 == 0 and time.perf_counter() - t_start > timeout_s:
            raise _Timeout
        x, xd, vhat = y[:2 * n].reshape(n, 2), y[2 * n:4 * n].reshape(n, 2), y[4 * n:].reshape(n, 2)
        M, h = model.dynamics(x, xd)
        mask = st.gate.link_mask(e.send, e.recv, t)
        bmask = st.gate.link_mask(eb.send, eb.recv, t)
        tau, vhat_rate = ctrl.rates(x, xd, vhat, M, h, p0 + Q * t, Q, mask, bmask)
        xdd = np.linalg.solve(M, (tau - h)[..., None])[..., 0]
        return np.concatenate([xd.ravel(), xdd.ravel(), vhat_rate.ravel()])

    x, xd, vhat = initial_state(scenario)
    y0 = np.concatenate([x.ravel(), xd.ravel(), vhat.ravel()])
    try:
        solve_ivp(rhs, (0.0, t_final), y0, method="RK45", rtol=1e-6, atol=1e-8)
        finished = True
    except _Timeout:
        finished = False
    return time.perf_counter() - t_start, finished, calls[0]


def peak_memory_subprocess(n: int, t_final: float) -> dict:
    """Run N arms in a fresh process (so its peak RSS is its own) and return its metrics."""
    code = ("import json, fts_mj; s = fts_mj.load_scenario().replace({'network.n_agents': %d, "
            "'initial.x': 'random', 'initial.xd': 'random', 'sim.t_final': %r, 'schedule.clip_to_run': True}); "
            "m = fts_mj.simulate(s).metrics; print(json.dumps({k: m[k] for k in "
            "('peak_memory_mb', 'wall_time_s', 'steps', 'logged_steps')}))") % (n, t_final)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_benchmark(*, repeats: int = 3, sizes=(4, 16, 64, 256), scipy_timeout_s: float = 600.0,
                  quick: bool = False) -> dict:
    """The benchmark as a JSON-ready dict: raw and closed-loop steps/s, scaling [us/arm step], RK45 [s], memory."""
    from fts_mj.scenario import load_scenario
    from fts_mj.api import simulate

    paper = load_scenario()
    steps = int(round(paper.sim.t_final / paper.sim.dt))
    simulate(_short(paper, 0.01))  # load the compiled kernel before timing
    raw, closed = [], []
    for _ in range(repeats):
        raw.append(raw_us_per_step(paper, steps))
        closed.append(closed_us_per_step(paper))
    raw_us, closed_us = statistics.median(raw), statistics.median(closed)
    out = {
        "machine": {"python": sys.version.split()[0], "cpus": _cpus()},
        "paper_steps": steps,
        "raw_steps_per_s": 1e6 / raw_us,
        "closed_loop_steps_per_s": 1e6 / closed_us,
        "closed_over_raw_throughput": raw_us / closed_us,
        "scaling": {},
    }
    t_scale = 0.5 if quick else 2.0
    for n in sizes:
        s = ring_scenario(paper, n, t_scale)
        k = int(round(t_scale / paper.sim.dt))
        r, c = [], []
        for _ in range(repeats):
            r.append(raw_us_per_step(s, k) / n)
            c.append(closed_us_per_step(s) / n)
        out["scaling"][str(n)] = {"raw_us_per_arm_step": statistics.median(r),
                                  "closed_loop_us_per_arm_step": statistics.median(c)}
    lo, hi = str(min(sizes)), str(max(sizes))
    out["closed_us_per_arm_step_ratio_largest_to_smallest"] = (
        out["scaling"][hi]["closed_loop_us_per_arm_step"] / out["scaling"][lo]["closed_loop_us_per_arm_step"])
    horizon = 1.0 if quick else 8.0
    fts = statistics.median(closed_us_per_step(_short(paper, horizon)) * horizon / paper.sim.dt * 1e-6
                            for _ in range(repeats))
    sec, finished, calls = scipy_rk45_seconds(_short(paper, horizon), horizon, scipy_timeout_s)
    out.update({"horizon_s": horizon, "fts_mj_s": fts, "scipy_rk45_s": sec, "scipy_rk45_finished": finished,
                "scipy_rk45_rhs_calls": calls, "scipy_over_fts_mj": sec / fts})
    mem = peak_memory_subprocess(max(sizes), 1.0 if quick else paper.sim.t_final)
    out["peak_memory"] = {"n_agents": max(sizes), **mem}
    return out


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
