"""The step, written once as compiled stages, and the fused loop that runs it: physics, sensors,
channel, law, actuator, log and checks in one compiled function, entered from Python once per
chunk of :data:`CHUNK` steps (docs/architecture.md).

:func:`fts_mj.simulation.run` takes this path when a run is eligible (:func:`fallback_reason`
is None) and its own Python loop otherwise. The Python loop calls the same stages
(:func:`~fts_mj.network.delivery.deliver`, :func:`~fts_mj.model.sensors.sense`,
:func:`actuate`, :func:`log_step`) around a controller that only Python runs, so the two give
bitwise the same trajectory (tests/test_fused.py). A step:

* ``mj_step1`` (MuJoCo's, called from compiled code through :mod:`fts_mj.model.native`), then
  MuJoCo's warning counters are read: a new warning stops the run at that step;
* the dynamics source: h = ``qfrc_bias`` (or ``qfrc_bias - qfrc_passive``; with
  ``plant.gravity = "paper"`` the printed G applied as ``qfrc_applied``); with
  ``controller.model = "nominal"`` the law's M, h from a second MjData (:func:`dynamics`);
* at a control tick (every ``control.period``): the sensors (noise drawn up front per chunk),
  the channel's deliveries and payload-ring slots (delay and held data), the law kernel
  :func:`fts_mj.control.compiled.tick`, the divergence check (|tau| not finite or above
  ``sim.max_torque``), the actuator (zero-order hold, clipping);
* the log row, the torque into ``ctrl`` (over the gear), ``mj_step2``, the constraint-force
  peak, the warning counters.

Python is entered between chunks for progress, the noise of the next chunk, MuJoCo's warning
texts and Ctrl-C (a KeyboardInterrupt raised by a SIGINT during a chunk is delivered when the
chunk returns, within a few milliseconds to a second).

The law stage is :func:`law_tick` (the paper's kernel); a compiled plug-in law in the array
form runs in a chunk of its own, the same body with its stage in that place (:func:`chunk_for`).

Not covered (the run then takes the Python loop, warns with :class:`FusedLoopWarning` and
records why in ``Run.loop_note``): the per-agent reference implementation (it is the slow
reference on purpose), plants other than MuJoCo's, analytic controller models, the nominal
model together with the printed gravity, plug-in laws in the message form and laws numba
refuses.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fts_mj.borrow import borrowed
from fts_mj.control.compiled import _IMPLICIT, threaded, tick
from fts_mj.jitcache import njit, source_digest  # numba's njit, its cache stamped with the package's source
from fts_mj.model.native import as_ptr, dynamics_terms, dynamics_terms_posed, mj_step1, mj_step2
from fts_mj.model.plant import printed_gravity
from fts_mj.model.sensors import SensorModel, SensorState, sense
from fts_mj.network.delivery import ages, deliver

CHUNK = 1000  # steps per compiled call at most: progress, warnings and Ctrl-C are handled between chunks
# arm-steps per compiled call at most: a large team's chunk is shorter, so that Ctrl-C (seen
# between calls, not inside compiled code) ends its run within about a tenth of a second, not
# the seconds 1000 of its steps take (1024 arms: 48 steps). A call costs a few hundred us of
# Python (the arguments' boxing, the chunk's leader series): a fraction of a per cent of a
# chunk this long
CHUNK_ARM_STEPS = 50_000


def chunk_steps(n_agents: int) -> int:
    """Steps per compiled call for a team of ``n_agents`` arms: :data:`CHUNK`, or fewer for a
    large team (at most :data:`CHUNK_ARM_STEPS` arm-steps, at least one step). The numbers do
    not depend on it: a run split into chunks of any length is bitwise the same."""
    return max(1, min(CHUNK, CHUNK_ARM_STEPS // max(int(n_agents), 1)))

_NO_SENSOR = SensorModel(0.0, 0.0, 0.0, False, 1.0, 0.0, False)

# statuses the compiled chunk returns
DONE, WARNED_STEP1, DIVERGED, WARNED_STEP2 = range(4)


class FusedLoopWarning(UserWarning):
    """A run that asked for the compiled controller could not take the fused loop: it runs on
    the Python loop (same numbers, slower); the message says which feature is not covered."""


def fallback_reason(st, *, model) -> str | None:
    """None when the set-up run ``st`` can take the fused loop; else why not, in one line.

    ``model``: the controller's model (None = the plant's own)."""
    from fts_mj.model.native import available
    from fts_mj.model.plant import MujocoPlant
    from fts_mj.network.channel import Channel
    from fts_mj.network.gate import IntermittentGate
    from fts_mj.network.links import LinkGate

    sc = st.scenario
    if sc.controller.implementation != "compiled":
        return f"controller.implementation = {sc.controller.implementation!r} (the per-agent reference)"
    if type(st.plant) is not MujocoPlant:
        return f"plant.kind = {sc.plant.kind!r} (the fused loop steps MuJoCo's plant only)"
    if model is not None and not (sc.controller.model == "nominal" and st.plant._gravity != "paper"):
        why = "an analytic model" if sc.controller.model != "nominal" else "the nominal copy with the printed G"
        return f"controller.model = {sc.controller.model!r} ({why}, evaluated in Python)"
    if type(st.gate) not in (IntermittentGate, LinkGate, Channel):
        return f"the gate is a {type(st.gate).__name__} (the fused loop reads per-step delivery tables only)"
    return available()


class Steps(NamedTuple):
    """The run's constants the step reads: ``steps``, ``every`` (sim.log_every), ``rows`` logged,
    ``hold`` (physics steps per control tick), ``dt`` [s], ``limit`` (sim.max_torque [N m]),
    ``two`` (exchange 2 logged apart), ``same_links`` (G_B = G: one delivered log), ``aged``
    (the ages of the data in use are logged), ``clip`` (a torque limit is set), ``sensed``
    (the law reads measured states: [sensor]), ``nominal`` (its M, h from the nominal model)."""

    steps: int
    every: int
    rows: int
    hold: int
    dt: float
    limit: float
    two: bool
    same_links: bool
    aged: bool
    clip: bool
    sensed: bool
    nominal: bool


class Out(NamedTuple):
    """The run's log, written in place: ``log`` (rows, 7, N, dof), ``delivered`` (rows, E),
    ``delivered_b`` (rows, E_B) (the same array when G_B = G), ``delivered_s`` (rows, E),
    ``cmd_log`` (rows, N, dof) the commanded torque, ``age`` (rows, E, 2) [s], ``xm_log``,
    ``xdm_log`` (rows, N, dof) the measured state, ``count[0]`` the rows written so far and
    ``peak[0]`` the largest |tau| delivered [N m]. Arrays a run does not log are (1, ...)
    placeholders."""

    log: np.ndarray
    delivered: np.ndarray
    delivered_b: np.ndarray
    delivered_s: np.ndarray
    cmd_log: np.ndarray
    age: np.ndarray
    xm_log: np.ndarray
    xdm_log: np.ndarray
    count: np.ndarray
    peak: np.ndarray


class Actuator(NamedTuple):
    """The actuator part: ``tlim`` (dof,) [N m] ((0,) for no limit), ``tau_cmd`` (N, dof) the
    command held between ticks (zero-order hold), ``tau_out`` (N, dof) what the motors deliver."""

    tlim: np.ndarray
    tau_cmd: np.ndarray
    tau_out: np.ndarray


class LawData(NamedTuple):
    """The paper's law kernel's part: its constants ``P``, links ``net``, state ``work`` and
    ``heard_prev``, payload ``ring``, ``tick_log`` (1, 7, N, dof): the row of its last tick, and
    ``tau`` (N, dof) its last torques (a view of ``work``). A law stage reads its own part; a
    compiled plug-in law's is :class:`fts_mj.control.plugin.PlugIn`, with the same ``tick_log``
    and ``tau``."""

    P: tuple
    net: tuple
    work: np.ndarray
    heard_prev: np.ndarray
    ring: np.ndarray
    tick_log: np.ndarray
    tau: np.ndarray


def _law_tick(lsrc, dl, x0, xd0, law, t):
    """The law stage of the paper's law at a control tick at t [s]: its kernel
    :func:`fts_mj.control.compiled.tick` on its part ``law`` (a :class:`LawData`); returns max
    |tau| [N m]. A compiled plug-in law's chunk calls its own stage in its place
    (:func:`chunk_for`), with the same arguments."""
    return tick(lsrc, law.net, dl, law.ring, x0, xd0, law.P, law.work, law.heard_prev, law.tick_log, 0)


# inlined into the chunk: a call would pass the ~30 arrays of the law's bundle (as the kernel is).
# The chunk's own copy is specialized by chunk_for (serial or threaded, with or without the
# implicit solver); this one is for callers that tick the paper's law outside a chunk.
law_tick = njit(cache=True, inline="always")(_law_tick)


@njit(cache=True)
def law_log(row, law):
    """The law's own log stage at log row ``row``: the paper's law has none (its arrays are
    the log's columns); a plug-in law's logs its ``log`` quantities."""


class Mj(NamedTuple):
    """The plant part, MuJoCo's: model and data addresses ``m``, ``d``, and the bindings' views the
    step reads and writes (``bias``, ``passive``, ``h``, ``ctrl``, ``warn``, ``qfrc_c``), the
    actuators ``act`` and ``gear`` ((0,) for unit gears), ``subtract_passive``, and the
    constraint peak ``cpeak`` (N,) tracked when ``track``; with ``printed`` (``plant.gravity =
    "paper"``) the printed G's constants ``pg`` and ``qfrc_applied``."""

    m: int
    d: int
    bias: np.ndarray
    passive: np.ndarray
    h: np.ndarray
    subtract_passive: bool
    ctrl: np.ndarray
    act: np.ndarray
    gear: np.ndarray
    warn: np.ndarray
    qfrc_c: np.ndarray
    track: bool
    cpeak: np.ndarray
    printed: bool
    pg: tuple
    applied: np.ndarray


class Nominal(NamedTuple):
    """The nominal dynamics source (``controller.model = "nominal"``): a second MjData of the
    unperturbed arms, its addresses ``m``, ``d`` (0 when the run has none), the views the stage
    writes the law's state into (``qpos``, ``qvel``) and reads M's h from (``bias``,
    ``passive``, ``subtract_passive``), and the arms' indices in it ``qidx``, ``didx`` (N, dof).
    With ``posed`` (the law reads the plant's own state, and the two models' poses agree:
    :meth:`~fts_mj.model.plant.NominalModel.pose_map`), the body and joint poses are copied from
    the plant's MjData, which ``mj_step1`` has just posed at that state, instead of computed
    again: ``pose_from``/``pose_to`` the plant's and the copy's (``xpos``, ``xquat``, ``xmat``,
    ``xipos``, ``ximat``) per body and (``xanchor``, ``xaxis``) per joint, ``bmap``/``jmap`` the
    plant's body and joint of each of the copy's."""

    m: int
    d: int
    qpos: np.ndarray
    qvel: np.ndarray
    bias: np.ndarray
    passive: np.ndarray
    subtract_passive: bool
    qidx: np.ndarray
    didx: np.ndarray
    posed: bool
    pose_from: tuple
    pose_to: tuple
    bmap: np.ndarray
    jmap: np.ndarray


@njit(cache=True, inline="always")
def _rows(src, dst, at):
    """dst[b] = src[at[b]] for every row b of ``dst`` (2d arrays of equal width, ``at`` int64)."""
    w = dst.shape[1]
    for b in range(at.shape[0]):
        a = at[b]
        for c in range(w):
            dst[b, c] = src[a, c]


@njit(cache=True)
def dynamics(true, lsrc, plant_h, nom, nominal, sensed):
    """The dynamics-source stage at a control tick, when the law does not read the plant's
    buffers directly: the law's state ``lsrc[0]``, ``lsrc[1]`` (already measured when
    ``sensed``, else copied from ``true``) and its h ``lsrc[3]`` (N * dof,) flat: the plant's own
    ``plant_h``, or with ``nominal`` the state copied into the nominal MjData ``nom``, its
    dynamics terms (:func:`~fts_mj.model.native.dynamics_terms`) and its ``qfrc_bias`` (minus
    ``qfrc_passive``), as :meth:`fts_mj.model.plant.NominalModel.dynamics` does."""
    xs, vs, qidx, didx = true
    lx, lv, lh = lsrc[0], lsrc[1], lsrc[3]
    n, dof = qidx.shape[0], qidx.shape[1]
    if not sensed:
        for i in range(n):
            for c in range(dof):
                lx[i * dof + c] = xs[qidx[i, c]]
                lv[i * dof + c] = vs[didx[i, c]]
    if not nominal:
        for i in range(n):
            for c in range(dof):
                lh[i * dof + c] = plant_h[didx[i, c]]
        return
    for i in range(n):
        for c in range(dof):
            nom.qpos[nom.qidx[i, c]] = lx[i * dof + c]
            nom.qvel[nom.didx[i, c]] = lv[i * dof + c]
    if nom.posed:  # the plant's poses at this very state: the same numbers mj_kinematics would give
        # each field by name, not by a loop over the tuples: numba indexes a tuple of arrays at a
        # run-time index by copying out an array struct per access, which cost 1.9 us of the
        # copy's 2.5 us per tick (the paper's arms with a payload), measured alone
        xpos, xquat, xmat, xipos, ximat, xanchor, xaxis = nom.pose_from
        ypos, yquat, ymat, yipos, yimat, yanchor, yaxis = nom.pose_to
        _rows(xpos, ypos, nom.bmap)
        _rows(xquat, yquat, nom.bmap)
        _rows(xmat, ymat, nom.bmap)
        _rows(xipos, yipos, nom.bmap)
        _rows(ximat, yimat, nom.bmap)
        _rows(xanchor, yanchor, nom.jmap)
        _rows(xaxis, yaxis, nom.jmap)
        dynamics_terms_posed(nom.m, nom.d, nom.bias, nom.subtract_passive)
    else:
        dynamics_terms(nom.m, nom.d, nom.bias, nom.subtract_passive)
    for i in range(n):
        for c in range(dof):
            a = nom.didx[i, c]
            lh[i * dof + c] = nom.bias[a] - nom.passive[a] if nom.subtract_passive else nom.bias[a]


@njit(cache=True, inline="always")
def row_of(k, every, steps, rows):
    """The log row of step k, -1 when it is not logged (every ``every``-th step and the last)."""
    if k % every == 0:
        return k // every
    return rows - 1 if k == steps - 1 else -1


@njit(cache=True, inline="always")
def warning_count(warn):
    """The sum of MuJoCo's warning counters ``warn`` (an int64: the base a step's halves compare
    against)."""
    s = np.int64(0)  # not the literal 0: see _chunk
    for w in range(warn.shape[0]):
        s += warn[w]
    return s


@njit(cache=True, inline="always")
def _warned(warn, base):
    return warning_count(warn) != base


@njit(cache=True, inline="always")
def actuate(tau, act):
    """The actuator stage at a control tick: hold ``tau`` (N, dof) [N m] as the command, clip it
    to the limit (np.clip's min(max(v, -lim), lim)); returns the largest delivered |tau|."""
    n, dof = tau.shape[0], tau.shape[1]
    clip = act.tlim.shape[0] > 0
    applied = 0.0
    for i in range(n):
        for c in range(dof):
            v = tau[i, c]
            act.tau_cmd[i, c] = v
            if clip:
                v = max(v, -act.tlim[c])
                v = min(v, act.tlim[c])
            act.tau_out[i, c] = v
            if abs(v) > applied:
                applied = abs(v)
    return applied


# inlined, as every per-step stage: a call passes each array of its bundles (Out, Delivery,
# Wire: ~30) field by field, which cost more than the stage (docs/explanation/fused-loop.md)
@njit(cache=True, inline="always")
def log_step(row, k, true, meas, tick_row, tau, cmd, cfg, out, dl, wire):
    """The log stage: row ``row`` of ``out`` (an :class:`Out`) at step k: the law's last tick row
    ``tick_row`` (7, N, dof) (v̂, φ, ψ, s held between ticks), the true state from ``true`` =
    (xs, vs, qidx, didx), the measured one ``meas`` = (xm, vm) (N * dof,), the delivered torque
    ``tau`` and the command ``cmd`` (N, dof), what each link delivered (``dl``) and the ages of
    the data in use (from ``wire``)."""
    xs, vs, qidx, didx = true
    log = out.log
    n, dof = qidx.shape[0], qidx.shape[1]
    # element loops, not slice assignments: numba's broadcasting copy of a small slice costs
    # more than the copy (this stage runs every logged step)
    for i in range(n):
        for c in range(dof):
            log[row, 0, i, c] = xs[qidx[i, c]]
            log[row, 1, i, c] = vs[didx[i, c]]
            log[row, 3, i, c] = tau[i, c]
            for f in (2, 4, 5, 6):  # v̂, φ, ψ, s of the law's last tick
                log[row, f, i, c] = tick_row[f, i, c]
            if cfg.clip:
                out.cmd_log[row, i, c] = cmd[i, c]
    if cfg.sensed:
        for i in range(n):
            for c in range(dof):
                out.xm_log[row, i, c] = meas[0][i * dof + c]
                out.xdm_log[row, i, c] = meas[1][i * dof + c]
    for e in range(dl.got.shape[0]):
        out.delivered[row, e] = dl.got[e]
    if not cfg.same_links:
        for e in range(dl.gotb.shape[0]):
            out.delivered_b[row, e] = dl.gotb[e]
    if cfg.two:
        for e in range(dl.gots.shape[0]):
            out.delivered_s[row, e] = dl.gots[e]
    if cfg.aged:
        ages(k, cfg.dt, wire, out.age[row])
    out.count[0] = row + 1


# ---- the physics halves of a step: the chunk's and fts_mj.envs.advance's (one copy of each) ----
@njit(cache=True, inline="always")
def physics_first(m, d, mj, qpos, qidx, didx, base):
    """The first half of a physics step: ``mj_step1`` on the model and data at addresses ``m``,
    ``d``; False when MuJoCo's warning counters ``mj.warn`` no longer sum to ``base`` (a bad
    position or velocity). Then h (nv,) into ``mj.h``: with ``mj.printed`` the printed G as
    ``qfrc_applied`` and h with it, else ``qfrc_bias`` minus ``qfrc_passive`` when
    ``mj.subtract_passive`` (``mj``: an :class:`Mj`; ``qpos`` its data's; ``qidx``, ``didx`` (N, dof) the
    arms' entries)."""
    mj_step1(m, d)
    if _warned(mj.warn, base):
        return False
    if mj.printed:  # the printed G as a generalized force, and h with it
        printed_gravity(qpos, qidx, didx, mj.pg, (mj.applied, mj.bias, mj.passive, mj.subtract_passive), mj.h)
    elif mj.subtract_passive:
        for e in range(mj.h.shape[0]):
            mj.h[e] = mj.bias[e] - mj.passive[e]
    return True


@njit(cache=True, inline="always")
def physics_second(m, d, mj, tau_out, didx, base):
    """The second half: the delivered torques ``tau_out`` (N, dof) [N m] into ``ctrl`` (over the
    gear), ``mj_step2``, the constraint peak of each arm when ``mj.track``; False when a
    MuJoCo warning was raised (a bad control or acceleration)."""
    n, dof = didx.shape[0], didx.shape[1]
    for i in range(n):
        for c in range(dof):
            a = i * dof + c
            mj.ctrl[mj.act[a]] = tau_out[i, c] if mj.gear.shape[0] == 0 else tau_out[i, c] / mj.gear[a]
    mj_step2(m, d)
    if mj.track:  # the largest |qfrc_constraint| on each arm's joints
        for i in range(n):
            for c in range(dof):
                v = abs(mj.qfrc_c[didx[i, c]])
                if v > mj.cpeak[i]:
                    mj.cpeak[i] = v
    return not _warned(mj.warn, base)
# ---- end of the physics halves ----


def _chunk(k0, k1, cfg, mj, srcs, wire, dl, lead, law, out, act, sens):
    """Steps k0..k1-1 of the run; returns (status, step).

    The step: ``mj_step1``; h (``qfrc_bias`` or minus ``qfrc_passive``); at a control tick
    (every ``cfg.hold`` steps) the sensors, the channel's deliveries, the law's tick, the
    divergence check and the actuator (ZOH, clip); the log row; ctrl = tau / gear;
    ``mj_step2``; the constraint peak; MuJoCo's warning counters after each half step.
    ``srcs`` = (the plant's true state, what the law reads, both as the kernel's ``src``; the
    :class:`Nominal` source); ``sens`` = (noise of this chunk's ticks, SensorModel, SensorState)."""
    # every array of the bundles as a borrowed view (fts_mj.borrow): the caller holds them for
    # the whole chunk, and numba's reference counts of the bundles' arrays, at each stage's
    # entry and each field read, took 9 % of the paper's run (perf: NRT_incref, NRT_decref)
    mj, srcs, wire, dl, lead, law, out, act, sens = borrowed((mj, srcs, wire, dl, lead, law, out, act, sens))
    m = as_ptr(mj.m)
    d = as_ptr(mj.d)
    warn = mj.warn
    src, lsrc, nom = srcs
    direct = not (cfg.sensed or cfg.nominal)  # the law reads the plant's buffers themselves
    qidx, didx = src[4], src[5]
    true = (src[0], src[1], qidx, didx)
    meas = (sens[2].xm, sens[2].vm)
    tau_out = act.tau_out
    # an int64 from the start: a sum begun at `base = 0` is typed Literal[int](0) at first, and
    # numba compiled each physics half twice (once for the literal), 0.7 s of the cold compile
    base = warning_count(warn)
    j = 0  # this chunk's control ticks so far: the row of its noise
    for k in range(k0, k1):
        if not physics_first(m, d, mj, src[0], qidx, didx, base):  # a bad position or velocity: state unusable
            return WARNED_STEP1, k
        row = row_of(k, cfg.every, cfg.steps, cfg.rows)
        if k % cfg.hold == 0:  # a control tick: sense, deliver, the law, the actuator
            if cfg.sensed:
                sense(j, true, sens[0], sens[1], sens[2])
            if not direct:
                dynamics(true, lsrc, mj.h, nom, cfg.nominal, cfg.sensed)
            j += 1
            deliver(k, wire, dl)
            r = k - k0
            peak = law_tick(lsrc, dl, lead[0][r], lead[1][r], law, k * cfg.dt)
            if not peak <= cfg.limit:
                if row >= 0:  # the failing tick's row, its state sound, with the torque it asked for
                    log_step(row, k, true, meas, law.tick_log[0], law.tau, law.tau, cfg, out, dl, wire)
                    law_log(row, law)
                return DIVERGED, k
            applied = actuate(law.tau, act)
            if applied > out.peak[0]:  # Run.max_abs_torque: what the motors delivered
                out.peak[0] = applied
        if row >= 0:
            log_step(row, k, true, meas, law.tick_log[0], tau_out, act.tau_cmd, cfg, out, dl, wire)
            law_log(row, law)
        if not physics_second(m, d, mj, tau_out, didx, base):  # a bad control or acceleration at this step
            return WARNED_STEP2, k
    return DONE, k1 - 1


# the package's source digest (fts_mj.jitcache) in each chunk's cached name: besides the cache's
# own stamp, it gives each version of the source a cache entry of its own, so that two
# checkouts sharing NUMBA_CACHE_DIR do not overwrite each other's chunks
_digest = source_digest()[:12]

_ABSENT: dict = {}  # arity -> the no-op stand-in


def _absent(stage):
    """The no-op stand-in for the compiled function ``stage``, of the same arity: inlined into
    its caller before typing (``inline="always"``), so neither it nor the real stage is compiled
    for a run without that stage. Written out per arity: numba's inliner takes no ``*args``."""
    n = stage.py_func.__code__.co_argcount
    if n not in _ABSENT:
        ns: dict = {}
        exec(f"def absent({', '.join(f'a{i}' for i in range(n))}):\n    return None", ns)  # noqa: S102
        _ABSENT[n] = njit(inline="always")(ns["absent"])
    return _ABSENT[n]


# the optional stages of the step (chunk_for says which compiled functions each one brings)
OPTIONAL = ("sense", "dynamics", "nominal", "printed", "aged", "implicit")


def _specialize(fn, name: str, *, inner: bool = False, inline=False, parallel: bool = False,
                error_model: str = "python", **globals_):
    """An njit dispatcher of the Python function ``fn`` (or a dispatcher's ``py_func``) whose
    globals ``globals_`` are replaced (a stage by its :func:`_absent` stand-in, a callee by its own
    specialization). ``name`` is its qualname: numba's cache keys a file by qualname and line,
    not by the globals, so each specialization needs a name of its own. ``inner``: a stage
    the chunk calls, compiled without a Python entry point and not cached on its own;
    ``inline``: inlined into its caller's IR (as the paper's tick is; a callable: numba's inline
    cost model, :func:`_not_into`); ``parallel``: its
    ``prange`` loops on numba's threads; ``error_model``: numba's (an inlined function takes
    its caller's)."""
    import types

    f = getattr(fn, "py_func", fn)
    missing = set(globals_) - set(f.__code__.co_names)
    if missing:  # a renamed callee: the stage would silently stay in
        raise RuntimeError(f"{f.__qualname__} calls none of {sorted(missing)}: update fts_mj.fused.chunk_for")
    g = dict(f.__globals__)
    g.update(globals_)
    copy = types.FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__)
    copy.__qualname__ = name
    copy.__module__ = f.__module__
    copy.__doc__ = f.__doc__
    if inline:
        return njit(inline=inline if callable(inline) else "always")(copy)
    if inner:  # called from compiled code only: no Python entry point to build (nor to cache)
        return njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, error_model=error_model)(copy)
    return njit(cache=True, parallel=parallel, error_model=error_model)(copy)


def _not_into(name: str):
    """numba's inline cost model (``inline=`` a callable of the call, the caller's IR and the
    callee's) that inlines a function wherever it is called but into the function named
    ``name``. The paper's kernel takes it for :func:`law_tick`: numba inlines the small law stage
    into the chunk with the kernel still a call in it, then the kernel at that call, now the
    chunk's; the chunk's code is the same. numba copies a callee's IR twice per inlined call, so
    the kernel inlined into the stage first was copied twice there and twice more with the
    stage. Consulting the model costs numba a parse of the kernel's bytecode at each of its two
    calls, far less (the compile's profile: docs/results/performance.md)."""
    def cost_model(expr, caller, callee) -> bool:
        return caller.func_id.func_qualname != name
    return cost_model


_CHUNKS: dict = {}
_PAPER_STAGES: dict = {}


def paper_stage(implicit: bool):
    """The paper's law stage as the serial chunk inlines it: :func:`law_tick` around the kernel
    :func:`fts_mj.control.compiled.tick`, whose implicit solver is bound to a no-op unless
    ``implicit`` (``controller.discretization = "implicit"``). Its arguments are
    :func:`law_tick`'s. The profile and the benchmark time this one: the kernel with the solver
    in it, even behind its untaken branch, costs an explicit tick more (its loops compile
    worse)."""
    if implicit not in _PAPER_STAGES:
        from fts_mj.control import compiled

        solver = {} if implicit else {compiled._implicit_agent.py_func.__name__: _absent(compiled._implicit_agent)}
        tag = "implicit" if implicit else "explicit"
        kernel = _specialize(compiled.tick, f"tick_{tag}", inline=_not_into(f"law_tick_{tag}"), **solver)
        _PAPER_STAGES[implicit] = _specialize(law_tick, f"law_tick_{tag}", inline=True, tick=kernel)
    return _PAPER_STAGES[implicit]


def chunk_for(stages: frozenset = frozenset(), law=None, *, threaded: bool = False):
    """The one builder of compiled chunks: :func:`_chunk`'s body specialized for

    * ``stages``, the optional stages the run uses (a subset of :data:`OPTIONAL`,
      :func:`stages_of`): a stage left out is bound to a no-op (:func:`_absent`) before typing,
      so numba compiles only what the run uses (the paper's path compiles neither the implicit
      solver, nor the sensors, the nominal model, the printed gravity or the ages of held data);
      ``sense``: the sensor stage; ``dynamics``: the law reads measured or nominal states
      (:func:`dynamics`), ``nominal`` its second MjData (``dynamics_terms``); ``printed``:
      :func:`~fts_mj.model.plant.printed_gravity` in :func:`physics_first`; ``aged``: the ages
      of the data in use (:func:`~fts_mj.network.delivery.ages`); ``implicit``: the implicit
      law's solver (``_implicit_agent`` of :mod:`fts_mj.control.compiled`);
    * ``law``: None for the paper's law (the kernel inlined, as :func:`law_tick`), or a
      compiled plug-in law's (stage, digest) (:mod:`fts_mj.control.plugin`): its stage in the
      law stage's place and its log stage (``log_extras``);
    * ``threaded``: the paper's kernel with its agent loops on numba's threads
      (:func:`fts_mj.control.compiled.threaded` chooses; bitwise the serial one's numbers).

    One dispatcher per combination and process; numba's disk cache keeps each one's machine
    code under a name holding the package's source digest (and the plug-in law's)."""
    stages = frozenset(stages)
    bad = stages - set(OPTIONAL)
    if bad:
        raise ValueError(f"chunk_for: unknown stages {sorted(bad)}; the optional stages are {OPTIONAL}")
    if law is not None and (threaded or "implicit" in stages):
        raise ValueError("chunk_for: a plug-in law's chunk is serial and has no implicit solver "
                         f"(threaded={threaded}, stages {sorted(stages)})")
    key = (stages, None if law is None else law[1], threaded)
    if key in _CHUNKS:
        return _CHUNKS[key]
    on = stages.__contains__
    tag = "".join(f"_{s}" for s in OPTIONAL if on(s)) or "_plain"
    tag += (f"_law_{law[1]}" if law is not None else "") + ("_threaded" if threaded else "")
    name = lambda base: f"{base}_{_digest}{tag}"  # noqa: E731
    from fts_mj.control import compiled

    # every stage the chunk calls is its own copy without a Python entry point (numba builds,
    # optimizes and links a wrapper for each dispatcher otherwise: about a quarter of the
    # compile); the chunk, cached on disk, holds their machine code
    # numba's "python" error model checks every float division for a zero divisor, to raise
    # ZeroDivisionError; "numpy" gives IEEE's inf or NaN, which the step's divergence check stops
    # at. Every chunk takes "numpy": the same numbers bit for bit (no division of the step by
    # zero happens in a sound run), and 8-12 % less CPU per step of the paper's scene, measured
    # side by side against the "python" chunk (a plug-in law's chunk: up to a quarter). A
    # plug-in law's stage is a call, compiled with "python" on its own (its cached dispatcher),
    # so that a law dividing by zero fails as it does on the Python runtime: an inlined stage
    # would take the chunk's model.
    em = "numpy"
    inner = lambda fn, **g: _specialize(fn, name(fn.py_func.__name__), inner=True, error_model=em, **g)  # noqa: E731
    off = lambda *fns: {f.py_func.__name__: _absent(f) for f in fns}  # noqa: E731
    if law is not None:
        from fts_mj.control.plugin import log_extras

        stage, log = law[0], log_extras
    else:
        solver = {} if on("implicit") else off(compiled._implicit_agent)
        if threaded:  # a call: the threaded loops cannot be inlined into the serial chunk
            kernel = _specialize(compiled.tick, name("tick_parallel"), parallel=True, error_model=em, **solver)
            stage = inner(law_tick, tick=kernel)
        else:  # inlined into the chunk, as the kernel and law_tick are
            stage = paper_stage(on("implicit"))
        log = inner(law_log)
    dyn = inner(dynamics, **({} if on("nominal") else off(dynamics_terms, dynamics_terms_posed))) \
        if on("dynamics") else _absent(dynamics)
    disp = _specialize(
        _chunk, name("_chunk"), error_model=em,
        law_tick=stage, law_log=log,
        log_step=inner(log_step, **({} if on("aged") else off(ages))),
        physics_first=inner(physics_first, **({} if on("printed") else off(printed_gravity))),
        physics_second=inner(physics_second), deliver=inner(deliver), actuate=inner(actuate),
        sense=inner(sense) if on("sense") else _absent(sense), dynamics=dyn)
    _CHUNKS[key] = disp
    return disp


def stages_of(cfg: Steps, *, printed: bool, implicit: bool) -> frozenset:
    """The optional stages (:data:`OPTIONAL`) a run with constants ``cfg`` uses; ``printed``:
    ``plant.gravity = "paper"``; ``implicit``: ``controller.discretization = "implicit"``."""
    on = {"sense": cfg.sensed, "dynamics": cfg.sensed or cfg.nominal, "nominal": cfg.nominal,
          "printed": printed, "aged": cfg.aged, "implicit": implicit}
    return frozenset(s for s in OPTIONAL if on[s])


def mj_views(plant) -> dict:
    """The :class:`Mj` fields of MuJoCo's ``plant`` (a :class:`~fts_mj.model.plant.MujocoPlant`)
    but its addresses: ``Mj(*addresses(plant.model, plant.data), **mj_views(plant))``."""
    d, gear = plant.data, plant._gear
    return dict(bias=d.qfrc_bias, passive=d.qfrc_passive, h=plant._h, subtract_passive=bool(plant._passive),
                ctrl=d.ctrl, act=np.ascontiguousarray(plant._act, dtype=np.int64),
                gear=np.zeros(0) if gear is None else np.ascontiguousarray(gear, dtype=float),
                warn=d.warning.number, qfrc_c=d.qfrc_constraint, track=bool(plant._track),
                cpeak=plant.constraint_peak, printed=plant._gravity == "paper", pg=plant.printed,
                applied=d.qfrc_applied)


class FusedLoop:
    """One run's fused loop over the bundles :func:`fts_mj.simulation.run` allocated.

    ``cfg`` (:class:`Steps`), ``wire`` and ``dl`` (:mod:`fts_mj.network.delivery`), ``law``
    (:class:`LawData`), ``out`` (:class:`Out`), ``act`` (:class:`Actuator`) are the same the
    Python loop uses, written in place as it writes them; ``lead`` is the run's Leader (its
    ``series`` gives x0, ẋ0 per step of a chunk)."""

    def __init__(self, st, *, cfg: Steps, wire, dl, law: LawData, out: Out, act: Actuator, lead, sensors=None,
                 model=None, plugin=None):
        plant, scene = st.plant, st.scene
        d = plant.data
        self.plant, self.lead, self.steps, self.dt = plant, lead, cfg.steps, cfg.dt
        # numba types a read-only array apart from a writeable one: a link model's read-only
        # table (Bernoulli loss) would compile the whole chunk again; a writeable copy loads it
        wire = wire._replace(**{f: np.array(a) for f, a in wire._asdict().items()
                                if isinstance(a, np.ndarray) and not a.flags.writeable})
        self.cfg, self.wire, self.dl, self.law, self.out, self.act = cfg, wire, dl, law, out, act
        self.plugin = plugin  # a compiled plug-in law's (stage, digest), or None: the paper's law
        self.stages = stages_of(cfg, printed=plant._gravity == "paper",
                                implicit=plugin is None and law.P.discretization == _IMPLICIT)
        self._prepared = None
        self.src = (d.qpos, d.qvel, d.M, plant._h, np.ascontiguousarray(scene.qpos_adr, dtype=np.int64),
                    np.ascontiguousarray(scene.dof_adr, dtype=np.int64),
                    np.ascontiguousarray(scene.M_index, dtype=np.int64))
        self.views = mj_views(plant)
        self.sensors = sensors
        n, dof = self.src[4].shape
        no = np.zeros(1)
        nidx = np.zeros((n, dof), dtype=np.int64)
        none = np.zeros((1, 1))
        self.nom_views = dict(qpos=no, qvel=no, bias=no, passive=no, subtract_passive=False, qidx=nidx, didx=nidx,
                              posed=False, pose_from=(none,) * 7, pose_to=(none,) * 7,
                              bmap=np.zeros(0, dtype=np.int64), jmap=np.zeros(0, dtype=np.int64))
        self.nominal = model
        Mv, Midx = d.M, self.src[6]
        if model is not None:  # a second MjData: the law's M, h are the nominal arms' at the law's state
            c = model.copy
            nd = c.data
            self.nom_views.update(qpos=nd.qpos, qvel=nd.qvel, bias=nd.qfrc_bias, passive=nd.qfrc_passive,
                                  subtract_passive=bool(c._passive),
                                  qidx=np.ascontiguousarray(c.scene.qpos_adr, dtype=np.int64),
                                  didx=np.ascontiguousarray(c.scene.dof_adr, dtype=np.int64))
            maps = model.pose_map(plant) if sensors is None else None  # measured states: poses of their own
            if maps is not None:
                poses = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis")
                self.nom_views.update(posed=True, pose_from=tuple(getattr(d, f) for f in poses),
                                      pose_to=tuple(getattr(nd, f) for f in poses), bmap=maps[0], jmap=maps[1])
            Mv, Midx = nd.M, np.ascontiguousarray(c.scene.M_index, dtype=np.int64)
        st_ = sensors.state if sensors is not None else SensorState(
            np.zeros(n * dof), np.zeros(n * dof), np.zeros((n, dof)), np.zeros((n, dof)), np.zeros(1, dtype=np.int64))
        self.sens = (np.zeros((1, n, 2, dof)), _NO_SENSOR, st_)
        if sensors is None and model is None:  # the law reads the plant's buffers directly
            self.lsrc = self.src
        else:  # the law's x, x', h flat (measured or copied), beside M: its indices become 0..N dof - 1
            eye = np.arange(n * dof, dtype=np.int64).reshape(n, dof)
            self.lsrc = (st_.xm, st_.vm, Mv, np.zeros(n * dof), eye, eye, Midx)

    def _args(self, k0: int, k1: int, mj, nom, *, draw: bool = True) -> tuple:
        """The chunk's arguments for steps k0..k1-1; ``draw``: this chunk's noise is drawn (else
        the placeholder: for typing only, the streams untouched)."""
        # x0, ẋ0 of each step, as Leader.at(k dt) gives them (the same arithmetic)
        x0s, xd0s = self.lead.series(np.arange(k0, k1) * self.dt)
        if self.sensors is not None and draw:  # this chunk's noise, drawn up front from the agents' streams
            ticks = len(range(-(-k0 // self.cfg.hold) * self.cfg.hold, k1, self.cfg.hold))
            self.sens = (self.sensors.draw(ticks), self.sensors.model, self.sensors.state)
        return (k0, k1, self.cfg, mj, (self.src, self.lsrc, nom), self.wire, self.dl,
                (np.ascontiguousarray(x0s), np.ascontiguousarray(xd0s)), self.law, self.out, self.act, self.sens)

    def prepare(self) -> tuple:
        """(the compiled chunk, seconds [s] it took to choose, compile or load it from numba's
        cache): the chunk of this run's optional stages (:func:`stages_of`), law and, for the
        paper's law on a large team, serial or threaded (:func:`fts_mj.control.compiled.threaded`,
        measured once per process), compiled for the types of its arguments before the first
        step, so that :attr:`fts_mj.simulation.Run.compile_s` holds the compile and
        ``wall_time_s`` the loop alone. Later calls cost nothing."""
        import time

        if self._prepared is not None:
            return self._prepared
        from fts_mj.model.native import addresses

        t0 = time.perf_counter()
        mj = Mj(*addresses(self.plant.model, self.plant.data), **self.views)
        c = self.nominal.copy if self.nominal is not None else None
        nom = Nominal(*(addresses(c.model, c.data) if c is not None else (0, 0)), **self.nom_views)
        self._parts = (mj, nom)
        par = False
        if self.plugin is None:  # a large team's first run measures whether threads pay (compiled.threaded)
            law = self.law
            probe = (self.lsrc, law.net, self.dl, law.ring, np.zeros(law.work.shape[2]), np.zeros(law.work.shape[2]),
                     law.P, law.work, law.heard_prev, law.tick_log, -1)
            par = threaded(self.src[4].shape[0], probe)
        chunk = chunk_for(self.stages, self.plugin, threaded=par)
        if self.sensors is not None:  # the noise array's type without reading the streams
            n, dof = self.src[4].shape
            self.sens = (np.zeros((1, n, 2, dof)), self.sensors.model, self.sensors.state)
        if not chunk.overloads:  # the first run of this chunk in this process: compile or load it now
            # (a later run whose types differ, e.g. another log size, compiles at its first call:
            # fts_mj.simulation.run takes numba's compile events out of its wall time)
            args = self._args(0, min(CHUNK, self.steps), mj, nom, draw=False)
            chunk.compile(tuple(chunk.typeof_pyval(a) for a in args))
        self._prepared = (chunk, time.perf_counter() - t0)
        return self._prepared

    def last_tau(self) -> np.ndarray:
        """The last tick's torques (N, dof) [N m] (a view of the controller's work array)."""
        return self.law.tau

    def run(self, progress, alarms: list, diverged) -> tuple:
        """Every chunk to the end or to the first failure: (error or None, last step k,
        rows written, peak |tau| [N m]). ``alarms``: the list MuJoCo's warnings go to (the
        plant's ``watch_warnings``); ``diverged(t)``: the DivergenceError of a torque past
        ``sim.max_torque`` at t [s]; ``progress(k, steps)`` every 1000 steps."""
        chunk = self.prepare()[0]
        mj, nom = self._parts
        length = chunk_steps(self.src[4].shape[0])
        k0 = 0
        status, k = DONE, 0
        while k0 < self.steps:
            k1 = min(k0 + length, self.steps)
            status, k = chunk(*self._args(k0, k1, mj, nom))
            if progress is not None:  # after each step k with k % 1000 == 0, as the Python loop calls it
                for done in range(-(-k0 // 1000) * 1000, k + (status == DONE), 1000):
                    progress(done, self.steps)
            if status != DONE:
                break
            k0 = k1
        peak = float(self.out.peak[0])
        rows_written = int(self.out.count[0])
        if status == DONE:
            return None, self.steps - 1, rows_written, peak
        t = k * self.dt
        if status == DIVERGED:
            return diverged(t), k, rows_written, peak
        message = alarms[0] if alarms else (self.plant.warnings() or ["MuJoCo warning"])[0]
        return self.plant.warning_error(message, t), k, rows_written, peak
