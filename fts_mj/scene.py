"""Compose the scene: N copies of models/arm.xml attached to models/scene.xml with
dm_control.mjcf (names get the arm's prefix, ``arm1/shoulder``), on a grid in the x-z plane."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ModelError
from .graph import grid_cell, grid_columns

def _models_dir() -> Path:
    """models/ of the repository (editable install, checkout), else the copy a wheel carries."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "models", here / "models"):
        if (candidate / "arm.xml").exists():
            return candidate
    return here.parent / "models"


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

    def body_ids(self, name: str) -> np.ndarray:
        import mujoco

        return np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"arm{i + 1}/{name}")
                         for i in range(self.n_agents)])


def compile_scene(scenario) -> CompiledScene:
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
    dof = model.jnt_dofadr[jid]
    return CompiledScene(model, n, model.jnt_qposadr[jid].astype(np.intp), dof.astype(np.intp), aid.astype(np.intp),
                         _block_index(model, dof), root)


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
