"""The simulation loop: plant, gate and controllers, one control tick per physics step.

Only arrays flow through here; plotting, rendering and theory live downstream.
"""
from __future__ import annotations

import time as _time
import warnings as _warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .agent import FollowerAgent, leader_s_message, leader_state_message
from .batch import BatchFollowers
from .errors import DivergenceError, ScenarioError, TheoryWarning
from .gate import LEADER, IntermittentGate, route
from .graph import build_graph, estimator_graph
from .kernel import LOG_FIELDS  # columns of the log buffer
from .law import Law
from .schedule import build_schedule
from .scenario import Scenario
from .trajectory import Trajectory

WARNING_CHECK_EVERY = 250  # steps between reads of MuJoCo's warning counters (a read costs ~90 us)


@dataclass
class Result:
    scenario: Scenario
    trajectory: Trajectory
    metrics: dict
    complete: bool = True
    warnings: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        """A few lines: size of the run, settling times, final errors (not the arrays)."""
        m = self.metrics

        def t(k):
            v = m.get(k)
            return "never" if v is None else f"{v:.3f} s"

        def e(k):
            v = m.get(k)
            return "-" if v is None else f"{v:.3e}"

        tr = self.trajectory
        span = f"t = {tr.t[0]:g}..{tr.t[-1]:g} s" if len(tr) else "empty"
        return "\n".join([
            f"Result({'complete' if self.complete else 'INCOMPLETE'}: {tr.n_agents} arms, {len(tr)} logged steps, "
            f"{span}, scenario {self.scenario.source})",
            f"  settling: position {t('settling_time_position')}, velocity {t('settling_time_velocity')}, "
            f"estimator {t('settling_time_estimator')}",
            f"  final errors: position {e('final_position_error')} rad, velocity {e('final_velocity_error')} rad/s, "
            f"estimator {e('final_estimator_error')} rad/s",
            "  .trajectory (arrays), .metrics (dict), .scenario" + (f"; {len(self.warnings)} warnings" if self.warnings else ""),
        ])


@dataclass
class Setup:
    """Everything a run is made of, built and validated before the first step."""

    scenario: Scenario
    graph: object
    estimator_graph: object
    schedule: object
    gate: object
    plant: object
    model: object  # where the controller's M, h come from (the plant, or an analytic model)
    x_init: np.ndarray
    xd_init: np.ndarray
    vhat_init: np.ndarray


def initial_state(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x(0), x'(0), vhat(0), each (N, 2); "random" ones are drawn from ``sim.seed``."""
    n, ini = scenario.network.n_agents, scenario.initial
    rng = np.random.default_rng(scenario.sim.seed)
    x = rng.uniform(*ini.x_range, size=(n, 2)) if ini.x == "random" else np.array(ini.x, dtype=float)
    xd = rng.uniform(*ini.xd_range, size=(n, 2)) if ini.xd == "random" else np.array(ini.xd, dtype=float)
    vhat = np.zeros((n, 2)) if ini.vhat == "zeros" else np.array(ini.vhat, dtype=float)
    return x, xd, vhat


def make_plant(scenario: Scenario, scene=None):
    from .scene import compile_scene

    kind = scenario.plant.kind
    if kind == "mujoco":
        from .plant import MujocoPlant

        return MujocoPlant(scene or compile_scene(scenario), gravity=scenario.plant.gravity, paper=scenario.paper_model)
    from .analytic import make_analytic_plant

    return make_analytic_plant(scenario, scene or compile_scene(scenario))


def make_controller_model(scenario: Scenario, plant, scene=None):
    """None when the controller uses the plant's own M, h; otherwise an analytic model."""
    if scenario.controller.model == "plant":
        return None
    from .analytic import make_dynamics_model

    return make_dynamics_model(scenario.controller.model, scenario, scene)


def setup(scenario: Scenario) -> Setup:
    from .scene import compile_scene

    graph = build_graph(scenario.network, seed=scenario.sim.seed)
    gb = estimator_graph(scenario.network, graph, seed=scenario.sim.seed)
    schedule = build_schedule(scenario.schedule, t_final=scenario.sim.t_final, seed=scenario.sim.seed)
    scene = compile_scene(scenario)
    plant = make_plant(scenario, scene)
    model = make_controller_model(scenario, plant, scene)
    x, xd, vhat = initial_state(scenario)
    return Setup(scenario, graph, gb, schedule, IntermittentGate(schedule), plant, model, x, xd, vhat)


class _AgentsAdapter:
    """Runs one FollowerAgent per follower, passing every message through the gate."""

    def __init__(self, law: Law, graph, gb, gate, vhat0: np.ndarray):
        self.gate = gate
        self.agents = []
        for i in range(1, graph.n + 1):
            w = {j: graph.weight(i, j) for j in [0, *graph.neighbours(i)] if graph.weight(i, j) > 0}
            wb = {j: gb.weight(i, j) for j in [0, *gb.neighbours(i)] if gb.weight(i, j) > 0}
            self.agents.append(FollowerAgent(i, law, weights=w, estimator_weights=wb, vhat0=vhat0[i - 1]))
        self.last_inbox: dict[int, list] = {}

    @property
    def vhat(self):
        return np.array([a.vhat for a in self.agents])

    def _stack(self, name):
        return np.array([getattr(a, name) for a in self.agents])

    phi = property(lambda self: self._stack("phi"))
    phi_dot = property(lambda self: self._stack("phi_dot"))
    psi = property(lambda self: self._stack("psi"))
    s = property(lambda self: self._stack("s"))

    def torque_at(self, t, x, xd, M, h, x0, xd0):
        agents = self.agents
        msgs = []
        for ag in agents:
            for j in ag.contacts:
                if j == 0:
                    msgs.append(leader_state_message(ag.id, t, x0, xd0))
                else:
                    src = agents[j - 1]
                    msgs.append(src.state_message(ag.id, t, x[j - 1], xd[j - 1]))
        inbox = route(self.gate, msgs)
        self.last_inbox = inbox
        for ag in agents:
            ag.virtual_error(x[ag.id - 1], xd[ag.id - 1], inbox.get(ag.id, []))
        msgs = []
        for ag in agents:
            for j in ag.weights:
                msgs.append(leader_s_message(ag.id, t) if j == 0 else agents[j - 1].s_message(ag.id, t))
        inbox_s = route(self.gate, msgs)
        return np.array([ag.torque(xd[ag.id - 1], M[ag.id - 1], h[ag.id - 1], inbox_s.get(ag.id, []))
                         for ag in agents])


class _TorqueTick:
    """Gives a controller with ``torque(...)`` (numpy batch, per-agent reference) the
    compiled controller's ``tick`` interface, so the loop is the same for all three."""

    def __init__(self, ctrl, *, with_time: bool = False):
        self.ctrl = ctrl
        self.with_time = with_time
        self.tau = None

    vhat = property(lambda self: self.ctrl.vhat)

    def tick(self, t, xs, vs, Ms, hs, qidx, didx, Midx, x0, xd0, mask, bmask, log, row):
        x, xd, M, h = xs[qidx], vs[didx], Ms[Midx], hs[didx]
        vhat = self.ctrl.vhat
        if self.with_time:
            tau = self.ctrl.torque_at(t, x, xd, M, h, x0, xd0)
        else:
            tau = self.ctrl.torque(x, xd, M, h, x0, xd0, mask, bmask)
        self.tau = tau
        if row >= 0:
            log[row] = (x, xd, vhat, tau, self.ctrl.phi, self.ctrl.psi, self.ctrl.s)
        return np.abs(tau).max() if np.isfinite(tau).all() else np.nan


def make_controller(scenario: Scenario, st: Setup, law: Law):
    impl = scenario.controller.implementation
    if impl == "compiled":
        from .kernel import TAU, CompiledFollowers

        ctrl = CompiledFollowers(law, st.graph.edges, st.estimator_graph.edges, st.vhat_init)
        scratch = CompiledFollowers(law, st.graph.edges, st.estimator_graph.edges, st.vhat_init)
        tau_view = ctrl.work[TAU]

        def warm_up(*a):
            """Compile (or load) the kernel for these argument types outside the timed loop."""
            scratch.tick(*a[:-2], np.zeros_like(a[-2][:1]), -1)

        return (lambda t, *a: ctrl.tick(*a)), (lambda: tau_view), warm_up
    if impl == "batch":
        wrapped = _TorqueTick(BatchFollowers(law, st.graph.edges, st.estimator_graph.edges, st.vhat_init))
    else:
        wrapped = _TorqueTick(_AgentsAdapter(law, st.graph, st.estimator_graph, st.gate, st.vhat_init), with_time=True)
    return wrapped.tick, (lambda: wrapped.tau), None


def simulate(scenario: Scenario, *, progress: Callable[[int, int], None] | None = None) -> Result:
    """Run a scenario to ``sim.t_final``; raise :class:`DivergenceError` (with the partial
    result in ``.result``) if the state or torque stops being finite or bounded."""
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"simulate() takes a Scenario (see fts_mj.load_scenario), got {type(scenario).__name__}")
    st = setup(scenario)
    from .metrics import compute_metrics, theory_report, theory_warnings

    theory = theory_report(scenario, st)
    for note in theory_warnings(theory):  # legal, but outside what the paper proves
        _warnings.warn(TheoryWarning(note), stacklevel=2)
    sim, leader = scenario.sim, scenario.leader
    dt, n = sim.dt, scenario.network.n_agents
    steps = int(round(sim.t_final / dt))
    every = sim.log_every
    logged_k = np.arange(0, steps, every)
    if logged_k[-1] != steps - 1:  # the last step is always logged: final errors are final
        logged_k = np.append(logged_k, steps - 1)
    rows = len(logged_k)
    log = np.zeros((rows, 7, n, 2))  # x, xd, vhat, tau, phi, psi, s (kernel.LOG_FIELDS)
    law = Law.from_scenario(scenario)
    plant, gate, model = st.plant, st.gate, st.model
    plant.reset(st.x_init, st.xd_init)
    Q = np.array(leader.velocity)
    p0 = np.array(leader.position)
    control, last_tau, warm_up = make_controller(scenario, st, law)
    e, eb = st.graph.edges, st.estimator_graph.edges
    same_links = eb is e  # G_B = G (the paper's reading): one gate query per tick serves both
    # the compiled tick gathers straight from the plant's buffers when it has them
    direct = model is None and hasattr(plant, "buffers")
    if direct:
        xs, vs, Ms, hs, qidx, didx, Midx = plant.buffers()
    else:
        qidx = didx = np.arange(2 * n, dtype=np.intp).reshape(n, 2)
        Midx = np.arange(4 * n, dtype=np.intp).reshape(n, 2, 2)
    limit = sim.max_torque
    check_warnings = hasattr(plant, "warnings")
    warnings: list[str] = []
    x0 = np.zeros(2)
    error: DivergenceError | None = None
    if warm_up is not None and direct:
        warm_up(xs, vs, Ms, hs, qidx, didx, Midx, x0, Q, gate.link_mask(e.send, e.recv, 0.0),
                gate.link_mask(eb.send, eb.recv, 0.0), log, -1)
    wall0 = _time.perf_counter()
    peak_max = 0.0
    k = 0
    for k in range(steps):
        t = k * dt
        plant.prepare()
        if not direct:
            x, xd = plant.state()
            M, h = plant.dynamics() if model is None else model.dynamics(x, xd)
            xs, vs = np.ascontiguousarray(x).reshape(-1), np.ascontiguousarray(xd).reshape(-1)
            Ms, hs = np.ascontiguousarray(M).reshape(-1), np.ascontiguousarray(h).reshape(-1)
        x0[:] = p0 + Q * t
        row = k // every if k % every == 0 else (rows - 1 if k == steps - 1 else -1)
        mask = gate.link_mask(e.send, e.recv, t)
        bmask = mask if same_links else gate.link_mask(eb.send, eb.recv, t)
        peak = control(t, xs, vs, Ms, hs, qidx, didx, Midx, x0, Q, mask, bmask, log, row)
        if peak > peak_max:  # over every step, logged or not
            peak_max = peak
        if not peak <= limit:
            x, xd = plant.state()
            error = _divergence(t, last_tau(), x, xd, limit)
            break
        plant.apply(last_tau())
        if check_warnings and k % WARNING_CHECK_EVERY == 0:
            warnings = plant.warnings()
            if warnings:
                error = DivergenceError(f"MuJoCo warned at t = {t:.4f} s: {', '.join(warnings)}",
                                        time=t, agent=None, quantity="mujoco_warning")
                break
        if progress is not None and k % 1000 == 0:
            progress(k, steps)
    else:
        if check_warnings and plant.warnings():
            warnings = plant.warnings()
            error = DivergenceError(f"MuJoCo warned during the run: {', '.join(warnings)}",
                                    time=sim.t_final, agent=None, quantity="mujoco_warning")
    wall = _time.perf_counter() - wall0
    if progress is not None:
        progress(steps if error is None else k, steps)
    done = k + 1 if error is None else k  # steps whose torque was applied
    logged = (k // every + 1) if error is not None else rows  # the failing tick's row is logged too
    traj = _trajectory(log[:logged], logged_k[:logged] * dt, p0, Q, gate)
    metrics = compute_metrics(scenario, traj, st, wall_time_s=wall, steps_done=done, theory=theory)
    if error is None:
        metrics["max_abs_torque"] = float(peak_max)
    metrics["complete"] = error is None
    if error is not None:
        metrics["error"] = str(error)
    result = Result(scenario, traj, metrics, complete=error is None, warnings=warnings)
    if error is not None:
        error.result = result
        raise error
    return result


def _trajectory(log: np.ndarray, t: np.ndarray, p0, Q, gate) -> Trajectory:
    rows = len(log)
    comm = np.array([gate.delivers(LEADER, 1, ti) for ti in t], dtype=bool) if not hasattr(gate, "schedule") \
        else gate.schedule.communicating_at(t)
    f = {name: log[:, c] for c, name in enumerate(LOG_FIELDS)}  # views: no second copy of the log
    return Trajectory(t=t, x0=p0 + np.outer(t, Q), xd0=np.tile(Q, (rows, 1)), communicating=comm, **f)


def _divergence(t, tau, x, xd, limit) -> DivergenceError:
    for name, arr in (("x", x), ("xd", xd), ("tau", tau)):
        bad = ~np.isfinite(arr)
        if bad.any():
            agent = int(np.argwhere(bad)[0][0]) + 1
            return DivergenceError(f"simulation diverged at t = {t:.4f} s: {name} of agent {agent} is not finite "
                                   f"({np.asarray(arr)[agent - 1].tolist()})", time=t, agent=agent, quantity=name)
    i, j = np.unravel_index(np.argmax(np.abs(tau)), tau.shape)
    return DivergenceError(f"simulation diverged at t = {t:.4f} s: |tau| of agent {i + 1}, joint {j + 1} is "
                           f"{abs(tau[i, j]):.3g} N m, above sim.max_torque = {limit:g}",
                           time=t, agent=int(i) + 1, quantity="tau")
