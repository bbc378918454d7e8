"""Periodic jamming of a link (``links.loss = "jamming"``): a loss model with bursts of a fixed
length at a fixed period, the shape of a periodic denial-of-service attack on a link.

Link {i, j} loses B = round(burst_length) message slots in a row (at least 1) out of every
P = round(burst_length / loss_rate) (at least B), so its long-run loss is B / P ~ loss_rate;
its phase, floor(u[0] P), comes from the link's own counter-based stream, so links are jammed
at different times, and the same (sim.seed, link) gives the same bursts on every path.
``max_burst`` cuts every burst after that many losses, as for the other models.

The module is the worked example of docs/architecture.md, "How to add a link model": a
function of the loss protocol of :data:`fts_mj.parts.LOSS`, its line there, the keys it reads
(links.loss_rate, links.burst_length), and tests/test_jamming.py.
"""
from __future__ import annotations

import numpy as np

from fts_mj.network.links import cap_bursts


def jamming_period(loss_rate: float, burst_length: float) -> tuple[int, int]:
    """(B, P): the burst and the period [message slots] of ``loss_rate`` in (0, 1) and
    ``burst_length`` >= 1 [messages]."""
    burst = max(1, int(round(burst_length)))
    return burst, max(burst, int(round(burst / loss_rate)))


def jamming_loss(u: np.ndarray, loss_rate: float, burst_length: float, max_burst: int | None) -> np.ndarray:
    """(n,) bool: the slots a periodically jammed link loses, its phase from ``u[0]`` (u: the
    link's uniforms (n,) in [0, 1)); see the module docstring."""
    burst, period = jamming_period(loss_rate, burst_length)
    phase = int(u[0] * period) if len(u) else 0
    lost = (np.arange(len(u)) + phase) % period < burst
    return lost if max_burst is None else cap_bursts(lost, max_burst)
