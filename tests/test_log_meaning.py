"""The log says what it means (issue 21 item 5): ``schedule_up`` is the global schedule's state
at each logged step; ``delivered`` / ``delivered_s`` are what each link delivered in exchange 1
(the state) and 2 (s); ``communicating`` (kept for old runs) is only "some link of G delivered
exchange 1", which under loss is false on rows where the schedule is up and exchange 2 got
through."""
import warnings

import numpy as np
import pytest

import fts_mj
from fts_mj.errors import TrajectoryError
from fts_mj.trajectory import Trajectory

# the paper's network, 3 s, heavy Bernoulli loss: on some ticks every state message is lost
LOSSY = {"sim.t_final": 3.0, "links.loss": "bernoulli", "links.loss_rate": 0.8}
REST = [[0.5, 2.0], [2.5, 3.0]]  # the paper's listed rests cut at 3 s


@pytest.fixture(scope="module")
def lossy_run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # loss is outside Theorem 2: it warns
        return fts_mj.simulate(fts_mj.load_scenario(overrides=LOSSY))


def in_rest(t, rest):
    return np.array([any(s <= tk < e for s, e in rest) for tk in t])


def trap_rows(tr):
    """Rows where the schedule communicates but no link of G delivered the state."""
    return tr.schedule_up & ~tr.communicating


def test_schedule_up_is_the_schedule(lossy_run):
    tr = lossy_run.trajectory
    assert tr.schedule_up.dtype == bool and tr.schedule_up.shape == tr.t.shape
    np.testing.assert_array_equal(tr.schedule_up, ~in_rest(tr.t, REST))
    assert lossy_run.metrics["rest_intervals"] == REST


def test_communicating_is_not_the_schedule_under_loss(lossy_run):
    """The naming trap: 'communicating' false while the schedule is up and psi acts."""
    tr = lossy_run.trajectory
    trap = trap_rows(tr)
    assert trap.sum() >= 10
    np.testing.assert_array_equal(tr.communicating, tr.delivered.any(axis=1))
    assert tr.delivered_in(2)[trap].any()  # exchange 2 got through on some of them
    assert tr.delivered_in(2) is tr.delivered_s and tr.delivered_in(1) is tr.delivered
    assert (np.abs(tr.psi[trap]) > 0).any()  # and psi (17) is not zero there


def test_nothing_is_delivered_during_the_schedules_rests(lossy_run):
    """Checked against schedule_up: a rest closes every link in both exchanges, and the paper's
    phi (16), psi (17) are zero; the estimate is frozen."""
    tr = lossy_run.trajectory
    rest = ~tr.schedule_up
    assert rest.sum() > 1500  # 2 s of rest at 1 ms
    assert not tr.delivered[rest].any() and not tr.delivered_s[rest].any()
    assert not tr.estimator_delivered[rest].any()
    assert np.all(tr.phi[rest] == 0) and np.all(tr.psi[rest] == 0)
    for s, e in REST:
        inside = (tr.t >= s) & (tr.t < e)
        assert np.all(tr.vhat[inside] == tr.vhat[inside][0])


def test_exchange_two_of_a_lossless_run_is_exchange_one(paper_run):
    tr = paper_run.trajectory
    assert tr.delivered_s is None and tr.delivered_in(2) is tr.delivered
    with pytest.raises(TrajectoryError, match=r"delivered_in\(3\)"):
        tr.delivered_in(3)


def test_rest_badge_follows_the_schedule(lossy_run):
    from fts_mj.media.video import frame_states

    tr = lossy_run.trajectory
    times = tr.t[trap_rows(tr)][:5]
    times = np.concatenate((times, [0.7, 1.9, 2.7]))  # and three times inside rests
    states = frame_states(lossy_run.scenario, tr, times, links=[(0, 1)])
    assert [f.schedule_up for f in states] == [True] * 5 + [False] * 3


def test_schedule_up_is_saved_and_old_files_still_read(lossy_run, tmp_path):
    tr = lossy_run.trajectory
    tr.save(tmp_path / "trajectory.npz")
    back = Trajectory.load(tmp_path / "trajectory.npz")
    np.testing.assert_array_equal(back.schedule_up, tr.schedule_up)
    tr.save(tmp_path / "trajectory.csv")
    import csv

    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["schedule_up"] == "1" for r in rows] == list(tr.schedule_up)
    assert [r["communicating"] == "1" for r in rows] == list(tr.communicating)
    # a file written before schedule_up existed: it reads, with schedule_up None
    old = {k: v for k, v in tr.arrays().items() if k != "schedule_up"}
    np.savez(tmp_path / "old.npz", **old)
    legacy = Trajectory.load(tmp_path / "old.npz")
    assert legacy.schedule_up is None
    np.testing.assert_array_equal(legacy.communicating, tr.communicating)


@pytest.mark.parametrize("law, absent", [("mei_ren_ma", ("phi", "psi")),  # it has a sliding variable s
                                         ("examples/pd_consensus.py:PDConsensus", ("phi", "psi", "s"))])
def test_a_law_without_phi_psi_s_logs_none(law, absent, tmp_path):
    """phi, psi, s are the paper's law's own log: a plug-in law without them writes no such
    arrays (not zeros that read as the paper's variables vanishing); its own are law_<name>."""
    from pathlib import Path

    spec = law if ":" not in law else str(Path(__file__).resolve().parent.parent / law)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = fts_mj.simulate(fts_mj.load_scenario(overrides={"sim.t_final": 0.2, "controller.law": spec})).trajectory
    assert [name for name in ("phi", "psi", "s") if getattr(tr, name) is None] == list(absent)
    assert tr.tau.shape == tr.x.shape and np.abs(tr.tau).max() > 0
    tr.save(tmp_path / "trajectory.npz")
    with np.load(tmp_path / "trajectory.npz") as z:
        assert not set(absent) & set(z.files) and {"vhat", "schedule_up", "delivered"} <= set(z.files)
    back = Trajectory.load(tmp_path / "trajectory.npz")
    assert [name for name in ("phi", "psi", "s") if getattr(back, name) is None] == list(absent)
    assert np.array_equal(back.tau, tr.tau)
    assert not [c for c in tr.csv_columns() if c.startswith(tuple(f"{a}[" for a in absent))]


def test_the_paper_law_keeps_its_arrays(paper_run, tmp_path):
    tr = paper_run.trajectory
    tr.save(tmp_path / "trajectory.npz")
    with np.load(tmp_path / "trajectory.npz") as z:
        assert {"vhat", "phi", "psi", "s", "communicating", "delivered"} <= set(z.files)
    assert np.abs(tr.psi).max() > 0 and np.abs(tr.phi).max() > 0
