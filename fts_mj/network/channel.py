"""Late and stale messages: a stateful channel on top of a :class:`~fts_mj.network.links.LinkGate`.

The gate decides whether the message of link e sent at tick k in exchange x (0: the state,
1: s) gets through (schedules and loss, at send time). The channel adds

* **delay**: that message arrives at tick a = k + d, with d whole steps, constant or uniform in
  [d_min, d_max] drawn per message from a second counter-based Philox stream of the link,
  keyed by (seed, link) and read at counter 2 k + x (so (seed, link, tick, exchange) decide it).
  A message is delivered at its arrival tick only if the link is up then too (its schedules,
  global and own: nothing is delivered during a rest, whatever the delay); one arriving during
  a rest is lost. Of the messages arriving at one tick, the newest (latest send tick) is used;
  a message arriving after a newer one was already used is discarded.
* **stale data**: at a tick where nothing new arrived, ``drop`` uses nothing (the term
  vanishes, as in the paper's rest), ``hold`` uses the last message received on the link
  again, also through a rest of the schedule (holding is not a delivery: nothing is
  *delivered* during a rest). Before a link's first message, nothing is held.

Both directions of a link share its losses and delays (a link fails, not a direction). Which
send tick's data is in use at each tick depends on (seed, link, tick, exchange) only, never on
the payloads, so the whole table is computed at construction (``in_use``); :meth:`route`
only stores payloads and looks them up. The reference runtime calls :func:`fts_mj.network.gate.route`
once per exchange per tick, in tick order; that is the order this channel needs.
"""
from __future__ import annotations

from typing import Iterable, Literal

import numpy as np

from fts_mj.network.gate import Message
from fts_mj.network.links import EXCHANGES, LinkGate, link_delay_uniforms, link_key

Stale = Literal["drop", "hold"]


def delay_steps(u: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Delays [steps] uniform on the integers lo..hi from uniforms ``u`` in [0, 1) (any shape)."""
    if hi == lo:
        return np.full(u.shape, lo, dtype=np.int64)
    return np.minimum(lo + np.floor(u * (hi - lo + 1)).astype(np.int64), hi)


def in_use_table(sent: np.ndarray, up: np.ndarray, delays: np.ndarray, *, hold: bool) -> tuple[np.ndarray, np.ndarray]:
    """For one link and exchange: (in_use, fresh), each (steps,).

    ``sent`` (steps,) bool: the message of tick k got through at send time; ``up`` (steps,) bool:
    the link's schedules are up at tick k; ``delays`` (steps,) int [steps]. ``in_use[a]``: the send
    tick of the data used at tick a, -1 for none; ``fresh[a]``: a newer message arrived at a."""
    steps = len(sent)
    k = np.flatnonzero(sent)
    arrive = k + delays[k]
    ok = arrive < steps
    k, arrive = k[ok], arrive[ok]
    ok = up[arrive]  # arriving during a rest: lost
    k, arrive = k[ok], arrive[ok]
    newest = np.full(steps, -1, dtype=np.int64)
    np.maximum.at(newest, arrive, k)  # of several arriving at one tick, the newest
    latest = np.maximum.accumulate(newest)  # the newest message received so far
    before = np.concatenate(([-1], latest[:-1]))
    fresh = newest > before  # older than one already used: discarded
    in_use = latest if hold else np.where(fresh, latest, -1)
    return in_use, fresh


class Channel:
    """Delay and stale data on the links of ``gate`` (see the module docstring).

    ``delay_min_steps`` <= ``delay_max_steps`` [steps of ``gate.dt``]; equal: a constant delay.
    Offers what a gate offers (``delivers``, ``link_mask``: a new message arrived and is used), and
    :meth:`route`, which :func:`fts_mj.network.gate.route` dispatches to."""

    def __init__(self, gate: LinkGate, *, delay_min_steps: int = 0, delay_max_steps: int = 0,
                 stale: Stale = "drop", seed: int = 0):
        self.link_gate = gate
        self.schedule, self.dt, self.steps = gate.schedule, gate.dt, gate.steps
        self.links, self.index, self.link_schedules = gate.links, gate.index, gate.link_schedules
        self.delay_min_steps, self.delay_max_steps = int(delay_min_steps), int(delay_max_steps)
        self.stale = stale
        L = len(self.links)
        self.delays = np.empty((self.steps, L, EXCHANGES), dtype=np.int64)  # [steps], per message slot
        self.in_use = np.empty((self.steps, L, EXCHANGES), dtype=np.int64)  # send tick of the data used, -1 none
        self.fresh = np.empty((self.steps, L, EXCHANGES), dtype=bool)  # a new message arrived and is used
        for e, lk in enumerate(self.links):
            if self.delay_max_steps > self.delay_min_steps:
                u = link_delay_uniforms(seed, lk, self.steps * EXCHANGES).reshape(self.steps, EXCHANGES)
            else:
                u = np.zeros((self.steps, EXCHANGES))
            self.delays[:, e, :] = delay_steps(u, self.delay_min_steps, self.delay_max_steps)
            for x in range(EXCHANGES):
                self.in_use[:, e, x], self.fresh[:, e, x] = in_use_table(
                    gate.table[:, e, x], gate.up[:, e], self.delays[:, e, x], hold=stale == "hold")
        for a in (self.delays, self.in_use, self.fresh):
            a.flags.writeable = False
        self.table = self.fresh  # what "delivered" means downstream: a message arrived and was used
        self.two_exchanges = bool((self.in_use[:, :, 0] != self.in_use[:, :, 1]).any())
        self._store: dict[tuple[int, int, int], dict[int, Message]] = {}

    # -- what a gate offers ---------------------------------------------------------------------
    def _tick(self, t: float) -> int:
        return self.link_gate.tick_of(t)  # the same ticks as the link model it wraps

    def delivers(self, sender: int, receiver: int, t: float, exchange: int = 0) -> bool:
        """Whether a new message sender -> receiver arrives (and is used) at t [s] in ``exchange``."""
        return bool(self.fresh[self._tick(t), self.index[link_key(sender, receiver)], exchange])

    def _columns(self, senders: np.ndarray, receivers: np.ndarray) -> np.ndarray:
        return self.link_gate.columns(senders, receivers)

    def link_mask(self, senders: np.ndarray, receivers: np.ndarray, t: float, exchange: int = 0) -> np.ndarray:
        """(E,) bool: a new message arrives on link e (senders[e] -> receivers[e]) at t [s]."""
        return self.fresh[self._tick(t), self._columns(senders, receivers), exchange]

    def ages(self, senders: np.ndarray, receivers: np.ndarray, t: float) -> np.ndarray:
        """(E, 2) [s]: age t - t_send of the data in use on link e at t, per exchange; NaN when none."""
        k = self._tick(t)
        used = self.in_use[k, self._columns(senders, receivers), :]
        return np.where(used >= 0, (k - used) * self.dt, np.nan)

    def age_table(self) -> np.ndarray:
        """(steps, L, 2) [s]: age of the data in use on each undirected link, per exchange; NaN when none."""
        k = np.arange(self.steps)[:, None, None]
        return np.where(self.in_use >= 0, (k - self.in_use) * self.dt, np.nan)

    # -- the messages ---------------------------------------------------------------------------
    def route(self, messages: Iterable[Message], exchange: int = 0) -> dict[int, list[Message]]:
        """Inbox per receiver of the tick the messages are sent at: for every message, the one of
        its (sender, receiver) whose data is in use now, as sent (its ``t`` the send time).

        Keeps every message that got through at send time until a newer one is in use."""
        inbox: dict[int, list[Message]] = {}
        gate = self.link_gate
        for m in messages:
            k = self._tick(m.t)
            e = self.index[link_key(m.sender, m.receiver)]
            store = self._store.setdefault((m.sender, m.receiver, exchange), {})
            if gate.table[k, e, exchange]:
                store[k] = m
            used = int(self.in_use[k, e, exchange])
            if used < 0:
                continue
            msg = store.get(used)
            if msg is None:  # pragma: no cover - in_use only names messages that got through
                raise RuntimeError(f"channel: message {m.sender}->{m.receiver} of tick {used} was not kept")
            for old in [s for s in store if s < used]:  # never used again: in_use does not go back
                del store[old]
            inbox.setdefault(m.receiver, []).append(msg)
        return inbox


def build_channel(links_cfg, gate: LinkGate, *, seed: int) -> LinkGate | Channel:
    """``gate`` itself when ``links_cfg`` (a ``LinksConfig``) has no delay and drops stale data;
    otherwise the :class:`Channel` of its ``delay``, ``delay_min``, ``delay_max`` [s] and ``stale``."""
    delay, stale = links_cfg.delay, links_cfg.stale
    if delay == "none" and stale == "drop":
        return gate
    lo = links_cfg.delay_min if delay != "none" else 0.0
    hi = lo if delay != "uniform" or links_cfg.delay_max is None else links_cfg.delay_max
    return Channel(gate, delay_min_steps=int(round(lo / gate.dt)), delay_max_steps=int(round(hi / gate.dt)),
                   stale=stale, seed=seed)
