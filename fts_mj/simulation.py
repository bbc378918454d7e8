"""The simulation loop: plant, gate and controllers, one control tick per physics step.

:func:`setup` builds everything a run is made of, once; :func:`run` steps it to the end and
stops at a :class:`~fts_mj.trajectory.Trajectory` (states, torques, what each link delivered,
the graph). Metrics, theory, figures and video are downstream (:mod:`fts_mj.api`); nothing
here imports them.
"""
from __future__ import annotations

import contextlib
import math
import os
import time as _time
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from fts_mj.errors import DivergenceError, LawError, ModelError, ScenarioError
from fts_mj.interrupts import deferred
from fts_mj.model.plant import Plant
from fts_mj.network.build import build_gate, build_graphs, links_channel, links_default, run_schedule
from fts_mj.network.gate import Gate
from fts_mj.network.graph import EdgeList, Graph
from fts_mj.network.schedule import Schedule
from fts_mj.parts import LEADER
from fts_mj.control.compiled import LOG_FIELDS  # columns of the log buffer
from fts_mj.control.params import LawParams
from fts_mj.scenario import Scenario
from fts_mj.trajectory import Trajectory

@dataclass
class Setup:
    """Everything a run is made of, built and validated once, before the first step."""

    scenario: Scenario
    graph: Graph  # G of (16)-(18)
    estimator_graph: Graph  # G_B of (19) (the same object as ``graph`` when G_B = G)
    schedule: Schedule
    gate: Gate
    plant: Plant
    model: object | None  # where the controller's M, h come from: None = the plant's own
    x_init: np.ndarray  # (N, dof) [rad]
    xd_init: np.ndarray  # (N, dof) [rad/s]
    vhat_init: np.ndarray  # (N, dof) [rad/s]
    scene: object = None  # the CompiledScene (its ArmLayout says which joints are controlled)

    @property
    def dof(self) -> int:
        """Controlled joints per arm."""
        return self.x_init.shape[1]


@dataclass
class Run:
    """What the loop did: the trajectory, and how far and how fast it got."""

    trajectory: Trajectory
    steps_done: int  # steps whose torque was applied
    wall_time_s: float  # [s] of the stepping loop alone, numba's compile not included
    max_abs_torque: float  # [N m] over every step, logged or not
    error: DivergenceError | LawError | None  # why the run stopped early; None when it reached t_final
    mujoco_warnings: list[str]
    constraint_peak: np.ndarray | None = None  # (N,) max |qfrc_constraint| on each arm's joints [N m]
    loop: str = "python"  # which loop stepped it: "fused" (fts_mj.fused) or "python" (this module's)
    loop_note: str | None = None  # why a compiled-controller run did not take the fused loop
    compile_s: float = 0.0  # [s] numba spent compiling the run's loop, or loading it from its cache
    stages: frozenset | None = None  # the fused chunk's optional stages (fts_mj.fused.OPTIONAL); None: Python loop

    @property
    def complete(self) -> bool:
        """True when the run reached sim.t_final (no error stopped it)."""
        return self.error is None


def initial_state(scenario: Scenario, dof: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x(0), x'(0), vhat(0), each (N, dof); "random" ones are drawn from ``sim.seed``. A given
    list must hold dof values per agent, else :class:`ScenarioError` names the key."""
    n, ini = scenario.network.n_agents, scenario.initial
    rng = np.random.default_rng(scenario.sim.seed)

    def given(key: str, value) -> np.ndarray:
        arr = np.array(value, dtype=float)
        if arr.shape != (n, dof):
            got = len(value[0]) if len(value) else 0
            raise ScenarioError(f"scenario key 'initial.{key}' gives {got} values per agent but the arm has {dof} "
                                f"joints: one list of {dof} values per agent, or \"random\"/\"zeros\"")
        return arr

    x = rng.uniform(*ini.x_range, size=(n, dof)) if ini.x == "random" else given("x", ini.x)
    xd = rng.uniform(*ini.xd_range, size=(n, dof)) if ini.xd == "random" else given("xd", ini.xd)
    vhat = np.zeros((n, dof)) if ini.vhat == "zeros" else given("vhat", ini.vhat)
    return x, xd, vhat


def Leader(scenario: Scenario, dof: int):
    """The virtual leader x0(t), ẋ0(t), each (dof,), of ``leader.kind``: a kind of
    :data:`fts_mj.parts.LEADER` (:mod:`fts_mj.model.leader`: the paper's ramp, a sine per joint),
    built from [leader]. Raises :class:`ScenarioError` when a key it reads has not one value per
    joint."""
    lead = scenario.leader
    cls = LEADER.factory(lead.kind)
    for k in cls.keys:
        if len(getattr(lead, k)) != dof:
            raise ScenarioError(f"scenario key 'leader.{k}' has {len(getattr(lead, k))} values but the arm has "
                                f"{dof} joints ({scenario.model.arm}): give one value per joint")
    return cls(lead, dof)


def make_plant(scenario: Scenario, scene=None):
    """The scenario's plant: MujocoPlant on the compiled scene, or an analytic plant (plant.kind)."""
    from fts_mj.model.scene import compile_scene

    kind = scenario.plant.kind
    scene = scene or compile_scene(scenario)
    check_two_link(scenario, scene)
    if kind == "mujoco":
        from fts_mj.model.plant import MujocoPlant

        return MujocoPlant(scene, gravity=scenario.plant.gravity, paper=scenario.paper_model,
                           compensate=scenario.plant.compensate)
    from fts_mj.model.analytic import make_analytic_plant

    return make_analytic_plant(scenario, scene or compile_scene(scenario))


def check_two_link(scenario: Scenario, scene) -> None:
    """The analytic plants and models (and the printed gravity) exist for the paper's planar
    2R arm only: refuse them, in one line, for an arm with another number of joints."""
    if scene.dof == 2:
        return
    for key, value, bad in (("plant.kind", scenario.plant.kind, ("analytic", "paper")),
                            ("controller.model", scenario.controller.model, ("consistent", "paper")),
                            ("plant.gravity", scenario.plant.gravity, ("paper",))):
        if value in bad:
            raise ModelError(f"{key} = {value!r} exists only for the planar 2R arm, but model.arm has {scene.dof} "
                             f"joints ({', '.join(scene.layout.joint_names)}): use plant.kind = 'mujoco', "
                             "controller.model = 'plant', plant.gravity = 'physical' or 'none'")


def make_controller_model(scenario: Scenario, plant, scene=None):
    """None when the controller uses the plant's own M, h; otherwise an analytic model."""
    if scenario.controller.model == "plant":
        return None
    if scenario.controller.model == "nominal":
        from fts_mj.model.plant import NominalModel
        from fts_mj.model.scene import compile_scene

        return NominalModel(compile_scene(scenario, nominal=True), gravity=scenario.plant.gravity,
                            paper=scenario.paper_model, compensate=scenario.plant.compensate)
    from fts_mj.model.analytic import make_dynamics_model

    return make_dynamics_model(scenario.controller.model, scenario, scene)


def logged_rows(scenario: Scenario) -> int:
    """Rows the log will have: every ``sim.log_every``-th step, and the last one."""
    steps = int(round(scenario.sim.t_final / scenario.sim.dt))
    every = min(scenario.sim.log_every, steps)
    return -(-steps // every) + (1 if (steps - 1) % every else 0)


def log_bytes(scenario: Scenario, *, n_links: int, dof: int = 2) -> int:
    """Bytes [B] the run's log takes: 7 arrays of (rows, N, dof) floats (x, xd, vhat, tau, phi,
    psi, s), tau_command with a torque limit, x_measured and xd_measured with sensors, the
    delivered masks (rows, n_links) bools (twice with loss or uniform delays: exchange 2 is logged too), and with a
    delay or held data the ages (rows, n_links, 2) floats of the data in use; ``n_links`` counts
    the links of G and G_B."""
    from fts_mj.model.sensors import sensors_on

    n = scenario.network.n_agents
    arrays = 7 + (scenario.actuator.torque_limit is not None) + 2 * sensors_on(scenario)
    lk = scenario.links
    two = (lk.loss != "none" and lk.loss_rate > 0.0) or lk.delay == "uniform"  # exchange 2 may differ
    masks = n_links * (2 if two else 1)
    ages = 2 * 8 * n_links if links_channel(scenario) else 0
    return logged_rows(scenario) * (arrays * n * dof * 8 + masks + ages)


def table_bytes(scenario: Scenario, *, n_links: int) -> int:
    """Bytes [B] of the per-step tables a run builds before its first step, one row per step
    (not per logged step): the global schedule's column as the fused loop tabulates it (the
    times and the mask, 19 B), a :class:`~fts_mj.network.links.LinkGate`'s times, schedules,
    losses and delivery table (32 + 5 B per link), and a channel's delays, data in use and
    ages (50 B per link)."""
    steps = int(round(scenario.sim.t_final / scenario.sim.dt))
    per_step = 19
    if not links_default(scenario):
        per_step += 32 + 5 * n_links
    if links_channel(scenario):
        per_step += 50 * n_links
    return steps * per_step


def available_memory() -> int | None:
    """Memory [B] the system can still give this process (MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_log_fits(scenario: Scenario, *, n_links: int, dof: int | None = 2, fraction: float = 0.8) -> None:
    """Refuse, before they are built, a run whose log and per-step tables (:func:`log_bytes`,
    :func:`table_bytes`) would not fit in ``fraction`` of the available memory, and say what
    would make it fit: a larger ``sim.log_every`` for the log, a shorter run or a larger
    ``sim.dt`` for the tables. :func:`setup` asks before the schedule and the scene with
    ``dof = None`` (the arms' joints unknown yet: the log's link masks only) and again with
    the arms' joints."""
    log, tables = log_bytes(scenario, n_links=n_links, dof=dof or 0), table_bytes(scenario, n_links=n_links)
    need = log + tables
    have = available_memory()
    if have is None or need <= fraction * have:
        return
    room = fraction * have
    gib = lambda b: f"{b / 2**30:.3g} GiB"  # noqa: E731  (3 digits, not 300 for t_final = 1e300)
    steps = int(round(scenario.sim.t_final / scenario.sim.dt))
    what = (f"the run's log and per-step tables would take {gib(need)} ({logged_rows(scenario):.3g} logged steps of "
            f"{scenario.network.n_agents} arms: {gib(log)}; tables of {steps:.3g} steps: {gib(tables)}), over "
            f"the {gib(room)} free")
    if dof is not None and tables < room:
        every = scenario.sim.log_every * math.ceil(log / (room - tables))
        raise ScenarioError(f"{what}; log fewer steps with --set sim.log_every={every} (or shorten sim.t_final)")
    raise ScenarioError(f"{what}; shorten sim.t_final ({scenario.sim.t_final:.3g} s is {steps:.3g} steps of sim.dt) "
                        "or raise sim.dt")


@deferred()  # the scene, MjData, the gate: Ctrl-C is held back to the end (fts_mj.interrupts)
def setup(scenario: Scenario) -> Setup:
    """Build the graphs, schedule, gate, plant and initial state of ``scenario``: the one place a
    run is made from a scenario. Its graphs, global schedule and gate come from
    :mod:`fts_mj.network.build`, as every other caller's do."""
    from fts_mj.model.scene import compile_scene

    graph, gb = build_graphs(scenario.network, seed=scenario.sim.seed)
    n_links = len(graph.edges) + len(gb.edges)
    check_log_fits(scenario, n_links=n_links, dof=None)  # before the schedule, the scene and the tables
    schedule = run_schedule(scenario)
    scene = compile_scene(scenario)
    check_log_fits(scenario, n_links=n_links, dof=scene.dof)  # before MjData, the log
    plant = make_plant(scenario, scene)
    model = make_controller_model(scenario, plant, scene)
    x, xd, vhat = initial_state(scenario, scene.dof)
    Leader(scenario, scene.dof)  # its dimension is checked before anything runs
    return Setup(scenario, graph, gb, schedule, build_gate(scenario, schedule, graph, gb), plant, model, x, xd, vhat,
                 scene)


def controller_path(scenario: Scenario) -> tuple[str, str | None]:
    """(the implementation the run uses, why it is not ``controller.implementation``, or None).

    Every law now runs as asked: the paper's kernel and the compiled plug-in laws read delayed
    and held data from their payload ring, and a law in the message form (or one numba refuses)
    runs on the per-agent law runtime, which routes every message through the channel."""
    return scenario.controller.implementation, None


def make_controller(scenario: Scenario, st: Setup, law: LawParams, *, depth: int = 1, rows: int = 1,
                    tick_log: np.ndarray | None = None):
    """(controller, compiled, note) of ``controller.law`` and ``controller.implementation``:
    ``controller(t, src, dl, x0, xd0, log, row)`` -> max |tau| runs one tick, ``controller.tau``
    its last torques (N, dof) [N m]; ``compiled`` is what the fused loop can run in its law stage
    (the paper's :class:`~fts_mj.control.compiled.CompiledFollowers`, or a compiled plug-in
    law's :class:`~fts_mj.control.runtime.CompiledTick`), else None; ``note`` why a law asked to
    run compiled runs on the Python runtime (numba refused it), else None. ``depth``: the payload
    ring's slots (:attr:`fts_mj.network.delivery.Wire.depth`), ``rows`` the log's,
    ``tick_log`` (1, 7, N, dof) the row of the last tick."""
    from fts_mj.control.compiled import CompiledFollowers
    from fts_mj.control.runtime import CompiledTick, KernelTick, LawTick, law_controller, paper_reference

    from fts_mj.control.baselines import PaperLaw
    from fts_mj.control.law import resolve_law

    impl = scenario.controller.implementation
    n, dof = np.shape(st.vhat_init)
    tick_log = np.zeros((1, 7, n, dof)) if tick_log is None else tick_log
    # the paper's law, by any name, is the one law with a hand-written kernel; a subclass of it
    # is a law of the user's (its own code must run)
    if scenario.controller.law != "paper" and resolve_law(scenario.controller.law) is not PaperLaw:
        ctrl, note = law_controller(scenario, st.graph, st.estimator_graph, st.gate, st.vhat_init, law.dt,
                                    implementation=impl, depth=depth, rows=rows, tick_log=tick_log)
        return ctrl, ctrl if isinstance(ctrl, CompiledTick) else None, note
    if len(scenario.controller.params):  # the paper's law reads [gains]: a table for it is a mistake
        raise LawError(f"controller.params {dict(scenario.controller.params)} are not parameters of controller.law = "
                       "'paper' (its gains are [gains]); set controller.law to the law they belong to")
    if impl == "compiled":
        kernel = CompiledFollowers(law, st.graph.edges, st.estimator_graph.edges, st.vhat_init, depth=depth)
        return KernelTick(kernel), kernel, None
    return LawTick(paper_reference(law, st.graph, st.estimator_graph, st.gate, st.vhat_init)), None, None


def law_source(st: Setup, xm: np.ndarray, xdm: np.ndarray, eye_q: np.ndarray, eye_M: np.ndarray) -> tuple:
    """The dynamics-source stage of the Python loop at a control tick: the controller's ``src``
    = (x, ẋ, M, h flat, ``eye_q``, ``eye_q``, ``eye_M``) for the measured ``xm``, ``xdm`` (N, dof),
    with M, h the plant's (after its ``prepare``) or the controller model's at the measured state;
    ``eye_q`` (N, dof), ``eye_M`` (N, dof, dof) the flat indices 0.. of each arm's entries."""
    M, h = st.plant.dynamics() if st.model is None else st.model.dynamics(xm, xdm)
    return (np.ascontiguousarray(xm).reshape(-1), np.ascontiguousarray(xdm).reshape(-1),
            np.ascontiguousarray(M).reshape(-1), np.ascontiguousarray(h).reshape(-1), eye_q, eye_q, eye_M)


def control_steps(scenario: Scenario) -> int:
    """Physics steps per control tick: control.period / sim.dt (1 when the period is "step")."""
    period = scenario.control.period
    return 1 if period is None else int(round(period / scenario.sim.dt))


@dataclass
class Parts:
    """One run's bundles (docs/architecture.md, "The bundles"), built from a :class:`Setup` by
    :func:`run_parts`: ``cfg`` (:class:`~fts_mj.fused.Steps`), the channel ``wire`` and ``dl``,
    the log ``out`` (``log`` (rows, 7, N, dof) and ``delivered`` (rows, E) are its arrays),
    the actuator ``act``, the law's last tick row ``tick_log`` (1, 7, N, dof), the measured
    state ``meas`` (N * dof,) x2, the ``sensors`` (or None), the torque limits ``tlim`` (dof,)
    [N m] (or None), the logged steps ``logged_k`` (rows,) and the links ``e``, ``eb``."""

    cfg: object
    wire: object
    dl: object
    log: np.ndarray
    delivered: np.ndarray
    out: object
    act: object
    tick_log: np.ndarray
    meas: tuple
    sensors: object
    tlim: np.ndarray | None
    logged_k: np.ndarray
    e: EdgeList
    eb: EdgeList


def run_parts(st: Setup) -> Parts:
    """The bundles a run of ``st`` steps through, zeroed: built here only, for :func:`run` and
    for every other driver of the same stages (:mod:`fts_mj.envs`)."""
    from fts_mj.fused import Actuator, Out, Steps
    from fts_mj.model.scene import torque_limits
    from fts_mj.model.sensors import Sensors, sensors_on
    from fts_mj.network.delivery import build_wire, new_delivery

    scenario = st.scenario
    sim = scenario.sim
    dt, n = sim.dt, scenario.network.n_agents
    steps = int(round(sim.t_final / dt))
    every = min(sim.log_every, steps)  # a huge log_every logs the first and the last step
    logged_k = np.arange(0, steps, every)
    if logged_k[-1] != steps - 1:  # the last step is always logged: final errors are final
        logged_k = np.append(logged_k, steps - 1)
    rows = len(logged_k)
    dof = st.dof
    e, eb = st.graph.edges, st.estimator_graph.edges
    same_links = eb is e  # G_B = G (the paper's reading): one delivered log serves both
    gate = st.gate
    two = bool(getattr(gate, "two_exchanges", False))  # exchange 2 (s) may be delivered otherwise than 1
    aged = hasattr(gate, "ages")  # delay or held data: the age of the data in use is logged
    hold = control_steps(scenario)
    tlim = torque_limits(scenario, dof)
    sensors = Sensors(scenario, n, dof, hold * dt) if sensors_on(scenario) else None
    # the run's bundles: constants, the channel's tables and deliveries, the log, the actuator
    cfg = Steps(steps, every, rows, hold, float(dt), float(sim.max_torque), two, same_links, aged, tlim is not None,
                sensors is not None, st.model is not None)
    wire = build_wire(gate, steps, dt, e, eb)
    dl = new_delivery(len(e.send), len(eb.send))
    log = np.zeros((rows, 7, n, dof))  # x, xd, vhat, tau, phi, psi, s (LOG_FIELDS)
    delivered = np.zeros((rows, len(e.send)), dtype=bool)
    out = Out(log, delivered, delivered if same_links else np.zeros((rows, len(eb.send)), dtype=bool),
              np.zeros((rows if two else 1, len(e.send)), dtype=bool),
              np.zeros((rows if tlim is not None else 1, n, dof)),
              np.full((rows if aged else 1, len(e.send), 2), np.nan),
              np.zeros((rows if sensors is not None else 1, n, dof)), np.zeros((rows if sensors is not None else 1, n, dof)),
              np.zeros(1, dtype=np.int64), np.zeros(1))
    act = Actuator(np.zeros(0) if tlim is None else np.ascontiguousarray(tlim, dtype=float), np.zeros((n, dof)),
                   np.zeros((n, dof)))
    tick_log = np.zeros((1, 7, n, dof))  # the controller's row of its last tick
    meas = (sensors.state.xm, sensors.state.vm) if sensors is not None else (np.zeros(n * dof), np.zeros(n * dof))
    return Parts(cfg, wire, dl, log, delivered, out, act, tick_log, meas, sensors, tlim, logged_k, e, eb)


def run(st: Setup, *, progress: Callable[[int, int], None] | None = None,
        loop: Literal["auto", "fused", "python"] = "auto") -> Run:
    """Step ``st`` to ``sim.t_final``, or until the state or torque stops being finite or
    bounded (then ``Run.error`` says where, and the trajectory ends at that step).

    ``progress(k, steps)`` is called every 1000 steps. ``loop``: "auto" takes the fused loop
    (:mod:`fts_mj.fused`, compiled, bitwise the same trajectory) when the run is eligible, else
    this module's Python loop, with a :class:`~fts_mj.fused.FusedLoopWarning` saying why when
    the compiled controller was asked for; "python" always this module's loop; "fused" raises
    :class:`ScenarioError` when the run is not eligible."""
    from fts_mj.fused import actuate, log_step, row_of
    from fts_mj.model.native import timers_off
    from fts_mj.model.plant import MujocoPlant
    from fts_mj.network.delivery import deliver

    if loop not in ("auto", "fused", "python"):
        raise ScenarioError(f"run(loop={loop!r}): use 'auto', 'fused' or 'python'")
    scenario = st.scenario
    sim = scenario.sim
    p = run_parts(st)  # the bundles (docs/architecture.md)
    cfg, wire, dl, out, act, tick_log, meas, sensors = p.cfg, p.wire, p.dl, p.out, p.act, p.tick_log, p.meas, p.sensors
    dt, n, dof, steps, every, rows, hold = cfg.dt, scenario.network.n_agents, st.dof, cfg.steps, cfg.every, cfg.rows, \
        cfg.hold
    plant, model = st.plant, st.model

    law = LawParams.from_scenario(scenario)
    plant.reset(st.x_init, st.xd_init)
    lead = Leader(scenario, dof)
    x0, xd0 = lead.x0, lead.xd0  # updated in place every tick
    control, compiled, refused = make_controller(scenario, st, law, depth=wire.depth, rows=rows, tick_log=tick_log)
    last_tau = lambda: control.tau  # noqa: E731
    extras = getattr(control, "extras", None)  # a plug-in law's logged quantities (N, names, dof), last tick
    extra_log = getattr(control, "extra_log", None)  # a compiled law's, written by its log stage
    if extra_log is None and extras is not None:
        extra_log = np.zeros((rows, *extras.shape))
    fast, note = _fused(st, loop, p, compiled=compiled, lead=lead, refused=refused)
    eye_q = np.arange(dof * n, dtype=np.intp).reshape(n, dof)
    eye_M = np.arange(dof * dof * n, dtype=np.intp).reshape(n, dof, dof)
    limit = sim.max_torque
    error: DivergenceError | LawError | None = None
    # MuJoCo's warnings (a NaN or huge value in qacc, ctrl...) are caught as they are raised,
    # so the run stops at the step of the blow-up instead of running on from a reset state
    watch = getattr(plant, "watch_warnings", None)
    # numba's compile is kept out of the loop's time: the fused chunk is compiled (or loaded
    # from numba's cache) before the clock starts; the Python loop's stages compile at their
    # first call, and that time is taken out of the wall time (numba's compile events)
    compile_s = fast.prepare()[1] if fast is not None else 0.0
    compiling = _CompileTimer()
    wall0 = _time.perf_counter()
    peak_max = 0.0
    k = 0
    # MuJoCo's profiling timers off while the loop runs: a run never reads d.timer, and their
    # clock reads are 15-20 % of a small scene's step (fts_mj.model.native.timers_off)
    timers = timers_off() if isinstance(plant, MujocoPlant) else contextlib.nullcontext()
    with (watch() if watch is not None else contextlib.nullcontext([])) as alarms, compiling, timers:
        if fast is not None:  # the same steps, compiled; then the Python loop below runs zero times
            try:
                error, k, _, peak_max = fast.run(
                    progress, alarms, lambda t: _divergence(t, fast.last_tau(), *plant.state(), limit))
            except Exception as exc:  # raised by a plug-in law's compiled code: that law's failed run
                if compiled is None or not hasattr(compiled, "raised"):
                    raise
                control.raised(exc)
                k, peak_max = int(round(control.time / dt)), float(out.peak[0])
        for k in (range(steps) if fast is None else ()):
            t = k * dt
            plant.prepare()
            if alarms:  # mj_step1 found a bad position or velocity: the state is not usable
                error = plant.warning_error(alarms[0], t)
                break
            row = row_of(k, every, steps, rows)
            x, xd = plant.state()
            true = (np.ascontiguousarray(x).reshape(-1), np.ascontiguousarray(xd).reshape(-1), eye_q, eye_q)
            if k % hold == 0:  # a control tick: measure, deliver, run the law, the actuator
                xm, xdm = (x, xd) if sensors is None else sensors.measure(x, xd)
                src = law_source(st, xm, xdm, eye_q, eye_M)
                lead.at(t)
                deliver(k, wire, dl)
                peak = control(t, src, dl, x0, xd0, tick_log, 0)
                if not peak <= limit:
                    error = _divergence(t, last_tau(), x, xd, limit)
                    if row >= 0:  # the failing tick's row, its state sound, with the torque it asked for
                        tau = np.ascontiguousarray(last_tau(), dtype=float)
                        log_step(row, k, true, meas, tick_log[0], tau, tau, cfg, out, dl, wire)
                        if extra_log is not None:
                            extra_log[row] = extras
                    break
                applied = actuate(np.ascontiguousarray(last_tau(), dtype=float), act)
                if applied > peak_max:  # Run.max_abs_torque: what the motors delivered
                    peak_max = applied
            if row >= 0:
                log_step(row, k, true, meas, tick_log[0], act.tau_out, act.tau_cmd, cfg, out, dl, wire)
                if extra_log is not None:
                    extra_log[row] = extras
            plant.apply(act.tau_out)
            if alarms:  # mj_step2 found a bad control or acceleration at this step
                error = plant.warning_error(alarms[0], t)
                break
            if progress is not None and k % 1000 == 0:
                progress(k, steps)
    failure = control.failure
    if failure is not None:  # a plug-in law raised, exited or returned NaN: its message, its partial run
        error = failure
    warnings: list[str] = list(alarms)
    wall = _time.perf_counter() - wall0 - compiling.seconds
    compile_s += compiling.seconds
    if progress is not None:
        progress(steps if error is None else k, steps)
    done = k + 1 if error is None else k  # steps whose torque was applied
    logged = int(out.count[0])  # the failing tick's row is logged too when its state was sound
    traj = run_trajectory(st, p, logged, lead, control=control, extra_log=extra_log)
    peaks = getattr(plant, "constraint_peak", None)
    return Run(traj, done, wall, float(peak_max), error, warnings, None if peaks is None else peaks.copy(),
               loop="python" if fast is None else "fused", loop_note=note, compile_s=compile_s,
               stages=None if fast is None else fast.stages)


class _CompileTimer:
    """A context that sums the seconds [s] numba spends compiling inside it (its
    ``numba:compile`` events, outermost only; loading from numba's cache is not one)."""

    seconds = 0.0

    def __enter__(self):
        from numba.core import event

        self._listener = event.TimingListener()
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc):
        from numba.core import event

        event.unregister("numba:compile", self._listener)
        self.seconds = self._listener.duration if self._listener.done else 0.0
        return False


def run_trajectory(st: Setup, p: Parts, logged: int, lead: Leader, *, control=None,
                   extra_log: np.ndarray | None = None) -> Trajectory:
    """The :class:`~fts_mj.trajectory.Trajectory` of the first ``logged`` rows of ``p``'s log
    (views, no copy): the leader's series at the logged times, the schedule, the delivered masks,
    exchange 2's, the ages, the commanded and measured states where the run logs them; the
    quantities ``control.absent`` names are None, a plug-in law's ``extra_log`` its columns."""
    out, cfg = p.out, p.cfg
    traj = _trajectory(p.log[:logged], p.logged_k[:logged] * cfg.dt, lead, p.e, p.eb, p.delivered[:logged],
                       out.delivered_b[:logged], st.schedule)
    if cfg.two:
        traj.delivered_s = out.delivered_s[:logged]
    for name in getattr(control, "absent", ()):  # φ, ψ, s are the paper's law's log: a law without them has none
        setattr(traj, name, None)
    if extra_log is not None:
        traj.law = {f"law_{name}": extra_log[:logged, :, c] for c, name in enumerate(control.log_names)}
    if cfg.aged:
        traj.age = out.age[:logged]
    if p.tlim is not None:
        traj.tau_command = out.cmd_log[:logged]
    if p.sensors is not None:
        traj.x_measured, traj.xd_measured = out.xm_log[:logged], out.xdm_log[:logged]
    return traj


def _fused(st: Setup, loop: str, p: Parts, *, compiled, lead, refused: str | None = None):
    """(the run's :class:`~fts_mj.fused.FusedLoop` or None, why not or None), as ``loop`` asks.
    ``p``: the run's bundles (:func:`run_parts`); ``lead``: the run's :class:`Leader`.
    ``compiled``: what the fused loop's law stage runs (the paper's
    :class:`~fts_mj.control.compiled.CompiledFollowers` or a compiled plug-in law's
    :class:`~fts_mj.control.runtime.CompiledTick`), or None: the law runs in Python.
    ``refused``: why numba refused a plug-in law asked to run compiled, or None."""
    if loop == "python":
        return None, refused
    from fts_mj.control.compiled import TAU, CompiledFollowers
    from fts_mj.fused import FusedLoop, FusedLoopWarning, LawData, fallback_reason

    model = st.model
    impl = st.scenario.controller.implementation
    why = fallback_reason(st, model=model)
    if why is None and compiled is None:
        if refused is None:  # a law in the message form: the user chose Python, no warning
            impl = "law runtime"
            why = (f"controller.law = {st.scenario.controller.law!r} is written in the message form (it runs on the "
                   "per-agent law runtime)")
        else:
            why = f"controller.law = {st.scenario.controller.law!r} runs on the Python runtime: {refused}"
    if why is not None:
        if loop == "fused":
            raise ScenarioError(f"the fused loop does not cover this run: {why}")
        # the reference is slow on purpose and an analytic plant is not MuJoCo at all: only a
        # run that could have been fast hears about it
        if impl == "compiled" and st.scenario.plant.kind == "mujoco":
            import warnings

            warnings.warn(FusedLoopWarning(f"this run takes the Python loop (same numbers, slower), not the fused "
                                           f"loop: {why}"), stacklevel=3)
        return None, why
    if isinstance(compiled, CompiledFollowers):
        law = LawData(compiled.P, compiled.net, compiled.work, compiled.heard_prev, compiled.ring, p.tick_log,
                      compiled.work[TAU])
        plugin = None
    else:  # a compiled plug-in law: its stage in the chunk (fts_mj.fused.chunk_for)
        law, plugin = compiled.part, (compiled.law.stage, compiled.law.digest)
    return FusedLoop(st, cfg=p.cfg, wire=p.wire, dl=p.dl, law=law, out=p.out, act=p.act, lead=lead,
                     sensors=p.sensors, model=model, plugin=plugin), None


def _trajectory(log: np.ndarray, t: np.ndarray, lead, e: EdgeList, eb: EdgeList, delivered: np.ndarray,
                delivered_b: np.ndarray, schedule: Schedule) -> Trajectory:
    f = {name: log[:, c] for c, name in enumerate(LOG_FIELDS)}  # views: no second copy of the log
    x0, xd0 = lead.series(t)
    # schedule_up is a function of time: tabulated here at the logged t = k dt, the same
    # comparisons the gate makes (Schedule.communicating_at), so no step of the loop logs it
    return Trajectory(t=t, x0=x0, xd0=xd0,
                      communicating=delivered.any(axis=1), schedule_up=schedule.communicating_at(t), **f,
                      links=np.stack([e.send, e.recv], axis=1).astype(np.int64), link_weights=e.weight.copy(),
                      delivered=delivered,
                      estimator_links=np.stack([eb.send, eb.recv], axis=1).astype(np.int64),
                      estimator_link_weights=eb.weight.copy(), estimator_delivered=delivered_b)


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
