"""The communication gate: every message between agents, and from the leader, passes here.

The gate decides per message (sender, receiver, send time). The paper's schedule is global,
so :class:`IntermittentGate` opens or closes every link at once; per-link schedules, packet
loss or delays are other gates with the same two methods.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Protocol

import numpy as np

from fts_mj.network.schedule import Schedule

LEADER = 0


@dataclass(frozen=True)
class Message:
    """One message: sender and receiver ids (0 the leader), send time t [s], payload."""

    sender: int  # 0 is the leader, 1..N followers
    receiver: int
    t: float  # send time [s]
    payload: Any


class Gate(Protocol):
    """What a gate offers: whether a message, or each link of a batch, is delivered at time t."""

    def delivers(self, sender: int, receiver: int, t: float) -> bool:
        """Whether the message from ``sender`` to ``receiver`` sent at t [s] is delivered."""

    def link_mask(self, senders: np.ndarray, receivers: np.ndarray, t: float) -> np.ndarray:
        """(E,) bool: whether link e (senders[e] -> receivers[e]) delivers at t [s]."""


class IntermittentGate:
    """Delivers every message during communication intervals and none during rest."""

    def __init__(self, schedule: Schedule):
        self.schedule = schedule
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def delivers(self, sender: int, receiver: int, t: float) -> bool:
        """True while the schedule communicates at t [s], for every link."""
        return self.schedule.communicating(t)

    def link_mask(self, senders: np.ndarray, receivers: np.ndarray, t: float) -> np.ndarray:
        """Boolean per link (read-only; cached because the schedule is global)."""
        n = len(senders)
        if n not in self._cache:
            up, down = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
            up.flags.writeable = down.flags.writeable = False
            self._cache[n] = (up, down)
        return self._cache[n][0 if self.schedule.communicating(t) else 1]


class OpenGate:
    """Delivers every message: continuous communication (the theory's "while communicating")."""

    def delivers(self, sender: int, receiver: int, t: float) -> bool:
        """Always True."""
        return True

    def link_mask(self, senders: np.ndarray, receivers: np.ndarray, t: float) -> np.ndarray:
        """(E,) all True."""
        return np.ones(len(senders), dtype=bool)


OPEN = OpenGate()


def route(gate: Gate, messages: Iterable[Message], exchange: int = 0) -> dict[int, list[Message]]:
    """Inbox per receiver: only the messages the gate delivers (none at all during rest).

    ``exchange``: 0 the state, 1 the s of the tick; asked of gates whose exchanges differ
    (``two_exchanges`` true, e.g. :class:`fts_mj.network.links.LinkGate` with loss). A stateful
    gate (one with a ``route`` method: :class:`fts_mj.network.channel.Channel`, delay and stale
    data) routes the messages itself; then each delivered Message may be an earlier one of the
    same link, its ``t`` the send time of the data in use. Call once per exchange per tick, in
    tick order."""
    own = getattr(gate, "route", None)
    if own is not None:
        return own(messages, exchange)
    inbox: dict[int, list[Message]] = {}
    two = exchange != 0 and getattr(gate, "two_exchanges", False)
    for m in messages:
        if (gate.delivers(m.sender, m.receiver, m.t, exchange) if two else gate.delivers(m.sender, m.receiver, m.t)):
            inbox.setdefault(m.receiver, []).append(m)
    return inbox
