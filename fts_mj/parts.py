"""The parts of a run, each a registry of kinds: kind -> factory, like ``controller.law``'s
shipped laws (:data:`fts_mj.control.law.SHIPPED`).

A registry names each kind's factory as ``"module:attribute"``, imported when a run builds
the part, so this module sits in the lowest layer and imports no part: the scenario schema
reads its allowed values and their one-line descriptions from here (``links.loss:
Literal[LOSS.kinds]``), so the list of kinds is written once. Each part has one protocol,
stated on its registry:

* :data:`LOSS` (``links.loss``), the link model's loss process: ``lose(u, loss_rate,
  burst_length, max_burst) -> lost``, the message slots (n,) bool one link loses, from its
  counter-based uniforms u (n,) in [0, 1) (:mod:`fts_mj.network.links`);
* :data:`LEADER` (``leader.kind``): a class built as ``cls(leader_config, dof)`` with
  ``at(t)`` (fills its ``x0``, ``xd0`` (dof,) in place) and ``series(t) -> (x0, xd0)``, each
  (rows, dof) (:mod:`fts_mj.model.leader`).

The sensor model and the actuator are compiled stages of the step (:func:`fts_mj.model.sensors.sense`,
:func:`fts_mj.fused.actuate`) whose options are numbers and flags, not kinds built in Python;
a new kind of them is a branch of that stage (docs/architecture.md).

A new kind touches its own module (the factory), its line here, the keys it reads in
:mod:`fts_mj.scenario`, and a test (docs/architecture.md, "How to add a link model").
"""
from __future__ import annotations

import importlib
from typing import Any

from fts_mj.errors import ScenarioError


class Registry:
    """Kinds of one part: ``key`` the scenario key that picks one, ``entries`` kind ->
    (factory, one-line description), the factory written ``"module:attribute"``."""

    def __init__(self, key: str, protocol: str, entries: dict[str, tuple[Any, str]]):
        self.key, self.protocol = key, protocol
        self._entries = dict(entries)

    @property
    def kinds(self) -> tuple[str, ...]:
        """The allowed values of :attr:`key`, in their order here (the first is the default)."""
        return tuple(self._entries)

    def describe(self) -> str:
        """"kind (what it is); kind (...)": the key's documentation, for ``fts-mj keys``."""
        return "; ".join(f"{k} ({doc})" for k, (_, doc) in self._entries.items())

    def check(self, kind: str) -> str:
        """``kind`` if registered, else a one-line :class:`~fts_mj.errors.ScenarioError`
        naming the key, the value and the allowed kinds."""
        if kind not in self._entries:
            raise ScenarioError(f"scenario key '{self.key}' must be one of {', '.join(map(repr, self.kinds))}, "
                                f"got {kind!r}")
        return kind

    def factory(self, kind: str) -> Any:
        """The factory of ``kind`` (its module imported on first use)."""
        target = self._entries[self.check(kind)][0]
        module, _, name = target.partition(":")
        return getattr(importlib.import_module(module), name)


LOSS = Registry("links.loss", "lose(u, loss_rate, burst_length, max_burst) -> lost (n,) bool", {
    "none": ("fts_mj.network.links:no_loss", "every message delivered"),
    "bernoulli": ("fts_mj.network.links:bernoulli_loss", "each message lost independently"),
    "gilbert_elliott": ("fts_mj.network.links:gilbert_elliott_loss", "bursts, a Markov chain per link"),
    "jamming": ("fts_mj.network.jamming:jamming_loss",
                "periodic jamming: bursts of burst_length messages at a fixed period, a random phase per link"),
})

LEADER = Registry("leader.kind", "cls(leader_config, dof) with at(t) and series(t)", {
    "ramp": ("fts_mj.model.leader:RampLeader", "x0 = position + velocity t, the paper's (3)"),
    "sine": ("fts_mj.model.leader:SineLeader", "offset + amplitude sin(2 pi frequency t + phase), per joint"),
})

