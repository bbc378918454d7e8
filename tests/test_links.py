"""Networks as they are ([links]): per-link schedules and packet loss, on both paths."""
import numpy as np
import pytest

import fts_mj
from fts_mj.control.compiled import CompiledFollowers
from fts_mj.control.params import LawParams
from fts_mj.control.runtime import paper_reference
from fts_mj.errors import FtsMjError
from fts_mj.network.graph import build_graph
from fts_mj.network.links import LinkGate, bursts, link_uniforms, losses
from fts_mj.simulation import setup

N_MSG = 200_000


def test_bernoulli_loss_rate_within_4_sigma():
    """Measured loss over 2e5 independent messages is within 4 sigma of loss_rate."""
    for p in (0.05, 0.3, 0.6):
        lost = losses(link_uniforms(7, (0, 1), N_MSG), "bernoulli", p)
        assert abs(lost.mean() - p) < 4 * np.sqrt(p * (1 - p) / N_MSG)


@pytest.mark.parametrize("p, burst", [(0.2, 5.0), (0.4, 3.0), (0.1, 1.5)])
def test_gilbert_elliott_loss_and_burst_length(p, burst):
    """GE over 2e5 messages: loss rate within 6 sigma of the correlated-sample error (lag-1
    correlation 1 - P(G->B) - P(B->G) inflates the variance by (1 + c) / (1 - c)), mean burst
    length within 5% of the parameter."""
    lost = losses(link_uniforms(3, (1, 2), N_MSG), "gilbert_elliott", p, burst)
    r = 1 / burst
    c = 1 - r - r * p / (1 - p)
    sigma = np.sqrt(p * (1 - p) / N_MSG * (1 + c) / (1 - c))
    assert abs(lost.mean() - p) < 6 * sigma
    b = bursts(lost)
    assert abs(b.mean() - burst) < 0.05 * burst


def test_max_burst_caps_every_burst():
    for model in ("gilbert_elliott", "bernoulli"):
        lost = losses(link_uniforms(0, (2, 3), N_MSG), model, 0.5, 10.0, max_burst=6)
        b = bursts(lost)
        assert b.max() == 6  # attained, never exceeded
    uncapped = bursts(losses(link_uniforms(0, (2, 3), N_MSG), "gilbert_elliott", 0.5, 10.0))
    assert uncapped.max() > 6  # the cap is what holds them (the test can fail)


def _measured_max_ratio(up: np.ndarray) -> float:
    """Largest rest / cycle over complete cycles (communication run, then rest run) of ``up``."""
    d = np.diff(np.concatenate((up, [True])).astype(np.int8))  # a rest reaching t_final ends there
    rest_start, rest_end = np.flatnonzero(d == -1) + 1, np.flatnonzero(d == 1) + 1
    starts = np.concatenate(([0], rest_end[:-1]))[:len(rest_end)]
    return max(((e - s) / (e - t0) for t0, s, e in zip(starts, rest_start, rest_end)), default=0.0)


def test_per_link_schedules_measured(paper):
    """With no global rest, each link's measured rest ratio (from its delivery mask) equals its
    generated schedule's largest, to 1e-9; the links' schedules differ."""
    s = paper.replace({"schedule.rest_intervals": [], "schedule.rest_ratio": 0.3, "links.schedule": "per_link"})
    gate = setup(s).gate
    assert isinstance(gate, LinkGate) and len(gate.links) == 5  # ring of 4 and the leader's pin
    ratios = []
    for e, lk in enumerate(gate.links):
        own = gate.link_schedules[lk]
        measured = _measured_max_ratio(gate.table[:, e, 0])
        assert abs(measured - own.rest_ratio_max) < 1e-9
        assert abs(own.rest_ratio_max - 0.3) < 2 / 2000  # the generator's target, to its stated tolerance
        ratios.append(tuple(own.rest))
    assert len(set(ratios)) == len(ratios)
    with pytest.warns(fts_mj.TheoryWarning, match="per_link"):
        m = fts_mj.simulate(s.replace({"sim.t_final": 3.0})).metrics
    short = setup(s.replace({"sim.t_final": 3.0})).gate
    assert m["rest_ratio_max_per_link"] == max(short.link_schedules[lk].rest_ratio_max for lk in short.links)
    assert set(m["links"]) == {f"{i}-{j}" for i, j in gate.links}


def test_nothing_delivered_during_global_rest(paper):
    """The paper's global rest closes every link, whatever per-link schedule or loss is on."""
    for links in ({"loss": "gilbert_elliott", "loss_rate": 0.3, "burst_length": 4.0},
                  {"loss": "bernoulli", "loss_rate": 0.2, "schedule": "per_link"}):
        over = {"schedule.rest_ratio": 0.2} if links.get("schedule") == "per_link" else {}
        s = paper.replace({**over, **{f"links.{k}": v for k, v in links.items()}})
        gate = setup(s).gate
        t = np.arange(gate.steps) * gate.dt
        rest = ~np.array([gate.schedule.communicating(v) for v in t])
        assert rest.sum() > 1000
        assert not gate.table[rest].any()
        assert gate.table[~rest].any()


def test_same_seed_same_drops_on_both_paths(paper):
    """A lossy LinkGate: the reference (asking per message, exchange by exchange) and the compiled
    kernel (fed the gate's per-link masks, a second one for exchange 2) agree per tick to 1e-12,
    and exchange 2's mask differs from exchange 1's on some ticks (so the second mask is used)."""
    s = paper.replace({"links.loss": "gilbert_elliott", "links.loss_rate": 0.4, "links.burst_length": 2.0,
                       "network.n_agents": 6, "network.topology": "random", "network.pins": "first 2",
                       "initial.x": "random", "initial.xd": "random", "sim.t_final": 1.0})
    gate, gate2 = setup(s).gate, setup(s).gate
    np.testing.assert_array_equal(gate.table, gate2.table)  # same seed, same drops
    other = setup(s.replace({"sim.seed": 1})).gate
    assert not np.array_equal(gate.table, other.table)
    law = LawParams.from_scenario(s)
    g = build_graph(s.network, seed=s.sim.seed)
    n, dof = g.n, 2
    rng = np.random.default_rng(5)
    vhat = rng.normal(size=(n, dof))
    ref = paper_reference(law, g, g, gate, vhat)
    comp = CompiledFollowers(law, g.edges, g.edges, vhat)
    differ = 0
    for k in range(40):
        t = k * s.sim.dt
        x, xd = rng.normal(size=(n, dof)), rng.normal(size=(n, dof))
        A = rng.normal(size=(n, dof, dof))
        M, h = A @ A.transpose(0, 2, 1) + np.eye(dof), rng.normal(size=(n, dof))
        x0, xd0 = rng.normal(size=dof), rng.normal(size=dof)
        mask = gate.link_mask(g.edges.send, g.edges.recv, t)
        smask = gate.link_mask(g.edges.send, g.edges.recv, t, 1)
        differ += not np.array_equal(mask, smask)
        tau_ref = ref.torque_at(t, x, xd, M, h, x0, xd0)
        tau = comp.torque(x, xd, M, h, x0, xd0, mask, mask, smask)
        scale = max(1.0, np.abs(tau_ref).max())
        np.testing.assert_allclose(tau, tau_ref, atol=1e-12 * scale, rtol=0, err_msg=f"tau, tick {k}")
        for name in ("vhat", "psi", "s"):
            np.testing.assert_allclose(getattr(comp, name), getattr(ref, name), atol=1e-12 * scale, rtol=0)
    assert differ > 5


def test_run_logs_exchange_two_and_paths_agree(paper):
    s = paper.replace({"links.loss": "bernoulli", "links.loss_rate": 0.3, "sim.t_final": 0.6})
    with pytest.warns(fts_mj.TheoryWarning, match="links.loss"):
        a = fts_mj.simulate(s)
    b = fts_mj.simulate(s.replace({"controller.implementation": "reference"}))
    tr = a.trajectory
    assert tr.delivered_s is not None and not np.array_equal(tr.delivered, tr.delivered_s)
    np.testing.assert_array_equal(tr.delivered_s, b.trajectory.delivered_s)
    np.testing.assert_allclose(tr.tau, b.trajectory.tau, atol=1e-9, rtol=0)
    for v in a.metrics["links"].values():
        assert abs(v["measured_loss_rate"] - 0.3) < 0.1 and v["longest_outage_s"] >= 0


def test_a_links_rest_ratio_counts_the_global_rests_too(paper):
    """Issue 20 item 16: the global rest [0.5, 1.0) and link 1-2's own [1.1, 1.9) leave that link
    a cycle [1.0, 1.9) resting 0.8 s of 0.9 s. Its rest ratio, and the run's worst, are measured
    on the schedule it follows (both schedules up), and equal the ratio read off its delivery
    table, to 1e-9; the links without their own rests keep the global 0.5."""
    from fts_mj.analysis.metrics import link_metrics

    s = paper.replace({"schedule.rest_intervals": [[0.5, 1.0]], "links.rest_intervals": {"1-2": [[1.1, 1.9]]},
                       "sim.t_final": 2.0})
    st = setup(s)
    m = link_metrics(st)
    e = st.gate.links.index((1, 2))
    assert _measured_max_ratio(st.gate.table[:, e, 0]) == pytest.approx(0.8 / 0.9, abs=1e-9)
    assert m["links"]["1-2"]["rest_ratio_max"] == pytest.approx(0.8 / 0.9, abs=1e-9)
    assert m["rest_ratio_max_per_link"] == pytest.approx(0.8 / 0.9, abs=1e-9)
    assert {k: v["rest_ratio_max"] for k, v in m["links"].items() if k != "1-2"} == \
        pytest.approx({k: 0.5 for k in m["links"] if k != "1-2"}, abs=1e-12)


def test_paper_gate_unchanged(paper):
    assert not isinstance(setup(paper).gate, LinkGate)
    assert "links" not in fts_mj.simulate(paper.replace({"sim.t_final": 0.2})).metrics


@pytest.mark.parametrize("over, words", [
    ({"links.loss_rate": 1.0}, "links.loss_rate"),
    ({"links.loss_rate": -0.1}, "links.loss_rate"),
    ({"links.burst_length": 0.5}, "links.burst_length"),
    ({"links.max_burst": 0}, "links.max_burst"),
    ({"links.loss": "gilbert_elliott", "links.loss_rate": 0.8, "links.burst_length": 2.0}, "too short"),
    ({"links.schedule": "per_link"}, "schedule.rest_ratio"),
    ({"links.loss": "burst"}, "links.loss"),
])
def test_bad_values_one_line(paper, over, words):
    with pytest.raises(FtsMjError) as exc:
        paper.replace(over)
    assert words in str(exc.value) and "\n" not in str(exc.value)
