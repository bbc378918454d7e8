"""A sweep's worker builds what repeats between runs once: the compiled scene, the theory
report and the package's fingerprint; the sweep reports its efficiency."""
from __future__ import annotations

import pytest

import fts_mj
from fts_mj.model import scene as scene_mod


@pytest.fixture
def paper():
    return fts_mj.load_scenario().replace({"sim.t_final": 0.2, "schedule.clip_to_run": True})


def test_kept_scenes_are_reused_by_their_inputs_only(paper, monkeypatch):
    # off until keep_scenes(): set here, as a sweep run in this process (run_one) turns it on for
    # the rest of the process, and an earlier test may have done so in this worker
    monkeypatch.setattr(scene_mod, "_KEPT", None)
    assert scene_mod.compile_scene(paper) is not scene_mod.compile_scene(paper)
    monkeypatch.setattr(scene_mod, "_KEPT", {})
    a = scene_mod.compile_scene(paper)
    assert scene_mod.compile_scene(paper.replace({"sim.seed": 7, "gains.k1": 9.0})) is a  # not read by the scene
    heavier = scene_mod.compile_scene(paper.replace({"plant.mass_scale": 1.2}))
    assert heavier is not a and scene_mod.compile_scene(paper) is a
    assert scene_mod.compile_scene(paper, nominal=True) is not a
    fresh = scene_mod.build_scene(paper.replace({"plant.mass_scale": 1.2}))
    assert (heavier.model.body_mass == fresh.model.body_mass).all()
    for k in range(scene_mod._KEEP_AT_MOST + 2):  # bounded: the oldest go first
        scene_mod.compile_scene(paper.replace({"plant.mass_scale": 1.0 + 0.01 * (k + 1)}))
    assert len(scene_mod._KEPT) == scene_mod._KEEP_AT_MOST


def test_a_sweep_reuses_scenes_and_gives_the_fresh_numbers(paper, monkeypatch):
    from fts_mj.simulation import run, setup

    fresh = run(setup(paper)).trajectory
    monkeypatch.setattr(scene_mod, "_KEPT", {})
    run(setup(paper))
    again = run(setup(paper)).trajectory  # on the kept scene's model, a new MjData
    assert (fresh.x == again.x).all() and (fresh.tau == again.tau).all()


def test_theory_report_once_per_inputs(paper):
    from fts_mj.analysis import theory

    r = theory.analyse(paper)
    assert theory.analyse(paper.replace({"sim.seed": 3})) is r  # the paper's initial state is given: same inputs
    other = theory.analyse(paper.replace({"gains.k1": 9.0}))
    assert other is not r and other.gamma_c1_high != r.gamma_c1_high
    theory._REPORTS.clear()
    assert theory.analyse(paper) == r  # the kept report is the one a fresh call computes


def test_sweep_reports_its_efficiency(paper, tmp_path):
    from fts_mj.studies.sweep import RunSpec, run_sweep, scenario_key

    tomls = [paper.replace({"sim.seed": k}).to_toml() for k in range(3)]
    specs = [RunSpec((k,), k, t, scenario_key(t)) for k, t in enumerate(tomls)]
    res = run_sweep(specs, tmp_path / "s", workers=1, progress=False, tail=0.1)
    loops = sum(rec["metrics"]["wall_time_s"] for rec in res.records.values())
    assert res.computed == 3 and res.workers == 1
    assert res.loop_s == pytest.approx(loops, rel=1e-12)
    assert res.efficiency == pytest.approx(loops / res.wall_s, rel=1e-12)
    assert 0.0 < res.efficiency < 1.0
    again = run_sweep(specs, tmp_path / "s", workers=1, progress=False, tail=0.1)
    assert again.computed == 0 and again.efficiency is None  # all found on disk: nothing to measure


def test_theory_cache_key_holds_everything_the_report_reads():
    """With every variant's report kept side by side, each one kept equals the one a fresh call
    computes: no two scenarios whose reports differ share a key (the network and its pins,
    G_B, a generated schedule and its seed, per-link schedules, gains, l1, the law's constants,
    the initial state and its seed, the leader)."""
    from fts_mj.analysis import theory

    gen = {"schedule.rest_ratio": 0.3}
    variants = [{}, {"network.pins": [1, 3]}, {"network.topology": "path"},
                {"network.estimator_edges": [[1, 2], [2, 3], [3, 4]]}, gen, {**gen, "sim.seed": 5},
                {**gen, "schedule.mu": 1.0}, {**gen, "links.schedule": "per_link"}, {"gains.k3": 7.0},
                {"theory.l1": 0.8}, {"controller.sig_delta": 1e-3}, {"initial.x": "random"},
                {"initial.x": "random", "sim.seed": 9}, {"leader.velocity": [0.2, 0.1]}]
    paper = fts_mj.load_scenario()  # 15 s: room for a generated schedule
    theory._REPORTS.clear()
    kept = [theory.analyse(paper.replace(v)) for v in variants]
    assert len(theory._REPORTS) == len({id(r) for r in kept})
    for v, r in zip(variants, kept):
        theory._REPORTS.clear()
        assert theory.analyse(paper.replace(v)) == r, v
    # and those that change what the theory reads do change the report
    for k in (1, 2, 3, 4, 8, 9, 11):  # pins, topology, G_B, rest ratio, k3, l1, random initial state
        assert kept[k] != kept[0], variants[k]


def test_a_kept_scene_is_not_reused_after_an_included_file_changed(paper, tmp_path):
    """The kept scenes' key (scene_inputs) holds the files an arm includes, not only its own."""
    from fts_mj.model.mjcf_files import mjcf_files
    from fts_mj.model.scene import MODELS_DIR

    inner, arm = tmp_path / "extra.xml", tmp_path / "arm.xml"
    inner.write_text("<mujoco/>")
    arm.write_text((MODELS_DIR / "arm.xml").read_text().replace("<worldbody>", '<include file="extra.xml"/>\n  <worldbody>', 1))
    sc = paper.replace({"model.arm": str(arm)})
    assert inner in mjcf_files(arm)
    key = scene_mod.scene_inputs(sc)
    assert str(inner) in key
    inner.write_text("<mujoco>\n</mujoco>")
    assert scene_mod.scene_inputs(sc) != key  # an edited include: another key, the scene built again
