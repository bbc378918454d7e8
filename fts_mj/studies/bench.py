"""Benchmark: fts-mj against MuJoCo's own stepping and against an adaptive ODE solver.

Prints one JSON object (see :func:`run_benchmark`). Ratios are measured side by side in
one process, interleaved and repeated, because shared machines are noisy: each figure is
the best (least disturbed) of ``repeats`` measurements.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source


def _short(scenario, t_final: float, **over):
    return scenario.replace({"sim.t_final": t_final, "schedule.clip_to_run": True, **over})


def native_us_per_step(st, steps: int, *, timers: bool = True) -> float:
    """``mj_step(m, d, nstep=steps)`` on the set-up run ``st``'s scene [us/step]: MuJoCo's own
    loop, the ceiling of any closed loop. It starts from the run's initial state with each
    motor holding the torque that cancels qfrc_bias there (so the arms stay near where the
    closed loop keeps them: contacts, limits and friction cost what they cost in the run).
    ``timers``: MuJoCo as the bindings leave it, its profiling timers on (the figure a user's
    ``mj_step`` gives); False: inside :func:`fts_mj.model.native.timers_off`, as a run steps."""
    import contextlib

    import mujoco

    from fts_mj.model.native import timers_off

    m, sc = st.plant.model, st.scene
    d = mujoco.MjData(m)
    d.qpos[sc.qpos_adr] = st.x_init
    d.qvel[sc.dof_adr] = st.xd_init
    mujoco.mj_forward(m, d)
    d.ctrl[sc.actuator_id] = d.qfrc_bias[sc.dof_adr] / np.where(sc.gear == 0, 1.0, sc.gear)
    with contextlib.nullcontext() if timers else timers_off():
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=steps)
        return (time.perf_counter() - t0) / steps * 1e6


def replay_us_per_step(st, tau: np.ndarray, *, timers: bool = True) -> float:
    """MuJoCo's own ``mj_step`` (called from compiled code, no Python per step) through the
    motion of a closed-loop run: from the run's initial state, with the torques ``tau``
    (steps, N, dof) [N m] it applied at each step [us/step]. The fair native figure where the
    cost of a step depends on the motion (contacts, friction loss and limits: the Jaco),
    which a held pose does not show. ``timers`` as :func:`native_us_per_step`."""
    import contextlib

    import mujoco

    from fts_mj.model.native import replay, timers_off

    m, sc = st.plant.model, st.scene
    ctrl = np.zeros((len(tau), m.nu))
    ctrl[:, sc.actuator_id.ravel()] = tau.reshape(len(tau), -1) / np.where(sc.gear == 0, 1.0, sc.gear).ravel()
    d = mujoco.MjData(m)
    d.qpos[sc.qpos_adr] = st.x_init
    d.qvel[sc.dof_adr] = st.xd_init
    replay(m, d, ctrl[:2])  # load the compiled loop before timing
    mujoco.mj_resetData(m, d)
    d.qpos[sc.qpos_adr] = st.x_init
    d.qvel[sc.dof_adr] = st.xd_init
    with contextlib.nullcontext() if timers else timers_off():
        t0 = time.perf_counter()
        replay(m, d, ctrl)
        return (time.perf_counter() - t0) / len(tau) * 1e6


_TICK_LOOPS: dict = {}


def _ticks(implicit: bool):
    """A compiled loop ``loop(count, *tick_args)`` that ticks the paper's law ``count`` times as
    the serial chunk inlines it (:func:`fts_mj.fused.paper_stage`, its solver bound to a no-op
    unless ``implicit``), under the chunk's error model: the same code the chunk runs (timed
    in one process, numba's default model and the kernel with its solver inlined took 2.79 us
    a tick where this took 2.15). Not cached on disk; one per process."""
    if implicit not in _TICK_LOOPS:
        from fts_mj.fused import paper_stage

        stage = paper_stage(implicit)

        @njit(error_model="numpy")  # the chunk's error model (fts_mj.fused.chunk_for)
        def loop(count, src, net, dl, ring, x0, xd0, P, work, heard, log, law):
            for _ in range(count):
                stage(src, dl, x0, xd0, law, 0.0)

        _TICK_LOOPS[implicit] = loop
    return _TICK_LOOPS[implicit]


def tick_args(st) -> tuple:
    """The arguments of :func:`fts_mj.control.compiled.tick` for the set-up run ``st``: the
    plant's buffers at the initial state, the law's state, every link up, the leader at rest
    with velocity 0.1 rad/s per joint, a one-row log (shapes as the fused loop passes them)."""
    from fts_mj.control.compiled import CompiledFollowers
    from fts_mj.control.params import LawParams
    from fts_mj.network.delivery import new_delivery

    st.plant.reset(st.x_init, st.xd_init)
    st.plant.prepare()
    e, eb = st.graph.edges, st.estimator_graph.edges
    c = CompiledFollowers(LawParams.from_scenario(st.scenario), e, eb, st.vhat_init)
    xs, vs, Ms, hs, qidx, didx, Midx = st.plant.buffers()
    qidx, didx, Midx = (np.ascontiguousarray(a, dtype=np.int64) for a in (qidx, didx, Midx))
    if len(eb.send) != len(e.send):
        raise ValueError("tick_args: G_B must be G (one mask serves both)")
    dl = new_delivery(len(e.send), len(eb.send))
    for m in (dl.mask, dl.bmask, dl.smask):
        m[:] = True
    lead = np.zeros(st.dof), np.full(st.dof, 0.1)
    return ((xs, vs, Ms, hs, qidx, didx, Midx), c.net, dl, c.ring, *lead, c.P, c.work, c.heard_prev,
            np.zeros((1, 7, st.x_init.shape[0], st.dof)))


def law_us_per_tick(st, ticks: int) -> float:
    """The control law alone: the paper's law stage as the serial chunk inlines it
    (:func:`fts_mj.fused.paper_stage`) called ``ticks`` times from compiled code on the plant's
    buffers at the initial state, every link up [us/tick]. With
    :func:`native_us_per_step` it splits a closed-loop step into physics, law and the rest."""
    from fts_mj.control.compiled import TAU
    from fts_mj.control.params import Discretization
    from fts_mj.fused import LawData

    args = tick_args(st)
    src, net, dl, ring, x0, xd0, P, work, heard, log = args
    loop = _ticks(P.discretization == int(Discretization.IMPLICIT))
    law = LawData(P, net, work, heard, ring, log, work[TAU])  # the part as the chunk passes it
    loop(1, *args, law)
    t0 = time.perf_counter()
    loop(ticks, *args, law)
    return (time.perf_counter() - t0) / ticks * 1e6


def closed_us_per_step(st, *, loop: str = "auto", kernel: list | None = None) -> float:
    """The full closed loop of the set-up run ``st`` (controller, gate, logging, checks)
    [us/step], loop only (no set-up); ``st`` is reused, so each repeat costs no compile.
    ``kernel``: a list that receives the system CPU time of the whole run [us/step] (Linux's
    own work for the process: chiefly zeroing the fresh pages the run's log is written into,
    which a log larger than the allocator keeps for reuse takes anew on every run)."""
    import resource

    from fts_mj.simulation import run

    sys0 = resource.getrusage(resource.RUSAGE_SELF).ru_stime
    r = run(st, loop=loop)
    if kernel is not None:
        kernel.append((resource.getrusage(resource.RUSAGE_SELF).ru_stime - sys0) / r.steps_done * 1e6)
    return r.wall_time_s / r.steps_done * 1e6


def side_by_side(st, steps: int, repeats: int, law: list | None = None,
                 untimed: list | None = None, kernel: list | None = None) -> tuple[float, float]:
    """(native, closed) [us/step]: the best of ``repeats`` interleaved measurements of each (the
    least disturbed by other processes on a shared machine). ``law``: a list that receives the
    best :func:`law_us_per_tick`, measured between them; ``untimed``: one that receives the best
    native figure with MuJoCo's profiling timers off (``native_us_per_step(timers=False)``: the
    physics a run steps, which keeps them off), measured between them too; ``kernel``: one that
    receives the least system CPU time [us/step] of the closed runs (:func:`closed_us_per_step`),
    after an untimed one (a team's first run also decides whether its tick takes threads, whose
    start is system time outside the loop)."""
    native, closed, ticks, quiet, sys = [], [], [], [], []
    if kernel is not None:
        closed_us_per_step(st)
    for _ in range(repeats):
        native.append(native_us_per_step(st, steps))
        if untimed is not None:
            quiet.append(native_us_per_step(st, steps, timers=False))
        if law is not None:
            ticks.append(law_us_per_tick(st, steps))
        closed.append(closed_us_per_step(st, kernel=sys))
    if law is not None:
        law.append(min(ticks))
    if untimed is not None:
        untimed.append(min(quiet))
    if kernel is not None:
        kernel.append(min(sys))
    return min(native), min(closed)


def profile(native: float, law: float, closed: float) -> dict:
    """A closed-loop step [us] split into MuJoCo's step, the law's tick and the rest (the
    fused loop's own work: masks, log, checks, ctrl; and the step1/step2 split)."""
    return {"native_us": native, "law_us": law, "rest_us": closed - native - law, "closed_us": closed}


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


def _timed_subprocess(argv: list[str], env: dict) -> tuple[float, float]:
    """(wall [s], CPU [s] user + system) of a child process running ``argv``."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def warm_phases(env: dict) -> dict | None:
    """The phases of a warm ``fts-mj run --no-video`` in a fresh process (``env``: its
    environment, the numba cache filled): ``scripts/first_run_profile.py``'s object, phase ->
    {"wall_s", "cpu_s"} [s] of the run's own process (the figures drawn by the worker, as the
    CLI draws them); None where the script is not there (an installed package)."""
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent.parent / "scripts" / "first_run_profile.py"
    if not script.is_file():
        return None
    done = subprocess.run([sys.executable, str(script)], check=True, capture_output=True, text=True, env=env)
    return json.loads(done.stdout)


def first_run(*, repeats: int = 1) -> dict:
    """The README's first command without its video, ``fts-mj run --no-video``, end to end in a
    fresh process: cold (a new, empty ``NUMBA_CACHE_DIR``: numba then reads no ``__pycache__``
    entry and compiles everything, as on a fresh install), then warm (the same cache, a second
    process), and ``fts-mj warmup`` on another empty cache. Wall and CPU seconds [s] of each
    process (CPU: the run's and every process it forked, the figure worker's included), and the
    run's own ``compile_s`` and ``wall_time_s`` from its metrics.json; each figure the best of
    ``repeats`` (cold and warm interleaved). ``warm_phases``: where the warm run's time goes
    (:func:`warm_phases`, the repeat with the least wall time in all)."""
    import os
    import tempfile
    from pathlib import Path

    best: dict = {}

    def keep(key, value):
        best[key] = min(best.get(key, float("inf")), value)

    with tempfile.TemporaryDirectory(prefix="fts-mj-first-run-") as tmp:
        for r in range(repeats):
            for phase in ("cold", "warm"):
                cache = Path(tmp, f"cache{r}")
                env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
                out = Path(tmp, f"{phase}{r}")
                wall, cpu = _timed_subprocess([sys.executable, "-m", "fts_mj", "-q", "run", "--no-video", "--out",
                                               str(out)], env)
                m = json.loads((out / "metrics.json").read_text())
                keep(f"{phase}_s", wall)
                keep(f"{phase}_cpu_s", cpu)
                keep(f"{phase}_compile_s", m["compile_s"])
                keep(f"{phase}_loop_s", m["wall_time_s"])
                if phase == "warm":
                    prof = warm_phases(env)
                    if prof is not None and ("warm_phases" not in best or prof["total_in_this_process"]["wall_s"]
                                             < best["warm_phases"]["total_in_this_process"]["wall_s"]):
                        best["warm_phases"] = prof
            env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp, f"warmup{r}"))}
            wall, cpu = _timed_subprocess([sys.executable, "-m", "fts_mj", "-q", "warmup"], env)
            keep("warmup_s", wall)
            keep("warmup_cpu_s", cpu)
    return {"command": "fts-mj run --no-video", "repeats": repeats, **best}


def sweep_efficiency(scenario, *, runs: int, workers: int, repeats: int = 3) -> dict:
    """A sweep of ``runs`` runs of ``scenario`` (seeds 0..runs-1) through
    :func:`~fts_mj.studies.sweep.run_sweep` on a pool of ``workers``: its efficiency, the sum of
    the runs' loop times over (wall time × workers) (:attr:`SweepResult.efficiency`), 1 when a
    run costs only its loop. The pool is started and warmed up (imports, the compiled loop
    loaded) before timing; each repeat writes a fresh folder; the best of ``repeats`` is kept
    (one batch of short runs on a shared machine is easily disturbed)."""
    import tempfile
    from pathlib import Path

    from fts_mj.studies.sweep import LocalPool, RunSpec, run_one, run_sweep, scenario_key

    tomls = [scenario.replace({"sim.seed": k}).to_toml() for k in range(runs)]
    specs = [RunSpec((k,), k, t, scenario_key(t)) for k, t in enumerate(tomls)]
    pool = LocalPool(workers)
    best = None
    try:
        for f in [pool.submit(run_one, tomls[0], 0.5) for _ in range(workers)]:
            f.result()  # every worker warm
        for r in range(repeats):
            with tempfile.TemporaryDirectory(prefix="fts-mj-bench-sweep-") as tmp:
                res = run_sweep(specs, Path(tmp) / "sweep", backend=pool, progress=False, tail=0.5)
            if best is None or res.efficiency > best.efficiency:
                best = res
    finally:
        pool.close()
    return {"workers": workers, "runs": runs, "repeats": repeats, "t_final": scenario.sim.t_final,
            "wall_s": best.wall_s, "loop_s": best.loop_s, "efficiency": best.efficiency}


def env_benchmark(*, repeats: int = 3, ticks: int = 3000, n: int = 4) -> dict:
    """Environment steps per second of :class:`fts_mj.envs.SyncParallelEnv` with ``n`` arms (the
    paper's scenario, its ring for other sizes), the physics' share of a step and what the rest
    costs, measured side by side, each the best of ``repeats`` runs of ``ticks`` steps [us/step]:

    * ``env``: ``env.step(actions)``, the actions prepared up front (no policy);
    * ``core``: the same stages without PettingZoo's dictionaries (:class:`fts_mj.envs.SyncCore`);
    * ``physics``: MuJoCo's ``mj_step1`` + ``mj_step2`` on the same scene from Python, per step of
      the environment (``control.period`` physics steps);
    * ``native``: MuJoCo's own loop ``mj_step(m, d, nstep)`` (:func:`native_us_per_step`), per step
      of the environment: ``env_over_native`` relates the environment to the machine's speed (on a
      loaded machine, an idle figure is the stored idle native rate over this ratio), and
      ``load_average`` (1 min, ``cpus`` cores) says how loaded it was;
    * ``law_policy``: ``env.step(LawPolicy(env)(obs))``, the paper's law as the policy;
    * ``run_python_loop``: :func:`fts_mj.simulation.run`'s Python loop on the same scenario (the
      same stages with the law, no observation), per control tick."""
    import mujoco

    from fts_mj.envs import LawPolicy, SyncParallelEnv
    from fts_mj.scenario import load_scenario

    paper = load_scenario()
    sc = paper if n == paper.network.n_agents else ring_scenario(paper, n, 1.0)
    sc = sc.replace({"sim.t_final": (ticks + 1) * sc.sim.dt * (1 if sc.control.period is None else
                                                               round(sc.control.period / sc.sim.dt)),
                     "schedule.clip_to_run": True})
    env = SyncParallelEnv(sc)
    env.reset()
    core = env.core
    hold = core.hold
    zero = {a: np.zeros(core.dof) for a in env.possible_agents}
    tau = np.zeros((core.n, core.dof))

    def t_env():
        env.reset()
        t0 = time.perf_counter()
        for _ in range(ticks):
            env.step(zero)
        return (time.perf_counter() - t0) / ticks * 1e6

    def t_core():
        core.reset()
        t0 = time.perf_counter()
        for _ in range(ticks):
            core.step(tau)
        return (time.perf_counter() - t0) / ticks * 1e6

    def t_physics():
        m, d = core.st.plant.model, mujoco.MjData(core.st.plant.model)
        t0 = time.perf_counter()
        for _ in range(ticks * hold):
            mujoco.mj_step1(m, d)
            mujoco.mj_step2(m, d)
        return (time.perf_counter() - t0) / ticks * 1e6

    def t_native():
        return native_us_per_step(core.st, ticks * hold) * hold

    def t_law():
        obs, _ = env.reset()
        policy = LawPolicy(env)
        t0 = time.perf_counter()
        for _ in range(ticks):
            obs, *_ = env.step(policy(obs))
        return (time.perf_counter() - t0) / ticks * 1e6

    def t_run():  # run()'s own Python loop over the same stages, the law in it, per tick
        return closed_us_per_step(core.st, loop="python") * hold

    t_env(), t_core(), t_law(), t_run()  # compile and warm up before timing
    best = {"env": [], "core": [], "physics": [], "native": [], "law_policy": [], "python_loop": []}
    for _ in range(repeats):  # interleaved: a disturbance hits every figure of a round alike
        for name, f in (("env", t_env), ("core", t_core), ("physics", t_physics), ("native", t_native),
                        ("law_policy", t_law), ("python_loop", t_run)):
            best[name].append(f())
    us = {k: min(v) for k, v in best.items()}
    return {"n_agents": n, "ticks": ticks, "physics_steps_per_env_step": hold,
            "env_steps_per_s": 1e6 / us["env"], "law_policy_env_steps_per_s": 1e6 / us["law_policy"],
            "load_average": os.getloadavg()[0], "cpus": os.cpu_count(),
            "us_per_env_step": {"env": us["env"], "core": us["core"], "physics": us["physics"],
                                "native": us["native"],
                                "pettingzoo_dicts": us["env"] - us["core"], "stages_outside_physics":
                                us["core"] - us["physics"], "law_policy": us["law_policy"],
                                "run_python_loop": us["python_loop"]},
            "env_over_run_python_loop": us["env"] / us["python_loop"], "env_over_native": us["env"] / us["native"],
            "share_outside_physics": 1.0 - us["physics"] / us["env"]}


VIDEO_SIZE = (640, 480)  # [px] the size the video's figures have been quoted at


def video_rates(scenario, traj, *, repeats: int, t_end: float | None = None, size=VIDEO_SIZE) -> dict:
    """Frames per second of ``write_video`` on the run ``traj`` of ``scenario`` at ``size``
    (render + encode, the renderer's set-up included: what a user waits for), the tuned path
    and ``reference=True`` (MuJoCo's default tessellation and floor, every frame written before
    the next), timed in turn ``repeats`` times, each the best of its repeats. Without an OpenGL
    backend: ``{"skipped": why}``."""
    import os
    import tempfile
    from pathlib import Path

    from fts_mj.media.render import RenderError
    from fts_mj.media.video import write_video

    best = {"tuned": 0.0, "reference": 0.0}
    frames = 0
    try:
        with tempfile.TemporaryDirectory(prefix="fts_mj_bench_video.") as tmp:
            for _ in range(repeats):
                for name in best:
                    info = write_video(scenario, traj, Path(tmp) / "bench.mp4", width=size[0], height=size[1],
                                       t_end=t_end, progress=False, reference=name == "reference")
                    frames = info.frames
                    best[name] = max(best[name], info.frames_per_second)
    except RenderError as exc:
        return {"skipped": str(exc)}
    return {"width": size[0], "height": size[1], "frames": frames, "frames_per_s": best["tuned"],
            "reference_frames_per_s": best["reference"], "speedup": best["tuned"] / best["reference"],
            "lp_num_threads": os.environ.get("LP_NUM_THREADS")}


def run_benchmark(*, repeats: int = 3, sizes=(4, 16, 64, 256, 1024), scipy_timeout_s: float = 600.0,
                  quick: bool = False) -> dict:
    """The benchmark as a JSON-ready dict: native and closed-loop steps/s on the paper's scene,
    the paper's video [frames/s] (:func:`video_rates`), per-arm-step [us] for N arms and for the
    Jaco scene, sweep efficiency, RK45 [s], memory.

    Every ratio is of two figures measured side by side in this process, interleaved, each the
    best of ``repeats``; scenes are set up once per size (composition is not timed)."""
    from fts_mj.scenario import load_scenario
    from fts_mj.simulation import log_bytes, run, setup
    from fts_mj.api import simulate

    paper = load_scenario()
    steps = int(round(paper.sim.t_final / paper.sim.dt))
    simulate(_short(paper, 0.01))  # load the compiled kernels before timing
    st = setup(paper)
    law, untimed = [], []
    native_us, closed_us = side_by_side(st, steps, repeats, law, untimed)
    # the paper's video (its whole run in quick mode too: a video's figure is of its 450 frames,
    # but quick renders its first 3 s)
    video = video_rates(paper, run(st).trajectory, repeats=repeats, t_end=3.0 if quick else None)
    python_us = min(closed_us_per_step(st, loop="python") for _ in range(repeats))
    out = {
        "machine": {"python": sys.version.split()[0], "cpus": _cpus()},
        "paper_steps": steps,
        "native_steps_per_s": 1e6 / native_us,
        "closed_loop_steps_per_s": 1e6 / closed_us,
        "closed_over_native": native_us / closed_us,
        # MuJoCo's step with its profiling timers off, as the closed loop steps it (timers_off)
        "native_timers_off_steps_per_s": 1e6 / untimed[0],
        "closed_over_native_timers_off": untimed[0] / closed_us,
        "python_loop_steps_per_s": 1e6 / python_us,
        "loop": setup_loop(st),
        "profile_us_per_step": profile(native_us, law[0], closed_us),
        "video": video,
        "scaling": {},
    }
    t_scale = 0.2 if quick else 1.0
    for n in sizes:
        s = ring_scenario(paper, n, t_scale)
        t0 = time.perf_counter()
        sn = setup(s)
        setup_s = time.perf_counter() - t0
        k = int(round(t_scale / paper.sim.dt))
        law, untimed, kernel = [], [], []
        r, c = side_by_side(sn, k, repeats, law, untimed, kernel)
        out["scaling"][str(n)] = {"raw_us_per_arm_step": r / n, "closed_loop_us_per_arm_step": c / n,
                                  "law_us_per_arm_step": law[0] / n, "closed_over_raw": c / r, "setup_s": setup_s,
                                  "raw_timers_off_us_per_arm_step": untimed[0] / n,
                                  "closed_over_raw_timers_off": c / untimed[0],
                                  # the run's log, 7 x dof floats per arm-step: its pages' zeroing
                                  "closed_kernel_us_per_arm_step": kernel[0] / n,
                                  "log_mb": log_bytes(s, n_links=len(sn.graph.edges.send) + len(sn.estimator_graph.edges.send),
                                                      dof=sn.dof) / 1e6}
        if n == max(sizes):  # the same loop on a run a fifth as long, whose smaller log the allocator recycles
            short = setup(ring_scenario(paper, n, t_scale / 5))
            closed_us_per_step(short)  # the first run's log is fresh memory: not timed
            brief, brief_kernel = [], []
            for _ in range(repeats):
                brief.append(closed_us_per_step(short, kernel=brief_kernel))
            out["scaling"][str(n)].update({"short_run_s": t_scale / 5, "closed_short_run_us_per_arm_step": min(brief) / n,
                                           "closed_short_run_kernel_us_per_arm_step": min(brief_kernel) / n})
            del short
        del sn
    lo, hi = str(min(sizes)), str(max(sizes))
    out["closed_us_per_arm_step_ratio_largest_to_smallest"] = (
        out["scaling"][hi]["closed_loop_us_per_arm_step"] / out["scaling"][lo]["closed_loop_us_per_arm_step"])
    jaco = _short(load_scenario("jaco"), 0.2 if quick else 1.0, **{"sim.log_every": 1})
    sj = setup(jaco)
    tau = run(sj).trajectory.tau  # the motion to replay
    replay, quiet, held, closed, ticks = [], [], [], [], []
    for _ in range(repeats):
        replay.append(replay_us_per_step(sj, tau))
        quiet.append(replay_us_per_step(sj, tau, timers=False))
        held.append(native_us_per_step(sj, len(tau)))
        ticks.append(law_us_per_tick(sj, len(tau)))
        closed.append(closed_us_per_step(sj))
    nj = jaco.network.n_agents
    out["jaco"] = {"n_agents": nj, "raw_us_per_arm_step": min(replay) / nj, "held_us_per_arm_step": min(held) / nj,
                   "closed_loop_us_per_arm_step": min(closed) / nj, "raw_over_closed": min(replay) / min(closed),
                   "raw_timers_off_us_per_arm_step": min(quiet) / nj,
                   "raw_timers_off_over_closed": min(quiet) / min(closed),
                   "profile_us_per_step": profile(min(replay), min(ticks), min(closed))}
    workers = _cpus()
    # issue 25's figure: at least 40 of the paper's 15 s runs (quick: a smoke test of short runs)
    out["sweep_efficiency"] = (sweep_efficiency(_short(paper, 1.0), runs=2 * workers, workers=workers, repeats=1)
                               if quick else sweep_efficiency(paper, runs=max(40, 4 * workers), workers=workers,
                                                              repeats=repeats))
    horizon = 1.0 if quick else 8.0
    sh = setup(_short(paper, horizon))
    # one 8 s run is ~50 ms: its best of a few is easily disturbed, and more repeats cost little
    fts = min(closed_us_per_step(sh) * horizon / paper.sim.dt * 1e-6 for _ in range(max(repeats, 20)))
    sec, finished, calls = scipy_rk45_seconds(_short(paper, horizon), horizon, scipy_timeout_s)
    out.update({"horizon_s": horizon, "fts_mj_s": fts, "scipy_rk45_s": sec, "scipy_rk45_finished": finished,
                "scipy_rk45_rhs_calls": calls, "scipy_over_fts_mj": sec / fts})
    out["features"] = feature_table(repeats=max(repeats, 2), t_final=1.0 if quick else 3.0)
    out["envs"] = env_benchmark(repeats=repeats, ticks=1000 if quick else 3000)
    if not quick:  # a cold compile and two more processes: left out of the smoke test
        out["first_run"] = first_run()
    mem_n = 256 if max(sizes) >= 256 else max(sizes)
    mem = peak_memory_subprocess(mem_n, 1.0 if quick else paper.sim.t_final)
    out["peak_memory"] = {"n_agents": mem_n, **mem}
    return out


# The feature table of issue 21: each row is the paper's scenario with one realistic feature
# switched on (the first row is the paper's own run, the reference of every ratio).
FEATURES: tuple[tuple[str, dict], ...] = (
    ("paper", {}),
    ("loss 0.2 + torque limit + linear law", {"links.loss": "bernoulli", "links.loss_rate": 0.2,
                                             "actuator.torque_limit": 500.0, "controller.law": "linear"}),
    ("implicit discretization", {"controller.discretization": "implicit"}),
    ("nominal model, payload 0.5 kg", {"controller.model": "nominal", "plant.payload": 0.5}),
    ("sensor.position_noise 1e-4", {"sensor.position_noise": 1e-4}),
    ("PD example law", {"controller.law": "examples/pd_consensus.py:PDConsensus"}),
    ("mei_ren_ma", {"controller.law": "mei_ren_ma"}),
    ("links.delay constant 1 ms", {"links.delay": "constant", "links.delay_min": 0.001}),
    ("links.stale hold", {"links.stale": "hold"}),
    ("plant.gravity paper", {"plant.gravity": "paper"}),
)


def feature_table(*, repeats: int = 2, t_final: float = 3.0, rows=FEATURES) -> list[dict]:
    """Per-step time of the closed loop [us/step] of each row of :data:`FEATURES` (the paper's
    scenario, ``t_final`` [s], with the row's overrides), and its ratio to the paper's run.

    Every row is set up once (compiling its kernels outside the timing), then the rows are run
    in turn ``repeats`` times, interleaved, each figure the best of its repeats: the ratios are
    of figures measured side by side in this process. ``loop`` says which loop stepped the row
    (and ``note`` why it was not the fused one)."""
    import warnings

    from fts_mj.scenario import load_scenario
    from fts_mj.simulation import run, setup

    paper = load_scenario()
    sts = []
    for name, over in rows:
        st = setup(_short(paper, t_final, **over))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = run(st)  # warm: numba's kernels compiled or loaded
        sts.append((name, st, r.loop, r.loop_note))
    best = [float("inf")] * len(sts)
    for _ in range(repeats):
        for i, (_, st, _, _) in enumerate(sts):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = run(st)
            best[i] = min(best[i], r.wall_time_s / r.steps_done * 1e6)
    return [{"run": name, "loop": loop, "us_per_step": us, "x_paper": us / best[0], "note": note}
            for (name, _, loop, note), us in zip(sts, best)]


def setup_loop(st) -> str:
    """Which loop the set-up run ``st`` takes: "fused" or "python" (then why)."""
    from fts_mj.fused import fallback_reason

    why = fallback_reason(st, model=st.model)
    return "fused" if why is None else f"python ({why})"


def _cpus() -> int:
    from fts_mj.studies.sweep import usable_cores

    return usable_cores()
