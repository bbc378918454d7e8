"""Compose the scene: N copies of models/arm.xml attached to models/scene.xml with
dm_control.mjcf (names get the arm's prefix, ``arm1/shoulder``), on a grid in the x-z plane."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fts_mj.errors import ModelError
from fts_mj.network.graph import grid_cell, grid_columns

def _models_dir() -> Path:
    """models/ of the repository (editable install, checkout), else the copy a wheel carries."""
    package = Path(__file__).resolve().parent.parent
    for candidate in (package.parent / "models", package / "models"):
        if (candidate / "arm.xml").exists():
            return candidate
    return package.parent / "models"


MODELS_DIR = _models_dir()
REACH = 1.0  # [m] l1 + l2 of models/arm.xml: only used to frame the camera

# distinct colours, one per arm, for 20 arms before they cycle: tab10 without its grey (the
# ghost and the resting links are grey) and its brown (too dull), then saturated colours from
# tab20 and Kelly's list. Pairwise CIE76 colour difference >= 18, chroma >= 30 (grey has 0),
# >= 30 from the video's ghost colour; tests/test_conveniences.py checks these margins.
_HEX = ("1f77b4 ff7f0e 2ca02c d62728 9467bd e377c2 bcbd22 17becf ffbb78 98df8a "
        "ff9896 f3c300 008856 e68fac f6a600 b3446c 882d17 e25822 000080 008080").split()
PALETTE = [tuple(round(int(h[k:k + 2], 16) / 255, 3) for k in (0, 2, 4)) for h in _HEX]


def model_path(name: str) -> Path:
    """A model file: absolute, else looked up in the models folder, then the working directory."""
    p = Path(name)
    if p.is_absolute():
        return p
    in_models = Path(os.environ.get("FTS_MJ_MODELS", MODELS_DIR)) / p
    if in_models.exists() or not p.exists():
        return in_models
    return p


def arm_color(i: int) -> tuple[float, float, float]:
    """RGB (0..1) of arm ``i`` (0-based); distinct for 20 arms, then cycled."""
    return PALETTE[i % len(PALETTE)]


def base_positions(n: int, spacing: float, base_height: float) -> np.ndarray:
    """(n, 3) arm base positions: a near-square grid in the x-z plane, centred on x = 0, filled
    row by row in a snake (see graph.grid_cell), so that a ring's edges join neighbours."""
    cols = grid_columns(n)
    rows = math.ceil(n / cols)
    out = np.zeros((n, 3))
    for k in range(n):
        r, c = grid_cell(k, n)
        out[k] = ((c - (cols - 1) / 2) * spacing, 0.0, base_height + (rows - 1 - r) * spacing)
    return out


def _load(path: Path):
    from dm_control import mjcf

    if not path.exists():
        raise ModelError(f"MJCF file {str(path)!r} does not exist (relative names are looked up in "
                         f"{str(MODELS_DIR)!r}, then in the working directory)")
    try:
        return mjcf.from_path(str(path))
    except Exception as exc:  # dm_control raises several types; keep MuJoCo's message
        raise ModelError(f"MJCF file {str(path)!r} could not be parsed: {exc}".replace("\n", " ")) from None


def compose(scenario):
    """The scene as an ``mjcf.RootElement`` (n_agents arms, camera framing them)."""
    cfg = scenario.model
    n = scenario.network.n_agents
    scene = _load(model_path(cfg.scene))
    arm_file = model_path(cfg.arm)
    _load(arm_file)  # fail before composing anything
    bases = base_positions(n, cfg.spacing, cfg.base_height)
    for i in range(n):
        arm = _load(arm_file)
        arm.model = f"arm{i + 1}"
        link = arm.find("material", "link")
        if link is not None:
            link.rgba = (*arm_color(i), 1.0)
        site = scene.worldbody.add("site", name=f"mount{i + 1}", pos=bases[i], group=4)
        site.attach(arm)
    scene.option.timestep = scenario.sim.dt
    if scenario.plant.gravity != "physical":
        scene.option.gravity = (0.0, 0.0, 0.0)
    _frame_camera(scene, bases)
    return scene


def _frame_camera(scene, bases: np.ndarray) -> None:
    cam = scene.find("camera", "front")
    if cam is None:
        return
    lo = bases.min(axis=0) - REACH - 0.2
    hi = bases.max(axis=0) + REACH + 0.2
    lo[2] = max(lo[2], 0.0)
    fovy = math.radians(cam.fovy if cam.fovy is not None else 45.0)
    aspect = 4.0 / 3.0
    half_h = max((hi[2] - lo[2]) / 2, (hi[0] - lo[0]) / 2 / aspect)
    dist = half_h / math.tan(fovy / 2)
    cam.pos = ((lo[0] + hi[0]) / 2, -dist, (lo[2] + hi[2]) / 2)


@dataclass(frozen=True, eq=False)
class CompiledScene:
    """The compiled model and where each arm lives in it."""

    model: object  # mujoco.MjModel
    n_agents: int
    qpos_adr: np.ndarray  # (n, 2) qpos indices of (shoulder, elbow)
    dof_adr: np.ndarray  # (n, 2) dof indices
    actuator_id: np.ndarray  # (n, 2)
    M_index: np.ndarray  # (n, 2, 2) indices into MjData.M (sparse, lower CSR) of each arm's block
    mjcf_root: object

    def joint_name(self, agent: int, joint: int) -> str:
        """MJCF name of joint ``joint`` (0-based) of agent ``agent`` (0-based), e.g. 'arm1/shoulder'."""
        import mujoco

        jnt = int(self.model.dof_jntid[self.dof_adr[agent, joint]])
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, jnt) or f"joint {jnt}"

    def body_ids(self, name: str) -> np.ndarray:
        """Body ids (n,) of ``armN/<name>`` for every arm (-1 where an arm has none)."""
        import mujoco

        return np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"arm{i + 1}/{name}")
                         for i in range(self.n_agents)])


def compile_scene(scenario) -> CompiledScene:
    """Compose and compile the scenario's MJCF (ModelError if refused); find each arm's joints, motors, M block."""
    import mujoco

    root = compose(scenario)
    try:
        model = mujoco.MjModel.from_xml_string(root.to_xml_string(), assets=root.get_assets())
    except Exception as exc:
        raise ModelError(f"MuJoCo could not compile the scene: {exc}".replace("\n", " ")) from None
    n = scenario.network.n_agents
    jid = np.array([[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"arm{i + 1}/{j}")
                     for j in ("shoulder", "elbow")] for i in range(n)])
    aid = np.array([[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"arm{i + 1}/{j}")
                     for j in ("shoulder", "elbow")] for i in range(n)])
    if (jid < 0).any() or (aid < 0).any():
        raise ModelError("the arm model must name its joints and motors 'shoulder' and 'elbow'")
    check_drivable(model, jid, aid, max_torque=scenario.sim.max_torque)
    dof = model.jnt_dofadr[jid]
    return CompiledScene(model, n, model.jnt_qposadr[jid].astype(np.intp), dof.astype(np.intp), aid.astype(np.intp),
                         _block_index(model, dof), root)


def check_drivable(model, jid: np.ndarray, aid: np.ndarray, *, max_torque: float) -> None:
    """Refuse a scene the controller cannot drive as it assumes: every degree of freedom a hinge
    joint ``shoulder`` / ``elbow`` of an arm, each driven by its own motor whose torque is the
    control exactly (gear 1, no range that clips below ``max_torque`` [N m], the divergence
    threshold). ``jid``, ``aid``: (n, 2) joint and actuator ids. Raises :class:`ModelError`."""
    import mujoco

    def name(obj, i: int) -> str:
        return mujoco.mj_id2name(model, obj, int(i)) or f"#{int(i)}"

    J, A = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    controlled = set(jid.ravel().tolist())
    for j in range(model.njnt):  # a free, ball or slide joint, or a hinge no motor drives
        where = "the arm" if name(J, j).startswith("arm") else "the scene (model.scene)"
        if int(model.jnt_type[j]) != hinge:
            kind = {0: "free", 1: "ball", 2: "slide"}.get(int(model.jnt_type[j]), str(int(model.jnt_type[j])))
            raise ModelError(f"joint {name(J, j)!r} of {where} is a {kind} joint: the controller drives two hinge "
                             "joints per arm (shoulder, elbow) and nothing else")
        if j not in controlled:
            raise ModelError(f"joint {name(J, j)!r} of {where} is a hinge no motor of the controller drives: "
                             "an uncontrolled degree of freedom; every joint must be an arm's shoulder or elbow")
    for a, j in zip(aid.ravel(), jid.ravel()):
        what = f"motor {name(A, a)!r}"
        if (int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT) or int(model.actuator_trnid[a, 0]) != j):
            raise ModelError(f"{what} must drive the joint {name(J, j)!r} directly (a joint transmission)")
        if (int(model.actuator_dyntype[a]) != 0 or int(model.actuator_biastype[a]) != 0
                or model.actuator_gainprm[a, 0] != 1.0):
            raise ModelError(f"{what} must be a plain <motor> (torque = control): gain 1, no bias, no dynamics")
        gear = float(model.actuator_gear[a, 0])
        if gear == 0.0:
            raise ModelError(f"{what} has gear 0: it applies no torque, so the arm cannot be driven")
        if gear != 1.0:
            raise ModelError(f"{what} has gear {gear!r}: the controller sends joint torques and does not take a "
                             "gear into account yet; set gear=\"1\"")
        for limited, rng, kind in ((model.actuator_ctrllimited[a], model.actuator_ctrlrange[a], "ctrlrange"),
                                   (model.actuator_forcelimited[a], model.actuator_forcerange[a], "forcerange")):
            if limited and not (rng[0] <= -max_torque and rng[1] >= max_torque):
                raise ModelError(f"{what} has {kind} [{float(rng[0])!r}, {float(rng[1])!r}]: it would clip the controller's torques "
                                 f"silently; remove it or widen it to at least +-sim.max_torque = {max_torque!r} N m")
    limited = getattr(model, "jnt_actfrclimited", None)  # joint-side force limit (MuJoCo >= 3)
    if limited is not None:
        for j in jid.ravel():
            rng = model.jnt_actfrcrange[j]
            if limited[j] and not (rng[0] <= -max_torque and rng[1] >= max_torque):
                raise ModelError(f"joint {name(J, j)!r} has actuatorfrcrange [{float(rng[0])!r}, {float(rng[1])!r}]: it would clip "
                                 f"the controller's torques silently; remove it or widen it to +-{max_torque!r} N m")


def _block_index(model, dof: np.ndarray) -> np.ndarray:
    """Where M[r, c] of each arm's 2x2 block sits in MjData.M (lower-triangular CSR)."""
    def at(r: int, c: int) -> int:
        r, c = max(r, c), min(r, c)
        start = model.M_rowadr[r]
        cols = model.M_colind[start:start + model.M_rownnz[r]]
        hit = np.flatnonzero(cols == c)
        if len(hit) != 1:
            raise ModelError(f"inertia entry ({r}, {c}) missing from the sparse M: the arms must be independent chains")
        return int(start + hit[0])

    return np.array([[[at(d[r], d[c]) for c in range(2)] for r in range(2)] for d in dof], dtype=np.intp)
