"""Analytic versus simulated dynamics: MuJoCo, Pinocchio, the consistent and the printed model."""
import json
import re

import mujoco
import numpy as np
import pytest

from fts_mj.model.analytic import arm_parameters, make_analytic_plant, make_dynamics_model
from fts_mj.studies.dynamics import mujoco_terms, pinocchio_terms, property_2_1, sample_states
from fts_mj.errors import ModelError, ScenarioError
from fts_mj.model.oracle import oracle_for_arm, oracle_for_scenario
from fts_mj.model.plant import MujocoPlant
from fts_mj.model.scene import MODELS_DIR, compile_scene
from fts_mj.api import simulate

TOL = 1e-9  # [kg m^2], [N m]: rounding-level agreement of independent rigid-body codes


def single_arm_terms(m, x, xd):
    """M, C x', G of a one-arm MjModel at states (n, 2), straight from mj_forward."""
    d = mujoco.MjData(m)
    out = [], [], []
    full = np.zeros((2, 2))
    for q, qd in zip(x, xd):
        d.qpos[:], d.qvel[:] = q, 0.0
        mujoco.mj_forward(m, d)
        G = d.qfrc_bias.copy()
        mujoco.mj_fullM(m, d, full)
        d.qvel[:] = qd
        mujoco.mj_forward(m, d)
        for lst, v in zip(out, (full.copy(), d.qfrc_bias - G, G)):
            lst.append(v)
    return tuple(np.array(v) for v in out)


@pytest.fixture(scope="module")
def scene(paper):
    return compile_scene(paper)


@pytest.fixture(scope="module")
def states():
    return sample_states(200, seed=11)


def test_mujoco_and_pinocchio_agree_on_one_arm(states):
    x, xd = states
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "arm.xml"))
    oracle = oracle_for_arm(MODELS_DIR / "arm.xml")
    np.testing.assert_allclose(oracle.model.gravity.linear, m.opt.gravity)  # 9.81 of a bare arm.xml
    M, Cqd, G = single_arm_terms(m, x, xd)
    got = [oracle.terms(q[None], qd[None]) for q, qd in zip(x, xd)]
    for k, ref in enumerate((M, Cqd, G)):
        np.testing.assert_allclose(np.array([g[k][0] for g in got]), ref, atol=TOL, rtol=0)
    assert np.abs(G).max() > 1.0 and np.abs(Cqd).max() > 0.1  # the terms compared are not trivially zero


def test_mujoco_and_pinocchio_agree_on_every_arm_of_the_scene(paper, scene, states):
    """The exported four-arm scene (names armI/...); Pinocchio's parser alone sees only arm1."""
    x, xd = states
    oracle = oracle_for_scenario(paper, scene)
    assert [n for n in oracle.model.names if n.endswith("shoulder")] == [f"arm{i}/shoulder" for i in range(1, 5)]
    ref = mujoco_terms(paper, scene, x, xd)
    got = pinocchio_terms(oracle, x, xd)
    for r, g in zip(ref, got):
        np.testing.assert_allclose(g, r, atol=TOL, rtol=0)


def test_consistent_model_matches_mujoco_for_each_gravity(paper, states):
    x, xd = states
    for gravity in ("physical", "none", "paper"):
        s = paper.replace({"plant.gravity": gravity})
        sc = compile_scene(s)
        model = make_dynamics_model("consistent", s, sc)
        ref = mujoco_terms(s, sc, x, xd)
        X, XD = x[:200].reshape(50, 4, 2), xd[:200].reshape(50, 4, 2)
        M, h = model.dynamics(X, XD)
        np.testing.assert_allclose(M.reshape(-1, 2, 2), ref[0], atol=TOL, rtol=0)
        np.testing.assert_allclose(h.reshape(-1, 2), ref[1] + ref[2], atol=TOL, rtol=0)


def test_consistent_model_reads_a_different_arm_from_the_mjcf(paper, tmp_path, states):
    """Masses, COM offsets off the link axis, a rotated inertia and armature: the model is read
    from the MjModel, not copied from the paper, and still matches MuJoCo."""
    text = (MODELS_DIR / "arm.xml").read_text()
    text = text.replace('<inertial pos="0.25 0 0" mass="2" diaginertia="1.0 1.965 1.0"/>',
                        '<inertial pos="0.3 0 0.05" mass="3.1" diaginertia="0.9 1.2 0.7" euler="0.3 0.2 0.1"/>')
    text = text.replace('<inertial pos="0.25 0 0" mass="0.64" diaginertia="0.035 0.06 0.035"/>',
                        '<inertial pos="0.2 0.01 -0.04" mass="0.9" diaginertia="0.05 0.08 0.04"/>')
    text = text.replace('<body name="link2" pos="0.5 0 0">', '<body name="link2" pos="0.6 0 0.1">')
    text = text.replace('armature="0"', 'armature="0.02"')
    path = tmp_path / "arm_variant.xml"
    path.write_text(text)
    s = paper.replace({"model.arm": str(path)})
    sc = compile_scene(s)
    x, xd = states
    model = make_dynamics_model("consistent", s, sc)
    ref = mujoco_terms(s, sc, x, xd)
    M, h = model.dynamics(x.reshape(50, 4, 2), xd.reshape(50, 4, 2))
    np.testing.assert_allclose(M.reshape(-1, 2, 2), ref[0], atol=TOL, rtol=0)
    np.testing.assert_allclose(h.reshape(-1, 2), ref[1] + ref[2], atol=TOL, rtol=0)
    assert abs(ref[0][0, 0, 0] - make_dynamics_model("paper", s).M(x[:1])[0, 0, 0]) > 0.1  # really another arm


def test_printed_C_satisfies_property_2_1_but_is_not_the_christoffel_matrix(paper, scene, states):
    """Property 2.1 holds for the printed C (docs/paper.md): (35) is exactly M'/2, so
    M' - 2C = 0, skew-symmetric. What (35) fails is being the Coriolis matrix of (34):
    C x' misses the Christoffel vector by O(1) N m (a workless force)."""
    x, xd = states
    p = property_2_1(make_dynamics_model("paper", paper, scene), x, xd)
    assert p["max_abs_N"] < 1e-8  # M' - 2C vanishes (finite-difference M', step 1e-6)
    assert p["skew_symmetric"]
    assert p["christoffel_max_abs_residual"] > 0.1  # N m
    assert not p["christoffel_consistent"]
    assert p["residual_max_abs_power"] < 1e-8  # x'^T (C x' - Christoffel) = 0: does no work


def test_consistent_C_passes_property_2_1_and_the_christoffel_test(paper, scene, states):
    x, xd = states
    p = property_2_1(make_dynamics_model("consistent", paper, scene), x, xd)
    assert p["max_abs_symmetric_part"] < 1e-8
    assert p["max_abs_N"] > 0.1  # skew but not zero: not the degenerate C = M'/2
    assert p["christoffel_max_abs_residual"] < 1e-8
    assert p["skew_symmetric"] and p["christoffel_consistent"]


def test_analytic_plant_step_is_mujocos_euler_step(paper, scene):
    """One step from the same state and torque: semi-implicit Euler, as MuJoCo's Euler integrator."""
    rng = np.random.default_rng(5)
    x, xd, tau = rng.uniform(-3, 3, (4, 2)), rng.uniform(-2, 2, (4, 2)), rng.normal(0, 5, (4, 2))
    mj = MujocoPlant(scene)
    an = make_analytic_plant(paper.replace({"plant.kind": "analytic"}), scene)
    for plant in (mj, an):
        plant.reset(x, xd)
        plant.prepare()
        plant.apply(tau)
        plant.prepare()
    for a, b in zip(mj.state(), an.state()):
        np.testing.assert_allclose(b, a, atol=1e-13, rtol=0)
    assert np.abs(an.state()[0] - x).max() > 1e-4  # it moved


def test_mujoco_and_analytic_plants_agree_for_the_first_2_s(paper):
    s = paper.replace({"sim.t_final": 2.0, "schedule.clip_to_run": True})
    a = simulate(s).trajectory
    b = simulate(s.replace({"plant.kind": "analytic"})).trajectory
    assert len(a) == len(b) == 2000
    assert np.abs(a.x - b.x).max() < 1e-3  # [rad], the criterion
    assert np.abs(a.x - a.x[0]).max() > 0.1  # the arms moved


@pytest.mark.parametrize("overrides", [{"plant.kind": "analytic"}, {"plant.kind": "paper"},
                                       {"controller.model": "paper"}, {"controller.model": "consistent"}])
def test_runs_with_analytic_plants_and_controller_models(paper, overrides):
    """The user commands of the issue: fts-mj run --set plant.kind=analytic / controller.model=paper."""
    s = paper.replace({"sim.t_final": 1.0, "schedule.clip_to_run": True, **overrides})
    res = simulate(s)
    assert res.complete and np.isfinite(res.trajectory.x).all()
    assert np.abs(res.trajectory.x - res.trajectory.x[0]).max() > 0.05  # the arms moved


def test_paper_plant_obeys_the_printed_equations(paper):
    s = paper.replace({"plant.kind": "paper"})
    plant = make_analytic_plant(s)
    rng = np.random.default_rng(8)
    x, xd, tau = rng.uniform(-3, 3, (4, 2)), rng.uniform(-2, 2, (4, 2)), rng.normal(0, 3, (4, 2))
    plant.reset(x, xd)
    plant.prepare()
    plant.apply(tau)
    a3, a2, a1, a4, a5, g = 0.04, 0.1, 2.25, 0.2, 1.0, 9.8  # printed (34)-(36)
    c, sn = np.cos(x[:, 1]), np.sin(x[:, 1])
    M = np.stack([np.stack([a1 + a2 + 4 * a3 * c, a2 + 2 * a3 * c], -1), np.stack([a2 + 2 * a3 * c, a2 + 0 * c], -1)], 1)
    k = a3 * xd[:, 1] * sn
    Cqd = np.stack([-2 * k * xd[:, 0] - k * xd[:, 1], -k * xd[:, 0]], -1)
    G = np.stack([a4 * g * np.sin(x[:, 0]), a5 * g * sn * c], -1)
    qacc = np.linalg.solve(M, (tau - Cqd - G)[..., None])[..., 0]
    np.testing.assert_allclose(plant.state()[1], xd + s.sim.dt * qacc, atol=1e-13, rtol=0)


def test_bad_model_kinds_and_non_rigid_arms_are_one_line_errors(paper, tmp_path):
    with pytest.raises(ScenarioError, match="'bogus' is not one of 'consistent', 'paper'"):
        make_dynamics_model("bogus", paper)
    path = tmp_path / "damped.xml"
    path.write_text((MODELS_DIR / "arm.xml").read_text().replace('damping="0"', 'damping="0.5"'))
    s = paper.replace({"model.arm": str(path), "plant.kind": "analytic"})
    with pytest.raises(ModelError, match="damping") as exc:
        make_analytic_plant(s)
    assert "\n" not in str(exc.value)


def test_report_command_writes_files_and_its_numbers_match_a_direct_computation(tmp_path):
    from fts_mj.cli import main

    out = tmp_path / "dyn"
    rc = main(["dynamics", "--out", str(out), "--states", "12", "--seed", "3",
               "--set", "sim.t_final=0.5", "--set", "schedule.clip_to_run=true"])
    assert rc == 0
    for f in ("report.md", "report.json", "states.npz", "terms_vs_q2.png", "trajectory_difference.png", "mismatch.png"):
        assert (out / f).stat().st_size > 0, f
    rep = json.loads((out / "report.json").read_text())
    # the same 12 states, computed here without the report's code: MuJoCo on the bare arm
    # (scene gravity 9.8 of models/scene.xml) against the printed formulas
    rng = np.random.default_rng(3)
    x, xd = rng.uniform(-np.pi, np.pi, (12, 2)), rng.uniform(-3, 3, (12, 2))
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "arm.xml"))
    m.opt.gravity[:] = (0, 0, -9.8)
    M, Cqd, G = single_arm_terms(m, x, xd)
    c, sn = np.cos(x[:, 1]), np.sin(x[:, 1])
    k = 0.04 * xd[:, 1] * sn
    Cqd_printed = np.stack([-2 * k * xd[:, 0] - k * xd[:, 1], -k * xd[:, 0]], -1)
    G_printed = np.stack([0.2 * 9.8 * np.sin(x[:, 0]), 1.0 * 9.8 * sn * c], -1)
    d = rep["differences"]["mujoco-paper"]
    assert d["Cqd"]["max"] == pytest.approx(np.abs(Cqd - Cqd_printed).max(), rel=1e-9)
    assert d["Cqd"]["rms"] == pytest.approx(np.sqrt(np.mean((Cqd - Cqd_printed) ** 2)), rel=1e-9)
    assert d["G"]["max"] == pytest.approx(np.abs(G - G_printed).max(), rel=1e-9)
    assert d["M"]["max"] < TOL  # M of (34) is realised exactly by the MJCF arm
    for pair in ("mujoco-pinocchio", "mujoco-consistent", "pinocchio-consistent"):
        assert max(rep["differences"][pair][t]["max"] for t in ("M", "Cqd", "G")) < TOL
    eig = np.linalg.eigvalsh(M)
    assert rep["property_2_2"]["mujoco"]["k_m"] == pytest.approx(eig[:, 0].min(), rel=1e-9)
    assert rep["property_2_2"]["mujoco"]["k_M"] == pytest.approx(eig[:, 1].max(), rel=1e-9)
    # gravity coefficients of the MJCF: m1 lc1 + m2 l1 and m2 lc2, from the model's own fields
    b1, b2 = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("link1", "link2"))
    g1 = m.body_mass[b1] * m.body_ipos[b1][0] + m.body_mass[b2] * m.body_pos[b2][0]
    assert rep["gravity"]["mjcf_m1_lc1_plus_m2_l1"] == pytest.approx(g1, rel=1e-12)
    assert rep["gravity"]["mjcf_m2_lc2"] == pytest.approx(m.body_mass[b2] * m.body_ipos[b2][0], rel=1e-12)
    assert rep["gravity"]["realisable"] is False
    assert rep["trajectory"]["max_position_difference_rad"] < 1e-3  # 0.5 s: far from separating
    assert set(rep["mismatch"]) == {"matched", "printed model", "matched, printed G in plant",
                                    "printed model, printed G in plant"}
    md = (out / "report.md").read_text()
    assert re.search(r"\| mujoco-paper \|", md) and "Property 2.2" in md


def test_arm_parameters_are_the_mjcf_numbers(scene):
    p = arm_parameters(scene)
    m = scene.model
    b1, b2 = scene.body_ids("link1")[0], scene.body_ids("link2")[0]
    assert p.m1[0] == m.body_mass[b1] and p.m2[0] == m.body_mass[b2]
    assert p.L[0] == pytest.approx(np.linalg.norm(m.body_pos[b2]), abs=1e-15)
    assert p.I2[0] == pytest.approx(m.body_inertia[b2][1], abs=1e-15)


def test_report_numbers_are_deterministic_for_a_seed(paper):
    from fts_mj.studies.dynamics import compute_report

    a, b = (compute_report(paper, n_states=40, seed=7, closed_loop=False) for _ in range(2))
    c = compute_report(paper, n_states=40, seed=8, closed_loop=False)
    public = lambda r: json.dumps({k: v for k, v in r.items() if not k.startswith("_")})  # noqa: E731
    assert public(a) == public(b)  # bitwise: the same seed gives the same report
    assert public(a) != public(c)
