"""Requirements in signal temporal logic: robustness against hand computations, the
scenario's [[requirements]] and their errors, and a run's robustness against its trajectory."""
from __future__ import annotations

import numpy as np
import pytest

from fts_mj import stl
from fts_mj.errors import RequirementError, ScenarioError
from fts_mj.scenario import load_scenario, requirement_signals

T = [0.0, 1.0, 2.0, 3.0]


def rob(formula, **sig):
    return stl.robustness("r", formula, T, sig, T[-1])


# robustness of x <= c is c - x; always: min over its interval, eventually: max; between
# samples a signal holds its last sample (rtamt's dense time), so an interval that starts or
# ends between samples sees the sample before.
@pytest.mark.parametrize("formula, x, expected", [
    ("always (x <= 1)", [0, 0.5, 2, 0], 1 - 2),                    # min over the whole run
    ("always[1, 2] (x <= 1)", [0, 0.5, 0.7, 3], 1 - 0.7),          # the 3 at t = 3 is outside
    ("always[1:2] (x <= 1)", [0, 0.5, 0.7, 3], 1 - 0.7),           # rtamt's own spelling
    ("always[0.5, 0.5] (x <= 3)", [1, 2, 0, 0], 3 - 1),            # held: x(0.5) = x(0) = 1
    ("always[2, end] (x <= 1)", [5, 5, 0.25, 0.5], 1 - 0.5),       # end = 3 s: the last sample counts
    ("eventually (x >= 1)", [0, 0.5, 2, 0], 2 - 1),                # max over the run
    ("eventually[0, 1] (x >= 1)", [0, 0.5, 2, 0], 0.5 - 1),        # x(1) = 0.5 is the largest in [0, 1]
    ("eventually[0, 1.5] (x >= 1)", [0, 0.5, 2, 0], 0.5 - 1),      # held: x(1.5) = x(1) = 0.5
    ("eventually[0, 2] always (x <= 1)", [3, 2, 0.5, 0], 1 - 0.5),  # best start t = 2: max(x(2..3)) = 0.5
])
def test_robustness_matches_hand_computation(formula, x, expected):
    assert rob(formula, x=x) == pytest.approx(expected, abs=1e-12)


def test_until_bounded_matches_hand_computation():
    # (x <= 1) until[0, 3] (y >= 2) = max over t' in [0, 3] of min(y(t') - 2, min over [0, t'] of 1 - x).
    # y >= 2 first at t' = 2 (y - 2 = 1), when 1 - x has been as low as 1 - 0.8: min(1, 0.2) = 0.2;
    # later t' only lower the inner minimum, earlier ones have y - 2 <= -1.
    x, y = [0, 0.5, 0.8, 0], [0, 1, 3, 0]
    assert rob("(x <= 1) until[0, 3] (y >= 2)", x=x, y=y) == pytest.approx(0.2, abs=1e-12)
    # with x below 0.6 the release at t' = 2 is worth min(1, 1 - 0.6)
    assert rob("(x <= 1) until[0, 3] (y >= 2)", x=[0, 0.5, 0.6, 0], y=y) == pytest.approx(0.4, abs=1e-12)
    # the deadline before y reaches 2: never released, so the margin is y's best in [0, 1]: 1 - 2
    assert rob("(x <= 1) until[0, 1] (y >= 2)", x=x, y=y) == pytest.approx(-1.0, abs=1e-12)


def test_robustness_sign_flips_with_the_signal():
    assert rob("always (x <= 1)", x=[0, 0.9, 0.9, 0]) > 0
    assert rob("always (x <= 1)", x=[0, 0.9, 1.1, 0]) < 0


@pytest.mark.parametrize("formula, words", [
    ("always[8, end] (e_z <= 0.01)", "unknown signal 'e_z'; did you mean 'e_x'"),
    ("always[8, 3] (e_x <= 0.01)", "interval [8, 3] must be [a, b] with 0 <= a <= b"),
    ("always[8, end (e_x <= 0.01)", "an interval must be [a, b]"),
    ("always[8, end] (e_x <== 0.01)", "is not a formula rtamt can read"),
    ("always[8, end] (0.01 >= 0)", "names no signal"),
    ("", "needs a formula"),
])
def test_bad_requirements_are_one_line_naming_the_requirement(formula, words):
    with pytest.raises(RequirementError) as err:
        load_scenario().replace({"requirements": [{"name": "sync", "formula": formula}]})
    msg = str(err.value)
    assert "'sync'" in msg and words in msg and "\n" not in msg


def test_requirement_table_errors():
    with pytest.raises(ScenarioError, match=r"requirement 'a' is named twice"):
        load_scenario().replace({"requirements": [{"name": "a", "formula": "always (e_x <= 1)"}] * 2})
    with pytest.raises(ScenarioError, match=r"requirements\[0\] must be a table with exactly the keys name and formula"):
        load_scenario().replace({"requirements": [{"name": "a", "formul": "always (e_x <= 1)"}]})
    with pytest.raises(RequirementError, match=r"requirement name '1a' must be a word"):
        load_scenario().replace({"requirements": [{"name": "1a", "formula": "always (e_x <= 1)"}]})


def test_requirements_in_a_scenario_file_round_trip(tmp_path):
    f = tmp_path / "req.toml"
    f.write_text('[sim]\nt_final = 2.0\n\n[[requirements]]\nname = "sync"\nformula = "always[1, end] (e_x <= 3)"\n'
                 '\n[[requirements]]\nname = "torque"\nformula = "always (tau_2 <= 1000)"\n')
    s = load_scenario(f)
    assert [(r.name, r.formula) for r in s.requirements] == [("sync", "always[1, end] (e_x <= 3)"),
                                                             ("torque", "always (tau_2 <= 1000)")]
    again = tmp_path / "again.toml"
    again.write_text(s.to_toml())
    assert load_scenario(again) == s
    assert "requirements" not in load_scenario().to_toml()  # none: the resolved TOML is as before


def test_signal_names_cover_agents():
    names = requirement_signals(3)
    assert {"e_x", "e_v", "e_vhat", "tau", "sat", "schedule_up", "e_x_3", "tau_1"} <= set(names)
    assert "e_x_4" not in names


def test_run_robustness_agrees_with_its_trajectory():
    from fts_mj.analysis.requirements import stride
    from fts_mj.api import simulate

    s = load_scenario(None, {"sim.t_final": 2.0, "schedule.clip_to_run": True}).replace({"requirements": [
        {"name": "late", "formula": "always[1, end] (e_x <= 3)"},
        {"name": "agent2", "formula": "eventually[0, 1] (e_v_2 >= 0.5)"},
        {"name": "rest", "formula": "eventually[0, 1] (schedule_up <= 0.5)"}]})
    r = simulate(s)
    tr = r.trajectory
    k = stride(s)
    assert k == 10 and tr.t[0] == 0.0  # samples at 0, 0.01, ... s, each the largest value of its 10 steps
    # always[1, end]: every logged step from t = 1 s on (1 s starts a bin)
    late = 3 - tr.position_error[tr.t >= 1 - 1e-9].max()
    # eventually[0, 1]: the bins starting at or before 1 s, i.e. the steps before 1.01 s
    agent2 = np.abs(tr.xd[:, 1] - tr.xd0).max(axis=1)[tr.t < 1.01 - 1e-9].max() - 0.5
    assert r.requirements["late"] == pytest.approx(late, abs=1e-12)
    assert r.requirements["agent2"] == pytest.approx(agent2, abs=1e-12)
    assert r.requirements["rest"] == pytest.approx(0.5)  # the paper's first rest starts at 0.5 s
    assert r.metrics["requirements"] == r.requirements


def test_sweep_tables_carry_each_requirements_robustness(tmp_path):
    from fts_mj.studies.sweep import ROBUSTNESS_PREFIX, Vary, plan, results_rows, run_sweep

    base = load_scenario(None, {"sim.t_final": 1.0, "schedule.clip_to_run": True}).replace(
        {"requirements": [{"name": "small", "formula": "always[0.5, end] (e_x <= 3)"}]})
    vary = Vary("gains.k1", (8.0, 10.0))
    result = run_sweep(plan(base, [vary]), tmp_path, workers=1, progress=False)
    rows = results_rows(result, [vary])
    for row in rows:
        rec = result.records[row["run"]]
        assert row[f"{ROBUSTNESS_PREFIX}small"] == rec["metrics"]["requirements"]["small"]
        assert 0 < row[f"{ROBUSTNESS_PREFIX}small"] < 3
    assert rows[0][f"{ROBUSTNESS_PREFIX}small"] != rows[1][f"{ROBUSTNESS_PREFIX}small"]
