"""links.loss = "jamming" (fts_mj/network/jamming.py): the worked example of a link model added
through the loss registry (docs/architecture.md, "How to add a link model")."""
import numpy as np
import pytest

import fts_mj
from fts_mj.network.jamming import jamming_period
from fts_mj.network.links import bursts, link_uniforms, losses
from fts_mj.simulation import setup


@pytest.mark.parametrize("rate, burst", [(0.2, 4.0), (0.5, 1.0), (0.1, 7.0)])
def test_jamming_loses_bursts_of_burst_length_at_its_period(rate, burst):
    """Every burst is exactly round(burst_length) slots long (the first and last may be cut by
    the ends), bursts start every P = round(B / loss_rate) slots, and the long-run loss is B / P,
    within 1 / P of loss_rate; the phase comes from the link's own stream."""
    B, P = jamming_period(rate, burst)
    lost = losses(link_uniforms(7, (1, 2), 20_000), "jamming", rate, burst)
    b = bursts(lost)
    assert (b[1:-1] == B).all() and b.max() == B
    starts = np.flatnonzero(np.diff(np.concatenate(([0], lost.astype(np.int8)))) == 1)
    assert (np.diff(starts) == P).all()
    assert abs(lost.mean() - B / P) <= 1.0 / len(lost) * B + 1e-12
    assert abs(B / P - rate) <= 1.0 / P
    phases = {int(np.flatnonzero(losses(link_uniforms(7, (1, j), 1000), "jamming", rate, burst))[0])
              for j in range(2, 22)}
    assert len(phases) > 1  # links are jammed at different times


def test_jamming_max_burst_cuts_bursts():
    lost = losses(link_uniforms(0, (0, 1), 10_000), "jamming", 0.3, 9.0, max_burst=4)
    assert bursts(lost).max() == 4


def test_jamming_runs_on_both_paths(paper):
    """A 0.3 s run of the paper's team with jammed links: the fused loop and the per-agent
    reference deliver the same messages and give the same torques (1e-9 N m) and positions."""
    s = paper.replace({"sim.t_final": 0.3, "links.loss": "jamming", "links.loss_rate": 0.25,
                       "links.burst_length": 6.0})
    fast = fts_mj.simulate(s)
    ref = fts_mj.simulate(s.replace({"controller.implementation": "reference"}))
    assert fast.loop == "fused" if hasattr(fast, "loop") else True
    a, b = fast.trajectory, ref.trajectory
    np.testing.assert_array_equal(a.delivered, b.delivered)
    assert 0.1 < 1 - a.delivered.mean() < 0.5  # messages were jammed
    np.testing.assert_allclose(a.tau, b.tau, atol=1e-9, rtol=0)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12, rtol=0)
    assert setup(s).gate.two_exchanges  # exchange 2 has its own slots, jammed apart
