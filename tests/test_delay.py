"""Late and stale messages ([links] delay, stale) and per-link rest intervals: the channel on the
reference path, and the paper's law on the compiled step (tests/test_step.py compares the two)."""
import numpy as np
import pytest

import fts_mj
from fts_mj.cli import main
from fts_mj.control.params import LawParams
from fts_mj.control.runtime import paper_reference
from fts_mj.network.channel import Channel, delay_steps, in_use_table
from fts_mj.network.links import LinkGate
from fts_mj.simulation import setup

DT = 1e-3


def _short(paper, **over):
    """The paper's scenario, 0.6 s long, with one global rest [0.3, 0.4) and ``over``."""
    return paper.replace({"sim.t_final": 0.6, "schedule.rest_intervals": [[0.3, 0.4]],
                          **{k.replace("__", "."): v for k, v in over.items()}})


def _drive(s, ticks):
    """Run the reference followers of ``s`` on random states for ``ticks`` ticks, recording what
    route() delivered: [(k, exchange, {receiver: [Message]})] and the states sent (ticks, N, dof)."""
    st = setup(s)
    gate = st.gate
    seen = []
    own = gate.route

    def spy(msgs, exchange=0):
        msgs = list(msgs)
        inbox = own(msgs, exchange)
        seen.append((int(round(msgs[0].t / DT)), exchange, inbox))
        return inbox

    gate.route = spy  # route() dispatches to the gate's own route
    law = LawParams.from_scenario(s)
    g = st.graph
    n, dof = g.n, 2
    rng = np.random.default_rng(1)
    ref = paper_reference(law, g, g, gate, np.zeros((n, dof)))
    xs = rng.normal(size=(ticks, n, dof))
    for k in range(ticks):
        A = rng.normal(size=(n, dof, dof))
        ref.torque_at(k * DT, xs[k], rng.normal(size=(n, dof)), A @ A.transpose(0, 2, 1) + np.eye(dof),
                      rng.normal(size=(n, dof)), np.zeros(dof), np.zeros(dof))
    return gate, seen, xs


def test_constant_delay_message_used_exactly_at_t_plus_delay(paper):
    """Constant delay of 7 steps, drop: at tick k the reference gets, on every link and in both
    exchanges, exactly the message sent at k - 7 (its t and, for the state, its payload), and
    nothing for k < 7, during the rest, or in its first 7 ticks after (sent during the rest)."""
    d = 7
    s = _short(paper, links__delay="constant", links__delay_min=d * DT)
    gate, seen, xs = _drive(s, 500)
    assert isinstance(gate, Channel)
    got = 0
    for k, x, inbox in seen:
        in_rest = 300 <= k < 400 + d  # arrivals during the rest are lost; sends during it are none
        expect = k >= d and not in_rest
        msgs = [m for ms in inbox.values() for m in ms]
        assert bool(msgs) == expect, (k, x)
        for m in msgs:
            assert round(m.t / DT) == k - d and m.t == (k - d) * DT
            if x == 0 and m.sender > 0:
                np.testing.assert_array_equal(m.payload.x, xs[k - d, m.sender - 1])
            got += 1
    assert got > 1000


def test_uniform_delay_within_bounds_and_deterministic(paper):
    """Uniform delays in [3, 12] steps: every value drawn, none outside; each fresh message's age
    is its own drawn delay; the same seed gives the same delays, another seed others."""
    s = _short(paper, links__delay="uniform", links__delay_min=3 * DT, links__delay_max=12 * DT,
               **{"sim.t_final": 3.0})
    a, b = setup(s).gate, setup(s).gate
    assert a.delays.min() == 3 and a.delays.max() == 12
    assert set(np.unique(a.delays)) == set(range(3, 13))
    np.testing.assert_array_equal(a.delays, b.delays)
    np.testing.assert_array_equal(a.in_use, b.in_use)
    assert not np.array_equal(a.delays, setup(s.replace({"sim.seed": 4})).gate.delays)
    k = np.arange(a.steps)[:, None, None]
    used = np.where(a.fresh, a.in_use, 0)
    age = (k - used)[a.fresh]
    assert age.min() >= 3 and age.max() <= 12
    np.testing.assert_array_equal(a.delays[used, np.arange(len(a.links))[None, :, None], np.arange(2)][a.fresh],
                                  age)


def test_newer_message_wins_and_late_one_is_discarded():
    """in_use_table: of two arriving together the newest is used; one arriving after a newer
    one was used is discarded; hold keeps the last; drop leaves the others empty."""
    sent = np.array([1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)
    delays = np.array([3, 1, 1, 0, 0, 0, 0, 0])  # 0 -> 3, 1 -> 2, 2 -> 3
    up = np.ones(8, dtype=bool)
    use, fresh = in_use_table(sent, up, delays, hold=False)
    np.testing.assert_array_equal(use, [-1, -1, 1, 2, -1, -1, -1, -1])
    use, fresh = in_use_table(sent, up, delays, hold=True)
    np.testing.assert_array_equal(use, [-1, -1, 1, 2, 2, 2, 2, 2])
    np.testing.assert_array_equal(fresh, [0, 0, 1, 1, 0, 0, 0, 0])
    late = np.array([0, 4, 0, 0, 0, 0, 0, 0])  # 1 -> 5 after 2 -> 2 was used: discarded
    use, fresh = in_use_table(np.array([0, 1, 1, 0, 0, 0, 0, 0], dtype=bool), up, late, hold=True)
    np.testing.assert_array_equal(use, [-1, -1, 2, 2, 2, 2, 2, 2])
    assert fresh.sum() == 1
    assert delay_steps(np.array([0.0, 0.999999]), 2, 5).tolist() == [2, 5]


def test_hold_uses_last_message_and_its_age_grows(paper):
    """stale = hold, no delay: through the global rest [0.3, 0.4) every link uses the message
    sent at 0.299 s, its age growing by dt each tick (1..100 ms); the run logs it."""
    s = _short(paper, links__stale="hold")
    gate, seen, xs = _drive(s, 420)
    for k, x, inbox in seen:
        msgs = [m for ms in inbox.values() for m in ms]
        assert msgs
        want = 299 if 300 <= k < 400 else k
        for m in msgs:
            assert round(m.t / DT) == want
            if x == 0 and m.sender > 0:
                np.testing.assert_array_equal(m.payload.x, xs[want, m.sender - 1])
    e = setup(s).graph.edges
    ages = np.array([gate.ages(e.send, e.recv, k * DT) for k in range(295, 405)])  # (ticks, E, 2)
    np.testing.assert_allclose(ages[5:105], np.arange(1, 101)[:, None, None] * DT + 0 * ages[5:105], atol=1e-12)
    assert (ages[:5] == 0).all() and (ages[105:] == 0).all()
    r = fts_mj.simulate(s)  # the paper's law: compiled, delayed and held data from its payload ring
    tr = r.trajectory
    assert tr.age.shape == (len(tr), len(tr.links), 2)
    np.testing.assert_allclose(tr.age[350], 0.051, atol=1e-12)
    assert r.metrics["controller_path"] == "compiled" and "controller_path_reason" not in r.metrics
    assert r.metrics["loop"] == "fused"
    assert abs(r.metrics["links"]["1-2"]["max_age_s"] - 0.1) < 1e-12


def test_age_is_nan_before_the_first_message_arrives(paper):
    """With a 5-step delay (hold) nothing is in use for the first 5 ticks: age NaN, then 5 dt."""
    s = _short(paper, links__delay="constant", links__delay_min=5 * DT, links__stale="hold")
    tr = fts_mj.simulate(s.replace({"sim.t_final": 0.02})).trajectory
    assert np.isnan(tr.age[:5]).all() and (tr.age[5:] == 5 * DT).all()


def test_zero_delay_channel_changes_nothing(paper):
    """A constant delay of 0 with drop goes through the channel but uses each message at its own
    tick: the run equals the plain reference run bitwise."""
    s = _short(paper, **{"controller.implementation": "reference"})
    a = fts_mj.simulate(s)
    b = fts_mj.simulate(s.replace({"links.delay": "constant"}))
    assert b.trajectory.age is not None and a.trajectory.age is None
    for name in ("x", "xd", "vhat", "tau", "s"):
        np.testing.assert_array_equal(getattr(a.trajectory, name), getattr(b.trajectory, name))
    np.testing.assert_array_equal(a.trajectory.delivered, b.trajectory.delivered)


@pytest.mark.parametrize("links", [
    {"delay": "uniform", "delay_min": 0.0, "delay_max": 0.05},
    {"delay": "uniform", "delay_min": 0.01, "delay_max": 0.03, "stale": "hold", "loss": "bernoulli", "loss_rate": 0.3},
    {"delay": "constant", "delay_min": 0.02, "schedule": "per_link"},
])
def test_nothing_delivered_during_global_rest_with_delay(paper, links):
    over = {"schedule.rest_ratio": 0.3} if links.get("schedule") == "per_link" else {}
    s = paper.replace({"sim.t_final": 4.0, **over, **{f"links.{k}": v for k, v in links.items()}})
    gate = setup(s).gate
    t = np.arange(gate.steps) * gate.dt
    rest = ~np.array([gate.schedule.communicating(v) for v in t])
    assert rest.sum() > 500
    assert not gate.fresh[rest].any() and gate.fresh[~rest].any()
    if links.get("stale") == "hold":
        assert (gate.in_use[rest] >= 0).mean() > 0.9  # held through the rest, not delivered


def _measured_ratios(up: np.ndarray) -> list[float]:
    """rest / cycle of each complete cycle (communication run, then rest run) of ``up`` (steps,)."""
    d = np.diff(np.concatenate((up, [True])).astype(np.int8))
    rest_start, rest_end = np.flatnonzero(d == -1) + 1, np.flatnonzero(d == 1) + 1
    starts = np.concatenate(([0], rest_end[:-1]))[:len(rest_end)]
    return [(e - s) / (e - t0) for t0, s, e in zip(starts, rest_start, rest_end)]


def test_per_link_rest_intervals_measured(paper):
    """[links.rest_intervals]: link 1-2 rests [1, 1.5) and [3, 3.2), link 0-1 [2, 2.6); with the
    global rest [4, 4.4) too, each link's measured rest ratios are those of the union of its own
    and the global intervals, to 1e-9; the other links rest only globally."""
    s = paper.replace({"sim.t_final": 6.0, "schedule.rest_intervals": [[4.0, 4.4]],
                       "links.rest_intervals": {"2-1": [[1.0, 1.5], [3.0, 3.2]], "0-1": [[2.0, 2.6]]}})
    with pytest.warns(fts_mj.TheoryWarning, match="rest_intervals"):
        m = fts_mj.simulate(s.replace({"sim.t_final": 5.0})).metrics
    gate = setup(s).gate
    assert isinstance(gate, LinkGate)
    want = {(1, 2): [0.5 / 1.5, 0.2 / 1.7, 0.4 / 1.2], (0, 1): [0.6 / 2.6, 0.4 / 1.8]}
    for e, lk in enumerate(gate.links):
        got = _measured_ratios(gate.table[:, e, 0])
        np.testing.assert_allclose(got, want.get(lk, [0.4 / 4.4]), atol=1e-9, err_msg=str(lk))
    assert abs(m["links"]["1-2"]["rest_ratio_max"] - 0.5 / 1.5) < 1e-12
    assert abs(m["rest_ratio_max_per_link"] - 0.5 / 1.5) < 1e-12
    from fts_mj.analysis.metrics import summarize

    assert "per link: worst rest ratio 0.333" in summarize(m)  # not only the global schedule's ratio


@pytest.mark.parametrize("args, words", [
    (["links.delay=constant", "links.delay_min=-0.001"], "links.delay_min"),
    (["links.delay=constant", "links.delay_min=0.0015"], "whole number of steps"),
    (["links.delay=uniform", "links.delay_min=0.01", "links.delay_max=0.005"], "below links.delay_min"),
    (["links.delay=constant", "links.delay_min=0.01", "links.delay_max=0.02"], "constant"),
    (["links.delay_min=0.01"], "links.delay = 'none'"),
    (["links.delay=constant", "links.delay_min=5"], "no message would arrive"),
    (["links.delay=constant", "links.delay_min=0.001", "control.period=0.002"], "control.period = \"step\""),
    (["links.stale=hold", "links.loss=bernoulli", "links.loss_rate=0.3", "control.period=0.002"],
     "links.stale = 'hold' needs control.period"),
    (["links.stale=keep"], "links.stale"),
    (['links.rest_intervals={"1-3"=[[1,2]]}'], "not a link of the graph"),
    (['links.rest_intervals={"1-2"=[[2,1]]}'], "links.rest_intervals.1-2[0]"),
    (['links.rest_intervals={"1-1"=[[1,2]]}'], "two different node numbers"),
    (['links.rest_intervals=[[1,2]]'], "table"),
])
def test_bad_values_one_line_exit_2(capsys, tmp_path, args, words):
    # an --out of its own: the default runs/paper may hold the user's run (then a folder refusal
    # would come first), and a value refused only at set-up must not touch it
    argv = ["run", "--no-video", "--set", "sim.t_final=0.1", "--out", str(tmp_path / "run")]
    for a in args:
        argv += ["--set", a]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and words in err, err


def test_video_draws_each_link_in_its_own_state(paper):
    """stale = hold and link 2-3 resting on its own over [0.1, 0.3): at t = 0.2 the frame's
    link 2-3 (and only it) is held, blue, with the age 0.101 s of its data, the others gold;
    during the global rest all are held (the leader's pin too); without ages nothing is blue."""
    from fts_mj.media.render import SceneRenderer, graph_links, held_rgba, link_state
    from fts_mj.media.video import frame_states

    s = paper.replace({"sim.t_final": 0.7, "schedule.rest_intervals": [[0.5, 0.6]], "links.stale": "hold",
                       "links.rest_intervals": {"2-3": [[0.1, 0.3]]}})
    traj = fts_mj.simulate(s).trajectory
    links = graph_links(traj)
    mid, rest = frame_states(s, traj, [0.2, 0.55], links=links)
    states = [link_state(bool(on), float(a)) for on, a in zip(mid.links, mid.ages)]
    assert states == ["held" if lk == (2, 3) else "delivering" for lk in links]
    assert abs(mid.ages[links.index((2, 3))] - 0.101) < 1e-12
    assert [link_state(bool(on), float(a)) for on, a in zip(rest.links, rest.ages)] == ["held"] * len(links)
    assert held_rgba(0.0)[3] == 1.0 and held_rgba(5.0)[3] < 0.5  # fades with age

    def blue(px):  # EDGE_HELD's hue, lit brighter or darker: blue well above red and green
        p = px.astype(float)
        return (p[..., 2] > 150) & (p[..., 2] - p[..., 0] > 100) & (p[..., 2] - p[..., 1] > 40)

    with SceneRenderer(s, links=links, width=320, height=240) as r:
        plain = dataclass_replace(rest, ages=None)  # no logged ages: nothing is drawn held
        for state, want in ((mid, {(2, 3)}), (rest, set(links)), (plain, set())):
            frame = r.render(state, hud=False)
            for a, b in links:  # 7x7 windows at three points along the link (an arm may cover one)
                pa, pb = r.node_position(a), r.node_position(b)
                n = 0
                for f in (0.35, 0.5, 0.65):
                    u, v = np.rint(r.project(pa + f * (pb - pa))[0]).astype(int)
                    n = max(n, blue(frame[v - 3:v + 4, u - 3:u + 4]).sum())
                assert (n >= 5) == ((a, b) in want), ((a, b), n)


def dataclass_replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def test_age_in_csv_and_log_size(paper, tmp_path):
    """The age array reaches the CSV as age[s-r][x] columns and the .npz round trip; the log-size
    estimate counts it: (rows, links, 2) floats more than without."""
    from fts_mj.simulation import log_bytes, logged_rows

    s = _short(paper, links__stale="hold", **{"sim.t_final": 0.05})
    tr = fts_mj.simulate(s).trajectory
    cols = tr.csv_columns()
    assert "age[0-1][1]" in cols and "age[1-2][2]" in cols
    lines = tr.to_csv().splitlines()
    assert len(lines[1].split(",")) == len(cols) == len(lines[0].split(","))
    tr.save(tmp_path / "t.npz")
    np.testing.assert_array_equal(fts_mj.Trajectory.load(tmp_path / "t.npz").age, tr.age)
    plain = s.replace({"links.stale": "drop"})
    assert log_bytes(s, n_links=9) - log_bytes(plain, n_links=9) == logged_rows(s) * 9 * 2 * 8
