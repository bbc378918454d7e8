"""Issue 12: any arm, any team. The arm layout is read from the scene (joints, motors, gear),
every layer works in dof per agent, arms of other dof or a leader of the wrong size are
refused in one line, and the paper's run is unchanged."""
import numpy as np
import pytest

import fts_mj
from fts_mj.errors import ModelError, ScenarioError
from fts_mj.model.scene import MODELS_DIR, compile_scene

ARM = (MODELS_DIR / "arm.xml").read_text()
X3 = [[0.9, 0.68, 0.1], [2.5, 2.26, -0.3], [1.8, 1.16, 0.5], [0.56, 0.36, 0.0]]
XD3 = [[0.63, 0.98, 0.2], [0.63, 0.6, -0.4], [0.91, 0.57, 0.0], [0.32, 0.56, 0.3]]


def three_joint(paper, **over):
    """The paper's scenario on models/arm3.xml (shoulder, elbow, wrist)."""
    return paper.replace({"model.arm": "arm3.xml", "initial.x": X3, "initial.xd": XD3,
                          "leader.velocity": [0.2, 0.3, -0.1], "leader.position": [0.0, 0.0, 0.0], **over})


def test_the_layout_is_read_from_the_scene(paper):
    sc = compile_scene(three_joint(paper))
    lay = sc.layout
    assert lay.dof == 3 and lay.joint_names == ("shoulder", "elbow", "wrist")
    assert lay.joints[2] == ("arm3/shoulder", "arm3/elbow", "arm3/wrist")
    m = sc.model
    import mujoco

    for i in range(4):
        for c in range(3):
            j = lay.joint_id[i, c]
            assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, int(lay.actuator_id[i, c])) == lay.joints[i][c]
            assert m.actuator_trnid[lay.actuator_id[i, c], 0] == j
            assert lay.qpos_adr[i, c] == m.jnt_qposadr[j] and lay.dof_adr[i, c] == m.jnt_dofadr[j]
    assert sc.M_index.shape == (4, 3, 3)


def test_a_three_joint_arm_is_controlled_logged_and_synchronizes(paper):
    """Every joint is in the log, every joint is driven (non-zero torque), and the team
    synchronizes to the leader within the paper's tolerance."""
    r = fts_mj.simulate(three_joint(paper))
    tr = r.trajectory
    assert tr.x.shape == (15000, 4, 3) and tr.x0.shape == (15000, 3) and tr.tau.shape == (15000, 4, 3)
    assert (np.abs(tr.tau).max(axis=(0, 1)) > 0.1).all()  # the wrist is driven too
    np.testing.assert_allclose(tr.x0[-1], np.array([0.2, 0.3, -0.1]) * tr.t[-1], atol=1e-12)
    assert r.metrics["final_position_error"] < 1e-4 and r.metrics["settling_time_position"] < 10.0
    assert r.metrics["dof"] == 3 and len(r.metrics["max_abs_torque_per_joint"]) == 3
    assert len(tr.csv_columns()) == 3 + 2 * 3 + 7 * 4 * 3  # t, communicating, schedule_up; the leader; per agent


def test_a_three_joint_run_is_the_same_on_both_paths(paper):
    s = three_joint(paper, **{"sim.t_final": 1.0, "controller.sig_delta": 1e-2})
    a = fts_mj.simulate(s).trajectory
    b = fts_mj.simulate(s.replace({"controller.implementation": "reference"})).trajectory
    np.testing.assert_allclose(a.tau, b.tau, atol=1e-9, rtol=0)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12, rtol=0)


def test_gear_is_taken_into_account(tmp_path, paper):
    """A motor with gear 2 receives ctrl = tau / 2: the run equals the gear-1 run."""
    arm = tmp_path / "geared.xml"
    arm.write_text(ARM.replace('<motor gear="1"/>', '<motor gear="2"/>'))
    s = paper.replace({"sim.t_final": 1.0})
    base = fts_mj.simulate(s).trajectory
    geared = fts_mj.simulate(s.replace({"model.arm": str(arm)})).trajectory
    assert compile_scene(s.replace({"model.arm": str(arm)})).gear.tolist() == [[2.0, 2.0]] * 4
    np.testing.assert_allclose(geared.x, base.x, atol=1e-12, rtol=0)
    np.testing.assert_allclose(geared.tau, base.tau, atol=1e-9, rtol=0)


def test_an_arm_without_motors_gets_one_per_joint(tmp_path, paper):
    arm = tmp_path / "bare.xml"
    text = ARM.split("<actuator>")[0] + ARM.split("</actuator>")[1]
    arm.write_text(text)
    sc = compile_scene(paper.replace({"model.arm": str(arm)}))
    import mujoco

    names = [mujoco.mj_id2name(sc.model, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a)) for a in sc.actuator_id.ravel()]
    assert names[:2] == ["arm1/motor_shoulder", "arm1/motor_elbow"] and len(names) == 8


def test_a_mixed_dof_team_is_refused(paper):
    s = paper.replace({"model.arm": ["arm.xml", "arm3.xml", "arm.xml", "arm.xml"]})
    with pytest.raises(ModelError, match=r"model.arm.*same number of joints.*arm.xml: 2, arm3.xml: 3") as info:
        compile_scene(s)
    assert "\n" not in str(info.value)
    with pytest.raises(ScenarioError, match="model.arm' lists 2 arms but network.n_agents = 4"):
        paper.replace({"model.arm": ["arm.xml", "arm.xml"]})


@pytest.mark.parametrize("over, words", [
    ({"leader.velocity": [0.2, 0.3]}, "'leader.velocity' has 2 values but the arm has 3 joints"),
    ({"leader.position": [0.0]}, "'leader.position' has 1 values but the arm has 3 joints"),
    ({"initial.x": [[0.1, 0.2]] * 4}, "'initial.x' gives 2 values per agent but the arm has 3 joints"),
])
def test_a_leader_or_state_of_the_wrong_dimension_is_refused(paper, over, words):
    with pytest.raises(ScenarioError, match=words) as info:
        fts_mj.simulate(three_joint(paper, **over))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("over", [{"plant.kind": "analytic"}, {"plant.kind": "paper"}, {"controller.model": "paper"},
                                  {"controller.model": "consistent"}, {"plant.gravity": "paper"}])
def test_the_two_link_models_are_refused_for_other_arms(paper, over):
    with pytest.raises(ModelError, match=r"exists only for the planar 2R arm, but model.arm has 3 joints") as info:
        fts_mj.simulate(three_joint(paper, **over))
    assert "\n" not in str(info.value)


def test_the_papers_run_is_unchanged(paper_run):
    """Settling times within 1 ms (one log sample; the anchor's tolerance, tests/test_paper_anchor.py)
    and the final error of the paper's scenario."""
    m = paper_run.metrics
    assert abs(m["settling_time_position"] - 6.504) <= 1e-3 + 1e-12
    assert abs(m["settling_time_velocity"] - 6.817) <= 1e-3 + 1e-12
    assert abs(m["settling_time_estimator"] - 10.386) <= 1e-3 + 1e-12
    assert abs(m["final_position_error"] - 2.501e-06) < 5e-10
    assert paper_run.trajectory.x.shape == (15000, 4, 2)


# -- the Jaco (dm_control's jaco_arm.xml, resolved inside the installed package) -----------------

@pytest.fixture(scope="module")
def jaco():
    return fts_mj.load_scenario("jaco")


@pytest.fixture(scope="module")
def jaco_scene(jaco):
    return compile_scene(jaco)


def test_the_jaco_resolves_inside_dm_control_and_gets_motors(jaco, jaco_scene):
    import dm_control

    from fts_mj.model.scene import resolve_arm

    path = resolve_arm(jaco.model.arm)
    assert str(path).startswith(str(next(iter(dm_control.__path__)))) and path.name == "jaco_arm.xml"
    lay = jaco_scene.layout
    assert lay.dof == 6 and lay.joint_names == tuple(f"joint_{k}" for k in range(1, 7))
    import mujoco

    m = jaco_scene.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a)) for a in lay.actuator_id[1]]
    assert names == [f"arm2/motor_joint_{k}" for k in range(1, 7)]
    np.testing.assert_array_equal(m.dof_armature[lay.dof_adr[0]], [4, 4, 4, 2, 2, 2])
    np.testing.assert_array_equal(m.dof_frictionloss[lay.dof_adr[0]], [2, 2, 2, 1, 1, 1])
    with pytest.raises(ModelError, match="no installed Python package 'no_such_pkg'"):
        resolve_arm("no_such_pkg:arm.xml")


def test_every_named_element_of_a_jaco_scene_has_its_arms_prefix(jaco_scene):
    import mujoco

    m, lay = jaco_scene.model, jaco_scene.layout
    owner = {}
    for i, r in enumerate(lay.root_body):
        owner[int(r)] = i
    for b in range(1, m.nbody):
        owner.setdefault(b, owner.get(int(m.body_parentid[b])))
    objs = [(mujoco.mjtObj.mjOBJ_BODY, m.nbody, lambda k: k), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt, lambda k: m.jnt_bodyid[k]),
            (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu, lambda k: m.jnt_bodyid[m.actuator_trnid[k, 0]])]
    seen = 0
    for obj, count, body_of in objs:
        for k in range(1 if obj == mujoco.mjtObj.mjOBJ_BODY else 0, count):
            name = mujoco.mj_id2name(m, obj, k)
            assert name and name.startswith(f"arm{owner[int(body_of(k))] + 1}/"), (obj, k, name)
            seen += 1
    assert seen == 4 * (8 + 6 + 6)  # attachment frame + 7 bodies, 6 joints, 6 motors per arm


def test_pinocchio_matches_mujoco_on_the_jaco(jaco, jaco_scene):
    """M (armature included) and the bias C x' + G at 100+ random states inside the joint ranges."""
    import mujoco

    from fts_mj.model.oracle import oracle_for_scenario
    from fts_mj.studies.dynamics import joint_ranges

    m, lay = jaco_scene.model, jaco_scene.layout
    d = mujoco.MjData(m)
    oracle = oracle_for_scenario(jaco, jaco_scene)
    lo, hi = joint_ranges(jaco_scene)
    assert lo[1] == pytest.approx(0.820305) and hi[2] == pytest.approx(5.951573)
    rng = np.random.default_rng(7)
    worst_M = worst_h = 0.0
    for _ in range(30):  # 30 scenes x 4 arms = 120 states
        x, xd = rng.uniform(lo, hi, size=(4, 6)), rng.uniform(-3, 3, size=(4, 6))
        d.qpos[lay.qpos_adr], d.qvel[lay.dof_adr] = x, xd
        mujoco.mj_forward(m, d)
        M, C, G = oracle.terms(x, xd)
        worst_M = max(worst_M, np.abs(d.M[jaco_scene.M_index] - M).max())
        worst_h = max(worst_h, np.abs(d.qfrc_bias[lay.dof_adr] - (C + G)).max())
    assert worst_M <= 1e-9 and worst_h <= 1e-9
    assert np.abs(M).max() > 2.0  # the armature is in: without it M would be ~0.1-0.5


def test_four_jacos_synchronize_within_ten_seconds(jaco):
    r = fts_mj.simulate(jaco)
    m = r.metrics
    assert r.trajectory.x.shape == (10000, 4, 6)
    assert m["settling_time_position"] is not None and m["settling_time_position"] <= 10.0
    assert m["final_position_error"] <= 1e-2
    assert m["joint_limit_hits"] == [0, 0, 0, 0]
    # friction loss is a constraint the law does not see: the solver pushes back with up to 2 N m
    assert all(1.0 <= f <= 2.0 + 1e-9 for f in m["max_constraint_force"])


def test_passive_compensation_cancels_damping(jaco):
    """h = qfrc_bias - qfrc_passive: the controller's h differs from the plain bias by the damping force."""
    from fts_mj.simulation import setup

    st = setup(jaco.replace({"plant.compensate": "bias+passive", "sim.t_final": 0.01}))
    p = st.plant
    p.reset(st.x_init, st.xd_init + 1.0)
    p.prepare()
    _, h = p.dynamics()
    lay = st.scene.layout
    expect = p.data.qfrc_bias[lay.dof_adr] + 0.01 * p.data.qvel[lay.dof_adr]  # damping 0.01 N m s/rad
    np.testing.assert_allclose(h, expect, atol=1e-12, rtol=0)


def test_hetero_team_runs_and_synchronizes():
    r = fts_mj.simulate(fts_mj.load_scenario("hetero"))
    assert r.trajectory.x.shape[2] == 2 and r.metrics["final_position_error"] < 1e-3


def test_a_sine_leader_warns_and_is_tracked(paper):
    s = three_joint(paper, **{"leader.kind": "sine", "leader.offset": [0.5, 0.6, 0.0],
                              "leader.amplitude": [0.3, 0.2, 0.1], "leader.frequency": [0.1, 0.2, 0.15],
                              "leader.phase": [0.0, 1.0, 0.0], "schedule.rest_intervals": [], "sim.t_final": 5.0})
    with pytest.warns(fts_mj.TheoryWarning, match="sine.*outside the theory"):
        r = fts_mj.simulate(s)
    tr = r.trajectory
    w = 2 * np.pi * np.array([0.1, 0.2, 0.15])
    np.testing.assert_allclose(tr.x0, [0.5, 0.6, 0.0] + np.array([0.3, 0.2, 0.1]) * np.sin(np.outer(tr.t, w) + [0, 1, 0]),
                               atol=1e-12)
    np.testing.assert_allclose(tr.xd0, np.array([0.3, 0.2, 0.1]) * w * np.cos(np.outer(tr.t, w) + [0, 1, 0]), atol=1e-12)
    assert r.metrics["final_position_error"] < 1e-2  # it still follows a slow sine
    with pytest.raises(ScenarioError, match="leader.kind = 'sine' needs"):
        three_joint(paper, **{"leader.kind": "sine"})


def test_export_and_dynamics_work_on_the_jaco(tmp_path):
    from fts_mj.cli import main

    assert main(["export-model", "--config", "jaco", "--out", str(tmp_path / "x" / "jaco.xml")]) == 0
    import mujoco

    assert mujoco.MjModel.from_xml_path(str(tmp_path / "x" / "jaco.xml")).nu == 24
    assert main(["dynamics", "--config", "jaco", "--states", "40", "--out", str(tmp_path / "d")]) == 0
    text = (tmp_path / "d" / "report.md").read_text()
    assert "exist only for the paper's planar 2R arm" in text and "k_m = 2 kg m^2" in text


def test_config_names_a_shipped_scenario_or_a_file(tmp_path):
    assert fts_mj.load_scenario("jaco").model.layout == "row"
    with pytest.raises(ScenarioError, match="neither a file nor a shipped scenario; shipped: hetero, jaco, paper"):
        fts_mj.load_scenario("jacco")
