"""Networks as they are: per-link schedules and packet loss, as a gate.

:class:`LinkGate` wraps the global schedule's gate. A message from i to j (0 the leader) sent
at tick k in exchange x (0: the state, 1: s) is delivered when

* the global schedule communicates at t = k dt,
* the undirected link {i, j}'s own schedule communicates (``links.schedule = "per_link"``),
* and the link's loss process does not lose message slot 2 k + x.

Both directions of a link share its schedule and its losses (a link fails, not a direction).
Every random number is counter based: link {i, j} owns a Philox stream keyed by
(seed, i, j), and slot 2 k + x reads its counter. The whole table of deliveries is drawn once
at construction, so whether a message got through depends on (seed, link, tick, exchange)
only, never on the order in which the per-agent reference asks and the compiled path reads
its per-link masks: both see the same deliveries, bit for bit.

Loss models (per message slot, whether or not the schedule lets it be sent, so that the loss
process is the same whatever the schedule):

* ``bernoulli``: each slot lost independently with probability ``loss_rate``;
* ``gilbert_elliott``: a two-state Markov chain per link (the Gilbert form: Good delivers,
  Bad loses), set by the stationary loss ``p_B = loss_rate`` and the mean burst length
  ``L`` [messages]: P(B -> G) = r = 1 / L, P(G -> B) = p = r p_B / (1 - p_B) (needs p <= 1,
  i.e. L >= p_B / (1 - p_B)). ``max_burst`` forces Bad -> Good after that many losses in a row.

The loss models are the kinds of :data:`fts_mj.parts.LOSS` (kind -> function of the protocol
``lose(u, loss_rate, burst_length, max_burst)``); others live in their own modules
(:mod:`fts_mj.network.jamming`).
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source
from fts_mj.errors import ScheduleError
from fts_mj.network.generator import generate_schedule
from fts_mj.network.schedule import Schedule, schedule_from_intervals
from fts_mj.parts import LOSS

LossModel = Literal[LOSS.kinds]
EXCHANGES = 2  # message slots per tick: the state (0), then s (1)
_LINK_STREAM = 0x11A4  # separates the links' streams from every other use of sim.seed
_DELAY_STREAM = 0xDE1A  # the links' delay streams, apart from their loss streams


def link_key(i: int, j: int) -> tuple[int, int]:
    """The undirected link {i, j} as (low, high); 0 is the leader."""
    return (i, j) if i < j else (j, i)


def link_seed(seed: int, link: tuple[int, int]) -> int:
    """An integer seed of link ``link``'s own streams, derived from (seed, link)."""
    return int(np.random.SeedSequence([int(seed), _LINK_STREAM, *link]).generate_state(1, np.uint64)[0])


def link_uniforms(seed: int, link: tuple[int, int], n: int) -> np.ndarray:
    """(n,) uniforms in [0, 1) of link ``link``: counter-based (Philox keyed by (seed, link)),
    so draw m is the same whoever asks and however many were asked before."""
    return np.random.Generator(np.random.Philox(key=link_seed(seed, link))).random(n)


def link_delay_uniforms(seed: int, link: tuple[int, int], n: int) -> np.ndarray:
    """(n,) uniforms in [0, 1) of link ``link``'s delay stream: a second Philox stream keyed by
    (seed, link), independent of its loss stream; draw m is message slot m = 2 k + exchange."""
    key = int(np.random.SeedSequence([int(seed), _DELAY_STREAM, *link]).generate_state(1, np.uint64)[0])
    return np.random.Generator(np.random.Philox(key=key)).random(n)


def ge_probabilities(loss_rate: float, burst_length: float) -> tuple[float, float]:
    """(p, r): P(Good -> Bad), P(Bad -> Good) per message of the Gilbert chain with stationary
    loss ``loss_rate`` and mean burst length ``burst_length`` [messages]."""
    r = 1.0 / burst_length
    p = r * loss_rate / (1.0 - loss_rate)
    if p > 1.0:
        raise ScheduleError(f"links.burst_length = {burst_length:g} is too short for links.loss_rate = {loss_rate:g}: "
                            f"Gilbert-Elliott needs burst_length >= loss_rate / (1 - loss_rate) = "
                            f"{loss_rate / (1 - loss_rate):g}")
    return p, r


def losses(u: np.ndarray, model: LossModel, loss_rate: float, burst_length: float = 1.0,
           max_burst: int | None = None) -> np.ndarray:
    """(n,) bool: message slot m lost, from the link's uniforms ``u`` (n,), by the loss model
    ``model`` (a kind of :data:`fts_mj.parts.LOSS`); a zero ``loss_rate`` loses nothing."""
    if loss_rate == 0.0:
        return np.zeros(len(u), dtype=bool)
    return LOSS.factory(model)(u, loss_rate, burst_length, max_burst)


def no_loss(u, loss_rate, burst_length, max_burst) -> np.ndarray:
    """``links.loss = "none"``: nothing lost."""
    return np.zeros(len(u), dtype=bool)


def bernoulli_loss(u, loss_rate, burst_length, max_burst) -> np.ndarray:
    """``links.loss = "bernoulli"``: slot m lost when u[m] < loss_rate, runs cut at ``max_burst``."""
    lost = u < loss_rate
    return lost if max_burst is None else cap_bursts(lost, max_burst)


def gilbert_elliott_loss(u, loss_rate, burst_length, max_burst) -> np.ndarray:
    """``links.loss = "gilbert_elliott"``: the Gilbert chain (module docstring), started in its
    stationary distribution (u[0] decides the first state)."""
    p, r = ge_probabilities(loss_rate, burst_length)
    cap = len(u) + 1 if max_burst is None else int(max_burst)
    return _gilbert_chain(np.ascontiguousarray(u, dtype=np.float64), p, r, float(loss_rate), cap)


# Markov chains are sequential: compiled, a 15 s run's 30 000 slots cost ~0.1 ms per link
# instead of ~10 ms, which matters for a 1024-arm team (2048 links)
@njit(cache=True)
def _gilbert_chain(u, p, r, loss_rate, cap):
    n = u.shape[0]
    lost = np.empty(n, dtype=np.bool_)
    bad = u[0] < loss_rate
    run = 0
    for m in range(n):
        if m > 0:
            bad = (u[m] >= r) if bad else (u[m] < p)
        if bad and run >= cap:
            bad = False  # the cap: the burst ends, this message gets through
        lost[m] = bad
        run = run + 1 if bad else 0
    return lost


def cap_bursts(lost: np.ndarray, cap: int) -> np.ndarray:
    """``lost`` with every run of losses cut after ``cap`` (the next one delivered)."""
    return _cap_runs(np.ascontiguousarray(lost, dtype=np.bool_), int(cap))


@njit(cache=True)
def _cap_runs(lost, cap):
    out = lost.copy()
    run = 0
    for m in range(out.shape[0]):
        if out[m]:
            if run >= cap:
                out[m] = False
                run = 0
            else:
                run += 1
        else:
            run = 0
    return out


def bursts(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in ``lost`` (1-D bool), in order."""
    d = np.diff(np.concatenate(([0], lost.astype(np.int8), [0])))
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


class LinkGate:
    """Per-link schedules and losses on top of the global schedule (see the module docstring).

    ``links``: the undirected links (i, j) that may carry messages; ``steps`` ticks of ``dt``
    [s]; ``link_schedules``: {link: Schedule} or None (global only)."""

    def __init__(self, schedule: Schedule, links, *, steps: int, dt: float, seed: int,
                 link_schedules: dict | None = None, loss: LossModel = "none", loss_rate: float = 0.0,
                 burst_length: float = 1.0, max_burst: int | None = None):
        self.schedule, self.dt, self.steps = schedule, float(dt), int(steps)
        self.links = sorted({link_key(int(i), int(j)) for i, j in links})
        self.index = {lk: e for e, lk in enumerate(self.links)}
        self.link_schedules = link_schedules or {}
        t = np.arange(self.steps) * self.dt
        glob = schedule.communicating_at(t)  # the same comparisons, without a Python call per step
        self.up = np.empty((self.steps, len(self.links)), dtype=bool)  # schedules only, (steps, L)
        self.lost = np.empty((self.steps, len(self.links), EXCHANGES), dtype=bool)  # loss process
        for e, lk in enumerate(self.links):
            own = self.link_schedules.get(lk)
            self.up[:, e] = glob if own is None else glob & own.communicating_at(t)
            u = link_uniforms(seed, lk, self.steps * EXCHANGES)
            self.lost[:, e, :] = losses(u, loss, loss_rate, burst_length, max_burst).reshape(self.steps, EXCHANGES)
        self.table = self.up[:, :, None] & ~self.lost  # (steps, L, 2): delivered
        self.table.flags.writeable = False
        self.two_exchanges = loss != "none" and loss_rate > 0.0  # exchange 2 may differ from exchange 1
        self._cols: dict[bytes, np.ndarray] = {}

    def tick_of(self, t: float) -> int:
        """The tick k of time t [s] (t = k dt), clamped to the run's ticks."""
        k = int(round(t / self.dt))
        return min(max(k, 0), self.steps - 1)

    def columns(self, senders: np.ndarray, receivers: np.ndarray) -> np.ndarray:
        """(E,) the table column of each link senders[e] -> receivers[e] (cached per edge list)."""
        tag = senders.tobytes() + b"|" + receivers.tobytes()
        cols = self._cols.get(tag)
        if cols is None:
            cols = np.array([self.index[link_key(int(s), int(r))] for s, r in zip(senders, receivers)], dtype=np.intp)
            self._cols[tag] = cols
        return cols

    def delivers(self, sender: int, receiver: int, t: float, exchange: int = 0) -> bool:
        """Whether the message sender -> receiver sent at t [s] in ``exchange`` (0, 1) is delivered."""
        return bool(self.table[self.tick_of(t), self.index[link_key(sender, receiver)], exchange])

    def link_mask(self, senders: np.ndarray, receivers: np.ndarray, t: float, exchange: int = 0) -> np.ndarray:
        """(E,) bool: whether link e (senders[e] -> receivers[e]) delivers at t [s] in ``exchange``."""
        return self.table[self.tick_of(t), self.columns(senders, receivers), exchange]

    def effective_schedule(self, link: tuple[int, int]) -> Schedule:
        """The schedule link (i, j) actually follows: the global one combined with its own (it
        communicates only while both do), i.e. the union of their rests. Its rest ratio is the
        link's; the link's own schedule alone understates it (a global rest next to its own)."""
        own = self.link_schedules.get(link_key(*link))
        return self.schedule if own is None else merge_schedules(self.schedule, own)


def merge_schedules(a: Schedule, b: Schedule) -> Schedule:
    """The schedule that rests whenever ``a`` or ``b`` rests (the union of their rest intervals)."""
    merged: list[list[float]] = []
    for s, e in sorted(a.rest + b.rest):
        if merged and s <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], e)
        else:
            merged.append([s, e])
    return Schedule(tuple((s, e) for s, e in merged), a.t_final)


def build_link_gate(links_cfg, schedule_cfg, schedule: Schedule, links, *, t_final: float, dt: float,
                    seed: int) -> LinkGate:
    """The :class:`LinkGate` of a ``LinksConfig`` (``links_cfg``) over the global ``schedule``;
    per-link schedules come from ``schedule_cfg``'s generator targets (rest_ratio, rho, mu),
    each with the seed :func:`link_seed` (seed, link), and from ``links.rest_intervals`` (a link
    with both rests whenever either does). ``links.delay`` and ``links.stale`` are the
    :func:`fts_mj.network.channel.build_channel` around it."""
    steps = int(round(t_final / dt))
    own = None
    keys = sorted({link_key(int(i), int(j)) for i, j in links})
    explicit = {}
    for name, pairs in getattr(links_cfg, "rest_intervals", ()):
        lk = tuple(int(v) for v in name.split("-"))
        if lk not in keys:
            raise ScheduleError(f"scenario key 'links.rest_intervals' names link {name!r}, which is not a link of the "
                                f"graph (G or G_B; 0 the leader): links are {', '.join(f'{i}-{j}' for i, j in keys)}")
        explicit[lk] = schedule_from_intervals(pairs, t_final, dt=dt, name=f"links.rest_intervals.{name}")
    if links_cfg.schedule == "per_link":
        if schedule_cfg.rest_ratio is None:
            raise ScheduleError("links.schedule = 'per_link' draws each link's schedule from schedule.rest_ratio "
                                "(and rho, mu): set schedule.rest_ratio")
        own = {}
        for lk in sorted({link_key(int(i), int(j)) for i, j in links}):
            own[lk] = generate_schedule(rest_ratio=schedule_cfg.rest_ratio, rho=schedule_cfg.rho, mu=schedule_cfg.mu,
                                        t_final=t_final, seed=link_seed(seed, lk) % 2**63, dt=dt)
    if explicit:
        own = dict(own or {})
        for lk, sch in explicit.items():
            own[lk] = sch if lk not in own else merge_schedules(own[lk], sch)
    return LinkGate(schedule, links, steps=steps, dt=dt, seed=seed, link_schedules=own, loss=links_cfg.loss,
                    loss_rate=links_cfg.loss_rate, burst_length=links_cfg.burst_length, max_burst=links_cfg.max_burst)
