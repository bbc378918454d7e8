"""One builder of a scenario's network (fts_mj.network.build): every caller of a scenario sees
the global schedule its run used.

With ``links.schedule = "per_link"`` the generator targets (schedule.rest_ratio...) draw each
link's own schedule and the *listed* ``schedule.rest_intervals`` stay the global one. A caller
that rebuilt [schedule] on its own got the generated schedule instead, which never ran (issue 21).
"""
import warnings

import numpy as np
import pytest

import fts_mj
from fts_mj.errors import ScenarioError, ScheduleError

# the paper's listed rests cut at t_final = 3 s; the generated schedule of rest_ratio 0.5 and
# the paper's seed would be ((0.2, 0.381), (1.381, 2.381), (2.938, 3.0))
PER_LINK = {"links.schedule": "per_link", "schedule.rest_ratio": 0.5, "sim.t_final": 3.0}
RUN_REST = [[0.5, 2.0], [2.5, 3.0]]
RUN_EPSILON = 1.5 / 2.0  # cycles (0, 0.5, 2.0) and (2.0, 2.5, 3.0): ratios 0.75 and 0.5
RUN_REST_FRACTION = (1.5 + 0.5) / 3.0


@pytest.fixture(scope="module")
def per_link():
    return fts_mj.load_scenario(overrides=PER_LINK)


@pytest.fixture(scope="module")
def per_link_run(per_link):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # per_link is outside Theorem 2: it warns
        return fts_mj.simulate(per_link)


def in_rest(t, rest):
    return np.array([any(s <= tk < e for s, e in rest) for tk in t])


def test_the_run_rests_on_the_listed_global_schedule(per_link_run):
    m, tr = per_link_run.metrics, per_link_run.trajectory
    assert m["rest_intervals"] == RUN_REST
    assert m["rest_ratio_max"] == pytest.approx(RUN_EPSILON, abs=1e-12)
    np.testing.assert_array_equal(tr.schedule_up, ~in_rest(tr.t, RUN_REST))


def test_theory_reads_the_runs_schedule(per_link, per_link_run):
    from fts_mj.analysis.theory import analyse

    report = analyse(per_link)  # as `fts-mj theory` calls it: nothing of the run passed in
    assert report.epsilon == pytest.approx(per_link_run.metrics["rest_ratio_max"], abs=1e-12)
    assert report.epsilon == pytest.approx(RUN_EPSILON, abs=1e-12)


def test_sweep_rest_fraction_is_the_runs_own(per_link, per_link_run):
    from fts_mj.studies.sweep import run_one

    rec = run_one(per_link.to_toml(), 0.5)
    own = sum(e - s for s, e in per_link_run.metrics["rest_intervals"]) / per_link.sim.t_final
    assert rec["error"] is None
    assert rec["metrics"]["rest_fraction"] == pytest.approx(own, abs=1e-12)
    assert rec["metrics"]["rest_fraction"] == pytest.approx(RUN_REST_FRACTION, abs=1e-12)
    assert rec["metrics"]["rest_ratio_max"] == pytest.approx(RUN_EPSILON, abs=1e-12)


def test_compare_rest_fraction_is_the_runs_own(per_link, per_link_run, monkeypatch):
    """A comparison's runs are the sweep's run_one on its planned TOML; the run itself is the
    one above (simulate() is what test_sweep... exercises), the schedule is the compare's own."""
    import fts_mj.api
    from fts_mj.studies.compare import plan_compare
    from fts_mj.studies.sweep import run_one

    _, specs = plan_compare(per_link, ("paper",), [])
    monkeypatch.setattr(fts_mj.api, "simulate", lambda scenario: per_link_run)
    rec = run_one(specs[0].toml, 0.5)
    assert rec["metrics"]["rest_fraction"] == pytest.approx(RUN_REST_FRACTION, abs=1e-12)


def test_dynamics_report_shades_the_runs_rests(per_link, tmp_path, monkeypatch):
    from fts_mj.studies import dynamics

    seen = {}
    monkeypatch.setattr(dynamics, "plot_terms", lambda *a, **k: tmp_path / "terms.png")
    monkeypatch.setattr(dynamics, "_write_states", lambda rep, out: None)
    monkeypatch.setattr(dynamics, "markdown", lambda rep: "")
    for name in ("plot_trajectory_difference", "plot_mismatch"):
        def capture(data, rest, path, *, name=name, **kw):
            seen[name] = rest
            return path
        monkeypatch.setattr(dynamics, name, capture)
    rep = {"_x": None, "_terms": None, "_trajectory": None, "_mismatch": None}
    dynamics.write_report(rep, per_link, tmp_path)
    assert seen == {"plot_trajectory_difference": RUN_REST, "plot_mismatch": RUN_REST}


def test_video_badge_reads_the_runs_schedule(per_link, per_link_run):
    """A new run's schedule_up, and an old run's file without it (rebuilt from its scenario)."""
    import dataclasses

    from fts_mj.media.video import frame_states

    tr = per_link_run.trajectory
    times = np.arange(0.0, 3.0, 0.05)
    want = ~in_rest(times, RUN_REST)
    for traj in (tr, dataclasses.replace(tr, schedule_up=None)):
        states = frame_states(per_link, traj, times, links=[(0, 1)])
        np.testing.assert_array_equal([f.schedule_up for f in states], want)


def test_validation_checks_the_schedule_the_run_uses():
    """per_link: the listed global schedule is the one that runs, so validation checks it (a
    rest shorter than a step could fall between two ticks); the generated one is not checked."""
    with pytest.raises(ScheduleError, match=r"rest interval .*shorter"):
        fts_mj.load_scenario(overrides={**PER_LINK, "schedule.rest_intervals": [[0.5, 0.5004], [1.0, 2.0]]})
    # without per_link the listed intervals are not read (the generated schedule replaces
    # them), so listing them is refused as a key without effect
    with pytest.raises(ScenarioError, match=r"'schedule.rest_intervals' .* has no effect"):
        fts_mj.load_scenario(overrides={**PER_LINK, "links.schedule": "global",
                                        "schedule.rest_intervals": [[0.5, 0.5004], [1.0, 2.0]]})


def test_no_other_module_builds_a_schedule_graph_or_gate():
    """The builders of a scenario's schedule, graphs and gate are called from network/build.py
    only (and the gate's own modules); everything else goes through it."""
    import ast
    from pathlib import Path

    builders = {"build_schedule", "build_graph", "estimator_graph", "build_link_gate", "build_channel",
                "IntermittentGate", "LinkGate", "generate_schedule"}
    package = Path(fts_mj.__file__).parent
    allowed = {"network/build.py", "network/links.py", "network/channel.py", "network/graph.py",
               "network/generator.py", "network/gate.py"}
    found = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package).as_posix()
        if rel in allowed:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
                if name in builders:
                    found.append(f"{rel}:{node.lineno} {name}()")
    assert found == []


@pytest.mark.parametrize("name", ["jaco", "hetero"])
def test_theory_draws_the_initial_state_the_run_draws(name):
    """`fts-mj theory` on a 6-joint arm (jaco lists 6 values per agent; the old theory built a
    2-joint state and refused it) and on a mixed 2-joint team: V(0) from the initial state
    setup() builds, without a scene of its own."""
    from fts_mj.analysis.theory import analyse
    from fts_mj.simulation import setup

    s = fts_mj.load_scenario(name)
    st = setup(s)
    ran = analyse(s, graph=st.graph, estimator_graph=st.estimator_graph, schedule=st.schedule,
                  initial=(st.x_init, st.xd_init, st.vhat_init))
    alone = analyse(s)
    assert alone.V_initial == ran.V_initial and alone.V0_estimator == ran.V0_estimator
    assert alone.epsilon == ran.epsilon
