"""The one step (fts_mj.fused stages, fts_mj.network.delivery): features on the compiled step
agree with their Python / reference results, and the step's functions stay small."""
import inspect
import warnings

import numpy as np
import pytest

import fts_mj
from fts_mj.simulation import run, setup

SHORT = {"sim.t_final": 0.6, "schedule.clip_to_run": True, "schedule.rest_intervals": [[0.2, 0.3], [0.45, 0.5]],
         "controller.sig_delta": 1e-2}

CHANNEL = {
    "delay_constant": {"links.delay": "constant", "links.delay_min": 0.001},
    "delay_7_steps_drop": {"links.delay": "constant", "links.delay_min": 0.007},
    "hold": {"links.stale": "hold"},
    "uniform_hold_loss": {"links.delay": "uniform", "links.delay_min": 0.0, "links.delay_max": 0.01,
                          "links.stale": "hold", "links.loss": "bernoulli", "links.loss_rate": 0.3},
    "per_link_delay_GB": {"links.delay": "constant", "links.delay_min": 0.003, "links.schedule": "per_link",
                          "schedule.rest_ratio": 0.4, "schedule.rest_intervals": [], "schedule.rho": 0.02,
                          "schedule.mu": 0.1, "network.estimator_edges": [[1, 2], [2, 3], [3, 4]],
                          "network.estimator_pins": [1, 3]},
    "hold_implicit": {"links.stale": "hold", "controller.discretization": "implicit"},
}


@pytest.mark.parametrize("case", list(CHANNEL))
def test_delay_and_hold_compiled_equal_the_reference(paper, case):
    """Delayed and held messages on the compiled step (payload ring) against the per-agent
    reference, which routes every message through the channel: the same deliveries and ages
    bit for bit; torques to 1e-9 N m and positions to 1e-12 rad (the two sum the neighbours in
    different orders), 1e-4 N m and 1e-8 rad for the implicit law (iterated solves, as in
    tests/test_fast_path.py)."""
    s = paper.replace({**SHORT, **CHANNEL[case]})
    a = run(setup(s))
    assert a.loop == "fused" and a.complete
    b = run(setup(s.replace({"controller.implementation": "reference"})))
    assert b.loop == "python"
    ta, tb = a.trajectory, b.trajectory
    tau_tol, x_tol = (1e-4, 1e-8) if "implicit" in case else (1e-9, 1e-12)
    np.testing.assert_allclose(ta.tau, tb.tau, atol=tau_tol, rtol=0)
    np.testing.assert_allclose(ta.x, tb.x, atol=x_tol, rtol=0)
    np.testing.assert_allclose(ta.vhat, tb.vhat, atol=x_tol, rtol=0)
    for name in ("delivered", "estimator_delivered", "delivered_s", "age"):
        u, v = getattr(ta, name, None), getattr(tb, name, None)
        assert (u is None) == (v is None), name
        if u is not None:
            np.testing.assert_array_equal(u, v, err_msg=name)
    assert ta.age is not None


@pytest.mark.parametrize("case", ["delay_constant", "uniform_hold_loss"])
def test_delay_and_hold_fused_is_bitwise_the_python_loop(paper, case):
    """The compiled kernel on the Python loop and on the fused loop: the same stages, bitwise."""
    from tests.test_fused import assert_same, both

    a, b = both(paper.replace({**SHORT, **CHANNEL[case]}))
    assert_same(a, b)
    np.testing.assert_array_equal(a.trajectory.age, b.trajectory.age)


def test_a_delay_changes_the_compiled_run(paper):
    """The ring is read: a 7-step delay moves the torques (away from the undelayed run's) by
    more than rounding, and a zero delay through the channel leaves them bitwise unchanged."""
    s = paper.replace(SHORT)
    plain = run(setup(s)).trajectory
    zero = run(setup(s.replace({"links.delay": "constant"}))).trajectory
    late = run(setup(s.replace(CHANNEL["delay_7_steps_drop"]))).trajectory
    np.testing.assert_array_equal(plain.tau, zero.tau)
    assert np.abs(late.tau - plain.tau).max() > 1e-3


def test_the_ring_is_as_deep_as_the_oldest_data_in_use(paper):
    """hold through the global rest [0.2, 0.3) uses data 100 steps old: 101 slots; a constant
    7-step delay with drop: 8."""
    from fts_mj.network.delivery import build_wire

    for over, depth in ((CHANNEL["hold"], 101), (CHANNEL["delay_7_steps_drop"], 8), ({}, 1)):
        st = setup(paper.replace({**SHORT, **over}))
        e, eb = st.graph.edges, st.estimator_graph.edges
        assert build_wire(st.gate, 600, 1e-3, e, eb).depth == depth


def test_no_function_of_the_step_takes_more_than_12_arguments():
    """The step's functions take bundles (RunModel/RunData-like NamedTuples), not long lists."""
    from fts_mj import fused
    from fts_mj.control import compiled
    from fts_mj.network import delivery

    for mod in (fused, compiled, delivery):
        for name, fn in vars(mod).items():
            py = getattr(fn, "py_func", fn)
            if inspect.isfunction(py) and py.__module__ == mod.__name__:
                assert len(inspect.signature(py).parameters) <= 12, f"{mod.__name__}.{name}"


def _old_measure(sensors, state, x, xd):
    """The sensor model as plain numpy (the body the Python loop ran before the compiled stage):
    the independent check of :func:`fts_mj.model.sensors.sense`. ``state``: a dict of its memory."""
    sm = sensors.model
    noise = np.stack([g.standard_normal((2, sensors.dof)) for g in state["rngs"]])
    xm = np.asarray(x, dtype=float) + sm.sigma_x * noise[:, 0]
    q = (lambda v: sm.res * np.round(v / sm.res)) if sm.res > 0 else (lambda v: v)
    xm = q(xm)
    if sm.difference:
        prev = state.get("prev")
        prev = q(np.asarray(x) - np.asarray(xd) * sm.period) if prev is None else prev
        v = (xm - prev) / sm.period
    else:
        v = np.array(xd, dtype=float)
    v = v + sm.sigma_v * noise[:, 1]
    if sm.filtered:
        vf = state.get("vf")
        state["vf"] = v.copy() if vf is None else vf + sm.gain * (v - vf)
        v = state["vf"].copy()
    state["prev"] = xm
    return xm, v


@pytest.mark.parametrize("over", [
    {"sensor.position_noise": 1e-3},
    {"sensor.position_noise": 1e-4, "sensor.velocity_noise": 1e-2, "sensor.encoder_resolution": 1e-3},
    {"sensor.velocity": "difference", "sensor.encoder_resolution": 2e-3, "sensor.velocity_cutoff": 30.0},
    {"sensor.velocity": "difference", "sensor.position_noise": 1e-4, "sensor.velocity_noise": 1e-3,
     "sensor.velocity_cutoff": 5.0}])
def test_sensor_stage_is_bitwise_the_numpy_model(paper, over):
    """The compiled sensor stage, fed noise drawn a chunk at a time, measures what the numpy model
    measures tick by tick, bit for bit (every draw of the same counter-based stream)."""
    from fts_mj.model.sensors import Sensors, sense

    n, dof, period = 4, 2, 2e-3
    s = paper.replace(over)
    a, b = Sensors(s, n, dof, period), Sensors(s, n, dof, period)
    ref = {"rngs": Sensors(s, n, dof, period).rngs}
    rng = np.random.default_rng(5)
    noise = b.draw(7)  # seven ticks' noise up front, as the fused loop draws a chunk's
    eye = np.arange(n * dof).reshape(n, dof)
    for j in range(7):
        x, xd = rng.normal(size=(n, dof)), rng.normal(size=(n, dof))
        xm, vm = a.measure(x, xd)
        sense(j, (x.reshape(-1).copy(), xd.reshape(-1).copy(), eye, eye), noise, b.model, b.state)
        wx, wv = _old_measure(a, ref, x, xd)
        np.testing.assert_array_equal(xm, wx)
        np.testing.assert_array_equal(vm, wv)
        np.testing.assert_array_equal(b.x, wx)
        np.testing.assert_array_equal(b.xd, wv)
    assert np.abs(xm - x).max() > 0  # the measurement is not the true state


def test_sensor_runs_take_the_fused_loop(paper):
    """[sensor] keys no longer send a run to the Python loop."""
    s = paper.replace({**SHORT, "sensor.position_noise": 1e-4})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = run(setup(s))
    assert r.loop == "fused" and r.loop_note is None


def test_printed_gravity_stage_is_bitwise_the_numpy_formula(paper):
    """The printed G of (36) as the compiled stage writes it (qfrc_applied and h) equals
    -paper_gravity evaluated with numpy, bit for bit, with and without qfrc_passive."""
    from fts_mj.model.plant import paper_gravity, printed_gravity

    rng = np.random.default_rng(2)
    n, nv = 4, 8
    qidx = didx = np.arange(nv, dtype=np.int64).reshape(n, 2)
    pm = paper.paper_model
    for subtract in (False, True):
        qpos, bias, passive = rng.uniform(-4, 4, nv), rng.normal(size=nv), rng.normal(size=nv)
        applied, h = np.zeros(nv), np.zeros(nv)
        printed_gravity(qpos, qidx, didx, (pm.a4, pm.a5, pm.g), (applied, bias, passive, subtract), h)
        want = -paper_gravity(qpos[qidx], pm.a4, pm.a5, pm.g)
        np.testing.assert_array_equal(applied[didx], want)
        hw = bias.copy()
        hw[didx] -= want
        if subtract:
            hw -= passive
        np.testing.assert_array_equal(h, hw)


@pytest.mark.parametrize("name", ["paper", "jaco"])
def test_dynamics_terms_are_bitwise_mj_step1s(name):
    """The nominal model's M, qfrc_bias and qfrc_passive from the part of mj_step1 they need equal
    mj_step1's own, bit for bit, on random states (the Jaco: contacts, limits, armature)."""
    import mujoco

    from fts_mj.model.native import addresses, dynamics_terms
    from fts_mj.model.scene import compile_scene

    m = compile_scene(fts_mj.load_scenario(name), nominal=True).model
    a, b = mujoco.MjData(m), mujoco.MjData(m)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q, v = rng.normal(size=m.nq), rng.normal(size=m.nv)
        for d in (a, b):
            d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_step1(m, a)
        dynamics_terms(*addresses(m, b), b.qfrc_bias, True)
        for f in ("M", "qfrc_bias", "qfrc_passive"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


@pytest.mark.parametrize("name", ["paper", "jaco"])
def test_nominal_poses_copied_from_the_plant_are_its_own_kinematics(name):
    """The nominal copy's body and joint poses, copied from the plant through pose_map after the
    plant's mj_step1, equal the copy's own mj_kinematics at that state bit for bit (payload,
    mass scale: the plant has extra bodies), and then dynamics_terms_posed gives dynamics_terms's
    M and qfrc_bias exactly. A copy whose frames differ, or a fluid, gets no map (poses computed)."""
    import mujoco

    from fts_mj.model.native import addresses, dynamics_terms, dynamics_terms_posed
    from fts_mj.simulation import setup

    sc = fts_mj.load_scenario(name).replace({"controller.model": "nominal", "plant.payload": 0.4,
                                             "plant.mass_scale": 1.2})
    st = setup(sc)
    plant, nom = st.plant, st.model.copy
    bmap, jmap = st.model.pose_map(plant)
    assert plant.model.nbody > nom.model.nbody  # the payload bodies
    m, a = nom.model, nom.data
    b = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    poses = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis")
    for _ in range(10):
        q = rng.normal(size=plant._qpos.shape)
        v = rng.normal(size=plant._qpos.shape)
        plant.data.qpos[plant._qpos], plant.data.qvel[plant._dof] = q, v
        mujoco.mj_step1(plant.model, plant.data)
        for d in (a, b):
            d.qpos[nom._qpos], d.qvel[nom._dof] = q, v
        for f in poses:
            at = bmap if f.startswith(("xpos", "xquat", "xmat", "xipos", "ximat")) else jmap
            getattr(a, f)[:] = getattr(plant.data, f)[at]
        dynamics_terms_posed(*addresses(m, a), a.qfrc_bias, True)
        dynamics_terms(*addresses(m, b), b.qfrc_bias, True)
        for f in poses + ("M", "qfrc_bias", "qfrc_passive"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert st.model.pose_map(plant) is not None
    m.body_pos[2, 0] += 1e-12  # the copy's frames no longer the plant's: no map
    assert st.model.pose_map(plant) is None
    m.body_pos[2, 0] -= 1e-12
    m.opt.density = 1.2  # a fluid: mj_passive would read geom poses
    assert st.model.pose_map(plant) is None


def test_the_fused_nominal_stage_copies_the_plants_poses_and_not_when_sensed(paper, monkeypatch):
    """The fused loop asks for the pose map when the law reads the plant's own state (and gets
    one on the paper's arms with a payload), and not when it reads measured states (the sensors'
    x is not the plant's); both runs bitwise their Python loop's (tests/test_fused.py)."""
    from fts_mj.model.plant import NominalModel
    from fts_mj.simulation import run, setup

    asked = []
    real = NominalModel.pose_map
    monkeypatch.setattr(NominalModel, "pose_map", lambda self, plant: asked.append(real(self, plant)) or asked[-1])
    base = {"controller.model": "nominal", "plant.payload": 0.5, "sim.t_final": 0.01, "schedule.clip_to_run": True}
    for over, maps in (({}, 1), ({"sensor.position_noise": 1e-4}, 0)):
        asked.clear()
        r = run(setup(paper.replace({**base, **over})), loop="fused")
        assert r.loop == "fused" and len(asked) == maps and all(a is not None for a in asked), over
