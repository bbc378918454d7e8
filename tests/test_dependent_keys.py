"""One rule for keys that act only with another key (issue 20 item 15): a value such a key
would be recorded with and ignored is refused in one line naming the key and the key it
depends on; in a sweep, before anything runs. The rule is the schema's ``needs``."""
import subprocess
import sys

import pytest

from fts_mj.errors import ScenarioError
from fts_mj.scenario import load_scenario, schema, shipped_scenarios
from fts_mj.studies.sweep import parse_vary, plan

SINE = {"leader.kind": "sine", "leader.offset": [0.0, 0.0], "leader.amplitude": [0.5, 0.5],
        "leader.frequency": [0.2, 0.2], "leader.phase": [0.0, 0.0]}

# key, a value it does nothing with under `off`, the settings `off` (over the paper scenario),
# the settings `on` under which the same value acts, and the key it depends on
CASES = [
    ("links.loss_rate", 0.5, {}, {"links.loss": "bernoulli"}, "links.loss"),
    ("links.burst_length", 3.0, {"links.loss": "bernoulli", "links.loss_rate": 0.3},
     {"links.loss": "gilbert_elliott", "links.loss_rate": 0.3}, "links.loss"),
    ("links.max_burst", 3, {}, {"links.loss": "bernoulli", "links.loss_rate": 0.3}, "links.loss"),
    ("links.delay_min", 0.01, {}, {"links.delay": "constant"}, "links.delay"),
    ("links.delay_max", 0.02, {}, {"links.delay": "uniform", "links.delay_min": 0.01}, "links.delay"),
    ("initial.x_range", [0.0, 1.0], {}, {"initial.x": "random"}, "initial.x"),
    ("initial.xd_range", [0.0, 0.5], {}, {"initial.xd": "random"}, "initial.xd"),
    ("schedule.rho", 0.1, {}, {"schedule.rest_ratio": 0.3}, "schedule.rest_ratio"),
    ("schedule.mu", 1.0, {}, {"schedule.rest_ratio": 0.3}, "schedule.rest_ratio"),
    ("schedule.rest_intervals", [[1.0, 2.0]], {"schedule.rest_ratio": 0.3}, {}, "schedule.rest_ratio"),
    ("schedule.clip_to_run", False, {"schedule.rest_ratio": 0.3}, {}, "schedule.rest_ratio"),
    ("network.edges", [[1, 2], [2, 3], [3, 4]], {}, {"network.topology": "custom"}, "network.topology"),
    ("network.edge_probability", 0.6, {}, {"network.topology": "random"}, "network.topology"),
    ("plant.payload", 1.0, {"plant.kind": "analytic"}, {}, "plant.kind"),
    ("plant.mass_scale", 2.0, {"plant.kind": "analytic"}, {}, "plant.kind"),
    ("plant.joint_damping", 0.1, {"plant.kind": "paper"}, {}, "plant.kind"),
    ("plant.frictionloss", 0.1, {"plant.kind": "analytic"}, {}, "plant.kind"),
    ("plant.gravity", "none", {"plant.kind": "paper"}, {"plant.kind": "analytic"}, "plant.kind"),
    ("plant.compensate", "bias+passive", {"plant.kind": "analytic"}, {}, "plant.kind"),
    ("leader.offset", [1.0, 1.0], {}, SINE, "leader.kind"),
    ("leader.amplitude", [1.0, 1.0], {}, SINE, "leader.kind"),
    ("leader.frequency", [1.0, 1.0], {}, SINE, "leader.kind"),
    ("leader.phase", [1.0, 1.0], {}, SINE, "leader.kind"),
    ("controller.phi_dot", "backward", {"controller.discretization": "implicit"}, {}, "controller.discretization"),
    ("controller.phi_dot_floor", 0.01, {"controller.phi_dot": "backward"}, {}, "controller.phi_dot"),
]


@pytest.mark.parametrize("key, value, off, on, depends", CASES, ids=[c[0] for c in CASES])
def test_a_key_without_effect_is_refused_naming_what_it_needs(paper, key, value, off, on, depends):
    with pytest.raises(ScenarioError) as exc:
        paper.replace({**off, key: value})
    text = str(exc.value)
    assert f"scenario key '{key}'" in text and "has no effect" in text and depends in text and "\n" not in text
    # the same value where the key acts is accepted, and kept
    s = paper.replace({**on, key: value})
    assert s.to_dict()[key.split(".")[0]][key.split(".")[1]] == value


def test_every_dependent_key_of_the_schema_is_covered():
    dependent = {r["key"] for r in schema() if r["needs"]}
    assert dependent == {c[0] for c in CASES}


def test_the_resting_values_pass(paper):
    # the paper's values and the schema defaults are never refused, whatever the setting:
    # a generated schedule over the paper's listed intervals, sine over the paper's ramp
    paper.replace({"schedule.rest_ratio": 0.3})
    paper.replace(SINE)
    paper.replace({"plant.kind": "paper", "controller.discretization": "implicit", "network.topology": "star"})


@pytest.mark.parametrize("name", shipped_scenarios())
def test_shipped_scenarios_stay_valid(name):
    load_scenario(name)


def test_a_sweep_is_refused_before_anything_runs(paper, tmp_path):
    # --vary links.loss_rate=0:0.6:4 with links.loss = "none" gave four identical rows
    with pytest.raises(ScenarioError, match=r"'links.loss_rate' = 0.2 has no effect with links.loss = 'none'"):
        plan(paper, [parse_vary("links.loss_rate=0:0.6:4")])
    out = tmp_path / "sw"
    p = subprocess.run([sys.executable, "-m", "fts_mj", "sweep", "--vary", "links.loss_rate=0:0.6:4",
                        "--set", "sim.t_final=0.2", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "links.loss_rate" in p.stderr and "links.loss" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not out.exists()
