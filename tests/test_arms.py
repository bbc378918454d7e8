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
    assert len(tr.csv_columns()) == 2 + 2 * 3 + 7 * 4 * 3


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
    """Settling times to the millisecond and the final error of the paper's scenario."""
    m = paper_run.metrics
    assert round(m["settling_time_position"], 3) == 6.504
    assert round(m["settling_time_velocity"], 3) == 6.817
    assert round(m["settling_time_estimator"], 3) == 10.386
    assert abs(m["final_position_error"] - 2.501e-06) < 5e-10
    assert paper_run.trajectory.x.shape == (15000, 4, 2)
