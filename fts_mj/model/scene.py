"""Compose the scene: N copies of models/arm.xml attached to models/scene.xml with
dm_control.mjcf (names get the arm's prefix, ``arm1/shoulder``), on a grid in the x-z plane."""
from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fts_mj.errors import ModelError
from fts_mj.interrupts import deferred
from fts_mj.network.graph import grid_cell, grid_columns

def _models_dir() -> Path:
    """models/ of the repository (editable install, checkout), else the copy a wheel carries."""
    package = Path(__file__).resolve().parent.parent
    for candidate in (package.parent / "models", package / "models"):
        if (candidate / "arm.xml").exists():
            return candidate
    return package.parent / "models"


MODELS_DIR = _models_dir()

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


def base_positions(n: int, spacing: float, base_height: float, *, layout: str = "grid") -> np.ndarray:
    """(n, 3) arm base positions [m]. ``layout="grid"``: a near-square grid in the x-z plane,
    centred on x = 0, filled row by row in a snake (see graph.grid_cell), so that a ring's
    edges join neighbours. ``"row"``: one row along x at ``base_height`` (arms on a floor)."""
    if layout == "row":
        out = np.zeros((n, 3))
        out[:, 0] = (np.arange(n) - (n - 1) / 2) * spacing
        out[:, 2] = base_height
        return out
    cols = grid_columns(n)
    rows = math.ceil(n / cols)
    out = np.zeros((n, 3))
    for k in range(n):
        r, c = grid_cell(k, n)
        out[k] = ((c - (cols - 1) / 2) * spacing, 0.0, base_height + (rows - 1 - r) * spacing)
    return out


PACKAGE_PREFIX = ":"  # "dm_control:third_party/kinova/jaco_arm.xml" = a file inside an installed package


def arm_files(scenario) -> list[Path]:
    """The MJCF file of each agent's arm (``model.arm``: one file for all, or one per agent)."""
    arm = scenario.model.arm
    n = scenario.network.n_agents
    names = [arm] * n if isinstance(arm, str) else list(arm)
    if len(names) != n:
        raise ModelError(f"model.arm lists {len(names)} arms but network.n_agents = {n}: give one file for all "
                         "agents or one per agent")
    return [resolve_arm(a) for a in names]


def resolve_arm(name: str) -> Path:
    """``PACKAGE:PATH`` (a file inside an installed Python package, meshes beside it, e.g.
    ``dm_control:third_party/kinova/jaco_arm.xml``), else a path as :func:`model_path` finds it."""
    head, sep, rest = name.partition(PACKAGE_PREFIX)
    if sep and head.isidentifier() and len(head) > 1:  # not a Windows drive letter
        import importlib.util

        try:
            spec = importlib.util.find_spec(head)
        except (ImportError, ValueError):
            spec = None
        if spec is None or not spec.submodule_search_locations:
            raise ModelError(f"model.arm = {name!r}: no installed Python package {head!r} to look {rest!r} up in")
        path = Path(list(spec.submodule_search_locations)[0]) / rest
        if not path.is_file():
            raise ModelError(f"model.arm = {name!r}: package {head!r} has no file {rest!r} (looked at {str(path)!r})")
        return path
    return model_path(name)


def _check_file(path: Path) -> None:
    """ModelError, in one line, unless ``path`` is a non-empty regular file (MuJoCo's and
    dm_control's own words for the rest are "could not find decoder for resource ...")."""
    if not path.exists():
        raise ModelError(f"MJCF file {str(path)!r} does not exist (relative names are looked up in "
                         f"{str(MODELS_DIR)!r}, then in the working directory)")
    # dm_control's words for these are "could not find decoder for resource ..."
    if path.is_dir():
        raise ModelError(f"MJCF file {str(path)!r} is a folder, not an .xml file (an empty model.arm or model.scene "
                         f"names the models folder itself): give an MJCF file, e.g. model.arm = \"arm.xml\"")
    if not path.is_file():
        raise ModelError(f"MJCF file {str(path)!r} is not a regular file (a device or a pipe): give an MJCF .xml file")
    if path.stat().st_size == 0:
        raise ModelError(f"MJCF file {str(path)!r} is empty: give an MJCF .xml file with a <mujoco> model")


def _load(path: Path):
    from dm_control import mjcf

    _check_file(path)
    try:
        return mjcf.from_path(str(path))
    except Exception as exc:  # dm_control raises several types; keep MuJoCo's message
        raise ModelError(f"MJCF file {str(path)!r} could not be parsed: {exc}".replace("\n", " ")) from None


def _add_motors(arm) -> None:
    """An arm with no actuator at all (dm_control's Jaco) gets one plain motor per joint,
    ``motor_<joint>`` (torque = control, gear 1); joints that are not hinges are refused when
    the scene compiles. An arm with some actuators is left as it is: a joint it leaves
    undriven is an error then, not silently completed."""
    if arm.find_all("actuator"):
        return
    for j in arm.find_all("joint"):
        if j.name is None:
            raise ModelError(f"arm {arm.model!r} has an unnamed joint: name every joint so that its motor can be "
                             "named motor_<joint>")
        arm.actuator.add("motor", name=f"motor_{j.name}", joint=j)


def arm_reach(path: Path) -> float:
    """[m] An upper bound of how far any point of the arm in ``path`` gets from its base: the
    ``tip`` site's distance at q = 0 when the arm names one (the paper's arm: 1 m), else the
    longest chain of body offsets plus the largest geom's bounding radius."""
    import mujoco

    spec = _load_spec(path)  # MuJoCo's parser: no dm_control import on a run's path
    try:
        m = spec.compile()
    except Exception as exc:
        raise ModelError(f"MJCF file {str(path)!r} does not compile: {exc}".replace("\n", " ")) from None
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
    if tip >= 0:
        return float(np.linalg.norm(d.site_xpos[tip]))
    chain = np.zeros(m.nbody)
    for b in range(1, m.nbody):  # parents come before children
        chain[b] = chain[m.body_parentid[b]] + np.linalg.norm(m.body_pos[b])
    reach = 0.0
    for g in range(m.ngeom):
        b = m.geom_bodyid[g]
        if b > 0:
            reach = max(reach, chain[b] + np.linalg.norm(m.geom_pos[g]) + m.geom_rbound[g])
    return float(reach)


def agent_values(value, n: int) -> list[float]:
    """One number per agent from a scalar or a list of n (checked by the scenario)."""
    return [float(v) for v in value] if isinstance(value, (tuple, list)) else [float(value)] * n


def _add_payload(arm, mass: float) -> None:
    """A point mass ``mass`` [kg] at the arm's tool tip: the site named ``tip`` when the arm has
    one, else the origin of its last body. It is a welded child body with no geom, its own
    inertia negligible (1e-12 kg m^2: MuJoCo needs it positive), so it changes M by J^T m J."""
    tip = arm.find("site", "tip")
    body, pos = (tip.parent, tip.pos if tip.pos is not None else (0.0, 0.0, 0.0)) if tip is not None \
        else (arm.find_all("body")[-1], (0.0, 0.0, 0.0))
    b = body.add("body", name="payload", pos=pos)
    b.add("inertial", pos=(0.0, 0.0, 0.0), mass=mass, diaginertia=(1e-12, 1e-12, 1e-12))


@deferred()  # Ctrl-C inside MjSpec / mjcf calls comes out as a TypeError: held back to the end
def compose(scenario, *, nominal: bool = False):
    """The scene as an ``mjcf.RootElement`` (n_agents arms, camera framing them). With
    ``plant.payload`` set, each arm carries its point mass at the tip unless ``nominal``
    (the unperturbed arm the controller's nominal model is compiled from)."""
    cfg = scenario.model
    n = scenario.network.n_agents
    scene = _load(model_path(cfg.scene))
    files = arm_files(scenario)
    scene_spec = _load_spec(model_path(cfg.scene))
    for f in dict.fromkeys(files):
        _load(f)  # fail before composing anything
        _merge_options(scene_spec, _load_spec(f), f)  # the refusal every run gives (dm_control raises a ValueError)
    bases = base_positions(n, cfg.spacing, cfg.base_height, layout=cfg.layout)
    for i in range(n):
        arm = _load(files[i])
        arm.model = f"arm{i + 1}"
        _add_motors(arm)
        link = arm.find("material", "link")
        if link is not None:
            link.rgba = (*arm_color(i), 1.0)
        else:  # an arm from elsewhere (the Jaco): its dark materials take the arm's colour
            for mat in arm.find_all("material"):
                rgba = mat.rgba if mat.rgba is not None else (1.0, 1.0, 1.0, 1.0)
                if float(np.mean(rgba[:3])) < 0.5:
                    mat.rgba = (*arm_color(i), float(rgba[3]))
        payload = agent_values(scenario.plant.payload, n)[i]
        if payload > 0 and not nominal:
            _add_payload(arm, payload)
        site = scene.worldbody.add("site", name=f"mount{i + 1}", pos=bases[i], group=4)
        site.attach(arm)
    scene.option.timestep = scenario.sim.dt
    if scenario.plant.gravity != "physical":
        scene.option.gravity = (0.0, 0.0, 0.0)
    _frame_camera(scene, bases, max(arm_reach(f) for f in dict.fromkeys(files)))
    return scene


def _frame_camera(scene, bases: np.ndarray, reach: float) -> None:
    cam = scene.find("camera", "front")
    if cam is None:
        return
    cam.pos = _camera_position(cam.fovy, bases, reach)


def _camera_position(fovy_deg, bases: np.ndarray, reach: float) -> tuple[float, float, float]:
    """Where the front camera (field of view ``fovy_deg`` [deg], None = 45) frames every arm [m]."""
    lo = bases.min(axis=0) - reach - 0.2
    hi = bases.max(axis=0) + reach + 0.2
    lo[2] = max(lo[2], 0.0)
    fovy = math.radians(fovy_deg if fovy_deg is not None else 45.0)
    aspect = 4.0 / 3.0
    half_h = max((hi[2] - lo[2]) / 2, (hi[0] - lo[0]) / 2 / aspect)
    dist = half_h / math.tan(fovy / 2)
    return ((lo[0] + hi[0]) / 2, -dist, (lo[2] + hi[2]) / 2)


def _load_spec(path: Path):
    """``path`` parsed by MuJoCo's own MJCF parser into an ``MjSpec``; ModelError if it cannot be."""
    import mujoco

    _check_file(path)
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        raise ModelError(f"MJCF file {str(path)!r} could not be parsed: {exc}".replace("\n", " ")) from None


_SCENE_SET = ("disableflags", "enableflags", "timestep", "gravity")  # set by the scene and the scenario
# <option> attributes whose numbers are MuJoCo enums: named in the messages (RK4, not 1)
_ENUMS = {"integrator": "mjtIntegrator", "cone": "mjtCone", "jacobian": "mjtJacobian", "solver": "mjtSolver"}


def _option_text(name: str, value) -> str:
    import mujoco

    enum = _ENUMS.get(name)
    if enum is not None:
        with contextlib.suppress(ValueError, AttributeError):
            return getattr(mujoco, enum)(int(value)).name.split("_", 1)[-1]
    return str(np.asarray(value).tolist())


def _merge_options(spec, arm, arm_file) -> None:
    """Refuse, in one line, an arm file whose <option> attributes differ from the scene's
    (``spec``): the scene keeps its own value, so accepting them would silently run another
    integrator, solver or gravity than the file asks for. Gravity counts when the arm file sets
    one (it differs from MuJoCo's default) other than the scene's; the timestep is the
    scenario's ``sim.dt`` and the flags are merged, as dm_control's compose merges them.
    :func:`compose` (export-model) and :func:`compose_spec` (every run) both check here."""
    import mujoco

    default_gravity = np.asarray(mujoco.MjSpec().option.gravity)
    for name in dir(spec.option):
        if name.startswith("_") or name in _SCENE_SET and name != "gravity" or callable(getattr(spec.option, name)):
            continue
        a, sc = np.asarray(getattr(arm.option, name)), np.asarray(getattr(spec.option, name))
        if name == "gravity" and np.array_equal(a, default_gravity):
            continue  # the arm file leaves gravity to the scene
        if not np.array_equal(a, sc):
            raise ModelError(f"arm file {arm_file}: <option {name}=...> is {_option_text(name, a)} but the scene's is "
                             f"{_option_text(name, sc)}: conflicting options; remove it from the arm file (the scene "
                             "sets the integrator, solver and gravity for every arm; plant.gravity turns gravity off)")


@deferred()  # Ctrl-C inside MjSpec / mjcf calls comes out as a TypeError: held back to the end
def compose_spec(scenario, *, nominal: bool = False):
    """The scene of :func:`compose` built with MuJoCo's ``MjSpec`` instead of dm_control.mjcf:
    each arm file parsed once (in C), copied per agent, recoloured, given its motors and
    payload, and attached under a body ``armN/`` at its base with the prefix ``armN/``. The
    compiled model has the same numbers as :func:`compose`'s (tests/test_scene_speed.py
    compares every array); it takes milliseconds an arm where dm_control takes tens (and its
    attach grows with the arms already attached), so 1024 arms compose in about two seconds."""
    cfg = scenario.model
    n = scenario.network.n_agents
    spec = _load_spec(model_path(cfg.scene))
    files = arm_files(scenario)
    parsed = {f: _load_spec(f) for f in dict.fromkeys(files)}  # fail before composing anything
    bases = base_positions(n, cfg.spacing, cfg.base_height, layout=cfg.layout)
    payloads = agent_values(scenario.plant.payload, n)
    # MjSpec's attach costs time in proportion to what the target already holds: N arms
    # attached to one spec cost O(N^2) (45 s for 1024). Groups of ~sqrt(N) arms, each composed
    # in a spec of its own and then attached whole, cost O(N^1.5) (2 s); the compiled model,
    # names and order included, is the same (tests/test_scene_speed.py)
    size = max(16, math.ceil(math.sqrt(n)))
    with _quiet_empty_prefix():
        for g0 in range(0, n, size):
            group = spec if size >= n else _empty_spec()
            for i in range(g0, min(n, g0 + size)):
                _attach_arm(group, parsed[files[i]].copy(), files[i], i, bases[i], payloads[i], nominal)
            if group is not spec:
                spec.attach(group, prefix="", frame=spec.worldbody.add_frame())
    for f, arm in parsed.items():  # an arm's <option><flag .../> applies to the scene (as dm_control merges it)
        spec.option.disableflags |= arm.option.disableflags
        spec.option.enableflags |= arm.option.enableflags
        _merge_options(spec, arm, f)
    spec.option.timestep = scenario.sim.dt
    if scenario.plant.gravity != "physical":
        spec.option.gravity = [0.0, 0.0, 0.0]
    cam = spec.camera("front")
    if cam is not None:
        cam.pos = _camera_position(cam.fovy, bases, max(arm_reach(f) for f in dict.fromkeys(files)))
    return spec


def compile_spec(spec):
    """``spec.compile()`` (the scene of :func:`compose_spec`) as an ``MjModel``; ModelError if
    MuJoCo refuses it."""
    try:
        with _quiet_empty_prefix():
            return spec.compile()
    except Exception as exc:
        raise ModelError(f"MuJoCo could not compile the scene: {exc}".replace("\n", " ")) from None


def _empty_spec():
    import mujoco

    return mujoco.MjSpec()


@contextlib.contextmanager
def _quiet_empty_prefix():
    """Attaching a group with the prefix "" makes MuJoCo warn (through its handler and as a
    Python warning) that the spec may not save to XML correctly; it is compiled, never saved."""
    import warnings

    import mujoco

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Attaching a spec with an empty prefix")
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _attach_arm(spec, arm, path, i: int, base, payload: float, nominal: bool) -> None:
    """Agent i's arm (an ``MjSpec`` copy of ``path``): motors, colour, payload; then its mount
    site and its body ``arm<i+1>/`` at ``base`` [m] in ``spec``, the arm attached under it."""
    _spec_motors(arm, path)
    link = arm.material("link")
    if link is not None:
        link.rgba = [*arm_color(i), 1.0]
    else:  # an arm from elsewhere (the Jaco): its dark materials take the arm's colour
        for mat in arm.materials:
            if float(np.mean(mat.rgba[:3])) < 0.5:
                mat.rgba = [*arm_color(i), float(mat.rgba[3])]
    if payload > 0 and not nominal:
        _spec_payload(arm, payload)
    spec.worldbody.add_site(name=f"mount{i + 1}", pos=base, group=4)
    frame = spec.worldbody.add_body(name=f"arm{i + 1}/", pos=base).add_frame()
    spec.attach(arm, prefix=f"arm{i + 1}/", frame=frame)


def _spec_motors(arm, path) -> None:
    """:func:`_add_motors` on an ``MjSpec``: one motor per joint when the arm has none."""
    import mujoco

    if arm.actuators:
        return
    for j in arm.joints:
        if not j.name:
            raise ModelError(f"arm {str(path)!r} has an unnamed joint: name every joint so that its motor can be "
                             "named motor_<joint>")
        arm.add_actuator(name=f"motor_{j.name}", target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)


def _spec_payload(arm, mass: float) -> None:
    """:func:`_add_payload` on an ``MjSpec``: a point mass at site ``tip``, else the last body."""
    tip = arm.site("tip")
    if tip is not None:
        body, pos = tip.parent, list(tip.pos)
    else:
        body, pos = arm.bodies[-1], [0.0, 0.0, 0.0]
    body.add_body(name="payload", pos=pos, mass=mass, ipos=[0.0, 0.0, 0.0], inertia=[1e-12, 1e-12, 1e-12],
                  explicitinertial=True)


@dataclass(frozen=True, eq=False)
class ArmLayout:
    """Where each agent's arm lives in a compiled model, read from the model itself.

    An agent's controlled joints are the joints of the subtree under its attachment frame
    (body ``armN/``), in kinematic order (MuJoCo numbers joints depth-first), each driven by
    exactly one motor. Every array is (n_agents, dof)."""

    joints: tuple[tuple[str, ...], ...]  # full names, e.g. ("arm1/shoulder", "arm1/elbow")
    joint_id: np.ndarray  # (n, dof) joint ids
    qpos_adr: np.ndarray  # (n, dof) qpos indices
    dof_adr: np.ndarray  # (n, dof) dof (qvel) indices
    actuator_id: np.ndarray  # (n, dof) the motor driving each joint
    gear: np.ndarray  # (n, dof) motor gear: joint torque = gear * ctrl
    root_body: np.ndarray  # (n,) body id of each arm's attachment frame ``armN/``

    @property
    def n_agents(self) -> int:
        """Number of arms."""
        return len(self.joints)

    @property
    def dof(self) -> int:
        """Controlled joints per arm (the same for every arm of a team)."""
        return self.qpos_adr.shape[1]

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Agent 1's joint names without the ``arm1/`` prefix (labels of figures and columns)."""
        return tuple(j.split("/", 1)[1] for j in self.joints[0])


def arm_layout(model, n_agents: int, *, arms: list | None = None) -> ArmLayout:
    """Read the :class:`ArmLayout` of the ``n_agents`` arms of a compiled scene; ``arms``
    (the files, for messages) names what a mixed-dof team is made of. Raises
    :class:`ModelError` naming the first joint no motor drives, a joint driven twice, or a
    team whose arms differ in dof."""
    import mujoco

    J, A, B = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_BODY
    roots = np.array([mujoco.mj_name2id(model, B, f"arm{i + 1}/") for i in range(n_agents)])
    if (roots < 0).any():
        raise ModelError("the scene has no attachment frame 'armN/' per agent: compose it with fts_mj.model.scene.compose")
    # which arm's subtree each body belongs to (parents have lower ids than children)
    owner = np.full(model.nbody, -1)
    for i, r in enumerate(roots):
        owner[r] = i
    for b in range(1, model.nbody):
        if owner[b] < 0:
            owner[b] = owner[model.body_parentid[b]]
    drives: dict[int, list[int]] = {}
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            drives.setdefault(int(model.actuator_trnid[a, 0]), []).append(a)
    joints, aids = [[] for _ in range(n_agents)], [[] for _ in range(n_agents)]
    for j in range(model.njnt):
        i = owner[model.jnt_bodyid[j]]
        if i < 0:
            continue  # a joint of the scene itself: check_drivable refuses it
        joints[i].append(j)
        motors = drives.get(j, [])
        if len(motors) > 1:
            names = ", ".join(repr(mujoco.mj_id2name(model, A, a)) for a in motors)
            raise ModelError(f"joint {mujoco.mj_id2name(model, J, j)!r} is driven by {len(motors)} motors ({names}): "
                             "the controller sends one torque per joint")
        aids[i].append(motors[0] if motors else -1)
    dofs = [len(js) for js in joints]
    if len(set(dofs)) > 1:
        what = [str(a) for a in arms] if arms is not None else [f"arm{i + 1}" for i in range(n_agents)]
        found = ", ".join(f"{w}: {d}" for w, d in zip(what, dofs))
        raise ModelError(f"model.arm: every agent's arm needs the same number of joints (the law compares x_i - x_j), "
                         f"found {found}")
    if dofs[0] == 0:
        raise ModelError("model.arm: the arm has no joint to control")
    jid = np.array(joints, dtype=np.intp)
    aid = np.array(aids, dtype=np.intp)
    names = tuple(tuple(mujoco.mj_id2name(model, J, int(j)) or f"#{int(j)}" for j in row) for row in jid)
    gear = np.where(aid >= 0, model.actuator_gear[np.maximum(aid, 0), 0], 0.0)
    return ArmLayout(names, jid, model.jnt_qposadr[jid].astype(np.intp), model.jnt_dofadr[jid].astype(np.intp),
                     aid, gear, roots.astype(np.intp))


@dataclass(frozen=True, eq=False)
class CompiledScene:
    """The compiled model and where each arm lives in it (:class:`ArmLayout`)."""

    model: object  # mujoco.MjModel
    n_agents: int
    layout: ArmLayout
    M_index: np.ndarray  # (n, dof, dof) indices into MjData.M (sparse, lower CSR) of each arm's block
    mjcf_root: object  # the mujoco.MjSpec it was compiled from (compose_spec)
    arm_files: tuple  # (n,) the MJCF file of each agent's arm

    qpos_adr = property(lambda self: self.layout.qpos_adr)  # (n, dof)
    dof_adr = property(lambda self: self.layout.dof_adr)  # (n, dof)
    actuator_id = property(lambda self: self.layout.actuator_id)  # (n, dof)
    gear = property(lambda self: self.layout.gear)  # (n, dof)
    dof = property(lambda self: self.layout.dof)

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


# compiled scenes kept for reuse by scene_inputs (None: off); a sweep's worker turns it on
_KEPT: dict | None = None
_KEEP_AT_MOST = 8


def keep_scenes() -> None:
    """From now on in this process, :func:`compile_scene` keeps the last few scenes it compiled
    and returns the kept one for a scenario with the same :func:`scene_inputs` (a sweep's worker
    composes and compiles each distinct scene once). The model is shared, never written after
    its compile; each plant makes its own MjData."""
    global _KEPT
    if _KEPT is None:
        _KEPT = {}


def scene_inputs(scenario, *, nominal: bool = False) -> str:
    """Everything :func:`compile_scene` reads, as one string: the scenario's ``[model]`` and
    ``[plant]`` sections, ``network.n_agents``, ``actuator.torque_limit``, ``sim.dt`` and
    ``sim.max_torque``, ``nominal``, and each file the MJCF reads (path, size, modification
    time): the scene's and arms' files, what they include and the assets they load
    (:func:`~fts_mj.model.mjcf_files.mjcf_files`)."""
    import os
    from dataclasses import asdict

    from fts_mj.model.mjcf_files import mjcf_files

    mains = [model_path(scenario.model.scene), *dict.fromkeys(arm_files(scenario))]
    files = list(dict.fromkeys(f for m in mains for f in mjcf_files(m)))
    stamps = []
    for f in files:
        st = os.stat(f)
        stamps.append((str(f), st.st_size, st.st_mtime_ns))
    return repr((asdict(scenario.model), asdict(scenario.plant), scenario.network.n_agents,
                 scenario.actuator.torque_limit, scenario.sim.dt, scenario.sim.max_torque, nominal, stamps))


def compile_scene(scenario, *, nominal: bool = False) -> CompiledScene:
    """The scenario's :class:`CompiledScene` (:func:`build_scene`), or, after
    :func:`keep_scenes`, the kept one of a scenario with the same :func:`scene_inputs`."""
    if _KEPT is None:
        return build_scene(scenario, nominal=nominal)
    key = scene_inputs(scenario, nominal=nominal)
    scene = _KEPT.pop(key, None) or build_scene(scenario, nominal=nominal)
    _KEPT[key] = scene  # the most recent last: the oldest goes first
    while len(_KEPT) > _KEEP_AT_MOST:
        del _KEPT[next(iter(_KEPT))]
    return scene


@deferred()  # Ctrl-C inside MjSpec / mjcf calls comes out as a TypeError: held back to the end
def build_scene(scenario, *, nominal: bool = False) -> CompiledScene:
    """Compose and compile the scenario's scene, read each arm's layout and check that the
    controller can drive it (:func:`check_drivable`). Raises :class:`ModelError`.

    Then the plant's perturbations are written into the compiled model (after the check,
    which refuses only ranges the MJCF itself sets): ``actuator.torque_limit`` as each motor's
    forcerange (the limit divided by |gear|: the limit is on the joint torque), and, unless
    ``nominal``, ``plant.mass_scale`` (link masses and inertias), ``plant.joint_damping`` and
    ``plant.frictionloss`` (added to every arm joint); ``plant.payload`` is composed in."""
    import mujoco

    root = compose_spec(scenario, nominal=nominal)
    model = compile_spec(root)
    n = scenario.network.n_agents
    files = tuple(arm_files(scenario))
    layout = arm_layout(model, n, arms=[scenario.model.arm] * n if isinstance(scenario.model.arm, str)
                        else list(scenario.model.arm))
    check_drivable(model, layout, max_torque=scenario.sim.max_torque)
    _perturb(model, layout, scenario, nominal=nominal)
    return CompiledScene(model, n, layout, _block_index(model, layout.dof_adr), root, files)


def torque_limits(scenario, dof: int) -> np.ndarray | None:
    """``actuator.torque_limit`` as (dof,) [N m], or None when "off"; a list of another length
    than dof raises :class:`ModelError`."""
    lim = scenario.actuator.torque_limit
    if lim is None:
        return None
    arr = np.array(lim, dtype=float).reshape(-1)
    if arr.size == 1:
        return np.full(dof, arr[0])
    if arr.size != dof:
        raise ModelError(f"actuator.torque_limit lists {arr.size} values but the arm has {dof} joints: give one "
                         "value for all joints, or one per joint")
    return arr


def _perturb(model, layout: ArmLayout, scenario, *, nominal: bool) -> None:
    """Write the torque limit and (unless nominal) the plant's model error into ``model``."""
    import mujoco

    lim = torque_limits(scenario, layout.dof)
    if lim is not None:
        for i in range(layout.n_agents):
            for c in range(layout.dof):
                a = layout.actuator_id[i, c]
                g = abs(float(layout.gear[i, c]))
                model.actuator_forcelimited[a] = 1
                model.actuator_forcerange[a] = (-lim[c] / g, lim[c] / g)
    if nominal:
        return
    p = scenario.plant
    dofs = layout.dof_adr.ravel()
    model.dof_damping[dofs] += p.joint_damping
    model.dof_frictionloss[dofs] += p.frictionloss
    if p.mass_scale != 1.0:
        owner = np.zeros(model.nbody, dtype=bool)
        owner[layout.root_body] = True
        for b in range(1, model.nbody):
            owner[b] = owner[b] or owner[model.body_parentid[b]]
        payload = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"arm{i + 1}/payload")
                   for i in range(layout.n_agents)]
        owner[[b for b in payload if b >= 0]] = False  # the payload is a given mass, not a link
        model.body_mass[owner] *= p.mass_scale
        model.body_inertia[owner] *= p.mass_scale
        mujoco.mj_setConst(model, mujoco.MjData(model))


def check_drivable(model, layout: ArmLayout, *, max_torque: float) -> None:
    """Refuse a scene the controller cannot drive as it assumes: every degree of freedom a hinge
    joint of an arm, each driven by its own plain motor (torque = gear * control, gear != 0),
    with no range that clips below ``max_torque`` [N m], the divergence threshold: the
    controller does not model torque limits, so a clipping range would change the law
    silently. Raises :class:`ModelError` naming the joint or motor."""
    import mujoco

    def name(obj, i: int) -> str:
        return mujoco.mj_id2name(model, obj, int(i)) or f"#{int(i)}"

    J, A = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    jid, aid = layout.joint_id, layout.actuator_id
    controlled = {int(j) for j, a in zip(jid.ravel(), aid.ravel()) if a >= 0}
    for j in range(model.njnt):  # a free, ball or slide joint, or a hinge no motor drives
        where = "the arm" if name(J, j).startswith("arm") else "the scene (model.scene)"
        if int(model.jnt_type[j]) != hinge:
            kind = {0: "free", 1: "ball", 2: "slide"}.get(int(model.jnt_type[j]), str(int(model.jnt_type[j])))
            raise ModelError(f"joint {name(J, j)!r} of {where} is a {kind} joint: the controller drives the hinge "
                             "joints of each arm and nothing else")
        if j not in controlled:
            raise ModelError(f"joint {name(J, j)!r} of {where} is a hinge no motor of the controller drives: "
                             "an uncontrolled degree of freedom; give every joint of an arm a <motor> (or none at "
                             "all: then one is added per joint)")
    for a, j in zip(aid.ravel(), jid.ravel()):
        what = f"motor {name(A, a)!r}"
        if (int(model.actuator_dyntype[a]) != 0 or int(model.actuator_biastype[a]) != 0
                or model.actuator_gainprm[a, 0] != 1.0):
            raise ModelError(f"{what} must be a plain <motor> (torque = gear * control): gain 1, no bias, no dynamics")
        gear = float(model.actuator_gear[a, 0])
        if gear == 0.0:
            raise ModelError(f"{what} has gear 0: it applies no torque, so the arm cannot be driven")
        for limited, rng, kind, scale in ((model.actuator_ctrllimited[a], model.actuator_ctrlrange[a], "ctrlrange", abs(gear)),
                                          (model.actuator_forcelimited[a], model.actuator_forcerange[a], "forcerange", 1.0)):
            # ctrl = tau / gear: a ctrlrange clips the torque at gear times its bounds
            if limited and not (rng[0] * scale <= -max_torque and rng[1] * scale >= max_torque):
                raise ModelError(f"{what} has {kind} [{float(rng[0])!r}, {float(rng[1])!r}]: it would clip the controller's torques "
                                 f"silently; remove it or widen it to at least +-sim.max_torque = {max_torque!r} N m"
                                 + (f" (divided by the gear {gear!r})" if kind == "ctrlrange" and gear != 1.0 else ""))
    limited = getattr(model, "jnt_actfrclimited", None)  # joint-side force limit (MuJoCo >= 3)
    if limited is not None:
        for j in jid.ravel():
            rng = model.jnt_actfrcrange[j]
            if limited[j] and not (rng[0] <= -max_torque and rng[1] >= max_torque):
                raise ModelError(f"joint {name(J, j)!r} has actuatorfrcrange [{float(rng[0])!r}, {float(rng[1])!r}]: it would clip "
                                 f"the controller's torques silently; remove it or widen it to +-{max_torque!r} N m")


def _block_index(model, dof: np.ndarray) -> np.ndarray:
    """Where M[r, c] of each arm's dof x dof block sits in MjData.M (lower-triangular CSR);
    ``dof`` (n, dof) dof indices -> (n, dof, dof)."""
    def at(r: int, c: int) -> int:
        r, c = max(r, c), min(r, c)
        start = model.M_rowadr[r]
        cols = model.M_colind[start:start + model.M_rownnz[r]]
        hit = np.flatnonzero(cols == c)
        if len(hit) != 1:
            raise ModelError(f"inertia entry ({r}, {c}) missing from the sparse M: the arms must be independent chains")
        return int(start + hit[0])

    k = dof.shape[1]
    return np.array([[[at(d[r], d[c]) for c in range(k)] for r in range(k)] for d in dof], dtype=np.intp)
