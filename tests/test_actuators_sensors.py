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


# -- 3. model error -------------------------------------------------------------------------

def _tip_jacobian(model, data, agent: int, dofs) -> np.ndarray:
    """Translational Jacobian (3, dof) of arm ``agent``'s tip site, over its joints."""
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"arm{agent + 1}/tip")
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site)
    return jacp[:, dofs]


def test_payload_changes_the_plant_not_the_nominal_model_by_jt_m_j(paper):
    masses = [0.0, 0.25, 0.5, 1.0]
    sc = paper.replace({"plant.payload": masses, "controller.model": "nominal"})
    st = setup(sc)
    nominal = st.model
    x = np.array([[0.3, 0.7], [1.1, -0.4], [2.0, 0.9], [-0.6, 1.5]])
    xd = np.array([[0.2, -0.1], [0.5, 0.3], [0.0, 0.4], [-0.3, 0.1]])
    st.plant.reset(x, xd)
    st.plant.prepare()
    M_plant = st.plant.dynamics()[0].copy()
    M_nom, _ = nominal.dynamics(x, xd)
    # the nominal copy is the unperturbed scene: equal to a plant compiled without the payload
    bare = MujocoPlant(compile_scene(paper))
    bare.reset(x, xd)
    bare.prepare()
    np.testing.assert_allclose(M_nom, bare.dynamics()[0], rtol=0, atol=1e-12)
    d = st.plant.data
    for i, m in enumerate(masses):
        J = _tip_jacobian(st.plant.model, d, i, st.scene.dof_adr[i])
        np.testing.assert_allclose(M_plant[i] - M_nom[i], m * J.T @ J, rtol=0, atol=1e-9)
    assert np.abs(M_plant[3] - M_nom[3]).max() > 0.1  # 1 kg at 1 m: a visible change


def test_nominal_controller_never_sees_the_payload(paper):
    """With controller.model = 'plant' the law compensates the payload (it reads the plant's
    M, h); 'nominal' does not, so the runs differ; 'nominal' without a payload is 'plant'."""
    plant = sim(paper, **{"plant.payload": 0.5})
    nominal = sim(paper, **{"plant.payload": 0.5, "controller.model": "nominal"})
    assert not np.allclose(plant.trajectory.tau, nominal.trajectory.tau)
    same = sim(paper, **{"controller.model": "nominal"})
    base = sim(paper)
    np.testing.assert_allclose(same.trajectory.x, base.trajectory.x, rtol=0, atol=1e-12)


def test_mass_scale_scales_the_plant_links_only(paper):
    sc = paper.replace({"plant.mass_scale": 1.5})
    m0, m1 = compile_scene(paper).model, compile_scene(sc).model
    np.testing.assert_allclose(m1.body_mass, 1.5 * m0.body_mass)
    np.testing.assert_allclose(m1.body_inertia, 1.5 * m0.body_inertia)
    np.testing.assert_array_equal(compile_scene(sc, nominal=True).model.body_mass, m0.body_mass)


def test_model_error_keys_refuse_analytic_plants(paper):
    with pytest.raises(ScenarioError, match="plant.payload"):
        paper.replace({"plant.payload": 0.1, "plant.kind": "analytic"})
    with pytest.raises(ScenarioError, match="one per agent"):
        paper.replace({"plant.payload": [0.1, 0.2]})


# -- 4. unmodelled friction -----------------------------------------------------------------

def test_friction_is_in_the_plant_and_leaves_a_residual(paper):
    sc = paper.replace({"plant.joint_damping": 0.05, "plant.frictionloss": 0.2})
    m = compile_scene(sc).model
    m0 = compile_scene(paper).model
    np.testing.assert_allclose(m.dof_damping, m0.dof_damping + 0.05)
    np.testing.assert_allclose(m.dof_frictionloss, m0.dof_frictionloss + 0.2)
    nom = compile_scene(sc, nominal=True).model
    np.testing.assert_array_equal(nom.dof_damping, m0.dof_damping)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clean = fts_mj.simulate(paper.replace({"sim.t_final": 10.0}))
        rough = fts_mj.simulate(sc.replace({"sim.t_final": 10.0}))
    # friction loss is a constraint the law does not see: the arms stop short of the leader
    assert rough.metrics["final_position_error"] > 100 * clean.metrics["final_position_error"]


# -- 5. sensors -----------------------------------------------------------------------------

def test_noise_std_is_the_setting_and_the_log_keeps_the_true_state(paper, short_run):
    r = sim(paper, **{"sensor.position_noise": 2e-3, "sensor.velocity_noise": 5e-3, "sim.t_final": 1.0})
    tr = r.trajectory
    ex, ev = tr.x_measured - tr.x, tr.xd_measured - tr.xd  # 1000 ticks x 4 arms x 2 joints
    assert np.std(ex) == pytest.approx(2e-3, rel=0.05)
    assert np.std(ev) == pytest.approx(5e-3, rel=0.05)
    assert abs(np.mean(ex)) < 4 * 2e-3 / np.sqrt(ex.size)
    # the law acted on the measurements: the torques differ from the exact run's
    assert not np.allclose(tr.tau[:500], short_run.trajectory.tau, atol=1e-6)


def test_the_controller_sees_only_the_measurement(paper):
    """The first tick's torque is the law's on the measured state (the plant's M, h)."""
    from fts_mj.control.compiled import CompiledFollowers
    from fts_mj.control.params import LawParams
    from fts_mj.simulation import Leader

    sc = paper.replace({**SHORT, "sensor.position_noise": 1e-2, "sensor.velocity_noise": 1e-2})
    r = sim(sc)
    st = setup(sc)
    st.plant.reset(st.x_init, st.xd_init)
    st.plant.prepare()
    M, h = st.plant.dynamics()
    lead = Leader(sc, 2)
    lead.at(0.0)
    e = st.graph.edges
    ctrl = CompiledFollowers(LawParams.from_scenario(sc), e, st.estimator_graph.edges, st.vhat_init)
    mask = st.gate.link_mask(e.send, e.recv, 0.0)
    tau = ctrl.torque(r.trajectory.x_measured[0], r.trajectory.xd_measured[0], M, h, lead.x0, lead.xd0, mask, mask)
    np.testing.assert_allclose(r.trajectory.tau[0], tau, rtol=0, atol=1e-12)
    true = CompiledFollowers(LawParams.from_scenario(sc), e, st.estimator_graph.edges, st.vhat_init)
    assert not np.allclose(true.torque(st.x_init, st.xd_init, M, h, lead.x0, lead.xd0, mask, mask), tau, atol=1e-3)


def test_encoder_quantises_to_whole_multiples(paper):
    res = 2 * np.pi / 4096  # a 12-bit encoder
    r = sim(paper, **{"sensor.encoder_resolution": res})
    q = r.trajectory.x_measured / res
    np.testing.assert_allclose(q, np.round(q), rtol=0, atol=1e-9)
    assert np.abs(r.trajectory.x_measured - r.trajectory.x).max() <= res / 2 + 1e-12
    np.testing.assert_array_equal(r.trajectory.xd_measured, r.trajectory.xd)  # velocity "true"


def test_same_seed_same_noise_other_seed_other_noise(paper):
    over = {"sensor.position_noise": 1e-3, "initial.x": "random", "initial.xd": "random"}
    a, b = sim(paper, **over), sim(paper, **over)
    c = sim(paper, **over, **{"sim.seed": 1})
    np.testing.assert_array_equal(a.trajectory.x_measured, b.trajectory.x_measured)
    np.testing.assert_array_equal(a.trajectory.x, b.trajectory.x)
    assert not np.allclose(a.trajectory.x_measured - a.trajectory.x, c.trajectory.x_measured - c.trajectory.x)


def test_differenced_velocity_and_its_filter(paper):
    from fts_mj.model.sensors import Sensors

    sc = paper.replace({"sensor.velocity": "difference", "control.period": 2e-3})
    r = sim(sc)
    tr = r.trajectory
    # (x(t) - x(t - T)) / T of the true angles, at the ticks (every 2nd logged step)
    ticks = np.arange(2, len(tr), 2)
    np.testing.assert_allclose(tr.xd_measured[ticks], (tr.x[ticks] - tr.x[ticks - 2]) / 2e-3, rtol=0, atol=1e-9)
    # the filter: a step input reaches 1 - exp(-2 pi fc t) after t
    s = Sensors(paper.replace({"sensor.velocity_cutoff": 10.0}), 1, 1, 1e-3)
    s.measure(np.zeros((1, 1)), np.zeros((1, 1)))
    for _ in range(50):
        v = s.measure(np.zeros((1, 1)), np.ones((1, 1)))[1]
    assert v[0, 0] == pytest.approx(1 - np.exp(-2 * np.pi * 10.0 * 0.05), rel=1e-12)


def test_sensor_keys_from_the_cli_and_bad_values(paper, tmp_path):
    from fts_mj.scenario import load_scenario, parse_override

    sc = load_scenario(overrides=dict(parse_override(t) for t in (
        "sensor.position_noise=1e-3", "sensor.velocity=difference", "sensor.velocity_cutoff=50",
        "actuator.torque_limit=[5, 2]", "control.period=0.002", "plant.payload=0.3", "plant.mass_scale=1.1",
        "plant.joint_damping=0.01", "plant.frictionloss=0.01", "controller.model=nominal")))
    assert sc.sensor.velocity == "difference" and sc.actuator.torque_limit == (5.0, 2.0)
    assert load_scenario(overrides={"actuator.torque_limit": "off"}).actuator.torque_limit is None
    for key, bad in (("sensor.position_noise", -1.0), ("sensor.velocity", "guess"),
                     ("sensor.velocity_cutoff", 0.0), ("plant.mass_scale", 0.0)):
        with pytest.raises(ScenarioError, match=key.split(".")[1]) as info:
            paper.replace({key: bad})
        assert "\n" not in str(info.value)


def test_reference_and_compiled_agree_on_the_general_loop(paper):
    """Limit, hold and noise together: the per-agent reference and the kernel give the same run."""
    over = {"actuator.torque_limit": 20.0, "control.period": 2e-3, "sensor.position_noise": 1e-3}
    a = sim(paper, **over)
    b = sim(paper, **over, **{"controller.implementation": "reference"})
    for k in ("tau", "tau_command", "x", "x_measured", "vhat"):
        np.testing.assert_allclose(getattr(a.trajectory, k), getattr(b.trajectory, k), rtol=0, atol=1e-9, err_msg=k)
