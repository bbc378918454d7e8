"""A finished run as a Rerun recording (.rrd): the viewer scrubs through it (``fts-mj export rerun``).

Like a video frame, a recording is a replay, never a simulation step: the logged joint angles
go into an MjData of the run's scene, ``mj_kinematics`` gives every body's world transform,
and the recording holds, on the timeline ``t`` (the run's logged times):

* ``world/arm_i/<body>``: each arm's bodies, their geoms drawn once as primitives (box,
  capsule, cylinder, sphere, ellipsoid) or as the model's mesh;
* ``world/ghost_i/<body>``: the leader's pose x0(t) on every arm, translucent (the video's ghost);
* ``network/link_j-i``: each link of G as a line from sender j (0 the leader) to receiver i,
  coloured by its state, with ``state`` (a scalar: 3 delivering, 2 holding, 1 resting, 0 lost),
  ``age`` [s] of the data in use (runs that log ages) and a text entry at each change of state;
* ``errors/position/arm_i`` ‖x_i − x0‖ [rad], ``errors/velocity/arm_i`` ‖ẋ_i − ẋ0‖ [rad/s],
  ``torque/arm_i/<joint>`` [N m].

A link's state at a logged row: *delivering* (a new message arrived, ``delivered``),
*holding* (none arrived, older data in use: a finite ``age``), *resting* (nothing in use, the
global schedule is in a rest, ``schedule_up`` false), *lost* (nothing in use while the global
schedule communicates: a lost message, a delay not yet over, or the link's own rest).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fts_mj.errors import FtsMjError

STATES = ("lost", "resting", "holding", "delivering")  # the state scalar's codes 0..3
STATE_RGBA = {"lost": (220, 40, 40, 255), "resting": (140, 140, 148, 255), "holding": (40, 115, 240, 255),
              "delivering": (255, 184, 0, 255)}  # delivering and holding as the video draws them
GHOST_ALPHA = 77  # of 255: the video's ghost (render.GHOST_RGBA)


class RecordingError(FtsMjError):
    """The recording cannot be written (rerun-sdk missing)."""


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise RecordingError("fts-mj export rerun needs the official Rerun SDK: pip install 'fts-mj[rerun]' "
                             "(rerun-sdk)") from None
    return rr


def link_states(traj) -> np.ndarray:
    """(rows, E) int8: each link of G's state code at each logged row (``STATES``)."""
    delivered = np.asarray(traj.delivered, dtype=bool)
    rows, n_links = delivered.shape
    held = np.zeros_like(delivered) if traj.age is None else np.isfinite(np.asarray(traj.age)[:, :, 0])
    up = np.ones(rows, dtype=bool) if traj.schedule_up is None else np.asarray(traj.schedule_up, dtype=bool)
    state = np.where(up[:, None], 0, 1).astype(np.int8)
    state = np.where(held & ~delivered, 2, state)
    return np.where(delivered, 3, state).astype(np.int8)


def _arm_bodies(model, roots: np.ndarray) -> list[list[int]]:
    """The body ids of each arm's subtree (its attachment frame and every body under it)."""
    parent = np.asarray(model.body_parentid)
    out = []
    for root in roots:
        bodies = []
        for b in range(model.nbody):
            a = b
            while a != 0 and a != root:
                a = parent[a]
            if a == root:
                bodies.append(b)
        out.append(bodies)
    return out


def _geom_archetype(rr, model, g: int, rgba):
    """The Rerun archetype drawing geom ``g`` in its own frame, or None (planes, height fields)."""
    import mujoco

    t, size = int(model.geom_type[g]), np.asarray(model.geom_size[g], dtype=float)
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
    if t == G.mjGEOM_CAPSULE:  # Rerun's capsule runs from its origin along +z
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[rgba])
    if t == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[rgba], fill_mode="solid")
    if t == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[rgba], fill_mode="solid")
    if t == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
    if t == G.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        return rr.Mesh3D(vertex_positions=np.asarray(model.mesh_vert[v0:v0 + nv]),
                         triangle_indices=np.asarray(model.mesh_face[f0:f0 + nf]), albedo_factor=rgba)
    return None


def _poses(model, data, qpos_adr: np.ndarray, angles: np.ndarray):
    """World positions (rows, nbody, 3) [m] and orientations (rows, nbody, 4) (quaternions x, y,
    z, w, Rerun's order) of every body for the arms' joint angles ``angles`` (rows, N, dof)
    [rad], by MuJoCo's forward kinematics."""
    import mujoco

    rows = angles.shape[0]
    pos, quat = np.empty((rows, model.nbody, 3)), np.empty((rows, model.nbody, 4))
    for r in range(rows):
        data.qpos[qpos_adr] = angles[r]
        mujoco.mj_kinematics(model, data)
        pos[r] = data.xpos
        quat[r] = data.xquat
    return pos, quat[:, :, [1, 2, 3, 0]]  # MuJoCo's w, x, y, z


def write_recording(scenario, traj, out) -> Path:
    """Write the run (``scenario``, its :class:`~fts_mj.trajectory.Trajectory`) to the Rerun
    recording ``out`` (.rrd), atomically (a temporary file beside it, then renamed); returns
    the path. See the module docstring for what it holds."""
    import mujoco

    from fts_mj.atomic import atomic_path
    from fts_mj.model.scene import compile_scene

    rr = _rerun()
    scene = compile_scene(scenario)
    model = scene.model
    data = mujoco.MjData(model)
    n, dof = traj.x.shape[1], traj.x.shape[2]
    t = np.asarray(traj.t, dtype=float)
    qpos_adr = np.asarray(scene.qpos_adr)
    arms = _arm_bodies(model, np.asarray(scene.layout.root_body))
    ghost_x = np.repeat(np.asarray(traj.x0)[:, None, :], n, axis=1)  # the leader's pose on every arm
    out = Path(out)
    with atomic_path(out) as tmp:
        rec = rr.RecordingStream("fts-mj", recording_id=f"fts-mj {scenario.source}")
        rec.save(str(tmp))
        times = [rr.TimeColumn("t", duration=t)]
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for kind, angles in (("arm", np.asarray(traj.x)), ("ghost", ghost_x)):
            pos, quat = _poses(model, data, qpos_adr, angles)
            for i, bodies in enumerate(arms):
                for b in bodies:
                    # world poses, so no body entity under another: Rerun composes a child's
                    # transform with its parent's (the geoms' static offsets under their body are meant so)
                    name = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}").split("/", 1)[-1]
                    path = f"world/{kind}_{i + 1}/{name or 'frame'}"
                    rec.send_columns(path, indexes=times,
                                     columns=rr.Transform3D.columns(translation=pos[:, b], quaternion=quat[:, b]))
                    for g in np.flatnonzero(np.asarray(model.geom_bodyid) == b):
                        rgba = (np.asarray(model.geom_rgba[g]) * 255).round().astype(np.uint8)
                        if kind == "ghost":
                            rgba = np.array([38, 38, 51, GHOST_ALPHA], dtype=np.uint8)
                        shape = _geom_archetype(rr, model, int(g), rgba)
                        if shape is None or rgba[3] == 0:
                            continue
                        q = np.asarray(model.geom_quat[g])  # MuJoCo's w, x, y, z; Rerun's x, y, z, w
                        rec.log(f"{path}/geom_{g}", rr.Transform3D(translation=model.geom_pos[g],
                                                                   quaternion=[q[1], q[2], q[3], q[0]]), shape,
                                static=True)
        _network(rr, rec, times, traj, model, data, scene)
        for i in range(n):
            ex = np.linalg.norm(np.asarray(traj.x)[:, i] - traj.x0, axis=1)
            ev = np.linalg.norm(np.asarray(traj.xd)[:, i] - traj.xd0, axis=1)
            rec.send_columns(f"errors/position/arm_{i + 1}", indexes=times, columns=rr.Scalars.columns(scalars=ex))
            rec.send_columns(f"errors/velocity/arm_{i + 1}", indexes=times, columns=rr.Scalars.columns(scalars=ev))
            for j in range(dof):
                name = scene.joint_name(i, j).split("/", 1)[-1]
                rec.send_columns(f"torque/arm_{i + 1}/{name}", indexes=times,
                                 columns=rr.Scalars.columns(scalars=np.asarray(traj.tau)[:, i, j]))
        rec.flush()
        rec.disconnect()
    return out


def _network(rr, rec, times, traj, model, data, scene) -> None:
    """The links of G: a line per link from its sender's base (the leader's node above the arms'
    centre) to its receiver's, coloured per row by its state; the state and age scalars; a text
    entry at each change."""
    import mujoco

    mujoco.mj_kinematics(model, data)
    bases = np.asarray(data.xpos[np.asarray(scene.layout.root_body)])  # (N, 3) [m]
    leader = bases.mean(axis=0) + np.array([0.0, 0.0, 1.0])
    nodes = np.vstack([leader, bases])
    rec.log("world/leader", rr.Points3D([leader], radii=[0.08], colors=[(30, 30, 36, 255)], labels=["leader"]),
            static=True)
    states = link_states(traj)
    colours = np.array([STATE_RGBA[s] for s in STATES], dtype=np.uint8)
    for e, (s, r) in enumerate(np.asarray(traj.links)):
        path = f"network/link_{s}-{r}"
        code = states[:, e]
        # the line is static, its colour is the state over time
        rec.log(path, rr.LineStrips3D([nodes[[s, r]]], radii=[0.01]), static=True)
        rec.send_columns(path, indexes=times, columns=rr.LineStrips3D.columns(colors=colours[code]))
        rec.send_columns(f"{path}/state", indexes=times, columns=rr.Scalars.columns(scalars=code.astype(float)))
        if traj.age is not None:
            rec.send_columns(f"{path}/age", indexes=times,
                             columns=rr.Scalars.columns(scalars=np.nan_to_num(np.asarray(traj.age)[:, e, 0], nan=0.0)))
        change = np.flatnonzero(np.r_[True, code[1:] != code[:-1]])
        rec.send_columns(f"{path}/events", indexes=[rr.TimeColumn("t", duration=np.asarray(traj.t)[change])],
                         columns=rr.TextLog.columns(text=[f"link {s}-{r}: {STATES[c]}" for c in code[change]]))
