"""Plug-in laws in the array form (:class:`~fts_mj.control.law.ArrayLaw`): one body, two runtimes.

The law's ``send`` and ``torque`` are plain functions over numpy arrays. They run

- compiled: :func:`compile_law` njits them and specializes the generic plug-in stage
  :func:`_stage` on them. The stage is the law stage of the step (the fused chunk calls it at
  every control tick, as it calls the paper's kernel): it gathers each follower's x, ẋ, M, h
  from the step's buffers, writes every follower's (and the leader's) payload of each exchange
  into the payload ring, builds each follower's inbox from the ring slots and in-use masks the
  channel stage gave (:mod:`fts_mj.network.delivery`), so loss, delay, held data, sensors, the
  control period and the nominal model work as they do for the paper's law;
- in Python: :class:`ArrayAgent` gives the same functions the message interface, so that
  :class:`fts_mj.control.runtime.LawRuntime` runs them with every message routed through the
  gate. That is the independent check of the compiled path, and the fallback where numba
  refuses the law (:attr:`CompiledLaw.refused` says why, in one line).

Compiled once per law: the stage and the chunk built on it are cached on disk by numba, under a
name that carries a digest of the law's source file and of this module.
"""
from __future__ import annotations

import collections
import hashlib
import inspect
import re
import types
from pathlib import Path
from typing import NamedTuple

import numpy as np

from fts_mj.borrow import borrowed  # views that count no references: the law's arrays
from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source
from fts_mj.control.law import LEADER, ArrayLaw, law_name

# the standard columns a law may fill from memory rows of these names (the log's 2, 4, 5, 6)
STANDARD = ("vhat", "phi", "psi", "s")
# the default leader's fields: what the leader sends in a field of this name (else 0)
_LEAD_ZERO, _LEAD_X, _LEAD_XD = 0, 1, 2
_LEAD_BY_NAME = {"x": _LEAD_X, "xd": _LEAD_XD, "vhat": _LEAD_XD}
# why a compiled law stopped the run (CompiledLaw.failure)
_OK, _BAD_SHAPE, _NOT_FINITE, _STD_NOT_FINITE = range(4)


class Own(NamedTuple):
    """What a follower knows of itself at a tick: ``t`` [s], ``dt`` [s] the control period,
    ``id`` (1..N), ``x`` (dof,) [rad], ``xd`` (dof,) [rad/s], ``M`` (dof, dof) [kg m²] and
    ``h`` = C ẋ + G (dof,) [N m] of its model."""

    t: float
    dt: float
    id: int
    x: np.ndarray
    xd: np.ndarray
    M: np.ndarray
    h: np.ndarray


class Inbox(NamedTuple):
    """What exchange k delivered to one follower, per neighbour slot d (D slots: the senders of
    the exchange's graph in id order, padded with unused slots): ``payload`` (D, fields, dof),
    ``a`` (D,) a_ij of G, ``b`` (D,) b_ij of G_B, ``used`` (D,) bool (data in use this tick),
    ``age`` (D,) [s] (NaN where unused), ``sender`` (D,) int (0 the leader, -1 padding)."""

    payload: np.ndarray
    a: np.ndarray
    b: np.ndarray
    used: np.ndarray
    age: np.ndarray
    sender: np.ndarray


def senders(graph: str, weights, estimator_weights) -> list[int]:
    """The senders a follower hears in an exchange over ``graph`` ("G", "G_B", "G+G_B"), in id
    order: those with a_ij > 0, b_ij > 0 or either (``weights``, ``estimator_weights``: by sender)."""
    g, b = {j for j, w in weights.items() if w > 0}, {j for j, w in estimator_weights.items() if w > 0}
    return sorted(g if graph == "G" else b if graph == "G_B" else g | b)


def params_type(cls, p) -> type:
    """The named tuple the functions get as ``p``: the fields of ``cls.constants``' namespace."""
    return collections.namedtuple(f"{cls.__name__}Params", list(vars(p)))


def leader_payload(cls, k: int, t: float, x0, xd0, p) -> np.ndarray:
    """The leader's payload (fields, dof) of exchange k at t [s]: ``cls.leader_send``, or by
    field name (``x``: x0; ``xd``, ``vhat``: ẋ0; any other field 0)."""
    names = cls.exchanges[k].payload
    out = np.zeros((len(names), len(x0)))
    if cls.leader_send is not None:
        cls.leader_send(k, t, np.array(x0), np.array(xd0), p, out)
        return out
    for f, name in enumerate(names):
        src = _LEAD_BY_NAME.get(name, _LEAD_ZERO)
        if src != _LEAD_ZERO:
            out[f] = x0 if src == _LEAD_X else xd0
    return out


class ArrayAgent:
    """One follower of an :class:`ArrayLaw` on the message interface, for
    :class:`~fts_mj.control.runtime.LawRuntime`: its ``send``/``torque`` build the inbox arrays
    from the routed :class:`~fts_mj.network.gate.Message` lists and call the law's functions
    (uncompiled). ``width[k]``: the slots D of exchange k (the team's largest in-degree), as the
    compiled stage pads them. Memory rows read as attributes (``agent.vhat``)."""

    def __init__(self, cls, info, p, width: tuple[int, ...]):
        self.cls, self.agent, self.p = cls, info, p
        self.mem = np.array(cls.initial(info, p), dtype=float).reshape(len(cls.memory), info.dof)
        self._rows = {name: r for r, name in enumerate(cls.memory)}
        self._slots = [senders(e.graph, info.weights, info.estimator_weights) for e in cls.exchanges]
        self._width = width
        self._fn = {m: getattr(getattr(cls, m), "py_func", getattr(cls, m)) for m in ("send", "torque")}

    def __getattr__(self, name):
        rows = self.__dict__.get("_rows", {})
        if name in rows:
            return self.mem[rows[name]].copy()
        raise AttributeError(name)

    def _own(self, state) -> Own:
        return Own(state.t, state.dt, self.agent.id, state.x, state.xd, state.M, state.h)

    def _inbox(self, k: int, t: float, msgs) -> Inbox:
        """Exchange k's inbox arrays from its delivered messages ``msgs``."""
        dof, D = self.agent.dof, self._width[k]
        nf = len(self.cls.exchanges[k].payload)
        slots = self._slots[k]
        sender = np.full(D, -1, dtype=np.int64)
        sender[:len(slots)] = slots
        a = np.zeros(D)
        b = np.zeros(D)
        for d, j in enumerate(slots):
            a[d] = self.agent.weights.get(j, 0.0)
            b[d] = self.agent.estimator_weights.get(j, 0.0)
        payload = np.zeros((D, nf, dof))
        used = np.zeros(D, dtype=np.bool_)
        age = np.full(D, np.nan)
        where = {j: d for d, j in enumerate(slots)}
        for m in msgs:
            d = where[m.sender]
            payload[d] = np.asarray(m.payload, dtype=float).reshape(nf, dof)
            used[d] = True
            age[d] = t - m.t
        return Inbox(payload, a, b, used, age, sender)

    def _inboxes(self, t, inbox) -> tuple:
        return tuple(self._inbox(k, t, inbox[k]) if k < len(inbox) else self._inbox(k, t, [])
                     for k in range(len(self.cls.exchanges)))

    def send(self, exchange: int, state, inbox) -> np.ndarray:
        """The law's ``send`` for this follower: its payload (fields, dof)."""
        out = np.zeros((len(self.cls.exchanges[exchange].payload), self.agent.dof))
        self._fn["send"](exchange, self._own(state), self.mem, self._inboxes(state.t, inbox), self.p, out)
        return out

    def torque(self, state, inbox):
        """The law's ``torque`` for this follower (dof,) [N m]; it updates the memory rows."""
        return self._fn["torque"](self._own(state), self.mem, self._inboxes(state.t, inbox), self.p)


# -- the compiled runtime -------------------------------------------------------------------------

class PlugIn(NamedTuple):
    """The compiled plug-in law's part of the step (constants, state, scratch and log).

    ``pt`` the parameters' values (a tuple of numbers); ``dt`` [s]; the payload ``ring``
    (depth, fields, N + 1, dof) (exchange k's fields from ``off[k]``, ``nf[k]`` of them) and
    ``ring_t`` (depth,) [s] the send time of each slot; ``lead_src`` (2, fields) the default
    leader's source per field; per exchange, follower and slot (2, N, D): ``s_send`` the sender,
    ``s_e``/``s_eb`` its link in G/G_B (-1 none), ``s_a``/``s_b`` the weights, and the inbox
    ``pay`` (2, N, D, fields, dof), ``used``, ``age``; ``mem`` (N, rows, dof) the memory;
    ``std`` (4,) the memory rows of v̂, φ, ψ, s (-1 none); ``logrows`` those of ``log``;
    scratch ``x``, ``xd``, ``h`` (N, dof), ``M`` (N, dof, dof); ``tau`` (N, dof) the last
    torques; ``tick_log`` (1, 7, N, dof) the last tick's log row; ``extras`` (N, len(log), dof)
    and ``extra_log`` (rows, N, len(log), dof); ``fail`` (3,) int64: why and where it stopped."""

    pt: tuple
    dt: float
    ring: np.ndarray
    ring_t: np.ndarray
    off: np.ndarray
    nf: np.ndarray
    lead_src: np.ndarray
    s_send: np.ndarray
    s_e: np.ndarray
    s_eb: np.ndarray
    s_a: np.ndarray
    s_b: np.ndarray
    pay: np.ndarray
    used: np.ndarray
    age: np.ndarray
    mem: np.ndarray
    std: np.ndarray
    logrows: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    h: np.ndarray
    M: np.ndarray
    tau: np.ndarray
    tick_log: np.ndarray
    extras: np.ndarray
    extra_log: np.ndarray
    fail: np.ndarray


# the law's own functions and constants, set per law in each specialized copy of _stage
SEND = TORQUE = LEAD = PARAMS = None
NX = 1
HAS_LEAD = False


@njit(cache=True, inline="always")
def _inboxes(law, i):
    """Follower i's inboxes of both exchanges (borrowed views of the part's inbox arrays)."""
    return (Inbox(borrowed(law.pay[0, i, :, :law.nf[0]]), borrowed(law.s_a[0, i]), borrowed(law.s_b[0, i]),
                  borrowed(law.used[0, i]), borrowed(law.age[0, i]), borrowed(law.s_send[0, i])),
            Inbox(borrowed(law.pay[1, i, :, :law.nf[1]]), borrowed(law.s_a[1, i]), borrowed(law.s_b[1, i]),
                  borrowed(law.used[1, i]), borrowed(law.age[1, i]), borrowed(law.s_send[1, i])))


@njit(cache=True, inline="always")
def _own_of(law, t, i):
    """What follower i (0-based) knows of itself at t [s], as borrowed views (an :class:`Own`)."""
    return Own(t, law.dt, i + 1, borrowed(law.x[i]), borrowed(law.xd[i]), borrowed(law.M[i]), borrowed(law.h[i]))


@njit(cache=True, inline="always")
def _fill_inbox(k, law, dl, t):
    """Exchange k's inboxes from the ring: per follower and slot, whether the link's data is in
    use (``dl``'s masks), its payload from the link's ring slot, and its age [s]."""
    # every array taken out of its bundle once, before the loops: a bundle's field read inside
    # a branch of the loop costs numba a reference count per read (this loop took 1.1 us per
    # exchange of the paper's four arms that way, 0.1 us this way, measured alone)
    n, D = law.s_send.shape[1], law.s_send.shape[2]
    off, nf = law.off[k], law.nf[k]
    gmask = dl.mask if k == 0 else dl.smask
    gslot = dl.gslot if k == 0 else dl.sslot
    bmask, bslot = dl.bmask, dl.bslot
    ring, ring_t, pay, used, age = law.ring, law.ring_t, law.pay, law.used, law.age
    s_e, s_eb, s_send = law.s_e, law.s_eb, law.s_send
    dof = pay.shape[4]
    for i in range(n):
        for d in range(D):
            e, eb = s_e[k, i, d], s_eb[k, i, d]
            use = False
            slot = 0
            if e >= 0:
                use = gmask[e]
                slot = gslot[e]
            elif eb >= 0:
                use = bmask[eb]
                slot = bslot[eb]
            used[k, i, d] = use
            if use:
                j = s_send[k, i, d]
                age[k, i, d] = t - ring_t[slot]
                for f in range(nf):
                    for c in range(dof):
                        pay[k, i, d, f, c] = ring[slot, off + f, j, c]
            else:
                age[k, i, d] = np.nan
                for f in range(nf):
                    for c in range(dof):
                        pay[k, i, d, f, c] = 0.0


def _stage(lsrc, dl, x0, xd0, law, t):
    """The plug-in law stage at a control tick at t [s]; returns max |tau| [N m] (NaN when a
    torque is not finite or the law broke its contract: ``law.fail`` says how).

    ``lsrc`` = (xs, vs, Ms, hs, qidx, didx, Midx) as the paper's kernel reads them, ``dl`` the
    tick's :class:`~fts_mj.network.delivery.Delivery`, x0, ẋ0 (dof,) the leader's state, ``law``
    a :class:`PlugIn`. Specialized per law by :func:`compile_law` (SEND, TORQUE... are the
    law's)."""
    xs, vs, Ms, hs, qidx, didx, Midx = lsrc
    n, dof = qidx.shape[0], qidx.shape[1]
    p = PARAMS(*law.pt)
    cur = dl.slot[0]
    law.ring_t[cur] = t
    R = law.ring[cur]
    for i in range(n):
        for c in range(dof):
            law.x[i, c] = xs[qidx[i, c]]
            law.xd[i, c] = vs[didx[i, c]]
            law.h[i, c] = hs[didx[i, c]]
            for r in range(dof):
                law.M[i, c, r] = Ms[Midx[i, c, r]]
    vrow = law.std[0]
    for i in range(n):  # v̂ as it was before the tick, as the Python runtime logs it
        for c in range(dof):
            law.tick_log[0, 2, i, c] = law.mem[i, vrow, c] if vrow >= 0 else np.nan
    for k in range(NX):
        off, nf = law.off[k], law.nf[k]
        lead = R[off:off + nf, 0]
        if HAS_LEAD:
            LEAD(k, t, borrowed(x0), borrowed(xd0), p, borrowed(lead))
        else:
            for f in range(nf):
                src = law.lead_src[k, f]
                for c in range(dof):
                    lead[f, c] = x0[c] if src == _LEAD_X else (xd0[c] if src == _LEAD_XD else 0.0)
        for i in range(n):
            SEND(k, _own_of(law, t, i), borrowed(law.mem[i]), _inboxes(law, i), p, borrowed(R[off:off + nf, i + 1]))
        _fill_inbox(k, law, dl, t)
    peak = 0.0
    finite = True
    for i in range(n):
        tau = TORQUE(_own_of(law, t, i), borrowed(law.mem[i]), _inboxes(law, i), p)
        if tau.ndim != 1 or tau.shape[0] != dof:
            law.fail[0], law.fail[1], law.fail[2] = _BAD_SHAPE, i + 1, tau.size
            return np.nan
        sound = True
        for c in range(dof):
            if not (np.isfinite(law.x[i, c]) and np.isfinite(law.xd[i, c]) and np.isfinite(law.h[i, c])):
                sound = False
            for r in range(dof):
                if not np.isfinite(law.M[i, c, r]):
                    sound = False
        for c in range(dof):
            v = tau[c]
            law.tau[i, c] = v
            if not np.isfinite(v):
                finite = False
                if sound:
                    law.fail[0], law.fail[1], law.fail[2] = _NOT_FINITE, i + 1, c
            elif abs(v) > peak:
                peak = abs(v)
            for q in range(4):  # a NaN estimate would turn the estimator's metrics into None, unsaid
                r = law.std[q]
                if r >= 0 and sound and not np.isfinite(law.mem[i, r, c]):
                    law.fail[0], law.fail[1], law.fail[2] = _STD_NOT_FINITE, i + 1, q
    for i in range(n):
        for c in range(dof):
            law.tick_log[0, 0, i, c] = law.x[i, c]
            law.tick_log[0, 1, i, c] = law.xd[i, c]
            law.tick_log[0, 3, i, c] = law.tau[i, c]
            for q in range(1, 4):
                r = law.std[q]
                law.tick_log[0, 3 + q, i, c] = law.mem[i, r, c] if r >= 0 else 0.0
        for q in range(law.logrows.shape[0]):
            for c in range(dof):
                law.extras[i, q, c] = law.mem[i, law.logrows[q], c]
    if law.fail[0] != _OK:
        return np.nan
    return peak if finite else np.nan


@njit(cache=True, inline="always")
def log_extras(row, law):
    """The plug-in law's log stage: its logged memory rows of the last tick into row ``row``.
    Inlined into the chunk, element by element: a call passing the part, or numba's slice copy,
    cost more than the copy (0.5 us a logged step with the linear law, measured in the run)."""
    src, dst = law.extras, law.extra_log
    for i in range(src.shape[0]):
        for q in range(src.shape[1]):
            for c in range(src.shape[2]):
                dst[row, i, q, c] = src[i, q, c]


def _digest(cls) -> str:
    """A digest of what a compiled law is made of: its source file, its declarations and this
    module (numba's disk cache checks neither the law's file nor the globals a copy is given)."""
    h = hashlib.sha256(Path(__file__).read_bytes())
    try:
        h.update(Path(inspect.getsourcefile(cls)).read_bytes())
    except (TypeError, OSError):
        h.update(repr(id(cls)).encode())  # no file: compiled per process
    # not the module's name: a law file's is drawn per process (fts_mj.control.law._import_file)
    decl = (cls.__qualname__, [(e.graph, e.payload) for e in cls.exchanges], cls.memory, cls.log,
            cls.leader_send is not None)
    h.update(repr(decl).encode())
    return h.hexdigest()[:12]


_STAGES: dict[tuple, object] = {}


def _specialize(fn, digest: str, **law_globals):
    """A copy of the template ``fn`` whose globals name the law's functions; compiled by numba
    and cached on disk under the law's digest."""
    g = dict(fn.__globals__)
    g.update(law_globals)
    copy = types.FunctionType(fn.__code__, g, fn.__name__)
    copy.__qualname__ = f"{fn.__qualname__}_{digest}"
    copy.__doc__ = fn.__doc__
    return njit(cache=True)(copy)


def _jit(fn):
    """The law's function for the stage: inlined into it (numba's IR inlining), which saves a
    call with some twenty arrays by value, and their reference counts, per follower and exchange."""
    return njit(getattr(fn, "py_func", fn), inline="always")


class CompiledLaw:
    """An :class:`ArrayLaw` compiled for one run: the specialized stage and its :class:`PlugIn`
    part. ``refused``: None, or why numba refused the law (one line; the run then takes the
    Python runtime). ``digest`` names its cache entries."""

    def __init__(self, cls, p, spec: str):
        self.cls, self.p, self.where = cls, p, f"controller.law = {spec!r}"
        self.refused: str | None = None
        self.stage = None
        self.digest = _digest(cls)
        bad = [k for k, v in vars(p).items() if isinstance(v, (str, tuple, list)) or v is None]
        if bad:
            self.refused = (f"its parameter {bad[0]!r} is a {type(getattr(p, bad[0])).__name__}; the compiled path "
                            "takes numbers")
        elif len(cls.exchanges) == 2 and cls.exchanges[1].graph != "G":
            self.refused = (f"its exchange 2 is over {cls.exchanges[1].graph!r}; the compiled step delivers a second "
                            "exchange over 'G' only")
        if self.refused is not None:
            return
        key = (self.digest, cls)
        if key not in _STAGES:
            lead = cls.leader_send
            _STAGES[key] = _specialize(_stage, self.digest, SEND=_jit(cls.send), TORQUE=_jit(cls.torque),
                                       LEAD=_jit(lead) if lead is not None else _jit(_no_lead),
                                       PARAMS=params_type(cls, p), NX=len(cls.exchanges),
                                       HAS_LEAD=lead is not None)
        self.stage = _STAGES[key]

    def part(self, graph, estimator_graph, vhat0: np.ndarray, dt: float, *, depth: int, rows: int, tick_log,
             scenario) -> PlugIn:
        """The :class:`PlugIn` of this law for G ``graph``, G_B ``estimator_graph``, the initial
        estimates ``vhat0`` (N, dof), the control period ``dt`` [s], the ring's ``depth`` and the
        log's ``rows``; ``tick_log`` the run's (1, 7, N, dof) row of the last tick."""
        from fts_mj.control.law import AgentInfo

        cls, p = self.cls, self.p
        n, dof = np.shape(vhat0)
        e, eb = graph.edges, estimator_graph.edges
        nf = [len(x.payload) for x in cls.exchanges] + [0] * (2 - len(cls.exchanges))
        off = [0, nf[0]]
        F = max(1, nf[0] + nf[1])
        lead_src = np.zeros((2, F), dtype=np.int64)
        for k, x in enumerate(cls.exchanges):
            for f, name in enumerate(x.payload):
                lead_src[k, f] = _LEAD_BY_NAME.get(name, _LEAD_ZERO)
        link = {(int(r), int(s)): q for q, (r, s) in enumerate(zip(e.recv, e.send))}
        blink = {(int(r), int(s)): q for q, (r, s) in enumerate(zip(eb.recv, eb.send))}
        per = []  # per exchange, per follower: its senders
        infos = []
        for i in range(1, n + 1):
            w = {j: graph.weight(i, j) for j in [0, *graph.neighbours(i)] if graph.weight(i, j) > 0}
            wb = {j: estimator_graph.weight(i, j) for j in [0, *estimator_graph.neighbours(i)]
                  if estimator_graph.weight(i, j) > 0}
            infos.append(AgentInfo(i, dof, dt, w, wb, np.array(vhat0[i - 1], dtype=float), scenario))
        for x in cls.exchanges:
            per.append([senders(x.graph, a.weights, a.estimator_weights) for a in infos])
        D = max([1] + [len(s) for ex in per for s in ex])
        shape = (2, n, D)
        s_send = np.full(shape, -1, dtype=np.int64)
        s_e = np.full(shape, -1, dtype=np.int64)
        s_eb = np.full(shape, -1, dtype=np.int64)
        s_a, s_b = np.zeros(shape), np.zeros(shape)
        for k, ex in enumerate(per):
            for i, slots in enumerate(ex):
                a = infos[i]
                for d, j in enumerate(slots):
                    s_send[k, i, d] = j
                    s_a[k, i, d] = a.weights.get(j, 0.0)
                    s_b[k, i, d] = a.estimator_weights.get(j, 0.0)
                    s_e[k, i, d] = link.get((i + 1, j), -1) if j in a.weights else -1
                    s_eb[k, i, d] = blink.get((i + 1, j), -1) if j in a.estimator_weights else -1
        mem = np.zeros((n, len(cls.memory), dof))
        for i, a in enumerate(infos):
            mem[i] = np.array(cls.initial(a, p), dtype=float).reshape(len(cls.memory), dof)
        rows_of = {name: r for r, name in enumerate(cls.memory)}
        std = np.array([rows_of.get(name, -1) for name in STANDARD], dtype=np.int64)
        logrows = np.array([rows_of[name] for name in cls.log], dtype=np.int64)
        L = len(cls.log)
        return PlugIn(tuple(vars(p).values()), float(dt), np.zeros((depth, F, n + 1, dof)), np.zeros(depth),
                      np.array(off, dtype=np.int64), np.array(nf, dtype=np.int64), lead_src, s_send, s_e, s_eb,
                      s_a, s_b, np.zeros((2, n, D, F, dof)), np.zeros(shape, dtype=np.bool_), np.full(shape, np.nan),
                      mem, std, logrows, np.zeros((n, dof)), np.zeros((n, dof)), np.zeros((n, dof)),
                      np.zeros((n, dof, dof)), np.zeros((n, dof)), tick_log, np.zeros((n, L, dof)),
                      np.zeros((rows, n, L, dof)), np.zeros(3, dtype=np.int64))

    def check(self, args) -> str | None:
        """Compile the stage for the argument types of ``args`` (lsrc, dl, x0, xd0, part, t);
        None, or why numba refused the law (:attr:`refused` is set to it)."""
        from numba import typeof
        from numba.core.errors import NumbaError

        if self.refused is not None:
            return self.refused
        try:
            self.stage.compile(tuple(typeof(a) for a in args))
        except NumbaError as exc:
            self.refused = refusal(exc, self.cls)
        return self.refused

    def failure(self, part: PlugIn, t: float):
        """The :class:`~fts_mj.errors.LawError` of a tick that broke the law's contract at t [s], or None."""
        from fts_mj.errors import LawError

        code, agent, what = (int(v) for v in part.fail)
        name = law_name(self.cls)
        if code == _BAD_SHAPE:
            return LawError(f"{self.where}: {name}.torque() of agent {agent} returned an array of {what} values at "
                            f"t = {t:.4f} s; expected ({part.tau.shape[1]},), one torque per joint [N m]")
        if code == _NOT_FINITE:
            return LawError(f"{self.where}: {name}.torque() of agent {agent} returned a non-finite torque "
                            f"{part.tau[agent - 1].tolist()} at t = {t:.4f} s from a finite state")
        if code == _STD_NOT_FINITE:
            return LawError(f"{self.where}: agent {agent}'s memory row {STANDARD[what]!r} is not finite at "
                            f"t = {t:.4f} s from a finite state")
        return None


@njit(cache=True)
def _no_lead(k, t, x0, xd0, p, out):  # typed in place of a leader_send the law does not have
    pass


def refusal(exc: BaseException, cls) -> str:
    """numba's refusal ``exc`` as one line: what it refused, and where in the law's file
    (file:line and the source line) when numba says so."""
    text = str(exc)
    lines = [ln.strip() for ln in text.splitlines()]
    first = next((n for n, ln in enumerate(lines) if ln and not ln.startswith(("Failed in", "During:", "- ", "File ",
                                                                                 "^", ">>>"))), None)
    what = type(exc).__name__ if first is None else lines[first]
    if first is not None and what.endswith(":"):  # "No implementation of ... for signature:" and the signature
        what += " " + next((ln.lstrip("> ") for ln in lines[first + 1:] if ln), "")
    here = Path(__file__).resolve()
    where = None
    for path, line in re.findall(r"at (\S+\.py) \((\d+)\)", text):
        if Path(path).resolve() != here:
            where = (path, int(line))
    source = ""
    if where is not None:
        try:
            source = Path(where[0]).read_text().splitlines()[where[1] - 1].strip()
        except (OSError, IndexError):
            source = ""
    loc = f" at {where[0]}:{where[1]}" + (f" ({source})" if source else "") if where is not None else ""
    what = what if len(what) <= 240 else what[:237] + "..."
    return f"numba refused {cls.__name__}{loc}: {what}"


__all__ = ["Own", "Inbox", "ArrayAgent", "CompiledLaw", "PlugIn", "log_extras", "refusal", "senders", "LEADER",
           "ArrayLaw"]
