import numpy as np
import pytest

import fts_mj
from fts_mj.errors import GraphError, ScheduleError
from fts_mj.network.gate import IntermittentGate, Message, route
from fts_mj.network.graph import build_graph
from fts_mj.network.schedule import schedule_from_intervals


def test_ring_H_and_lambda_min(paper):
    g = build_graph(paper.network)
    H = np.array([[3, -1, 0, -1], [-1, 2, -1, 0], [0, -1, 2, -1], [-1, 0, -1, 2]], dtype=float)
    np.testing.assert_array_equal(g.H, H)
    assert g.lambda_min_H == pytest.approx(0.18639, abs=1e-5)
    assert np.all(np.linalg.eigvalsh(g.H) > 0)


def test_path_lambda_min(paper):
    g = build_graph(paper.replace({"network.topology": "path"}).network)
    assert g.lambda_min_H == pytest.approx(0.12061, abs=1e-5)


def test_disconnected_graph_names_unreachable_followers(paper):
    with pytest.raises(GraphError, match=r"followers 3, 4 have no path"):
        paper.replace({"network.topology": "custom", "network.edges": [[1, 2], [3, 4]]})


def test_paper_schedule_cycle_ratios(paper):
    s = schedule_from_intervals(paper.schedule.rest_intervals, 15.0)
    np.testing.assert_allclose(s.rest_ratios, [0.75, 2 / 3, 0.8333333, 0.4375], atol=1e-6)
    assert s.rest_ratio_max == pytest.approx(5 / 6)
    assert s.rho == pytest.approx(0.2) and s.mu == pytest.approx(2.0)


@pytest.mark.parametrize("bad, words", [
    ([[1.0, 0.5]], "empty or reversed"),
    ([[1.0, 2.0], [1.5, 3.0]], "overlaps"),
    ([[2.0, 3.0], [0.5, 1.0]], "overlaps or precedes"),
    ([[14.0, 16.0]], "past the end"),  # with the strict check (clip_to_run = false)
])
def test_bad_rest_intervals(paper, bad, words):
    with pytest.raises(ScheduleError, match=words):
        paper.replace({"schedule.rest_intervals": bad, "schedule.clip_to_run": False})


def test_gate_delivers_nothing_during_rest(paper):
    gate = IntermittentGate(schedule_from_intervals(paper.schedule.rest_intervals, 15.0))
    for t, up in [(0.1, True), (0.5, False), (1.99, False), (2.0, True), (6.0, False), (6.3, True)]:
        msgs = [Message(j, 1, t, None) for j in (0, 2, 4)]
        inbox = route(gate, msgs)
        assert (inbox == {}) == (not up)
        if up:
            assert [m.sender for m in inbox[1]] == [0, 2, 4]


def test_agents_receive_exactly_their_neighbours(paper):
    """Through the reference agents: during rest no inbox at all, else exactly G's neighbours."""
    from fts_mj.control.params import LawParams
    from fts_mj.control.runtime import paper_reference
    from fts_mj.simulation import setup

    st = setup(paper)
    ad = paper_reference(LawParams.from_scenario(paper), st.graph, st.estimator_graph, st.gate, st.vhat_init)
    x, xd = st.x_init, st.xd_init
    M = np.tile(np.eye(2), (4, 1, 1))
    expected = {1: {0, 2, 4}, 2: {1, 3}, 3: {2, 4}, 4: {1, 3}}
    ad.torque_at(0.1, x, xd, M, np.zeros((4, 2)), np.zeros(2), np.array([0.2, 0.3]))
    assert {i: {m.sender for m in box} for i, box in ad.last_inbox[0].items()} == expected
    ad.torque_at(1.0, x, xd, M, np.zeros((4, 2)), np.zeros(2), np.array([0.2, 0.3]))
    assert ad.last_inbox == [{}, {}]
    assert np.all(ad.phi == 0) and np.all(ad.psi == 0)
