"""Large teams: the MjSpec composer builds the model dm_control.mjcf builds, in linear-ish time;
the log's size is known, and refused, before a run."""
import mujoco
import numpy as np
import pytest

import fts_mj
from fts_mj.errors import ScenarioError
from fts_mj.model.scene import compile_spec, compose, compose_spec

# arrays that hold names or file paths: dm_control names unnamed elements (an exclude of the
# Jaco), MjSpec leaves them unnamed, so the name buffer's addresses shift
NAMING = {"names", "names_map", "paths", "mesh_pathadr", "hfield_pathadr", "skin_pathadr", "texture_pathadr",
          "plugin_attr"}


def _arrays(m):
    out = {}
    for name in dir(m):
        if name.startswith("_") or name in NAMING or name.startswith("name_"):
            continue
        try:
            v = getattr(m, name)
        except Exception:
            continue
        if isinstance(v, np.ndarray):
            out[name] = v
    for name in dir(m.opt):
        v = getattr(m.opt, name)
        if not name.startswith("_") and isinstance(v, (np.ndarray, float, int)):
            out[f"opt.{name}"] = np.asarray(v)
    return out


def _names(m):
    kinds = ((mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
             (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu), (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
             (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_MATERIAL, m.nmat))
    return {int(k): [mujoco.mj_id2name(m, k, i) for i in range(c)] for k, c in kinds}


SCENES = {
    "paper": ("paper", {}),
    "hetero": ("hetero", {}),
    "jaco": ("jaco", {}),
    "payload_no_gravity": ("paper", {"plant.payload": [0.5, 0.0, 1.0, 0.2], "plant.gravity": "none"}),
    "three_joints": ("paper", {"model.arm": "arm3.xml", "initial.x": "random", "initial.xd": "random",
                               "leader.position": [0.0, 0.0, 0.0], "leader.velocity": [0.1, 0.1, 0.1]}),
    "40_arms_in_groups": ("paper", {"network.n_agents": 40, "initial.x": "random", "initial.xd": "random"}),
}


@pytest.mark.parametrize("case", list(SCENES))
def test_spec_composer_builds_dm_controls_model(case):
    """Every numeric array of the compiled model (masses, inertias, joints, actuators, geoms,
    the camera, options) and the names of bodies, joints, motors, sites, geoms, materials."""
    name, over = SCENES[case]
    s = fts_mj.load_scenario(None if name == "paper" else name).replace(over)
    root = compose(s)
    a = mujoco.MjModel.from_xml_string(root.to_xml_string(), assets=root.get_assets())
    b = compile_spec(compose_spec(s))
    ua, ub = _arrays(a), _arrays(b)
    assert ua.keys() == ub.keys()
    differ = [k for k in ua if ua[k].shape != ub[k].shape or not np.array_equal(ua[k], ub[k], equal_nan=True)]
    assert differ == []
    assert _names(a) == _names(b)


def test_1024_arms_compose_and_set_up(paper):
    """1024 arms: compiled with one 2-DoF block per arm in the sparse M; the set-up and a few
    steps of the fused loop work (how long it takes is the benchmark's business)."""
    from fts_mj.simulation import run, setup

    s = paper.replace({"network.n_agents": 1024, "network.topology": "ring", "initial.x": "random",
                       "initial.xd": "random", "sim.t_final": 0.005, "schedule.clip_to_run": True})
    st = setup(s)
    assert st.scene.model.nq == 2048 and st.scene.M_index.shape == (1024, 2, 2)
    r = run(st)
    assert r.loop == "fused" and r.complete and r.trajectory.x.shape == (5, 1024, 2)


def test_log_size_counts_every_array(paper):
    """log_bytes counts the 7 logged (rows, N, dof) arrays, the delivered masks and, when set,
    tau_command and the measured states, for the arm's dof."""
    from fts_mj.simulation import log_bytes, logged_rows

    s = paper.replace({"network.n_agents": 8, "initial.x": "random", "initial.xd": "random"})
    rows = logged_rows(s)
    assert log_bytes(s, n_links=20) == rows * (7 * 8 * 2 * 8 + 20)
    sat = s.replace({"actuator.torque_limit": 50.0, "sensor.position_noise": 1e-3})
    assert log_bytes(sat, n_links=20) == rows * ((7 + 3) * 8 * 2 * 8 + 20)
    assert log_bytes(s, n_links=20, dof=6) == rows * (7 * 8 * 6 * 8 + 20)


def test_a_log_too_big_is_refused_before_anything_is_built(paper, monkeypatch):
    import fts_mj.simulation as sim

    monkeypatch.setattr(sim, "available_memory", lambda: 10 * 2**20)  # 10 MiB
    s = paper.replace({"network.n_agents": 64, "initial.x": "random", "initial.xd": "random"})
    with pytest.raises(ScenarioError, match="sim.log_every="):
        sim.setup(s)
