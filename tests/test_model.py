"""The MJCF arm realises the paper's inertia matrix (34); qfrc_bias is C x' + G."""
import mujoco
import numpy as np
import pytest

from fts_mj.model.scene import MODELS_DIR, compile_scene

A1, A2, A3 = 2.25, 0.1, 0.04  # the paper's (34)


def paper_M(q2):
    c = np.cos(q2)
    return np.array([[A1 + A2 + 4 * A3 * c, A2 + 2 * A3 * c], [A2 + 2 * A3 * c, A2]])


def consistent_Cqd(q, qd):
    h = 2 * A3 * np.sin(q[1])
    C = np.array([[-h * qd[1], -h * (qd[0] + qd[1])], [h * qd[0], 0.0]])
    return C @ qd


@pytest.fixture(scope="module")
def arm():
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "arm.xml"))
    return m, mujoco.MjData(m)


def test_mass_matrix_matches_paper_formula(arm):
    m, d = arm
    rng = np.random.default_rng(1)
    M = np.zeros((2, 2))
    for _ in range(200):
        d.qpos[:] = rng.uniform(-np.pi, np.pi, 2)
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(M, paper_M(d.qpos[1]), atol=1e-9, rtol=0)


def test_bias_minus_gravity_is_consistent_coriolis(arm):
    m, d = arm
    rng = np.random.default_rng(2)
    for _ in range(200):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        d.qpos[:], d.qvel[:] = q, 0.0
        mujoco.mj_forward(m, d)
        G = d.qfrc_bias.copy()
        d.qvel[:] = qd
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qfrc_bias - G, consistent_Cqd(q, qd), atol=1e-9, rtol=0)


def test_no_armature_damping_or_limits(arm):
    m, _ = arm
    assert np.all(m.dof_armature == 0) and np.all(m.dof_damping == 0) and not m.jnt_limited.any()


def test_every_element_is_named(paper):
    """As dm_control's suite_test: unnamed bodies, joints, geoms, sites, actuators fail."""
    m = compile_scene(paper).model
    for kind, count in [(mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
                        (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
                        (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu), (mujoco.mjtObj.mjOBJ_CAMERA, m.ncam)]:
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0  # the world body
        for i in range(start, count):
            assert mujoco.mj_id2name(m, kind, i), f"unnamed {kind.name} #{i}"


def test_scene_blocks_equal_dense_mass_matrix(paper):
    from fts_mj.model.plant import MujocoPlant

    scene = compile_scene(paper)
    plant = MujocoPlant(scene)
    rng = np.random.default_rng(3)
    plant.reset(rng.uniform(-3, 3, (4, 2)), rng.uniform(-1, 1, (4, 2)))
    plant.prepare()
    M, h = plant.dynamics()
    full = np.zeros((scene.model.nv, scene.model.nv))
    mujoco.mj_fullM(scene.model, plant.data, full)
    for i in range(4):
        d = scene.dof_adr[i]
        np.testing.assert_allclose(M[i], full[np.ix_(d, d)], atol=1e-12)
        np.testing.assert_allclose(M[i], paper_M(plant.state()[0][i, 1]), atol=1e-9)
    assert [mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(2)] == ["arm1/shoulder", "arm1/elbow"]


def test_paper_gravity_mode_applies_printed_G(paper):
    """gravity='paper': MuJoCo's gravity is off and the printed G (36) is in h."""
    from fts_mj.model.plant import MujocoPlant

    s = paper.replace({"plant.gravity": "paper"})
    plant = MujocoPlant(compile_scene(s), gravity="paper", paper=s.paper_model)
    x = np.array([[0.3, 0.7], [1.0, -0.4], [2.0, 0.1], [-1.0, 1.5]])
    plant.reset(x, np.zeros((4, 2)))
    plant.prepare()
    _, h = plant.dynamics()
    g, a4, a5 = 9.8, 0.2, 1.0
    expect = np.stack([a4 * g * np.sin(x[:, 0]), a5 * g * np.sin(x[:, 1]) * np.cos(x[:, 1])], axis=1)
    np.testing.assert_allclose(h, expect, atol=1e-12)
    plant.apply(h)  # tau = G holds the arms at rest: accelerations vanish
    np.testing.assert_allclose(plant.data.qacc, 0.0, atol=1e-9)
