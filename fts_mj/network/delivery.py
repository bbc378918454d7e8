"""The channel part of the step: what each link delivers at tick k, and whose data the law uses.

Every gate is tabulated once, before the first step, into a :class:`Wire` (constant tables);
at each control tick the compiled stage :func:`deliver` fills a :class:`Delivery` (mutable,
one per run) from it:

* ``got``, ``gotb``, ``gots``: the link delivered a new message at tick k (the logged
  ``delivered`` masks), G's exchange 1, G_B's exchange 1, G's exchange 2;
* ``mask``, ``bmask``, ``smask``: the law has data of that link in use (the same as ``got``
  without a channel; with :class:`~fts_mj.network.channel.Channel` the table ``in_use >= 0``,
  so a held message keeps its term on through a rest);
* ``gslot``, ``bslot``, ``sslot``: the slot of the payload ring where that data sits, and
  ``slot[0]`` the slot tick k writes its own payloads to.

The payload ring (``(depth, 4, N + 1, dof)``: x, ẋ, v̂, s of the leader and each follower)
holds the last ``depth`` ticks' messages, ``depth`` the oldest age any in-use datum reaches
(1 without a channel: the tick's own payloads only). The law kernel writes the tick's payloads
to ``slot[0]`` and reads each neighbour's from the link's slot, so delay and held data run
compiled, with the arithmetic of the undelayed law on the data of the send tick.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source

# payload fields of the ring (axis 1)
RX, RV, RVH, RS = range(4)
RING_FIELDS = 4


class Wire(NamedTuple):
    """A gate tabulated per step (constant through the run).

    ``table`` (steps, L, 2) bool: link l delivered exchange x at tick k (L = 1 for the global
    schedule: every link at once); ``in_use`` (steps, L, 2) int64: the send tick of the data in
    use, -1 none, or (0, 0, 0) when the gate has no channel (data in use = delivered now);
    ``cols`` (E,), ``bcols`` (E_B,): the column of G's and G_B's links; ``sx``: the column of
    exchange 2 (0 when it is delivered as exchange 1); ``depth``: the payload ring's slots."""

    table: np.ndarray
    in_use: np.ndarray
    cols: np.ndarray
    bcols: np.ndarray
    sx: int
    depth: int


class Delivery(NamedTuple):
    """One tick's deliveries (see the module docstring); written in place by :func:`deliver`."""

    mask: np.ndarray  # (E,) bool: data of G's link e in use, exchange 1
    bmask: np.ndarray  # (E_B,) bool: G_B's, exchange 1
    smask: np.ndarray  # (E,) bool: G's, exchange 2
    got: np.ndarray  # (E,) bool: a new message arrived (logged as delivered)
    gotb: np.ndarray  # (E_B,) bool
    gots: np.ndarray  # (E,) bool
    gslot: np.ndarray  # (E,) int64: ring slot of G's link e's exchange-1 data
    bslot: np.ndarray  # (E_B,) int64
    sslot: np.ndarray  # (E,) int64: ring slot of its exchange-2 data
    slot: np.ndarray  # (1,) int64: the slot of this tick's own payloads


def build_wire(gate, steps: int, dt: float, e, eb) -> Wire:
    """The :class:`Wire` of ``gate`` for a run of ``steps`` steps of ``dt`` [s]; ``e``, ``eb``
    the links of G and G_B (:class:`~fts_mj.network.graph.EdgeList`).

    The global schedule is one column (every link at once), asked of the schedule at exactly
    the times the loop's ticks have (k * dt); a :class:`~fts_mj.network.links.LinkGate` gives
    its own table and the column of each link; a :class:`~fts_mj.network.channel.Channel` its
    ``fresh`` table (delivered) and its ``in_use`` table (used), and the ring's depth is the
    oldest in-use age plus one."""
    from fts_mj.network.channel import Channel
    from fts_mj.network.links import LinkGate

    two = bool(getattr(gate, "two_exchanges", False))
    in_use = np.zeros((0, 0, 0), dtype=np.int64)
    depth = 1
    links = gate.link_gate if isinstance(gate, Channel) else gate
    if isinstance(links, LinkGate):
        cols = np.ascontiguousarray(links.columns(e.send, e.recv), dtype=np.int64)
        bcols = np.ascontiguousarray(links.columns(eb.send, eb.recv), dtype=np.int64)
        table = np.ascontiguousarray(gate.table)  # a Channel's: a new message arrived and is used
        if isinstance(gate, Channel):
            in_use = np.ascontiguousarray(gate.in_use, dtype=np.int64)
            used = in_use >= 0
            if used.any():
                age = np.arange(in_use.shape[0], dtype=np.int64)[:, None, None] - in_use
                depth = int(age[used].max()) + 1
        return Wire(table, in_use, cols, bcols, 1 if two else 0, depth)
    on = gate.schedule.communicating_at(np.arange(steps) * dt)  # t = k dt, as the loop's ticks are
    table = np.repeat(on[:, None, None], 2, axis=2)
    return Wire(table, in_use, np.zeros(len(e.send), dtype=np.int64), np.zeros(len(eb.send), dtype=np.int64),
                0, 1)


def new_delivery(n_links: int, n_est_links: int) -> Delivery:
    """A zeroed :class:`Delivery` for E = ``n_links`` links of G and E_B = ``n_est_links`` of G_B."""
    b = lambda n: np.zeros(n, dtype=np.bool_)  # noqa: E731
    i = lambda n: np.zeros(n, dtype=np.int64)  # noqa: E731
    return Delivery(b(n_links), b(n_est_links), b(n_links), b(n_links), b(n_est_links), b(n_links),
                    i(n_links), i(n_est_links), i(n_links), i(1))


def new_ring(depth: int, n_agents: int, dof: int) -> np.ndarray:
    """The payload ring (depth, 4, N + 1, dof), zeroed (the leader's s stays 0)."""
    return np.zeros((depth, RING_FIELDS, n_agents + 1, dof))


# inlined into its callers (the fused chunk): a call would pass the Wire's and the Delivery's
# arrays field by field, which costs more than filling the masks
@njit(cache=True, inline="always")
def deliver(k, wire, dl):
    """Fill ``dl`` (a :class:`Delivery`) with tick k's deliveries from ``wire`` (a :class:`Wire`)."""
    depth = wire.depth
    cur = k % depth
    dl.slot[0] = cur
    table, cols, bcols, sx = wire.table, wire.cols, wire.bcols, wire.sx
    if wire.in_use.shape[0] == 0:  # no channel: the data in use is the tick's own
        for e in range(dl.mask.shape[0]):
            g = table[k, cols[e], 0]
            gs = table[k, cols[e], sx]
            dl.mask[e] = g
            dl.got[e] = g
            dl.smask[e] = gs
            dl.gots[e] = gs
            dl.gslot[e] = cur
            dl.sslot[e] = cur
        for e in range(dl.bmask.shape[0]):
            g = table[k, bcols[e], 0]
            dl.bmask[e] = g
            dl.gotb[e] = g
            dl.bslot[e] = cur
        return
    use = wire.in_use
    for e in range(dl.mask.shape[0]):
        c = cols[e]
        dl.got[e] = table[k, c, 0]
        dl.gots[e] = table[k, c, sx]
        u = use[k, c, 0]
        dl.mask[e] = u >= 0
        dl.gslot[e] = u % depth if u >= 0 else cur
        u = use[k, c, sx]
        dl.smask[e] = u >= 0
        dl.sslot[e] = u % depth if u >= 0 else cur
    for e in range(dl.bmask.shape[0]):
        c = bcols[e]
        dl.gotb[e] = table[k, c, 0]
        u = use[k, c, 0]
        dl.bmask[e] = u >= 0
        dl.bslot[e] = u % depth if u >= 0 else cur


@njit(cache=True)
def ages(k, dt, wire, age_row):
    """``age_row`` (E, 2) [s]: tick k's age of the data in use on G's links, NaN where none."""
    use = wire.in_use
    for e in range(age_row.shape[0]):
        for x in range(2):
            u = use[k, wire.cols[e], x]
            age_row[e, x] = (k - u) * dt if u >= 0 else np.nan
