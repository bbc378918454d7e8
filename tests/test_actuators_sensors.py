"""The arms as they are (issue 14): torque limits, control rate, model error, unmodelled
friction and sensors. Every one is off by default; these runs are short (0.5 s)."""
from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest

import fts_mj
from fts_mj.errors import ModelError, ScenarioError
from fts_mj.model.analytic import make_analytic_plant
from fts_mj.model.plant import MujocoPlant
from fts_mj.model.scene import compile_scene
from fts_mj.simulation import make_controller_model, setup

SHORT = {"sim.t_final": 0.5}


def sim(paper, **over):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the short run's clipped schedule is outside Theorem 2
        return fts_mj.simulate(paper.replace({**SHORT, **over}))


ARRAYS = ("t", "x", "xd", "vhat", "tau", "phi", "psi", "s", "communicating", "delivered")


@pytest.fixture(scope="module")
def short_run(paper):
    return sim(paper)


# -- 1. actuators ---------------------------------------------------------------------------

def test_torque_limit_bounds_the_applied_torque_and_logs_the_command(paper):
    lim = np.array([5.0, 2.0])
    r = sim(paper, **{"actuator.torque_limit": lim.tolist()})
    tr = r.trajectory
    assert np.all(np.abs(tr.tau) <= lim + 1e-12)
    assert np.abs(tr.tau_command).max() > 10 * lim.max()  # the law asked for far more: the limit bites
    np.testing.assert_array_equal(tr.tau, np.clip(tr.tau_command, -lim, lim))
    m = r.metrics
    assert 0 < m["torque_saturated_fraction"] <= 1
    assert m["max_abs_torque_command"] == pytest.approx(np.abs(tr.tau_command).max())
    assert m["max_abs_torque"] <= lim.max() + 1e-12


def test_mujoco_forcerange_clips_as_the_loop_logs(paper):
    """MuJoCo's own actuator force (forcerange set from the limit, over the gear) is the
    clipped command; the analytic plant clips alike."""
    sc = paper.replace({"actuator.torque_limit": [5.0, 2.0]})
    plant = MujocoPlant(compile_scene(sc))
    x = np.tile([0.3, 0.2], (4, 1))
    plant.reset(x, 0 * x)
    tau = np.array([[9.0, -1.0], [-7.0, 3.0], [1.0, 1.5], [-5.5, -2.5]])
    plant.prepare()
    plant.apply(tau)
    clipped = np.clip(tau, [-5, -2], [5, 2])
    np.testing.assert_allclose(plant.applied_torque(), clipped, atol=1e-12)
    ana = make_analytic_plant(sc.replace({"plant.kind": "analytic"}))
    ana.reset(x, 0 * x)
    ana.apply(tau)
    np.testing.assert_allclose(ana.applied_torque(), clipped, atol=1e-12)


def test_torque_limit_with_gear_is_on_the_joint_torque(paper, tmp_path):
    from fts_mj.model.scene import MODELS_DIR

    text = (MODELS_DIR / "arm.xml").read_text()
    geared = text.replace('<motor gear="1"/>', '<motor gear="2"/>')
    assert geared != text
    arm = tmp_path / "geared.xml"
    arm.write_text(geared)
    sc = compile_scene(paper.replace({"model.arm": str(arm), "actuator.torque_limit": 4.0}))
    assert sc.gear.tolist() == [[2.0, 2.0]] * 4
    np.testing.assert_allclose(sc.model.actuator_forcerange, [[-2.0, 2.0]] * 8)


def test_bad_torque_limit_is_one_line(paper):
    with pytest.raises(ScenarioError, match="torque_limit"):
        paper.replace({"actuator.torque_limit": -1.0})
    with pytest.raises(ModelError, match="3 values but the arm has 2"):
        compile_scene(paper.replace({"actuator.torque_limit": [1.0, 2.0, 3.0]}))


def test_general_loop_with_a_limit_that_never_bites_is_the_default_bitwise(paper, short_run):
    r = sim(paper, **{"actuator.torque_limit": 1e5})
    for k in ARRAYS:
        assert np.array_equal(getattr(r.trajectory, k), getattr(short_run.trajectory, k)), k
    assert np.array_equal(r.trajectory.tau_command, short_run.trajectory.tau)
    assert short_run.trajectory.tau_command is None and "torque_saturated_fraction" not in short_run.metrics


# -- 2. control rate ------------------------------------------------------------------------

def test_period_of_one_step_is_the_default_bitwise(paper, short_run):
    r = sim(paper, **{"control.period": paper.sim.dt})
    for k in ARRAYS:
        assert np.array_equal(getattr(r.trajectory, k), getattr(short_run.trajectory, k)), k


def test_zero_order_hold_over_five_steps(paper, short_run):
    dt = paper.sim.dt
    r = sim(paper, **{"control.period": 5 * dt})
    tau = r.trajectory.tau  # (steps, N, dof), every step logged
    blocks = tau[: len(tau) // 5 * 5].reshape(-1, 5, *tau.shape[1:])
    assert np.all(blocks == blocks[:, :1])  # constant within each hold
    assert np.any(np.diff(blocks[:, 0], axis=0) != 0)  # and changes between holds
    # the estimator's Euler step is the period: v̂ moves only at the ticks, by 5 dt y1 sig(.)
    vh = r.trajectory.vhat
    moved = np.flatnonzero(np.any(np.diff(vh, axis=0) != 0, axis=(1, 2))) + 1
    assert np.all(moved % 5 == 0)
    assert not np.array_equal(r.trajectory.x, short_run.trajectory.x)


def test_period_not_a_multiple_of_dt_is_one_line(paper):
    with pytest.raises(ScenarioError, match="whole multiple of sim.dt"):
        paper.replace({"control.period": 2.5e-3})
