"""Sweep records are keyed on the content of every file a run reads outside the package
(issue 20 item 17): an arm outside models/ and what it includes, a plug-in law's module and
the user's modules it imports. Editing one of them recomputes; what is not covered is said in
every record."""
import hashlib
import json
import shutil
import sys

import pytest

from fts_mj.model.scene import MODELS_DIR
from fts_mj.studies.inputs import NOT_COVERED, external_inputs, mjcf_files
from fts_mj.studies.sweep import parse_vary, plan, run_sweep, scenario_key


def _key(paper, **over):
    return scenario_key(paper.replace(over).to_toml())


def test_the_paper_key_is_its_toml_alone(paper):
    toml = paper.to_toml()
    assert external_inputs(paper.to_dict()) == {}
    assert scenario_key(toml) == hashlib.sha256(toml.encode()).hexdigest()[:20]


def test_an_edited_arm_outside_models_is_recomputed_not_reused(paper, tmp_path):
    # the reused record said max |tau| 665 N m where a fresh run of the edited arm gives more
    arm = tmp_path / "my_arm.xml"
    shutil.copy(MODELS_DIR / "arm.xml", arm)
    base = paper.replace({"model.arm": str(arm), "sim.t_final": 0.05})
    specs = plan(base, [parse_vary("gains.k1=8")])
    first = run_sweep(specs, tmp_path / "sw", workers=1, progress=False)
    assert first.computed == 1
    rec = json.loads((tmp_path / "sw" / "runs" / f"{specs[0].key}.json").read_text())
    assert rec["inputs"] == {str(arm.resolve()): hashlib.sha256(arm.read_bytes()).hexdigest()}
    assert rec["inputs_not_covered"] == NOT_COVERED
    same = run_sweep(plan(base, [parse_vary("gains.k1=8")]), tmp_path / "sw", workers=1, progress=False)
    assert (same.computed, same.reused) == (0, 1)
    arm.write_text(arm.read_text().replace('mass="2"', 'mass="4"', 1))  # a heavier link 1
    specs2 = plan(base, [parse_vary("gains.k1=8")])
    assert specs2[0].key != specs[0].key and specs2[0].toml == specs[0].toml
    edited = run_sweep(specs2, tmp_path / "sw", workers=1, progress=False)
    assert (edited.computed, edited.reused) == (1, 0)
    tau = [r.records[s.key]["metrics"]["max_abs_torque"] for r, s in ((first, specs[0]), (edited, specs2[0]))]
    assert tau[1] > tau[0] * 1.05  # the heavier arm needs more torque: a different run, not the old record


def test_included_files_and_meshes_are_part_of_the_arm(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "link.stl").write_bytes(b"solid x")
    (tmp_path / "part.xml").write_text('<mujoco><include file="deeper.xml"/></mujoco>')
    (tmp_path / "deeper.xml").write_text("<mujoco/>")
    (tmp_path / "arm.xml").write_text('<mujoco><compiler meshdir="meshes"/><include file="part.xml"/>'
                                      '<asset><mesh name="l" file="link.stl"/></asset></mujoco>')
    found = {p.name for p in mjcf_files(tmp_path / "arm.xml")}
    assert found == {"arm.xml", "part.xml", "deeper.xml", "link.stl"}


def test_a_law_module_and_the_users_modules_it_imports_key_the_record(paper, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "law_helpers_x1.py").write_text("GAIN = 1.0\n")
    (tmp_path / "my_laws_x1.py").write_text("from law_helpers_x1 import GAIN\nclass L:\n    pass\n")
    law_file = tmp_path / "file_law_x1.py"
    law_file.write_text("import law_helpers_x1\nclass L:\n    pass\n")
    keys = {}
    for name, law in (("module", "my_laws_x1:L"), ("file", f"{law_file}:L")):
        keys[name] = _key(paper, **{"controller.law": law})
        found = external_inputs(paper.replace({"controller.law": law}).to_dict())
        assert str((tmp_path / "law_helpers_x1.py").resolve()) in found
    (tmp_path / "law_helpers_x1.py").write_text("GAIN = 2.0\n")  # an edit of the imported helper only
    for name, law in (("module", "my_laws_x1:L"), ("file", f"{law_file}:L")):
        assert _key(paper, **{"controller.law": law}) != keys[name]
    sys.modules.pop("law_helpers_x1", None)
