"""The network of a scenario, built in one place: its graphs G and G_B, the global schedule a
run uses, and the gate every message passes.

Every caller that needs one of these from a scenario (the run's ``setup()``, the scenario's own
validation, the theory, the sweep's rest fraction, the dynamics report, the video) gets it from
here, so they all see the schedule that actually runs. Nothing here compiles a MuJoCo scene:
the cheap callers (validation, theory) pay only for graphs and intervals.

The functions read the scenario's sections by attribute (``scenario.network``,
``.schedule``, ``.links``, ``.sim``) and do not import :mod:`fts_mj.scenario`, which sits
above this layer. :mod:`fts_mj.network.schedule` (the Schedule type) and
:mod:`fts_mj.network.generator` (which builds Schedules) do not import this module: the three
form a line, not a cycle.
"""
from __future__ import annotations

import dataclasses

from fts_mj.errors import ScheduleError
from fts_mj.network.gate import Gate, IntermittentGate
from fts_mj.network.generator import generate_schedule
from fts_mj.network.graph import Graph, build_graph, estimator_graph
from fts_mj.network.schedule import Schedule, schedule_from_intervals


def build_schedule(cfg, *, t_final: float, seed: int = 0, dt: float) -> Schedule:
    """The schedule of a ``ScheduleConfig``: its listed intervals (cut at ``t_final`` [s] unless
    ``cfg.clip_to_run`` is false), or one generated on the time grid of ``dt`` [s].

    This reads the [schedule] section alone; the global schedule of a *run* also depends on
    ``links.schedule`` and is :func:`run_schedule`."""
    if cfg.rest_ratio is None:
        if cfg.rho is not None or cfg.mu is not None:
            raise ScheduleError("schedule.rho and schedule.mu are only read with schedule.rest_ratio set (a generated schedule)")
        return schedule_from_intervals(cfg.rest_intervals, t_final, clip=cfg.clip_to_run, dt=dt)
    return generate_schedule(rest_ratio=cfg.rest_ratio, rho=cfg.rho, mu=cfg.mu, t_final=t_final, seed=seed, dt=dt)


def run_schedule(scenario) -> Schedule:
    """The global schedule a run of ``scenario`` uses (its rest intervals are in metrics.json and
    its state per logged step is the trajectory's ``schedule_up``).

    With ``links.schedule = "per_link"`` the generator targets (schedule.rest_ratio, rho, mu)
    draw each link's own schedule (:func:`fts_mj.network.links.build_link_gate`), and the global
    one is the listed ``schedule.rest_intervals``; otherwise it is :func:`build_schedule` of
    [schedule]."""
    cfg = scenario.schedule
    if scenario.links.schedule == "per_link":
        cfg = dataclasses.replace(cfg, rest_ratio=None, rho=None, mu=None)
    sim = scenario.sim
    return build_schedule(cfg, t_final=sim.t_final, seed=sim.seed, dt=sim.dt)


def build_graphs(network_cfg, *, seed: int) -> tuple[Graph, Graph]:
    """(G, G_B) of a ``NetworkConfig``, each checked against Assumption 2.1 (raises
    :class:`~fts_mj.errors.GraphError`); G_B is G itself unless network.estimator_edges or
    estimator_pins are set. ``seed``: ``sim.seed`` (a random topology is drawn from it)."""
    graph = build_graph(network_cfg, seed=seed)
    return graph, estimator_graph(network_cfg, graph, seed=seed)


def links_channel(scenario) -> bool:
    """True when messages go through the stateful channel (links.delay or links.stale = "hold")."""
    lk = scenario.links
    return lk.delay != "none" or lk.stale == "hold"


def links_default(scenario) -> bool:
    """True when [links] is the paper's network: one global schedule, no loss, no delay, no
    held data, no link resting on its own."""
    lk = scenario.links
    return (lk.schedule == "global" and (lk.loss == "none" or lk.loss_rate == 0.0) and not lk.rest_intervals
            and not links_channel(scenario))


def build_gate(scenario, schedule: Schedule, graph: Graph, gb: Graph) -> Gate:
    """The paper's :class:`IntermittentGate` over ``schedule``, or a
    :class:`~fts_mj.network.links.LinkGate` when [links] asks for per-link schedules or loss (on
    every link of G and G_B), inside a :class:`~fts_mj.network.channel.Channel` with a delay or
    held data. A LinkGate tabulates (steps, links, 2) bools: build it after the log's memory
    check."""
    if links_default(scenario):
        return IntermittentGate(schedule)
    from fts_mj.network.channel import build_channel
    from fts_mj.network.links import build_link_gate

    sim = scenario.sim
    pairs = list(zip(graph.edges.send, graph.edges.recv)) + list(zip(gb.edges.send, gb.edges.recv))
    gate = build_link_gate(scenario.links, scenario.schedule, schedule, pairs, t_final=sim.t_final, dt=sim.dt,
                           seed=sim.seed)
    return build_channel(scenario.links, gate, seed=sim.seed)

