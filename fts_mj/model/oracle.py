"""An independent oracle for M, C x' and G: Pinocchio loading the same MJCF as MuJoCo.

Pinocchio's rigid-body algorithms share no code with MuJoCo: CRBA gives M, RNEA with zero
acceleration (``nonLinearEffects``) gives C x' + G, ``computeGeneralizedGravity`` gives G.
Two things had to be faced (checked with pin 4.1):

- Pinocchio keeps its own gravity (9.81); MuJoCo's ``opt.gravity`` is copied in.
- Its MJCF parser reads only the FIRST body under ``<worldbody>``: a four-arm scene loads
  as one arm. :func:`pinocchio_xml` therefore wraps the world's bodies in a single fixed
  body at the origin, which changes no kinematics (the attachment frames ``arm1/`` with
  their ``pos`` and the bodies' own frames are parsed as given).

- Its parser does not compute inertias from mesh geoms (the Jaco's bodies have none of
  their own), so for any scene with a mesh :func:`compiled_mjcf` writes the compiled
  model's bodies, joints and inertials (MuJoCo's ``body_*`` / ``jnt_*`` arrays) as plain
  MJCF without geoms, and Pinocchio runs its own CRBA / RNEA on that.
- MuJoCo adds ``armature`` to M's diagonal; Pinocchio's CRBA does not: it is added here.

Joints are mapped by name (``shoulder``/``elbow`` of one arm, the scene's ArmLayout
``arm1/joint_1``... of a scenario).
"""
from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

from fts_mj.errors import ModelError
from fts_mj.model.plant import paper_gravity

WRAPPER = "pinocchio_world"  # name of the fixed body that holds the world's bodies


def pinocchio_xml(xml: str) -> str:
    """The MJCF text with every top-level body moved into one fixed body (see module doc)."""
    root = ET.fromstring(xml)
    world = root.find("worldbody")
    if world is None:
        raise ModelError("the MJCF has no <worldbody>")
    bodies = world.findall("body")
    if len(bodies) <= 1:
        return xml
    wrapper = ET.SubElement(world, "body", name=WRAPPER)
    for b in bodies:
        world.remove(b)
        wrapper.append(b)
    return ET.tostring(root, encoding="unicode")


def load_pinocchio(xml: str):
    """A ``pinocchio.Model`` from MJCF text (written to a temporary file: the parser takes paths)."""
    import pinocchio

    fd, path = tempfile.mkstemp(suffix=".xml", prefix="fts_mj_pin_")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(pinocchio_xml(xml))
        return pinocchio.buildModelFromMJCF(path)
    except Exception as exc:  # pinocchio raises RuntimeError / ValueError with a message
        raise ModelError(f"Pinocchio could not load the MJCF: {exc}".replace("\n", " ")) from None
    finally:
        os.unlink(path)


def compiled_mjcf(model) -> str:
    """MJCF text of a compiled ``mujoco.MjModel``'s kinematic tree: every body with its pos and
    quat relative to its parent, its compiled inertial (pos, quat, mass, diagonal inertia) and
    its hinge / slide joints; no geoms, no actuators. What Pinocchio needs, whatever the
    source file's meshes and defaults were."""
    import mujoco

    def f(v) -> str:
        return " ".join(repr(float(x)) for x in np.ravel(v))

    root = ET.Element("mujoco", model="fts_mj_compiled")
    ET.SubElement(root, "compiler", angle="radian")
    world = ET.SubElement(root, "worldbody")
    elems = {0: world}
    for b in range(1, model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        el = ET.SubElement(elems[int(model.body_parentid[b])], "body", name=name, pos=f(model.body_pos[b]),
                           quat=f(model.body_quat[b]))
        mass = float(model.body_mass[b])
        if mass > 0:
            ET.SubElement(el, "inertial", pos=f(model.body_ipos[b]), quat=f(model.body_iquat[b]),
                          mass=repr(mass), diaginertia=f(np.maximum(model.body_inertia[b], 0.0)))
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            kind = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}.get(
                int(model.jnt_type[j]))
            if kind is None:
                raise ModelError(f"joint {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)!r}: the oracle "
                                 "handles hinge and slide joints")
            ET.SubElement(el, "joint", name=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}",
                          type=kind, pos=f(model.jnt_pos[j]), axis=f(model.jnt_axis[j]))
        elems[b] = el
    return ET.tostring(root, encoding="unicode")


class PinocchioArms:
    """Per-arm blocks of M, C x' and G from Pinocchio, for states (N, dof).

    ``joint_names`` is (N, dof): each arm's controlled joint names, in order.
    ``armature`` (N, dof) [kg m^2] is added to M's diagonal, as MuJoCo does.
    ``gravity`` is the world gravity vector (3,) to use (MuJoCo's ``opt.gravity``);
    ``paper`` (a ``[paper_model]`` section) adds the printed G, as the MuJoCo plant does
    when ``plant.gravity = 'paper'``.
    """

    def __init__(self, model, joint_names, gravity, *, paper=None, armature=None):
        import pinocchio

        self._pin = pinocchio
        self.model = model
        self.model.gravity.linear = np.asarray(gravity, dtype=float)
        self.data = model.createData()
        self.paper = paper
        names = list(model.names)
        try:
            jid = np.array([[names.index(j) for j in pair] for pair in joint_names])
        except ValueError:
            missing = [j for pair in joint_names for j in pair if j not in names]
            raise ModelError(f"Pinocchio's model has no joint {missing[0]!r}; it has {names[1:]}") from None
        self.iq = np.array([[model.idx_qs[int(j)] for j in row] for row in jid])
        self.iv = np.array([[model.idx_vs[int(j)] for j in row] for row in jid])
        self.n_agents = len(jid)
        self.armature = None if armature is None else np.asarray(armature, dtype=float)

    def terms(self, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M (N, dof, dof) (armature included), C x' (N, dof), G (N, dof) at one state
        ``x``, ``xd`` (N, dof) [rad], [rad/s] of every arm."""
        pin, m, d = self._pin, self.model, self.data
        q = np.zeros(m.nq)
        v = np.zeros(m.nv)
        q[self.iq] = x
        v[self.iv] = xd
        Mf = pin.crba(m, d, q).copy()
        Mf = np.triu(Mf) + np.triu(Mf, 1).T  # CRBA fills the upper triangle only
        nle = pin.nonLinearEffects(m, d, q, v).copy()
        G = pin.computeGeneralizedGravity(m, d, q).copy()
        M = Mf[self.iv[:, :, None], self.iv[:, None, :]]
        Cqd = nle[self.iv] - G[self.iv]
        G = G[self.iv]
        if self.armature is not None:
            M = M + self.armature[:, :, None] * np.eye(M.shape[-1])
        if self.paper is not None:
            G = G + paper_gravity(np.asarray(x), self.paper.a4, self.paper.a5, self.paper.g)
        return M, Cqd, G


def oracle_for_arm(path) -> PinocchioArms:
    """One arm from its own MJCF file (joints ``shoulder``, ``elbow``; its own gravity)."""
    import mujoco

    text = open(path).read()
    mj = mujoco.MjModel.from_xml_path(str(path))
    return PinocchioArms(load_pinocchio(text), [("shoulder", "elbow")], mj.opt.gravity)


def oracle_for_scenario(scenario, scene=None) -> PinocchioArms:
    """The scenario's N-arm scene, exported by ``fts_mj.model.scene.compose`` (names ``armI/...``).

    Gravity is the compiled scene's ``opt.gravity`` (zero unless plant.gravity is
    'physical'); with plant.gravity = 'paper' the printed G is added, as in the MuJoCo plant.
    """
    from fts_mj.model.scene import compile_scene, compose

    scene = scene or compile_scene(scenario)
    m = scene.model
    if (m.geom_type == 7).any():  # mjGEOM_MESH: Pinocchio cannot take inertias from meshes
        xml = compiled_mjcf(m)
    else:  # the composed MJCF itself: Pinocchio parses the inertials and frames as written
        xml = compose(scenario).to_xml_string()
    names = [list(row) for row in scene.layout.joints]
    paper = scenario.paper_model if scenario.plant.gravity == "paper" else None
    return PinocchioArms(load_pinocchio(xml), names, m.opt.gravity, paper=paper,
                         armature=m.dof_armature[scene.dof_adr])
