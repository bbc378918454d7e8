"""The paper's scenario in MuJoCo: synchronization happens, rest freezes the protocol."""
import numpy as np

import fts_mj


def test_estimator_and_positions_converge(paper_run):
    tr = paper_run.trajectory
    assert tr.estimator_error[-1] < 1e-6
    assert tr.position_error[-1] < 1e-2
    m = paper_run.metrics
    assert m["settling_time_estimator"] is not None and m["settling_time_estimator"] < 15.0
    assert m["settling_time_position"] is not None and m["settling_time_position"] < 15.0
    assert tr.position_error[0] > 0.5  # it did start far away


def test_rest_intervals_zero_phi_psi_and_freeze_estimator(paper_run):
    tr = paper_run.trajectory
    rest = ~tr.schedule_up  # the global schedule, not what a link delivered
    assert rest.sum() > 3000  # 4.2 s of rest at 1 ms
    assert np.all(tr.phi[rest] == 0) and np.all(tr.psi[rest] == 0)
    # vhat is constant over each rest interval
    for s, e in paper_run.scenario.schedule.rest_intervals:
        inside = (tr.t >= s) & (tr.t < e)
        assert np.array_equal(rest[inside], np.ones(inside.sum(), dtype=bool))
        assert np.all(tr.vhat[inside] == tr.vhat[inside][0])
    comm = tr.schedule_up
    assert np.abs(tr.phi[comm]).max() > 0.1  # and they act otherwise


def test_rest_law_tracks_frozen_estimate(paper_run):
    """During rest (25) reduces to x'' = -(a + y)(x' - vhat): check with finite differences."""
    tr, g = paper_run.trajectory, paper_run.scenario.gains
    dt = paper_run.scenario.sim.dt
    k = np.flatnonzero((tr.t > 1.0) & (tr.t < 1.9))
    acc = (tr.xd[k + 1] - tr.xd[k]) / dt  # MuJoCo's Euler: v_{k+1} = v_k + dt a_k
    np.testing.assert_allclose(acc, -(g.a + g.y) * (tr.xd[k] - tr.vhat[k]), atol=1e-6)


def test_same_scenario_twice_is_identical(paper):
    s = paper.replace({"sim.t_final": 2.0, "schedule.clip_to_run": True})
    a, b = fts_mj.simulate(s).trajectory, fts_mj.simulate(s).trajectory
    for name, arr in a.arrays().items():
        assert np.array_equal(arr, getattr(b, name)), name
