"""Bad input fails loudly and precisely; divergence is caught; nothing half-written is left."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fts_mj
from fts_mj.errors import DivergenceError, FtsMjError, ModelError, OutputError, ScenarioError


def short(paper, **over):
    return paper.replace({"sim.t_final": 0.2, "schedule.rest_intervals": [[0.05, 0.1]], **over})


@pytest.mark.parametrize("override, words", [
    ({"gains.kk1": 1}, "did you mean 'gains.k1'"),
    ({"sim.dtt": 1}, "did you mean 'sim.dt'"),
    ({"gains.k1": "big"}, "'gains.k1' must be a number, got 'big'"),
    ({"gains.alpha": 1.0}, "'gains.alpha' must lie in the open interval (0, 1)"),
    ({"gains.u": 0.0}, "'gains.u' must lie in the open interval (0, 1)"),
    ({"gains.k3": -2.0}, "'gains.k3' must be a positive"),
    ({"sim.dt": 0.0}, "'sim.dt' must be a positive"),
    ({"sim.t_final": -1.0}, "'sim.t_final' must be a positive"),
    ({"initial.x": [[0.1, 0.2]]}, "one [q1, q2, ...] list per agent"),
    ({"initial.xd": [[0.1, 0.2, 0.3]] + [[0.1, 0.2]] * 3}, "'initial.xd' must give every agent the same number"),
    ({"initial.xd": [["a", 0.2]] * 4}, "'initial.xd' must be a list of lists of numbers"),
    ({"initial.x": [[float("nan"), 0.0]] * 4}, "'initial.x' must be finite"),
    ({"schedule.rest_intervals": [[1.0, 2.0], [1.5, 3.0]]}, "overlaps"),
    ({"schedule.rest_intervals": [[3.0, 4.0], [1.0, 2.0]]}, "sorted"),
    ({"schedule.rest_intervals": [[2.0, 2.0]]}, "empty"),
    ({"schedule.rest_intervals": [[14.0, 16.0]], "schedule.clip_to_run": False}, "past the end of the run"),
    ({"network.topology": "custom", "network.edges": [[1, 2], [3, 4]]}, "followers 3, 4 have no path from the leader"),
    ({"network.pins": [5]}, "names follower 5, but followers are 1..4"),
    ({"network.topology": "custom", "network.edges": [[1, 2], [2, 7]]}, "names follower 7"),
    ({"network.topology": "ringg"}, "'network.topology' must be one of 'ring'"),
    ({"sim.dt": 0.3, "sim.t_final": 1.0, "schedule.rest_intervals": []}, "not a whole number of steps"),
    ({"schedule.rest_intervals": [[1.0, 1.0005]]}, "shorter than sim.dt"),
    ({"initial.x": "random", "initial.x_range": [2.0, 1.0]}, "low <= high"),
    # a period longer than the run: one torque at t = 0, held (it ended 91 rad off, silently)
    ({"control.period": 20.0, "sim.t_final": 1.0, "schedule.rest_intervals": []}, "fewer than 2 control ticks"),
    ({"control.period": 0.6, "sim.t_final": 1.0, "schedule.rest_intervals": []}, "use a period <= 0.5 s"),
    ({"model.base_height": -0.5}, "must be a finite number >= 0"),
])
def test_validation_names_the_problem(paper, override, words):
    with pytest.raises(ScenarioError) as info:
        paper.replace(override)
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_theory_warnings_are_warned_and_recorded(paper):
    # the paper's own schedule: max rest ratio 0.833 > l1/(l1+l2) = 0.5676
    with pytest.warns(fts_mj.TheoryWarning, match="maximum rest ratio 0.8333 exceeds") as rec:
        r = fts_mj.simulate(paper.replace({"sim.t_final": 7.0}))
    assert len(rec) == 1 and r.metrics["warnings"] == [str(rec[0].message)]
    # a path graph: Theorem 2's conditions fail for the paper's gains; no rest at all
    with pytest.warns(fts_mj.TheoryWarning, match="Theorem 2's conditions fail") as rec:
        r = fts_mj.simulate(paper.replace({"sim.t_final": 0.5, "network.topology": "path", "schedule.rest_intervals": []}))
    assert len(rec) == 1 and r.metrics["theorem2_conditions_hold"] is False
    # inside the theory: no warning at all
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", fts_mj.TheoryWarning)
        r = fts_mj.simulate(paper.replace({"sim.t_final": 0.5, "schedule.rest_intervals": []}))
    assert r.metrics["warnings"] == [] and r.metrics["theorem2_conditions_hold"] is True


def test_final_step_is_logged_and_torque_peak_counts_every_step(paper):
    full = fts_mj.simulate(paper.replace({"sim.t_final": 1.0, "schedule.rest_intervals": [[0.2, 0.4]]}))
    sparse = fts_mj.simulate(paper.replace({"sim.t_final": 1.0, "schedule.rest_intervals": [[0.2, 0.4]],
                                            "sim.log_every": 7}))
    assert sparse.trajectory.t[-1] == full.trajectory.t[-1] == 0.999
    np.testing.assert_array_equal(sparse.trajectory.x[-1], full.trajectory.x[-1])
    assert sparse.metrics["final_position_error"] == full.metrics["final_position_error"]
    assert sparse.metrics["max_abs_torque"] == full.metrics["max_abs_torque"] == np.abs(full.trajectory.tau).max()


def test_missing_mjcf_names_the_file(paper):
    with pytest.raises(ModelError, match="nope.xml' does not exist"):
        fts_mj.simulate(short(paper, **{"model.arm": "nope.xml"}))


def test_malformed_mjcf_includes_mujocos_message(paper, tmp_path):
    bad = tmp_path / "arm.xml"
    bad.write_text('<mujoco><worldbody><body name="base"><joint name="shoulder"/>'
                   '<geom size="0.1" mass="-1"/></body></worldbody></mujoco>')
    with pytest.raises(ModelError, match="mass, inertia or density are negative"):
        fts_mj.simulate(short(paper, **{"model.arm": str(bad)}))


def test_output_folder_with_another_run_is_refused(tmp_path):
    from fts_mj.cli import main

    out = tmp_path / "o"
    args = ["run", "--out", str(out), "--no-figures", "--no-video", "--set", "sim.t_final=0.1", "--set", "schedule.rest_intervals=[]"]
    assert main(args) == 0
    assert main(args) == 0  # the same run again is fine
    assert main(args + ["--set", "gains.k1=9"]) == 2
    assert main(args + ["--set", "gains.k1=9", "--force"]) == 0


def test_cli_errors_are_one_line_with_exit_2(tmp_path):
    p = subprocess.run([sys.executable, "-m", "fts_mj", "run", "--out", str(tmp_path / "x"), "--set", "gains.alhpa=0.3"],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "did you mean 'gains.alpha'" in p.stderr
    assert "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "fts_mj", "run", "--debug", "--out", str(tmp_path / "x"),
                        "--set", "gains.alhpa=0.3"], capture_output=True, text=True)
    assert p.returncode != 0 and "Traceback" in p.stderr


def test_divergence_stops_with_time_agent_quantity_and_saves_partial(paper, tmp_path):
    from fts_mj.cli import main

    s = paper.replace({"gains.k1": 1e4, "sim.dt": 0.01})
    with pytest.raises(DivergenceError) as info:
        fts_mj.simulate(s)
    e = info.value
    assert e.quantity == "tau" and e.agent in (1, 2, 3, 4) and 0.0 <= e.time < 0.1
    assert f"agent {e.agent}" in str(e) and "sim.max_torque" in str(e)
    assert not e.result.complete and len(e.result.trajectory) >= 1
    out = tmp_path / "div"
    assert main(["run", "--out", str(out), "--no-figures", "--no-video", "--set", "gains.k1=1e4", "--set", "sim.dt=0.01"]) == 2
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False and "diverged" in m["error"]
    with np.load(out / "trajectory.npz") as z:
        assert len(z["t"]) == len(e.result.trajectory) and np.isfinite(z["x"]).all()


def test_killed_run_leaves_no_partial_output(tmp_path):
    out = tmp_path / "killed"
    p = subprocess.Popen([sys.executable, "-m", "fts_mj", "run", "--out", str(out), "--no-figures",
                          "--set", "network.n_agents=64", "--set", "initial.x=random", "--set", "initial.xd=random",
                          "--set", "sim.t_final=600", "--set", "sim.log_every=100", "--no-video",
                          "--set", "schedule.rest_intervals=[]"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(4.0)
    assert p.poll() is None, p.stderr.read()
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    left = sorted(os.listdir(out)) if out.exists() else []
    # only hidden leftovers (the lock file, the staging folder the next writer deletes)
    assert [f for f in left if not f.startswith(".")] == []


finite = st.floats(-3, 3)
pair = st.tuples(finite, finite)


BREAKABLE = ["k1", "alpha", "sig_delta", "pins", "x", "xd", "intervals"]


@st.composite
def scenarios(draw):
    """Random legal scenarios, with at most one value broken (hypothesis shrinks to none)."""
    n = draw(st.integers(1, 6))
    broken = draw(st.sampled_from([None, None, None, *BREAKABLE]))
    topology = draw(st.sampled_from(["ring", "path", "star", "complete", "grid", "random", "custom"]))
    points = sorted(set(draw(st.lists(st.floats(0.001, 0.1), max_size=6))))
    over = {
        "network.n_agents": n,
        "network.topology": topology,
        "network.pins": draw(st.lists(st.integers(1, n), min_size=1, max_size=n, unique=True)),
        "network.edges": draw(st.lists(st.tuples(st.integers(1, n), st.integers(1, n)), max_size=8))
        if topology == "custom" else [],
        "gains.k1": draw(st.floats(0.1, 50)),
        "gains.k4": draw(st.floats(0.01, 20)),
        "gains.alpha": draw(st.floats(0.05, 0.95)),
        "gains.u": draw(st.floats(0.05, 0.95)),
        "sim.dt": draw(st.sampled_from([1e-3, 5e-3, 2e-2])),
        "sim.t_final": 0.1,
        "schedule.rest_intervals": [[points[i], points[i + 1]] for i in range(0, len(points) - 1, 2)],
        "initial.x": draw(st.one_of(st.just("random"), st.lists(pair, min_size=n, max_size=n))),
        "initial.xd": draw(st.lists(pair, min_size=n, max_size=n)),
        "controller.phi_dot": draw(st.sampled_from(["analytic", "backward"])),
        "controller.sig_delta": draw(st.sampled_from([0.0, 1e-2])),
        "controller.discretization": draw(st.sampled_from(["explicit", "implicit"])),
    }
    bad = {
        "k1": ("gains.k1", st.floats(-1, 0)),
        "alpha": ("gains.alpha", st.sampled_from([0.0, 1.0, 1.2, float("nan")])),
        "sig_delta": ("controller.sig_delta", st.just(-1.0)),
        "pins": ("network.pins", st.one_of(st.just("first 9"), st.lists(st.integers(0, n + 1), max_size=3))),
        "x": ("initial.x", st.lists(pair, max_size=2)),
        "xd": ("initial.xd", st.lists(st.tuples(st.just(float("inf")), finite), min_size=n, max_size=n)),
        "intervals": ("schedule.rest_intervals", st.lists(st.tuples(st.floats(0, 0.12), st.floats(0, 0.12)), max_size=3)),
    }
    if broken is not None:
        key, strategy = bad[broken]
        over[key] = draw(strategy)
    return over


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(over=scenarios())
def test_any_scenario_completes_finite_or_raises_ftsmj_error(over):
    try:
        s = fts_mj.load_scenario(overrides=over)
        r = fts_mj.simulate(s)
    except FtsMjError:
        return
    assert r.complete
    for name, arr in r.trajectory.arrays().items():
        assert np.isfinite(arr).all() if arr.dtype != bool else True, name


def test_video_refuses_a_run_folder_of_another_scenario(tmp_path):
    from fts_mj.cli import main

    run = tmp_path / "run"
    sets = ["--set", "sim.t_final=0.3", "--set", "schedule.rest_intervals=[]"]
    assert main(["run", "--out", str(run), "--no-video", "--no-figures", *sets]) == 0
    small = ["--width", "64", "--height", "48", "--fps", "10"]
    assert main(["video", "--out", str(run / "sync.mp4"), *small, *sets, "--set", "gains.k1=9"]) == 2
    assert not (run / "sync.mp4").exists()
    assert main(["video", "--out", str(run / "sync.mp4"), *small, *sets]) == 0  # the same scenario
    assert (run / "sync.mp4").stat().st_size > 0
