"""The environments' step in one compiled call (MuJoCo's plant): from the agents' torques to the
next control tick's observation.

:func:`advance` runs what :class:`~fts_mj.envs.core.SyncCore` would otherwise drive one Python
call at a time, composed of the stages the fused chunk (:mod:`fts_mj.fused`) calls, so the
arithmetic is the chunk's: the divergence check of the torques, :func:`~fts_mj.fused.actuate`,
then per physics step :func:`~fts_mj.fused.log_step` and
:func:`~fts_mj.fused.physics_second` (ctrl, ``mj_step2``, the constraint peak, the warning
counters), with the command held through the steps between ticks
(:func:`~fts_mj.fused.physics_first` each); at the next tick ``mj_step1``, the sensors
(:func:`~fts_mj.model.sensors.sense`), the channel (:func:`~fts_mj.network.delivery.deliver`)
and the tick's payloads into the ring; then :func:`gather` writes the observation into the
arrays it is given. Python is entered once per environment step: the leader's x0, ẋ0 and the
sensor noise come in blocks of :data:`BLOCK` ticks drawn up front (the same streams, read in
the same order, so the same numbers as one tick at a time).
"""
from __future__ import annotations

import numpy as np

from fts_mj.borrow import borrowed
from fts_mj.jitcache import njit, source_digest  # numba's njit, its cache stamped with the package's source
from fts_mj.fused import actuate, log_step, physics_first, physics_second, row_of
from fts_mj.envs.rewards import tracking_reward
from fts_mj.model.native import as_ptr
from fts_mj.model.sensors import sense
from fts_mj.network.delivery import deliver

BLOCK = 512  # control ticks of leader states and sensor noise drawn per Python refill

# statuses advance returns
TICK, END, DIVERGED, WARNED, NONFINITE = range(5)


@njit(cache=True)
def gather(k, done, run, view, obs):
    """The observation at step k into ``obs`` = (state (N, 2, dof), payload (N, S, 2, dof),
    in_use (N, S) int8, fresh (N, S) int8, age (N, S) [s], x, ẋ (N, dof) the true state [rad],
    [rad/s]), as :meth:`fts_mj.envs.core.SyncCore.observe` documents it: per slot the payload of
    the data its link has in use (zeros where none), whether a new message arrived, the data's
    age; ``state`` the measured state of the tick, or the true one when ``done`` (the run
    ended). ``run`` = (cfg, mj, true, meas, wire, dl, out, act, tick_row, sensors, ring, xm, xdm);
    ``view`` = (edge, valid, sender, col) (N, S), the slots' link, mask, sender and column
    (``obs[7]``, the reward, is :func:`_advance`'s)."""
    cfg, wire, dl, ring, xm, xdm = run[0], run[4], run[5], run[10], run[11], run[12]
    xs, vs, qidx, didx = run[2]
    edge, valid, sender, col = view
    state, payload, in_use, fresh, age, xt, xdt = obs[0], obs[1], obs[2], obs[3], obs[4], obs[5], obs[6]
    n, n_slots, dof = edge.shape[0], edge.shape[1], qidx.shape[1]
    chan = wire.in_use.shape[0] > 0
    kk = min(k, cfg.steps - 1)
    for i in range(n):
        for c in range(dof):
            xt[i, c] = xs[qidx[i, c]]
            xdt[i, c] = vs[didx[i, c]]
            state[i, 0, c] = xt[i, c] if done else xm[i, c]
            state[i, 1, c] = xdt[i, c] if done else xdm[i, c]
        for s in range(n_slots):
            e = edge[i, s]
            use = dl.mask[e] and valid[i, s]
            w = 1.0 if use else 0.0  # a multiplication, as numpy's payload * mask: -0.0 and NaN alike
            g, j = dl.gslot[e], sender[i, s]
            for f in range(2):
                for c in range(dof):
                    payload[i, s, f, c] = ring[g, f, j, c] * w
            in_use[i, s] = 1 if use else 0
            fresh[i, s] = 1 if (dl.got[e] and valid[i, s]) else 0
            age[i, s] = (kk - wire.in_use[kk, col[i, s], 0]) * cfg.dt if (chan and use) else 0.0


@njit(cache=True)
def _tick(k, base, m, d, run, t0, lead, noise):
    """The next tick's stages up to the channel at step k: ``mj_step1`` and h, the sensors (the
    noise of tick k / hold, row k / hold - t0 of ``noise``), the channel, the tick's payloads
    (x, ẋ measured; the leader's ``lead`` row) into the ring. Returns the status."""
    cfg, mj, true, meas, wire, dl, ring, xm, xdm = run[0], run[1], run[2], run[3], run[4], run[5], run[10], \
        run[11], run[12]
    sm, ss = run[9]
    qidx, didx = true[2], true[3]
    n, dof = qidx.shape[0], qidx.shape[1]
    if not physics_first(m, d, mj, true[0], qidx, didx, base):
        return WARNED
    r = k // cfg.hold - t0
    if cfg.sensed:
        sense(r, true, noise, sm, ss)
    for i in range(n):
        for c in range(dof):
            xm[i, c] = meas[0][i * dof + c] if cfg.sensed else true[0][qidx[i, c]]
            xdm[i, c] = meas[1][i * dof + c] if cfg.sensed else true[1][didx[i, c]]
    deliver(k, wire, dl)
    slot = dl.slot[0]
    for c in range(dof):
        ring[slot, 0, 0, c] = lead[0][r, c]
        ring[slot, 1, 0, c] = lead[1][r, c]
    for i in range(n):
        for c in range(dof):
            ring[slot, 0, i + 1, c] = xm[i, c]
            ring[slot, 1, i + 1, c] = xdm[i, c]
    return TICK


def _advance(start, k, tau, base, run, t0, lead, noise, view, obs, reward):
    """From step k (a control tick whose stages up to the channel ran) to the next tick, with the
    torques ``tau`` (N, dof) [N m]; with ``start`` only the tick stages at k (the episode's
    first). Returns (status, k): TICK (k the new tick, its stages up to the channel done), END
    (k = steps), DIVERGED (|tau| not finite or above ``sim.max_torque``; k unchanged, the row
    logged), WARNED (a MuJoCo warning at step k), NONFINITE (the new tick's measured state is
    not finite). The observation is gathered into ``obs`` in every case (:func:`gather`); with
    ``reward``, at a new tick, the default reward too (``obs[7]`` (N,),
    :func:`~fts_mj.envs.rewards.tracking_reward` at the tick's state and leader)."""
    # borrowed views of the bundles' arrays (fts_mj.borrow), held by the caller for the call: no
    # reference counts at each stage's entry and field read (as the fused chunk)
    run, lead, noise, view, obs = borrowed((run, lead, noise, view, obs))
    cfg, mj, true, meas, wire, dl, out, act, tick_row = run[0], run[1], run[2], run[3], run[4], run[5], run[6], \
        run[7], run[8]
    m = as_ptr(mj.m)
    d = as_ptr(mj.d)
    qidx, didx = true[2], true[3]
    n, dof = qidx.shape[0], qidx.shape[1]
    status = TICK
    if start:
        status = _tick(k, base, m, d, run, t0, lead, noise)
    else:
        peak = 0.0  # max |tau|, NaN when a torque is not finite (as the Python loop's check)
        for i in range(n):
            for c in range(dof):
                v = abs(tau[i, c])
                if not np.isfinite(v):
                    peak = np.nan
                elif v > peak and peak == peak:
                    peak = v
        row = row_of(k, cfg.every, cfg.steps, cfg.rows)
        if not peak <= cfg.limit:
            if row >= 0:  # the failing tick's row, as run() logs it
                log_step(row, k, true, meas, tick_row, tau, tau, cfg, out, dl, wire)
            status = DIVERGED
        else:
            applied = actuate(tau, act)
            if applied > out.peak[0]:
                out.peak[0] = applied
            while True:  # this step, then the steps to the next tick with the command held
                if row >= 0:
                    log_step(row, k, true, meas, tick_row, act.tau_out, act.tau_cmd, cfg, out, dl, wire)
                if not physics_second(m, d, mj, act.tau_out, didx, base):
                    status = WARNED
                    break
                k += 1
                if k >= cfg.steps:
                    status = END
                    break
                if k % cfg.hold == 0:
                    status = _tick(k, base, m, d, run, t0, lead, noise)
                    if status == TICK:
                        xm, xdm = run[11], run[12]
                        for i in range(n):
                            for c in range(dof):
                                if not (np.isfinite(xm[i, c]) and np.isfinite(xdm[i, c])):
                                    status = NONFINITE
                    break
                if not physics_first(m, d, mj, true[0], qidx, didx, base):
                    status = WARNED
                    break
                row = row_of(k, cfg.every, cfg.steps, cfg.rows)
    gather(k, status != TICK, run, view, obs)
    if reward and status == TICK:
        r = k // cfg.hold - t0
        obs[7][:] = tracking_reward(obs[5], obs[6], lead[0][r], lead[1][r], act.tau_out)
    return status, k


# the package's source digest in the cached function's name (as fused.py's chunks have it): a
# cache entry per version of the source (fts_mj.jitcache stamps the cache with it as well)
_advance.__qualname__ = f"_advance_{source_digest()[:12]}"
advance = njit(cache=True)(_advance)
