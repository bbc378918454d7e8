"""Rule 6 of issue 10: arms the controller cannot drive are refused when the scene is compiled,
and printed-model coefficients that make M indefinite are refused when the scenario loads."""
import math

import numpy as np
import pytest

from fts_mj.errors import ModelError, ScenarioError
from fts_mj.model.scene import MODELS_DIR, compile_scene

ARM = (MODELS_DIR / "arm.xml").read_text()
SCENE = (MODELS_DIR / "scene.xml").read_text()


def _variant(tmp_path, paper, *, arm=None, scene=None):
    a, s = tmp_path / "arm.xml", tmp_path / "scene.xml"
    a.write_text(ARM if arm is None else arm)
    s.write_text(SCENE if scene is None else scene)
    return paper.replace({"model.arm": str(a), "model.scene": str(s), "network.n_agents": 2,
                          "initial.x": "random", "initial.xd": "random"})


def _sub(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


def test_the_shipped_arm_and_an_unclipping_range_compile(tmp_path, paper):
    compile_scene(_variant(tmp_path, paper))
    wide = _sub(ARM, '<motor name="shoulder" joint="shoulder" class="arm"/>',
                '<motor name="shoulder" joint="shoulder" class="arm" ctrlrange="-1e7 1e7"/>')
    compile_scene(_variant(tmp_path, paper, arm=wide))  # wider than sim.max_torque = 1e6: never clips


@pytest.mark.parametrize("old, new, words", [
    ('<motor gear="1"/>', '<motor gear="0"/>', "gear 0"),
    ('<motor name="elbow" joint="elbow" class="arm"/>',
     '<motor name="elbow" joint="elbow" class="arm" ctrlrange="-10 10"/>', r"'arm\d/elbow' has ctrlrange \[-10.0, 10.0\]"),
    ('<motor name="shoulder" joint="shoulder" class="arm"/>',
     '<motor name="shoulder" joint="shoulder" class="arm" forcerange="-5 5"/>', "forcerange .*clip"),
    ('<joint name="elbow"/>', '<joint name="elbow" type="slide" axis="1 0 0"/>', "'arm1/elbow' of the arm is a slide joint"),
    ('<site name="tip" pos="0.5 0 0"/>',
     '<site name="tip" pos="0.5 0 0"/><body name="hand" pos="0.5 0 0"><joint name="wrist"/>'
     '<inertial pos="0.1 0 0" mass="0.1" diaginertia="0.01 0.01 0.01"/></body>',
     "'arm1/wrist' of the arm is a hinge no motor"),
])
def test_an_arm_the_controller_cannot_drive_is_refused(tmp_path, paper, old, new, words):
    with pytest.raises(ModelError, match=words) as info:
        compile_scene(_variant(tmp_path, paper, arm=_sub(ARM, old, new)))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("body, words", [
    ('<body name="ball" pos="0 0 3"><freejoint name="ball"/>'
     '<inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/></body>', "'ball' of the scene .* free joint"),
    ('<body name="door" pos="3 0 1"><joint name="hinge"/>'
     '<inertial pos="0.1 0 0" mass="1" diaginertia="0.1 0.1 0.1"/></body>', "'hinge' of the scene .*uncontrolled"),
])
def test_a_scene_adding_uncontrolled_dofs_is_refused(tmp_path, paper, body, words):
    scene = _sub(SCENE, "</worldbody>", body + "</worldbody>")
    with pytest.raises(ModelError, match=words):
        compile_scene(_variant(tmp_path, paper, scene=scene))


def test_the_cli_says_it_in_one_line(tmp_path, paper, capsys):
    from fts_mj.cli import main

    a = tmp_path / "arm.xml"
    a.write_text(_sub(ARM, '<motor gear="1"/>', '<motor gear="0"/>'))
    assert main(["run", "--set", f"model.arm='{a}'", "--set", "sim.t_final=0.01", "--no-figures", "--no-video",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "gear 0" in err and len(err.splitlines()) == 1 and "Traceback" not in err


# -- the printed model's M ------------------------------------------------------------------------

def _min_eig_over_q2(a1, a2, a3):
    c = np.cos(np.linspace(0, 2 * math.pi, 2001))
    M = np.empty((len(c), 2, 2))
    M[:, 0, 0] = a1 + a2 + 4 * a3 * c
    M[:, 0, 1] = M[:, 1, 0] = a2 + 2 * a3 * c
    M[:, 1, 1] = a2
    return np.linalg.eigvalsh(M)[:, 0].min()


@pytest.mark.parametrize("a1, a2, a3", [
    (2.25, 0.1, 0.04), (2.25, 0.1, 0.2), (2.25, 0.1, 0.25), (1.0, -0.1, 0.0), (0.1, 0.1, 0.049), (0.1, 0.1, 0.051),
    (-1.0, 0.1, 0.0), (0.0, 0.5, 0.0),
])
def test_printed_inertia_must_be_positive_definite(paper, a1, a2, a3):
    """The rule a2 > 0 and a1 a2 > 4 a3^2 agrees with the eigenvalues over q2 (0.2% margin cases)."""
    pd = _min_eig_over_q2(a1, a2, a3) > 0
    over = {"paper_model.a1": a1, "paper_model.a2": a2, "paper_model.a3": a3}
    for used in ({"plant.kind": "paper"}, {"controller.model": "paper"}):
        if pd:
            paper.replace({**over, **used})
        else:
            with pytest.raises(ScenarioError, match="printed inertia"):
                paper.replace({**over, **used})
    paper.replace(over)  # the printed model unused (plant and controller on MuJoCo): not checked


def test_an_arm_file_with_a_conflicting_option_is_refused(tmp_path, paper):
    """The scene sets the integrator for every arm; an arm file asking for another one was
    silently compiled with the scene's (Euler): now it is one line naming the file and option."""
    arm = _sub(ARM, '<mujoco model="arm">', '<mujoco model="arm">\n  <option integrator="implicitfast"/>')
    with pytest.raises(ModelError, match=r"<option integrator=\.\.\.> is IMPLICITFAST but the scene's is EULER"):
        compile_scene(_variant(tmp_path, paper, arm=arm))
