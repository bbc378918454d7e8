"""The followers' control law compiled with numba: the default fast path.

Same arithmetic as :mod:`fts_mj.control.batch` (and so as the per-agent reference
:mod:`fts_mj.control.reference`), written as loops over agents and their links: agent i reads its own
state, and of its neighbours only what the gate delivered (``mask``). One call per tick
gathers the state from the plant's buffers, computes every torque, advances the
estimators and writes the log row, so the Python interpreter is touched once per step.

Why numba: the paper's scenario has 4 arms; at that size numpy's per-call overhead (~1 us
a call, ~60 calls a tick) costs 15x MuJoCo's own step. Compiled, a tick costs about as much
as the physics.
"""
from __future__ import annotations

import types

import numpy as np
from numba import prange

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source
from fts_mj.control.implicit import solve_warm as _solve
from fts_mj.control.params import Discretization, LawParams, PhiDot
from fts_mj.control.sig import chord, floor_slope, sig_dsig1, sigc1
from fts_mj.network.delivery import RS, RV, RVH, RX, new_delivery, new_ring

# rows of the work array (16, N, dof); ROOTS on: the implicit law's last two roots of each of its
# three equations (estimator, virtual error, position; older first), its solver's warm starts
VHAT, PREV_PHI, PHI, PHI_DOT, S, PSI, TAU, VHAT_NEXT, VHAT_RATE, BRACKET, ROOTS = range(11)
WORK_ROWS = ROOTS + 6
# rows of the per-link scratch (5, dof, E + N): sig and dsig of x_i - x_j, sig of s_i - s_j per
# link of G, and the implicit solver's weights and offsets (agent i's at g_start[i] + i on)
SX, DSX, SS, CW, CO = range(5)
SCRATCH_ROWS = 5
# columns of the log array (rows, 7, N, dof)
LOG_FIELDS = ("x", "xd", "vhat", "tau", "phi", "psi", "s")
_BACKWARD = int(PhiDot.BACKWARD)  # a compile-time constant for the kernel
_IMPLICIT = int(Discretization.IMPLICIT)


def _renamed(fn, name: str):
    """A copy of the function ``fn`` named ``name``: numba caches a compiled function under its
    qualified name, so one body compiled two ways needs two names."""
    g = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    g.__qualname__ = name
    g.__doc__ = fn.__doc__
    return g


def _tick(src, net, dl, ring, x0, xd0, P, work, heard_prev, log, row):
    """One control tick for all followers; returns max |tau| (NaN if any is not finite).

    ``src`` = (xs, vs, Ms, hs, qidx, didx, Midx): flat buffers (x, ẋ, sparse M, C ẋ + G) and
    qidx, didx (N, dof), Midx (N, dof, dof) where each arm's entries sit in them (dof is read
    from qidx); ``net`` = (g_send, g_w, g_start, b_send, b_w, b_start, g_twin, scratch): links of
    G and G_B grouped by receiver (g_start has N + 1 entries), sender 0 the leader, g_twin (E,)
    each link's reverse in G (-1: none), and ``scratch`` (SCRATCH_ROWS, dof, E + N) the kernel's
    workspace (:class:`CompiledFollowers` builds both); ``dl`` a
    :class:`~fts_mj.network.delivery.Delivery` (which links' data is in use, and in which slot
    of ``ring``); ``ring`` (depth, 4, N + 1, dof) the payload ring, this tick's payloads written
    to slot ``dl.slot[0]``; x0, xd0 (dof,) the leader's state. P: a LawParams. work:
    (WORK_ROWS, N, dof) state and outputs; log: (rows, 7, N, dof), written at ``row`` when row >= 0.

    The cost is the fractional powers (a glibc ``pow`` is ~20 ns, the rest of a link's terms a
    few): one per link and joint serves sig and dsig of (16) (:func:`~fts_mj.control.sig.sig_dsig1`),
    and a link whose reverse reads the same tick's data shares its power with it, since
    sig(-z) = -sig(z) and dsig(-z) = dsig(z) exactly. Every loop over agents writes agent i's
    rows only (a link's scratch belongs to its receiver), so the loops are ``prange``: compiled
    with ``parallel=True`` (:data:`tick_parallel`) the result is bitwise the same for any
    thread count."""
    xs, vs, Ms, hs, qidx, didx, Midx = src
    g_send, g_w, g_start, b_send, b_w, b_start, g_twin, scr = net
    mask, bmask, smask, gslot, sslot, bslot = dl.mask, dl.bmask, dl.smask, dl.gslot, dl.sslot, dl.bslot
    n, dof = qidx.shape[0], qidx.shape[1]
    k1, k2, k3, k4 = P.k1, P.k2, P.k3, P.k4
    a_, y, y1, u, alpha = P.a, P.y, P.y1, P.u, P.alpha
    dl_, dle, floor, dt = P.sig_delta, P.estimator_sig_delta, P.phi_dot_floor, P.dt
    cdl, cdle, dfl = chord(alpha, dl_), chord(u, dle), floor_slope(alpha, floor)
    backward = P.phi_dot == _BACKWARD
    implicit = P.discretization == _IMPLICIT
    cur = dl.slot[0]
    R = ring[cur]  # this tick's payloads: x, x', vhat, s of the leader (row 0) and each follower
    for c in range(dof):
        R[RX, 0, c] = x0[c]
        R[RV, 0, c] = xd0[c]
        R[RVH, 0, c] = xd0[c]  # the leader sends its true velocity in place of an estimate
    for i in prange(n):
        for c in range(dof):
            R[RX, i + 1, c] = xs[qidx[i, c]]
            R[RV, i + 1, c] = vs[didx[i, c]]
            R[RVH, i + 1, c] = work[VHAT, i, c]
    # sig and dsig of x_i - x_j on each link, one power per link and joint (or per pair)
    for i in prange(n):
        for e in range(g_start[i], g_start[i + 1]):
            t = g_twin[e]
            if t >= 0 and t < e and gslot[e] == cur and gslot[t] == cur:
                continue  # the reverse link's, negated: read below
            j = g_send[e]
            for c in range(dof):
                scr[SX, c, e], scr[DSX, c, e] = sig_dsig1(R[RX, i + 1, c] - ring[gslot[e], RX, j, c],
                                                          alpha, dl_, cdl, floor, dfl)
    # exchange 1: phi (16), phi' and s (18)
    for i in prange(n):
        heard = False
        for c in range(dof):
            phi = 0.0
            phid = 0.0
            for e in range(g_start[i], g_start[i + 1]):
                w = g_w[e] * mask[e]
                j = g_send[e]
                dx = R[RX, i + 1, c] - ring[gslot[e], RX, j, c]
                dv = R[RV, i + 1, c] - ring[gslot[e], RV, j, c]
                t = g_twin[e]
                if t >= 0 and t < e and gslot[e] == cur and gslot[t] == cur:
                    sx, dsx = -scr[SX, c, t], scr[DSX, c, t]
                else:
                    sx, dsx = scr[SX, c, e], scr[DSX, c, e]
                phi += w * (k1 * dx + k2 * sx)
                phid += w * (k1 * dv + k2 * dsx * dv)
                if w > 0.0:
                    heard = True
            phi = -phi
            phid = -phid
            work[PHI, i, c] = phi
            if backward:
                phid = (phi - work[PREV_PHI, i, c]) / dt
            work[PHI_DOT, i, c] = phid
            s = R[RV, i + 1, c] - work[VHAT, i, c] - phi
            work[S, i, c] = s
            R[RS, i + 1, c] = s
        if backward:
            if not (heard and heard_prev[i]):
                for c in range(dof):
                    work[PHI_DOT, i, c] = 0.0
            for c in range(dof):
                work[PREV_PHI, i, c] = work[PHI, i, c]
            heard_prev[i] = heard
    # sig of s_i - s_j on each link (the explicit law's psi), shared by pairs as above
    if not implicit:
        for i in prange(n):
            for e in range(g_start[i], g_start[i + 1]):
                t = g_twin[e]
                if t >= 0 and t < e and sslot[e] == cur and sslot[t] == cur:
                    continue
                j = g_send[e]
                for c in range(dof):
                    scr[SS, c, e] = sigc1(R[RS, i + 1, c] - ring[sslot[e], RS, j, c], alpha, dl_, cdl)
    # exchange 2: psi (17), tau (25), estimator (19)
    for i in prange(n):
        if implicit:
            _implicit_agent(i, net, dl, ring, P, work)
        for c in range(0 if implicit else dof):  # the explicit law, as printed
            psi = 0.0
            for e in range(g_start[i], g_start[i + 1]):
                w = g_w[e] * smask[e]
                ds = R[RS, i + 1, c] - ring[sslot[e], RS, g_send[e], c]
                t = g_twin[e]
                ss = -scr[SS, c, t] if t >= 0 and t < e and sslot[e] == cur and sslot[t] == cur else scr[SS, c, e]
                psi += w * (k3 * ds + k4 * ss)
            psi = -psi
            work[PSI, i, c] = psi
            z = 0.0
            for e in range(b_start[i], b_start[i + 1]):
                vj = ring[bslot[e], RVH, b_send[e], c]
                z += (b_w[e] * bmask[e]) * (work[VHAT, i, c] - vj)
            sz = sigc1(z, u, dle, cdle)
            work[VHAT_RATE, i, c] = -y1 * sz  # d vhat / dt of (19), for continuous-time baselines
            work[VHAT_NEXT, i, c] = work[VHAT, i, c] - dt * y1 * sz
            vh = work[VHAT, i, c]
            work[BRACKET, i, c] = (psi + work[PHI_DOT, i, c] + y * work[PHI, i, c] - a_ * work[S, i, c]
                                   - y * (R[RV, i + 1, c] - vh))
        for r in range(dof):
            # M_i v + h_i, summed in column order (the 2-DoF sum is M[r,0] v0 + M[r,1] v1 + h)
            t = Ms[Midx[i, r, 0]] * work[BRACKET, i, 0]
            for c in range(1, dof):
                t += Ms[Midx[i, r, c]] * work[BRACKET, i, c]
            t += hs[didx[i, r]]
            work[TAU, i, r] = t
    for i in prange(n):
        for c in range(dof):
            if row >= 0:
                log[row, 0, i, c] = R[RX, i + 1, c]
                log[row, 1, i, c] = R[RV, i + 1, c]
                log[row, 2, i, c] = work[VHAT, i, c]
                log[row, 3, i, c] = work[TAU, i, c]
                log[row, 4, i, c] = work[PHI, i, c]
                log[row, 5, i, c] = work[PSI, i, c]
                log[row, 6, i, c] = work[S, i, c]
            work[VHAT, i, c] = work[VHAT_NEXT, i, c]
    peak = 0.0  # max is exact in any order; summed serially all the same
    for i in range(n):
        for c in range(dof):
            t = work[TAU, i, c]
            if not np.isfinite(t):
                return np.nan
            if abs(t) > peak:
                peak = abs(t)
    return peak


# the same body twice: serial (prange is range) and threaded, each cached under its own name.
# The serial one is inlined into its callers (the fused chunk, by way of fts_mj.fused.paper_stage):
# a call passes the ~30 arrays of its bundles field by field, and the inlined tick is the faster
# step. The threaded one cannot be (its loops would take the caller's serial flags).
tick = njit(cache=True, inline="always")(_tick)
tick_parallel = njit(cache=True, parallel=True)(_renamed(_tick, "tick_parallel"))

# Teams of at least this many arms are offered numba's threads. Whether threads pay depends on
# the machine's cores and on how busy they are: a threaded loop waits at its end for its
# slowest thread, and on shared cores that is one the operating system has not scheduled (a
# loaded bench measured threads 15-237x slower than serial). So a team takes them only on a
# clear, repeated win measured on idle enough cores, once per process (N, thread count):
# scripts/bench_parallel_tick.py; docs/explanation/fused-loop.md. Either way the numbers are
# bitwise the same; NUMBA_NUM_THREADS=1 keeps every team serial.
PARALLEL_MIN = 64
CLEAR_WIN = 0.7  # the threaded tick must take at most this fraction of the serial one's time
_THREADED: dict[tuple[int, int], bool] = {}  # (N, threads) -> the threaded tick was chosen


def threaded(n: int, probe: tuple | None = None) -> bool:
    """Whether a team of ``n`` arms takes :data:`tick_parallel`: at least :data:`PARALLEL_MIN`
    arms, more than one numba thread (``numba.set_num_threads``, NUMBA_NUM_THREADS), a core
    free for each thread (:func:`cores_free`) and the threaded tick measured clearly faster on
    this machine (:func:`_threaded_is_faster`). ``probe``: :func:`tick`'s arguments for a team
    whose choice is not made yet (copies of its state are ticked); without one an undecided team
    stays serial. The choice is kept for the process."""
    from numba import get_num_threads

    threads = get_num_threads()
    if n < PARALLEL_MIN or threads < 2:
        return False
    key = (n, threads)
    if key not in _THREADED:
        if probe is None:
            return False
        # on busy cores no probe at all: neither the threaded kernel's compile nor a measurement
        # that a lull between other jobs would tip the wrong way
        _THREADED[key] = cores_free(threads) and _threaded_is_faster(probe)
    return _THREADED[key]


def cores_free(threads: int) -> bool:
    """Whether the machine has a core for each of ``threads`` threads: the 1-minute load average
    of the others (this process's own runnable thread taken off) leaves ``threads`` of the CPUs
    this process may use idle, to within half a core."""
    import os

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    others = max(os.getloadavg()[0] - 1.0, 0.0)
    return cpus - others >= threads - 0.5


def clear_win(serial: list[float], par: list[float], margin: float = CLEAR_WIN) -> bool:
    """Whether threads win clearly over interleaved timings [s] of the same work, ``serial[r]``
    and ``par[r]`` taken side by side in round r: the median of the rounds' ratios and the ratio
    of the best times both at most ``margin`` (one lucky round, or one stalled one, does not
    decide)."""
    ratios = sorted(p / s for s, p in zip(serial, par))
    mid = len(ratios) // 2
    median = ratios[mid] if len(ratios) % 2 else 0.5 * (ratios[mid - 1] + ratios[mid])
    return median <= margin and min(par) <= margin * min(serial)


def _threaded_is_faster(args: tuple, ticks: int = 10, rounds: int = 7) -> bool:
    """Time ``ticks`` serial and threaded ticks side by side in each of ``rounds`` rounds (the
    order alternating), on copies of the mutable arguments of :func:`tick` (``args``: its 11
    arguments), after one untimed call of each (their compile or cache load, the thread pool's
    start); True on a :func:`clear_win`."""
    import time

    src, net, dl, ring, x0, xd0, P, work, heard, log, _row = args
    copies = lambda: ((*net[:7], net[7].copy()), ring.copy(), work.copy(), heard.copy(), log.copy())  # noqa: E731
    times: dict = {tick: [], tick_parallel: []}
    for kernel in times:  # compile (or load) both, and start the threads, before timing
        n2, r2, w2, h2, l2 = copies()
        kernel(src, n2, dl, r2, x0, xd0, P, w2, h2, l2, -1)
    for r in range(rounds):
        for kernel in ((tick, tick_parallel) if r % 2 == 0 else (tick_parallel, tick)):
            n2, r2, w2, h2, l2 = copies()
            t0 = time.perf_counter()
            for _ in range(ticks):
                kernel(src, n2, dl, r2, x0, xd0, P, w2, h2, l2, -1)
            times[kernel].append(time.perf_counter() - t0)
    return clear_win(times[tick], times[tick_parallel])


class CompiledFollowers:
    """All followers' controllers through :func:`tick`.

    ``edges``, ``estimator_edges``: the links of G and G_B (:class:`fts_mj.network.graph.EdgeList`,
    sorted by receiver); ``vhat0`` (N, dof) [rad/s] the estimators' initial values (its shape sets dof);
    ``depth``: slots of the payload ring :meth:`step` reads delayed and held data from
    (:attr:`fts_mj.network.delivery.Wire.depth`; 1: each tick's own payloads)."""

    def __init__(self, law: LawParams, edges, estimator_edges, vhat0: np.ndarray, *, depth: int = 1):
        n = edges.n
        self.n = n
        vhat0 = np.asarray(vhat0, dtype=float).reshape(n, -1)
        self.dof = dof = vhat0.shape[1]
        self.P = LawParams(*law)  # a plain NamedTuple: numba types it by its fields
        self.g = (edges.send.astype(np.int64), edges.weight.astype(float), _starts(edges))
        self.b = (estimator_edges.send.astype(np.int64), estimator_edges.weight.astype(float), _starts(estimator_edges))
        self.work = np.zeros((WORK_ROWS, n, dof))
        self.work[VHAT] = vhat0
        self.heard_prev = np.zeros(n, dtype=np.bool_)
        self._eye_q = np.arange(dof * n, dtype=np.int64).reshape(n, dof)
        self._eye_M = np.arange(dof * dof * n, dtype=np.int64).reshape(n, dof, dof)
        self._nolog = np.zeros((1, 7, n, dof))
        # the kernel's per-link workspace, allocated once (a tick allocates nothing)
        scratch = np.zeros((SCRATCH_ROWS, dof, len(edges.send) + n))
        self.net = (*self.g, *self.b, _twins(edges), scratch)
        self.ring = new_ring(depth, n, dof)
        # the masks-only interface (tick, torque): this tick's own payloads, slot 0
        self._ring1 = new_ring(1, n, dof)
        self._dl1 = new_delivery(len(edges.send), len(estimator_edges.send))

    vhat = property(lambda self: self.work[VHAT].copy())
    phi = property(lambda self: self.work[PHI].copy())
    phi_dot = property(lambda self: self.work[PHI_DOT].copy())
    s = property(lambda self: self.work[S].copy())
    psi = property(lambda self: self.work[PSI].copy())
    tau = property(lambda self: self.work[TAU].copy())

    def tick(self, src, x0, xd0, masks, log, row) -> float:
        """:func:`tick` on this team's links and state, every neighbour's data of this tick; returns
        max |tau| [N m] (NaN if not finite). ``src`` = (xs, vs, Ms, hs, qidx, didx, Midx) as :func:`tick`.

        ``masks`` = (mask, bmask, smask): ``mask`` (E,), ``bmask`` (E_B,) the links of G and G_B that
        delivered exchange 1; ``smask`` (E,) those of G that delivered exchange 2 (s), None: ``mask``."""
        mask, bmask, smask = masks
        dl = self._dl1
        dl.mask[:] = mask
        dl.bmask[:] = bmask
        dl.smask[:] = mask if smask is None else smask
        kernel = tick_parallel if threaded(self.n) else tick
        return kernel(src, self.net, dl, self._ring1, x0, xd0, self.P, self.work, self.heard_prev, log, row)

    def step(self, src, dl, x0, xd0, log, row) -> float:
        """:func:`tick` with the deliveries ``dl`` (a :class:`~fts_mj.network.delivery.Delivery`
        filled by :func:`~fts_mj.network.delivery.deliver`, delayed and held data read from this
        team's payload ring); ``src`` = (xs, vs, Ms, hs, qidx, didx, Midx) as :func:`tick`."""
        kernel = tick_parallel if threaded(self.n) else tick
        return kernel(src, self.net, dl, self.ring, x0, xd0, self.P, self.work, self.heard_prev, log, row)

    def torque(self, x, xd, M, h, x0, xd0, mask, est_mask, s_mask=None) -> np.ndarray:
        """One tick from plain arrays, for any plant and for the equality tests: torques (N, dof) [N m].

        ``x``, ``xd`` (N, dof), ``M`` (N, dof, dof), ``h`` (N, dof), the leader's ``x0``, ``xd0`` (dof,), and
        per-link delivery masks of G and G_B, (E,) and (E_B,) bool, and ``s_mask`` (E,) of G's exchange 2
        (None: ``mask``). Advances the estimators."""
        x, xd, h = (np.ascontiguousarray(a, dtype=float).reshape(-1) for a in (x, xd, h))
        M = np.ascontiguousarray(M, dtype=float).reshape(-1)
        masks = (np.asarray(mask, np.bool_), np.asarray(est_mask, np.bool_),
                 None if s_mask is None else np.asarray(s_mask, np.bool_))
        self.tick((x, xd, M, h, self._eye_q, self._eye_q, self._eye_M), np.asarray(x0, float),
                  np.asarray(xd0, float), masks, self._nolog, -1)
        return self.work[TAU].copy()

    def rates(self, x, xd, vhat, M, h, x0, xd0, mask, est_mask) -> tuple[np.ndarray, np.ndarray]:
        """The law as a continuous-time vector field: torques (N, dof) [N m] and d vhat/dt (N, dof)
        [rad/s^2] at the estimate ``vhat`` (N, dof), without advancing any state (analytic φ̇)."""
        if self.P.phi_dot == _BACKWARD:
            raise ValueError("rates() needs controller.phi_dot = 'analytic': a backward difference has memory")
        if self.P.discretization == _IMPLICIT:
            raise ValueError("rates() needs controller.discretization = 'explicit': the implicit law is a map, "
                             "not a vector field")
        self.work[VHAT] = vhat
        tau = self.torque(x, xd, M, h, x0, xd0, mask, est_mask)
        return tau, self.work[VHAT_RATE].copy()


@njit(cache=True)
def _implicit_agent(i, net, dlv, ring, P, work):
    """Agent i's part of exchange 2 under ``controller.discretization = "implicit"``: v̂⁺ from
    (19), s⁺ from (17)-(18) and x⁺ from (16), each by backward Euler with the neighbours held
    (docs/discretization.md); writes v̂⁺, d v̂/dt, ψ(s⁺), Δφ/dt and the bracket of (25) into
    ``work``, and each equation's root to its warm starts (rows ROOTS on, see
    :func:`~fts_mj.control.implicit.solve_warm`). ``net``, ``dlv`` (the Delivery), ``ring`` as
    :func:`tick` (this tick's payloads already in the ring, sig(x_i - x_j) in the scratch's SX
    row); the equations' weights and offsets go to agent i's part of the scratch (rows CW, CO
    from g_start[i] + i)."""
    g_send, g_w, g_start, b_send, b_w, b_start, g_twin, scr = net
    mask, bmask, smask, gslot, sslot, bslot = dlv.mask, dlv.bmask, dlv.smask, dlv.gslot, dlv.sslot, dlv.bslot
    R = ring[dlv.slot[0]]
    dof = work.shape[2]
    k1, k2, k3, k4, a_, y, y1, u, alpha = P.k1, P.k2, P.k3, P.k4, P.a, P.y, P.y1, P.u, P.alpha
    dl, dle, dt = P.sig_delta, P.estimator_sig_delta, P.dt
    cdl, cdle = chord(alpha, dl), chord(u, dle)
    cur = dlv.slot[0]
    lo, hi = g_start[i] + i, g_start[i + 1] + i + 1  # agent i's part of the scratch
    for c in range(dof):
        cw = scr[CW, c, lo:hi]
        co = scr[CO, c, lo:hi]
        vh = work[VHAT, i, c]
        si = R[RS, i + 1, c]
        # (19): W + dt y1 B sig(W)^u = z, W the disagreement at v̂⁺, B the sum of delivered b_ij
        z = 0.0
        bsum = 0.0
        for e in range(b_start[i], b_start[i + 1]):
            vj = ring[bslot[e], RVH, b_send[e], c]
            wb = b_w[e] * bmask[e]
            z += wb * (vh - vj)
            bsum += wb
        sz = 0.0
        if bsum > 0.0:
            cw[0] = dt * y1 * bsum
            co[0] = 0.0
            sz = sigc1(_solve(1.0, cw, co, 1, u, dle, z, work[ROOTS:ROOTS + 2, i, c]), u, dle, cdle)
        work[VHAT_RATE, i, c] = -y1 * sz
        dvh = -dt * y1 * sz
        work[VHAT_NEXT, i, c] = vh + dvh
        # (17)-(18): s⁺ = s + dt (psi(s⁺) - (a + y) s⁺) - (v̂⁺ - v̂), the neighbours' s_j held;
        # unknown ds = s⁺ - s_i, offsets s_j - s_i
        m = 0
        asum = 0.0
        rhs = -dvh - dt * (a_ + y) * si
        for e in range(g_start[i], g_start[i + 1]):
            w = g_w[e] * smask[e]
            if w > 0.0:
                o = ring[sslot[e], RS, g_send[e], c] - si
                cw[m] = dt * k4 * w
                co[m] = o
                asum += w
                rhs += dt * k3 * w * o
                m += 1
        ds = _solve(1.0 + dt * (a_ + y + k3 * asum), cw, co, m, alpha, dl, rhs, work[ROOTS + 2:ROOTS + 4, i, c])
        psi = 0.0
        for e in range(g_start[i], g_start[i + 1]):
            w = g_w[e] * smask[e]
            if w > 0.0:
                d = ds - (ring[sslot[e], RS, g_send[e], c] - si)
                psi += w * (k3 * d + k4 * sigc1(d, alpha, dl, cdl))
        work[PSI, i, c] = -psi
        # (16): x⁺ = x + dt x'⁺ with x'⁺ = v̂⁺ + s⁺ + phi(x⁺), the neighbours' next positions
        # predicted as x_j + dt x'_j; unknown eta = x⁺ - x_i - dt x'_i = dt² x''_i, offsets
        # o_j = x_j - x_i + dt (x'_j - x'_i)
        # right side dt (ds + dv̂ - phi_i + k1 sum_j a_ij o_j), its k1 (x_j - x_i) parts cancelled
        # by hand: they are O(1) where the right side is O(dt²) x'', and tau is eta / dt²
        m = 0
        asum = 0.0
        acc = ds + dvh
        for e in range(g_start[i], g_start[i + 1]):
            w = g_w[e] * mask[e]
            if w > 0.0:
                j = g_send[e]
                dx = R[RX, i + 1, c] - ring[gslot[e], RX, j, c]
                dv = ring[gslot[e], RV, j, c] - R[RV, i + 1, c]
                cw[m] = dt * k2 * w
                co[m] = dt * dv - dx
                asum += w
                t = g_twin[e]
                sx = -scr[SX, c, t] if t >= 0 and t < e and gslot[e] == cur and gslot[t] == cur else scr[SX, c, e]
                acc += w * (k2 * sx + dt * k1 * dv)
                m += 1
        rhs = dt * acc
        eta = _solve(1.0 + dt * k1 * asum, cw, co, m, alpha, dl, rhs, work[ROOTS + 4:ROOTS + 6, i, c])
        phi1 = 0.0
        m = 0
        for e in range(g_start[i], g_start[i + 1]):
            w = g_w[e] * mask[e]
            if w > 0.0:
                d = eta - co[m]
                phi1 += w * (k1 * d + k2 * sigc1(d, alpha, dl, cdl))
                m += 1
        work[PHI_DOT, i, c] = (-phi1 - work[PHI, i, c]) / dt  # the increment of phi the step applies
        work[BRACKET, i, c] = eta / (dt * dt)


def _twins(edges) -> np.ndarray:
    """(E,) int64: the index of each link's reverse (j -> i for i -> j) among ``edges``, -1 for a
    link from the leader or one without a reverse."""
    index = {(int(r), int(s)): e for e, (r, s) in enumerate(zip(edges.recv, edges.send))}
    return np.array([index.get((int(s), int(r)), -1) if s > 0 else -1 for r, s in zip(edges.recv, edges.send)],
                    dtype=np.int64)


def _starts(edges) -> np.ndarray:
    """Start of each receiver's links (N + 1 entries; links are sorted by receiver)."""
    return np.searchsorted(edges.recv, np.arange(1, edges.n + 2)).astype(np.int64)
