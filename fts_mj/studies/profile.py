"""Where a closed-loop step's time goes: `fts-mj bench --profile`.

Three measurements of one set-up run, each on a loaded machine made robust by medians and
best-of-N:

* **the stages, in the run itself.** The fused chunk (:mod:`fts_mj.fused`) is recompiled with
  every stage wrapped in a timer: the CPU's cycle counter (``llvm.readcyclecounter``, a few ns)
  read before and after ``mj_step1``, ``mj_step2``, the rest of the two physics halves (warning
  counters, h, ctrl, the constraint peak), the channel's :func:`~fts_mj.network.delivery.deliver`,
  the law's tick, the actuator, the log; the step's own loop is what is left of the time between
  two steps. The chunk's body and stages are the run's own (the wrappers replace the globals
  its code reads, :func:`_with_globals`), so it steps the run's motion; each stage's
  figure is its **median** over the run's steps, which a preemption by another process does not
  move.
* **MuJoCo alone on the same motion.** The run's torques replayed through ``mj_step`` (MuJoCo's
  whole step) and through ``mj_step1`` + ``mj_step2`` (the split the closed loop needs: the law
  reads M and ``qfrc_bias`` of the current state, :mod:`fts_mj.model.native`), both called from
  compiled code and timed per step with the same counter; and ``mj_step(m, d, nstep)`` from
  Python as the benchmark times it (CPU time, best of N).
* **the law's tick, taken apart** by subtraction: the kernel
  :func:`fts_mj.control.compiled.tick` ticked on the run's last state in a compiled loop, and the
  same kernel with its fractional powers replaced by a multiplication (``sig`` and ``dsig``
  linear): the difference is what the powers cost; the number of powers a tick takes is counted
  from the links.

From these, :func:`limit` states the bound: a closed loop has to do MuJoCo's split step and the
law's arithmetic, so closed / native cannot exceed mj_step / (mj_step1 + mj_step2 + tick).
"""
from __future__ import annotations

import time

import numpy as np
from numba import carray, types

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source
from numba.core import cgutils
from numba.extending import intrinsic

from fts_mj.model.native import as_ptr, mj_step, mj_step1, mj_step2

# the timer slots: one per stage (median per step over the steps the stage ran at)
STAGES = ("mj_step1", "physics_first_rest", "sources", "deliver", "law_tick", "actuate", "log",
          "mj_step2", "physics_second_rest")
_START = len(STAGES)  # the counter at the start of each step (a step's time is the next start minus it)
_WIDTH = _START + 1


@intrinsic
def clock(typingctx):
    """Inside compiled code: the CPU's cycle counter (``llvm.readcyclecounter``, the TSC on x86) [cycles]."""
    sig = types.int64()

    def codegen(context, builder, signature, args):
        import llvmlite.ir as ir

        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])

    return sig, codegen


# clock_gettime(CLOCK_THREAD_CPUTIME_ID): this thread's CPU time, a system call (a few hundred
# ns), for scenes whose step is long enough that another process's time slice lands inside most
# steps (a median of wall-clock cycles then no longer filters it out)
_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.voidptr))
_THREAD_CPUTIME = 3
LONG_STEP_US = 200.0  # steps at least this long [us] are timed in CPU time, shorter ones in cycles


@njit(inline="always")
def cpu_clock():
    """Inside compiled code: this thread's CPU time [ns] (clock_gettime(CLOCK_THREAD_CPUTIME_ID))."""
    ts = np.zeros(2, dtype=np.int64)
    _clock_gettime(_THREAD_CPUTIME, ts.ctypes.data)
    return ts[0] * 1_000_000_000 + ts[1]


@intrinsic
def _int64_ptr(typingctx, address):
    sig = types.CPointer(types.int64)(address)

    def codegen(context, builder, signature, args):
        import llvmlite.ir as ir

        return builder.inttoptr(args[0], ir.PointerType(ir.IntType(64)))

    return sig, codegen


@njit
def _read_clock():
    return clock()


def cycles_per_us(seconds: float = 0.05) -> float:
    """The cycle counter's rate [cycles/us], against ``time.perf_counter`` over ``seconds``."""
    _read_clock()
    t0, c0 = time.perf_counter(), _read_clock()
    while time.perf_counter() - t0 < seconds:
        pass
    return (_read_clock() - c0) / ((time.perf_counter() - t0) * 1e6)


def timer(long_steps: bool):
    """(the compiled clock, its ticks per us): the cycle counter, or this thread's CPU time for
    ``long_steps`` (see :data:`LONG_STEP_US`)."""
    return (cpu_clock, 1000.0) if long_steps else (clock, cycles_per_us())


def _timed(fn, slot: int, nargs: int, address: int, rows: int, *, step: bool = False, result: bool = True,
           clock=clock):
    """``fn`` (a compiled function of ``nargs`` arguments) wrapped so that its cycles are added to
    column ``slot`` of the current step's row of the (rows, _WIDTH) int64 buffer at ``address``
    (row 0 column 0 holds the current step's row). ``step``: this call opens a step (the row
    advances and the step's start is recorded)."""
    names = ", ".join(f"a{i}" for i in range(nargs))
    body = ["    buf = carray(_int64_ptr(ADDRESS), (ROWS, WIDTH))"]
    if step:
        body += ["    row = buf[0, 0] + 1", "    buf[0, 0] = row", "    t0 = clock()", "    buf[row, START] = t0"]
    else:
        body += ["    row = buf[0, 0]", "    t0 = clock()"]
    body += [f"    r = fn({names})" if result else f"    fn({names})", "    buf[row, SLOT] += clock() - t0"]
    body += ["    return r"] if result else []
    src = f"def timed({names}):\n" + "\n".join(body) + "\n"
    ns = {"fn": fn, "clock": clock, "carray": carray, "_int64_ptr": _int64_ptr, "ADDRESS": address, "ROWS": rows,
          "WIDTH": _WIDTH, "SLOT": slot, "START": _START}
    exec(src, ns)  # a wrapper of fixed arity: numba compiles no *args through an inlined call
    return njit(inline="always")(ns["timed"])


def _with_globals(fn, name: str, **globals_):
    """A copy of the Python function ``fn`` (or a dispatcher's ``py_func``) named ``name`` whose
    globals ``globals_`` are replaced: the same body around the timed stages."""
    import types as _types

    f = getattr(fn, "py_func", fn)
    g = dict(f.__globals__)
    g.update(globals_)
    copy = _types.FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__)
    copy.__qualname__ = name
    return copy


def instrumented_chunk(buf: np.ndarray, clock=clock, plugin=None, *, implicit: bool = False):
    """The fused chunk with each stage timed into ``buf`` ((steps + 2, _WIDTH) int64, zeroed: row
    0 the cursor, row 1 + k step k's ticks of ``clock`` per stage). Compiled for this buffer (its
    address is a constant of the code): not cached, a few seconds. ``plugin``: a compiled
    plug-in law's (stage, digest) (:attr:`fts_mj.fused.FusedLoop.plugin`), whose stage and log
    stage take the paper's law's places, as in its own chunk; else the paper's law stage as the
    serial chunk inlines it (:func:`fts_mj.fused.paper_stage`, with the implicit solver only when
    ``implicit``)."""
    from fts_mj import fused
    from fts_mj.control.plugin import log_extras
    from fts_mj.model import native

    a, rows = int(buf.ctypes.data), buf.shape[0]
    s = {name: i for i, name in enumerate(STAGES)}
    step1 = _timed(native.mj_step1, s["mj_step1"], 2, a, rows, result=False, clock=clock)
    step2 = _timed(native.mj_step2, s["mj_step2"], 2, a, rows, result=False, clock=clock)
    first = njit(inline="always")(_with_globals(fused.physics_first, "physics_first_timed",
                                                     mj_step1=step1))
    second = njit(inline="always")(_with_globals(fused.physics_second, "physics_second_timed",
                                                       mj_step2=step2))
    # the rest of a half is the half's cycles minus MuJoCo's: timed whole into its own slot
    # and subtracted when the buffer is read (rest = slot - mj_step)
    g = dict(
        physics_first=_timed(first, s["physics_first_rest"], 7, a, rows, step=True, clock=clock),
        physics_second=_timed(second, s["physics_second_rest"], 6, a, rows, clock=clock),
        sense=_timed(fused.sense, s["sources"], 5, a, rows, result=False, clock=clock),
        dynamics=_timed(fused.dynamics, s["sources"], 6, a, rows, result=False, clock=clock),
        deliver=_timed(fused.deliver, s["deliver"], 3, a, rows, result=False, clock=clock),
        law_tick=_timed(fused.paper_stage(implicit) if plugin is None else plugin[0], s["law_tick"], 6, a, rows,
                        clock=clock),
        actuate=_timed(fused.actuate, s["actuate"], 2, a, rows, clock=clock),
        log_step=_timed(fused.log_step, s["log"], 11, a, rows, result=False, clock=clock),
        law_log=_timed(fused.law_log if plugin is None else log_extras, s["log"], 2, a, rows, result=False,
                       clock=clock),
    )
    # numba's error model as the paper's production chunk has it (fts_mj.fused.chunk_for)
    return njit(_with_globals(fused._chunk, "chunk_timed", **g), error_model="numpy")


def _median_us(col: np.ndarray, rate: float) -> float:
    ran = col[col > 0]
    return float(np.median(ran)) / rate if len(ran) else 0.0


def stage_profile(st, *, repeats: int = 3) -> dict:
    """The stages of the set-up run ``st`` timed inside its fused loop [us]: each stage's median
    over the steps it ran at (``per_tick``: the control-tick stages, once per ``control.period``)
    and per step (``per_step``: the tick stages spread over the steps of a period), the step's
    own loop (a step's median time minus its stages' medians), the median step, the best of
    ``repeats`` runs each. Also ``uninstrumented_us``: the plain run's CPU time per step (the
    whole ``run()`` call, its set-up and trajectory included, best of ``repeats``), beside which
    the median step shows what the timers add."""
    import numba

    from fts_mj import fused
    from fts_mj.simulation import run

    steps = int(round(st.scenario.sim.t_final / st.scenario.sim.dt))
    buf = np.zeros((steps + 2, _WIDTH), dtype=np.int64)
    clk, rate = timer(long_steps(st))
    made: dict = {}

    def chunk(stages=frozenset(), law=None, *, threaded=False):  # in fts_mj.fused.chunk_for's place
        if "chunk" not in made:  # the run's law is known here: the paper's, or a plug-in's stage
            made["chunk"] = instrumented_chunk(buf, clk, law, implicit="implicit" in stages)
        return made["chunk"]
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # the serial chunk, the one the timers wrap (a team's threaded tick is apart)
    saved = fused.chunk_for
    best: dict | None = None
    plain = np.inf
    try:
        run(st)  # the plain loop loaded
        for _ in range(repeats):
            c0 = time.process_time()
            r = run(st)
            plain = min(plain, (time.process_time() - c0) / r.steps_done * 1e6)
            fused.chunk_for = chunk  # the run's FusedLoop asks fused.chunk_for for its chunk
            buf[:] = 0
            try:
                r = run(st)
            finally:
                fused.chunk_for = saved
            if r.error is not None:
                raise RuntimeError(f"the profiled run failed: {r.error}")
            got = _read(buf, steps, rate, st)
            if best is None or got["step_us"] < best["step_us"]:
                best = got
    finally:
        fused.chunk_for = saved
        numba.set_num_threads(threads)
    best["uninstrumented_us"] = plain
    return best


def _read(buf: np.ndarray, steps: int, rate: float, st) -> dict:
    rows = buf[1:steps + 1]
    col = {name: rows[:, i].astype(float) for i, name in enumerate(STAGES)}
    col["physics_first_rest"] = col["physics_first_rest"] - col["mj_step1"]
    col["physics_second_rest"] = col["physics_second_rest"] - col["mj_step2"]
    hold = round(st.scenario.control.period / st.scenario.sim.dt) if st.scenario.control.period else 1
    tick_stages = ("sources", "deliver", "law_tick", "actuate")
    per_tick = {k: _median_us(col[k], rate) for k in STAGES}
    per_step = {k: v / hold if k in tick_stages else v for k, v in per_tick.items()}
    step = np.diff(rows[:, _START]).astype(float) / rate
    step_us = float(np.median(step))
    loop = step_us - sum(per_step.values())
    return {"per_tick_us": per_tick, "per_step_us": {**per_step, "loop": loop}, "step_us": step_us,
            "steps": steps, "physics_steps_per_tick": hold}


# ---- MuJoCo alone, through the run's motion ----
def _replay_loop(clock):
    """Step the data at ``da`` through ``controls`` (steps, nu): whole ``mj_step`` or the split
    ``mj_step1`` + ``mj_step2`` (``split``); each step's ticks of ``clock`` into ``out`` (steps,)."""
    @njit
    def replay(ma, da, controls, ctrl, split, out):
        m = as_ptr(ma)
        d = as_ptr(da)
        for k in range(controls.shape[0]):
            for a in range(ctrl.shape[0]):
                ctrl[a] = controls[k, a]
            t0 = clock()
            if split:
                mj_step1(m, d)
                mj_step2(m, d)
            else:
                mj_step(m, d)
            out[k] = clock() - t0
    return replay


def mujoco_profile(st, tau: np.ndarray, *, repeats: int = 3) -> dict:
    """MuJoCo's own step through the motion of the run of ``st`` whose delivered torques were
    ``tau`` (steps, N, dof) [N m], from the run's initial state [us per step]: ``mj_step`` and
    ``mj_step1`` + ``mj_step2`` called from compiled code (median per step, best of ``repeats``
    runs, interleaved; the split and ``mj_step_timers_off`` with MuJoCo's profiling timers off,
    as a run steps, :func:`fts_mj.model.native.timers_off`), and ``mj_step(m, d, nstep)`` called once from Python on the same
    replay's first state and held torques (CPU time per step, best of ``repeats``: the
    benchmark's native figure)."""
    import contextlib

    import mujoco

    from fts_mj.model.native import addresses, timers_off
    from fts_mj.studies.bench import native_us_per_step

    m, sc = st.plant.model, st.scene
    gear = np.where(sc.gear == 0, 1.0, sc.gear).ravel()
    ctrl = np.zeros((len(tau), m.nu))
    ctrl[:, sc.actuator_id.ravel()] = tau.reshape(len(tau), -1) / gear
    clk, rate = timer(long_steps(st))
    replay = _replay_loop(clk)
    d = mujoco.MjData(m)
    out = np.zeros(len(tau), dtype=np.int64)
    best = {"mj_step": np.inf, "mj_step_timers_off": np.inf, "mj_step1_step2": np.inf, "mj_step_nstep_python": np.inf}
    for _ in range(repeats):
        for name in ("mj_step", "mj_step_timers_off", "mj_step1_step2"):
            mujoco.mj_resetData(m, d)
            d.qpos[sc.qpos_adr] = st.x_init
            d.qvel[sc.dof_adr] = st.xd_init
            # the split as a run steps it, MuJoCo's profiling timers off (simulation.run's timers_off)
            with contextlib.nullcontext() if name == "mj_step" else timers_off():
                replay(*addresses(m, d), ctrl, d.ctrl, name == "mj_step1_step2", out)
            best[name] = min(best[name], float(np.median(out)) / rate)
        c0 = time.process_time()
        native_us_per_step(st, len(tau))
        best["mj_step_nstep_python"] = min(best["mj_step_nstep_python"], (time.process_time() - c0) / len(tau) * 1e6)
    return best


# ---- the law's tick, taken apart ----
@njit(inline="always")
def _sig_dsig_linear(z, p, delta, cdelta, floor, dfloor):
    return z * p, p  # no power: what the tick costs without them


@njit(inline="always")
def _sigc_linear(z, p, delta, cdelta):
    return z * p


def _tick_variants(implicit: bool):
    """The paper's kernel as the serial chunk inlines it (taken from
    :func:`fts_mj.fused.paper_stage`, the implicit solver bound to a no-op unless ``implicit``),
    and the same kernel with its powers replaced by a multiplication."""
    import types as _types

    from fts_mj.fused import paper_stage

    kernel = paper_stage(implicit).py_func.__globals__["tick"]  # the one the chunk inlines
    body = kernel.py_func
    g = dict(body.__globals__)
    g.update(sig_dsig1=_sig_dsig_linear, sigc1=_sigc_linear)
    fn = _types.FunctionType(body.__code__, g, "tick_without_powers")
    fn.__qualname__ = "tick_without_powers"
    return kernel, njit(inline="always")(fn)


def _tick_loop(kernel, clock=clock):
    @njit(error_model="numpy")  # the chunk's error model (fts_mj.fused.chunk_for)
    def loop(count, src, net, dl, ring, x0, xd0, P, work, heard, log, out):
        for k in range(count):
            t0 = clock()
            kernel(src, net, dl, ring, x0, xd0, P, work, heard, log, -1)
            out[k] = clock() - t0
    return loop


@njit
def _pow_loop(z, p, out):
    s = 0.0
    t0 = clock()
    for k in range(z.shape[0]):
        s += abs(z[k]) ** p
    out[0] = clock() - t0
    return s


def law_profile(st, ticks: int = 2000, *, repeats: int = 3) -> dict:
    """The law's kernel on the plant's state after the run of ``st`` (every link up), in a
    compiled loop of ``ticks`` ticks, median per tick [us], best of ``repeats`` (at least 7,
    the two kernels interleaved): as it is
    (``tick_us``), with its fractional powers replaced by a multiplication
    (``tick_without_powers_us``), their difference (``powers_us``); ``powers_per_tick`` the
    powers it takes (the position and s differences per link and joint, a link whose reverse
    reads the same data sharing its power, and one per joint for the estimator) and
    ``pow_ns`` a fractional power's cost in a loop of them [ns]."""
    from fts_mj.control.compiled import CompiledFollowers
    from fts_mj.control.params import Discretization, LawParams
    from fts_mj.network.delivery import new_delivery

    e, eb = st.graph.edges, st.estimator_graph.edges
    P = LawParams.from_scenario(st.scenario)
    c = CompiledFollowers(P, e, eb, st.vhat_init)
    st.plant.prepare()
    xs, vs, Ms, hs, qidx, didx, Midx = st.plant.buffers()
    qidx, didx, Midx = (np.ascontiguousarray(a, dtype=np.int64) for a in (qidx, didx, Midx))
    dl = new_delivery(len(e.send), len(eb.send))
    for mk in (dl.mask, dl.bmask, dl.smask):
        mk[:] = True
    n, dof = qidx.shape
    lead = np.zeros(dof), np.full(dof, 0.1)
    log = np.zeros((1, 7, n, dof))
    clk, rate = timer(long_steps(st))
    out = np.zeros(ticks, dtype=np.int64)
    implicit = P.discretization == int(Discretization.IMPLICIT)
    kernels = {name: _tick_loop(k, clk) for name, k in zip(("tick_us", "tick_without_powers_us"),
                                                            _tick_variants(implicit))}
    best = {k: np.inf for k in kernels}
    # at least 7 interleaved rounds: the powers are a difference of two timings, and one of
    # them taken in a slow stretch of a shared machine once read 0.21 us for 28 powers of ~45 ns each
    for _ in range(max(repeats, 7)):
        for name, loop in kernels.items():
            work = c.work.copy()
            loop(ticks, (xs, vs, Ms, hs, qidx, didx, Midx), c.net, dl, c.ring, *lead, c.P, work,
                 c.heard_prev.copy(), log, out)
            best[name] = min(best[name], float(np.median(out)) / rate)
    twins = c.net[6]
    shared = int(np.sum(twins >= 0) // 2)  # each pair of reverse links takes one power
    explicit = P.discretization != int(Discretization.IMPLICIT)
    powers = (len(e.send) - shared) * dof * (2 if explicit else 1) + n * dof
    z = np.random.default_rng(0).uniform(1e-6, 1.0, 100_000)
    pw = np.zeros(1, dtype=np.int64)
    pow_ns = np.inf
    for _ in range(repeats):
        _pow_loop(z, P.alpha, pw)
        pow_ns = min(pow_ns, pw[0] / rate * 1e3 / len(z))
    return {**best, "powers_us": best["tick_us"] - best["tick_without_powers_us"], "powers_per_tick": powers,
            "pow_ns": pow_ns, "links": len(e.send), "n_agents": n, "dof": dof}


def long_steps(st) -> bool:
    """Whether the set-up run ``st``'s steps are timed in CPU time: MuJoCo's step on its scene
    (:func:`~fts_mj.studies.bench.native_us_per_step`, 50 steps) at least :data:`LONG_STEP_US`."""
    from fts_mj.studies.bench import native_us_per_step

    return native_us_per_step(st, 50) >= LONG_STEP_US


def limit(mj: dict, law: dict, stages: dict) -> dict:
    """The bound on closed / native the profiles give: a closed loop does MuJoCo's split step
    and the law's tick at least, so closed / native <= mj_step / (mj_step1 + mj_step2 + tick per
    physics step). MuJoCo's are medians per step on the run's motion (the split timed as one: a
    sum of the halves' medians would understate a step whose cost varies with the motion); the
    tick is its median inside the run (the run's own deliveries and states). ``without_powers``:
    the bound if the tick's powers (:func:`law_profile`'s difference) cost nothing;
    ``bound_timers_off``: the same against MuJoCo's step with its profiling timers off too (the
    split is timed so, as a run steps);
    ``measured``: native over the instrumented run's median step, and ``loop_overhead_us`` what
    that step spends outside MuJoCo's halves and the law."""
    per_step = stages["per_step_us"]
    split = mj["mj_step1_step2"]
    tick = per_step["law_tick"]
    native = mj["mj_step"]
    powers = max(law["powers_us"], 0.0) / stages["physics_steps_per_tick"]
    return {"native_us": native, "split_us": split, "law_per_step_us": tick,
            "bound": native / (split + tick),
            "native_timers_off_us": mj["mj_step_timers_off"],
            "bound_timers_off": mj["mj_step_timers_off"] / (split + tick),
            "without_powers": native / (split + tick - powers),
            "measured": native / stages["step_us"],
            "loop_overhead_us": stages["step_us"] - per_step["mj_step1"] - per_step["mj_step2"] - per_step["law_tick"]}


def profile_run(st, *, repeats: int = 3) -> dict:
    """Every profile of the set-up run ``st`` (:func:`stage_profile`, :func:`mujoco_profile` on its
    motion, :func:`law_profile`) and their :func:`limit`."""
    from fts_mj.simulation import run

    r = run(st)
    if r.error is not None:
        raise RuntimeError(f"the profiled run failed: {r.error}")
    steps = r.steps_done
    tau = _every_step_tau(st, r)
    stages = stage_profile(st, repeats=repeats)
    mj = mujoco_profile(st, tau[:steps], repeats=repeats)
    law = law_profile(st, repeats=repeats)
    return {"n_agents": st.scenario.network.n_agents, "dof": st.dof, "steps": steps, "stages": stages,
            "mujoco": mj, "law": law, "limit": limit(mj, law, stages)}


def _every_step_tau(st, r) -> np.ndarray:
    """The delivered torques (steps, N, dof) [N m] of run ``r``: its log when every step is
    logged, else a rerun that logs every step."""
    if st.scenario.sim.log_every == 1:
        return r.trajectory.tau
    from fts_mj.simulation import run, setup

    return run(setup(st.scenario.replace({"sim.log_every": 1}))).trajectory.tau


def profile_cases(*, repeats: int = 3, quick: bool = False) -> dict:
    """The three cases of issue 25's targets: the paper's scenario, a ring of 1024 arms
    (random initial states), the four Jacos; the profile of each (:func:`profile_run`)."""
    import warnings

    from fts_mj.errors import TheoryWarning
    from fts_mj.scenario import load_scenario
    from fts_mj.simulation import setup
    from fts_mj.studies.bench import _short, ring_scenario

    paper = load_scenario()
    cases = {"paper": _short(paper, 3.0 if quick else paper.sim.t_final),
             "ring_1024": ring_scenario(paper, 1024, 0.05 if quick else 0.2),
             # as the benchmark times it: every step logged (its replay needs every step's torque)
             "jaco": _short(load_scenario("jaco"), 0.2 if quick else 1.0, **{"sim.log_every": 1})}
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TheoryWarning)
        for name, sc in cases.items():
            out[name] = profile_run(setup(sc), repeats=repeats)
    return out
