"""The fused loop: physics steps, control ticks, gate decisions, logging and divergence checks
in one compiled function, entered from Python once per chunk of :data:`CHUNK` steps.

:func:`fts_mj.simulation.run` takes this path when a run is eligible (:func:`fallback_reason`
is None) and its own Python loop otherwise. Both do the same steps in the same order, with
the same arithmetic, so they give bitwise the same trajectory (tests/test_fused.py):

* ``mj_step1`` (MuJoCo's, called from compiled code through :mod:`fts_mj.model.native`), then
  MuJoCo's warning counters are read: a new warning stops the run at that step;
* h = ``qfrc_bias`` (or ``qfrc_bias - qfrc_passive``), the leader's x0, ẋ0 at t = k dt, the
  gate's masks of tick k, read from a per-step delivery table (the global schedule tabulated
  per step, or :attr:`fts_mj.network.links.LinkGate.table`);
* the control law: the compiled kernel :func:`fts_mj.control.compiled.tick` itself, gathering
  from the bindings' views of MjData (qpos, qvel, the sparse M, h) through the arms' indices,
  so n-DoF and mixed arms are covered alike; with ``control.period`` the tick runs every k-th
  step and the torque is held (zero-order hold); with ``actuator.torque_limit`` it is clipped;
* the divergence check (|tau| not finite or above ``sim.max_torque``), the log row, the torque
  into ``ctrl`` (over the gear), ``mj_step2``, the constraint-force peak, the warning counters.

Python is entered between chunks for progress, MuJoCo's warning texts and Ctrl-C (a
KeyboardInterrupt raised by a SIGINT during a chunk is delivered when the chunk returns,
within a few milliseconds to a second).

Not covered (the run then takes the Python loop, warns with :class:`FusedLoopWarning` and
records why in ``Run.loop_note``): the per-agent reference implementation (it is the slow
reference on purpose), plants other than MuJoCo's, ``plant.gravity = "paper"`` (the printed G
is evaluated with numpy's sin in Python), a controller model other than the plant's own,
sensors (noise, encoders, filters), and gates other than the global schedule and the
per-link tables.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from fts_mj.control.compiled import TAU, tick
from fts_mj.model.native import as_ptr, mj_step1, mj_step2

CHUNK = 1000  # steps per compiled call: progress, warnings and Ctrl-C are handled between chunks

# statuses the compiled chunk returns
DONE, WARNED_STEP1, DIVERGED, WARNED_STEP2 = range(4)


class FusedLoopWarning(UserWarning):
    """A run that asked for the compiled controller could not take the fused loop: it runs on
    the Python loop (same numbers, slower); the message says which feature is not covered."""


def fallback_reason(st, *, model, sensors) -> str | None:
    """None when the set-up run ``st`` can take the fused loop; else why not, in one line.

    ``model``: the controller's model (None = the plant's own), ``sensors``: the run's
    :class:`~fts_mj.model.sensors.Sensors` or None."""
    from fts_mj.model.native import available
    from fts_mj.model.plant import MujocoPlant
    from fts_mj.network.gate import IntermittentGate
    from fts_mj.network.links import LinkGate

    sc = st.scenario
    if sc.controller.implementation != "compiled":
        return f"controller.implementation = {sc.controller.implementation!r} (the per-agent reference)"
    if type(st.plant) is not MujocoPlant:
        return f"plant.kind = {sc.plant.kind!r} (the fused loop steps MuJoCo's plant only)"
    if st.plant._gravity == "paper":
        return "plant.gravity = 'paper' (the printed G is applied from Python)"
    if model is not None:
        return f"controller.model = {sc.controller.model!r} (a model other than the plant's own)"
    if sensors is not None:
        return "[sensor] keys are set (noise, encoders and filters run in Python)"
    if type(st.gate) not in (IntermittentGate, LinkGate):
        return f"the gate is a {type(st.gate).__name__} (the fused loop reads per-step delivery tables only)"
    return available()


def delivery_table(gate, steps: int, dt: float, e, eb) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(table (steps, L, 2) bool, cols (E,), bcols (E_B,)): link ``cols[e]`` of the table is G's
    link e, ``bcols`` G_B's; ``table[k, l, x]`` whether it delivers exchange x at t = k dt.

    The global schedule is one column (every link at once), asked of the schedule at exactly
    the times the Python loop asks (k * dt); a :class:`~fts_mj.network.links.LinkGate` gives
    its own table and the column of each link."""
    from fts_mj.network.links import LinkGate, link_key

    if isinstance(gate, LinkGate):
        cols = np.array([gate.index[link_key(int(s), int(r))] for s, r in zip(e.send, e.recv)], dtype=np.int64)
        bcols = np.array([gate.index[link_key(int(s), int(r))] for s, r in zip(eb.send, eb.recv)], dtype=np.int64)
        return np.ascontiguousarray(gate.table), cols, bcols
    on = gate.schedule.communicating_at(np.arange(steps) * dt)  # t = k dt, as the Python loop computes it
    table = np.repeat(on[:, None, None], 2, axis=2)
    return table, np.zeros(len(e.send), dtype=np.int64), np.zeros(len(eb.send), dtype=np.int64)


@njit(cache=True)
def _row_of(k, every, steps, rows):
    if k % every == 0:
        return k // every
    return rows - 1 if k == steps - 1 else -1


@njit(cache=True)
def _warned(warn, base):
    s = 0
    for w in range(warn.shape[0]):
        s += warn[w]
    return s != base


@njit(cache=True)
def _read_masks(table, k, cols, bcols, sx, mask, bmask, smask):
    """Step k's masks from the delivery table: G's exchange 1 and 2 (column sx), G_B's."""
    for e in range(mask.shape[0]):
        mask[e] = table[k, cols[e], 0]
        smask[e] = table[k, cols[e], sx]
    for e in range(bmask.shape[0]):
        bmask[e] = table[k, bcols[e], 0]


@njit(cache=True)
def _record(row, mask, bmask, smask, delivered, delivered_b, delivered_s, same_links, two):
    """Log the masks at ``row``, as the Python loop's record() does."""
    delivered[row, :] = mask
    if not same_links:
        delivered_b[row, :] = bmask
    if two:
        delivered_s[row, :] = smask


def _chunk(ma, da, k0, k1, steps, every, rows, hold, dt, limit, rows_written,
           qpos, qvel, Mv, bias, passive, h, subtract_passive, ctrl, act, gear, warn,
           qidx, didx, Midx, g, b, table, cols, bcols, sx, two, same_links,
           x0s, xd0s, P, work, heard_prev, log, tick_log, delivered, delivered_b, delivered_s,
           general, tlim, tau_cmd, tau_out, cmd_log, qfrc_c, track, cpeak, mask, bmask, smask, acc):
    """Steps k0..k1-1 of the run; returns (status, step, rows_written). acc[0] is the peak |tau|."""
    m = as_ptr(ma)
    d = as_ptr(da)
    n, dof = qidx.shape[0], qidx.shape[1]
    base = 0
    for w in range(warn.shape[0]):
        base += warn[w]
    clip = tlim.shape[0] > 0
    for k in range(k0, k1):
        t = k * dt
        mj_step1(m, d)
        if _warned(warn, base):  # a bad position or velocity: the state is not usable
            return WARNED_STEP1, k, rows_written
        if subtract_passive:
            for j in range(h.shape[0]):
                h[j] = bias[j] - passive[j]
        row = _row_of(k, every, steps, rows)
        r = k - k0
        if not general:  # the paper's loop: a tick every step, the kernel logs its own row
            _read_masks(table, k, cols, bcols, sx, mask, bmask, smask)
            if row >= 0:
                _record(row, mask, bmask, smask, delivered, delivered_b, delivered_s, same_links, two)
                rows_written = row + 1
            peak = tick(qpos, qvel, Mv, h, qidx, didx, Midx, g[0], g[1], g[2], b[0], b[1], b[2],
                        mask, bmask, smask, x0s[r], xd0s[r], P, work, heard_prev, log, row)
            if peak > acc[0]:  # over every step, logged or not
                acc[0] = peak
            if not peak <= limit:
                return DIVERGED, k, rows_written
            for i in range(n):
                for c in range(dof):
                    a = i * dof + c
                    ctrl[act[a]] = work[TAU, i, c] if gear.shape[0] == 0 else work[TAU, i, c] / gear[a]
        else:  # the arm as it is: a tick every ``hold`` steps, torque held and clipped
            if k % hold == 0:
                _read_masks(table, k, cols, bcols, sx, mask, bmask, smask)
                peak = tick(qpos, qvel, Mv, h, qidx, didx, Midx, g[0], g[1], g[2], b[0], b[1], b[2],
                            mask, bmask, smask, x0s[r], xd0s[r], P, work, heard_prev, tick_log, 0)
                if not peak <= limit:
                    if row >= 0:
                        rows_written = row
                    return DIVERGED, k, rows_written
                applied = 0.0
                for i in range(n):
                    for c in range(dof):
                        v = work[TAU, i, c]
                        tau_cmd[i, c] = v
                        if clip:  # np.clip: min(max(v, -lim), lim)
                            lo, hi = -tlim[c], tlim[c]
                            v = max(v, lo)
                            v = min(v, hi)
                        tau_out[i, c] = v
                        if abs(v) > applied:
                            applied = abs(v)
                if applied > acc[0]:  # Run.max_abs_torque: what the motors delivered
                    acc[0] = applied
            if row >= 0:
                log[row, :, :, :] = tick_log[0]  # vhat, phi, psi, s of the last tick (held)
                for i in range(n):
                    for c in range(dof):
                        log[row, 0, i, c] = qpos[qidx[i, c]]  # the true state, the applied torque
                        log[row, 1, i, c] = qvel[didx[i, c]]
                        log[row, 3, i, c] = tau_out[i, c]
                if clip:
                    cmd_log[row, :, :] = tau_cmd
                _record(row, mask, bmask, smask, delivered, delivered_b, delivered_s, same_links, two)
                rows_written = row + 1
            for i in range(n):
                for c in range(dof):
                    a = i * dof + c
                    ctrl[act[a]] = tau_out[i, c] if gear.shape[0] == 0 else tau_out[i, c] / gear[a]
        mj_step2(m, d)
        if track:  # the largest |qfrc_constraint| on each arm's joints
            for i in range(n):
                for c in range(dof):
                    v = abs(qfrc_c[didx[i, c]])
                    if v > cpeak[i]:
                        cpeak[i] = v
        if _warned(warn, base):  # a bad control or acceleration at this step
            return WARNED_STEP2, k, rows_written
    return DONE, k1 - 1, rows_written


def _callees_digest() -> str:
    """A digest of the modules whose compiled functions the chunk calls. numba's disk cache
    checks the caller's own file only: a chunk compiled with an older ``tick`` inlined would
    be loaded again after ``tick`` changed. The digest in the cached function's name gives
    each version of the callees a cache entry of its own."""
    import hashlib
    from pathlib import Path

    from fts_mj.control import compiled, implicit, params, sig
    from fts_mj.model import native

    h = hashlib.sha256()
    for mod in (compiled, params, sig, implicit, native):
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:12]


_chunk.__qualname__ = f"_chunk_{_callees_digest()}"
_chunk = njit(cache=True)(_chunk)


class FusedLoop:
    """One run's fused loop over the arrays :func:`fts_mj.simulation.run` allocated.

    ``log`` (rows, 7, N, dof), ``delivered`` (rows, E) and ``delivered_b`` (rows, E_B) (the same
    array when G_B = G), ``delivered_s`` (rows, E) or None are written in place, exactly as the
    Python loop writes them; ``cmd_log`` (rows, N, dof) when a torque limit is set. ``lead`` is
    the run's Leader (its ``series`` gives x0, ẋ0 per step of a chunk)."""

    def __init__(self, st, *, ctrl, lead, log, delivered, delivered_b, delivered_s, every: int, rows: int,
                 steps: int, hold: int, tlim, cmd_log):
        plant, scene = st.plant, st.scene
        d = plant.data
        sc = st.scenario
        self.plant, self.lead, self.steps, self.dt = plant, lead, steps, float(sc.sim.dt)
        e, eb = st.graph.edges, st.estimator_graph.edges
        self.ctrl = ctrl
        table, cols, bcols = delivery_table(st.gate, steps, self.dt, e, eb)
        two = delivered_s is not None
        n, dof = log.shape[2], log.shape[3]
        general = tlim is not None or hold > 1
        self.general = general
        self.log = log
        gear = plant._gear
        self._keep = (table, cols, bcols)  # the chunk reads these; keep them alive
        h = plant._h
        self.args = dict(
            steps=steps, every=every, rows=rows, hold=hold, dt=self.dt, limit=float(sc.sim.max_torque),
            qpos=d.qpos, qvel=d.qvel, Mv=d.M, bias=d.qfrc_bias, passive=d.qfrc_passive, h=h,
            subtract_passive=bool(plant._passive), ctrl=d.ctrl,
            act=np.ascontiguousarray(plant._act, dtype=np.int64),
            gear=np.zeros(0) if gear is None else np.ascontiguousarray(gear, dtype=float),
            warn=d.warning.number,
            qidx=np.ascontiguousarray(scene.qpos_adr, dtype=np.int64),
            didx=np.ascontiguousarray(scene.dof_adr, dtype=np.int64),
            Midx=np.ascontiguousarray(scene.M_index, dtype=np.int64),
            g=ctrl.g, b=ctrl.b, table=table, cols=cols, bcols=bcols, sx=1 if two else 0, two=two,
            same_links=delivered_b is delivered, P=ctrl.P, work=ctrl.work, heard_prev=ctrl.heard_prev,
            log=log, tick_log=np.zeros((1, 7, n, dof)), delivered=delivered,
            delivered_b=delivered_b, delivered_s=delivered if delivered_s is None else delivered_s,
            general=general, tlim=np.zeros(0) if tlim is None else np.ascontiguousarray(tlim, dtype=float),
            tau_cmd=np.zeros((n, dof)), tau_out=np.zeros((n, dof)),
            cmd_log=np.zeros((1, n, dof)) if cmd_log is None else cmd_log,
            qfrc_c=d.qfrc_constraint, track=bool(plant._track), cpeak=plant.constraint_peak,
            mask=np.zeros(len(e.send), dtype=np.bool_), bmask=np.zeros(len(eb.send), dtype=np.bool_),
            smask=np.zeros(len(e.send), dtype=np.bool_), acc=np.zeros(1))

    def last_tau(self) -> np.ndarray:
        """The last tick's torques (N, dof) [N m] (a view of the controller's work array)."""
        return self.ctrl.work[TAU]

    def run(self, progress, alarms: list, diverged) -> tuple:
        """Every chunk to the end or to the first failure: (error or None, last step k,
        rows written, peak |tau| [N m]). ``alarms``: the list MuJoCo's warnings go to (the
        plant's ``watch_warnings``); ``diverged(t)``: the DivergenceError of a torque past
        ``sim.max_torque`` at t [s]; ``progress(k, steps)`` every 1000 steps."""
        from fts_mj.model.native import addresses

        a = self.args
        ma, da = addresses(self.plant.model, self.plant.data)
        rows_written, k0 = 0, 0
        status, k = DONE, 0
        while k0 < self.steps:
            k1 = min(k0 + CHUNK, self.steps)
            # x0, ẋ0 of each step, as Leader.at(k dt) gives them (the same arithmetic)
            x0s, xd0s = self.lead.series(np.arange(k0, k1) * self.dt)
            status, k, rows_written = _chunk(ma, da, k0, k1, a["steps"], a["every"], a["rows"], a["hold"], a["dt"],
                                             a["limit"], rows_written, a["qpos"], a["qvel"], a["Mv"], a["bias"],
                                             a["passive"], a["h"], a["subtract_passive"], a["ctrl"], a["act"],
                                             a["gear"], a["warn"], a["qidx"], a["didx"], a["Midx"], a["g"], a["b"],
                                             a["table"], a["cols"], a["bcols"], a["sx"], a["two"], a["same_links"],
                                             np.ascontiguousarray(x0s), np.ascontiguousarray(xd0s), a["P"],
                                             a["work"], a["heard_prev"], a["log"], a["tick_log"], a["delivered"],
                                             a["delivered_b"], a["delivered_s"], a["general"], a["tlim"],
                                             a["tau_cmd"], a["tau_out"], a["cmd_log"], a["qfrc_c"], a["track"],
                                             a["cpeak"], a["mask"], a["bmask"], a["smask"], a["acc"])
            if progress is not None:  # after each step k with k % 1000 == 0, as the Python loop calls it
                for done in range(-(-k0 // 1000) * 1000, k + (status == DONE), 1000):
                    progress(done, self.steps)
            if status != DONE:
                break
            k0 = k1
        peak = float(a["acc"][0])
        if status == DONE:
            return None, self.steps - 1, rows_written, peak
        t = k * self.dt
        if status == DIVERGED:
            return diverged(t), k, rows_written, peak
        message = alarms[0] if alarms else (self.plant.warnings() or ["MuJoCo warning"])[0]
        return self.plant.warning_error(message, t), k, rows_written, peak
