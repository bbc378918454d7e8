"""MuJoCo's C API called from compiled (numba) code: ``mj_step1`` and ``mj_step2``.

The fused loop (:mod:`fts_mj.fused`) steps the physics without returning to Python. It calls
the very ``libmujoco.so`` the Python bindings loaded (same file, so the same process-wide
state: the warning handler the bindings installed is the one MuJoCo calls), declared to
numba as external functions: the symbols are resolved when the compiled code is linked, so
the compiled loop can be cached on disk like any ``@njit(cache=True)`` function (a ctypes
function pointer would bake an address into the code and defeat the cache).

The model and data are passed as integer addresses (``MjModel._address``,
``MjData._address``) and turned into pointers inside the compiled code by :func:`as_ptr`;
every array the loop reads or writes is one of the bindings' numpy views of that data
(``d.qpos``, ``d.M``, ``d.ctrl``, ``d.warning.number``...), so nothing is copied.
"""
from __future__ import annotations

import contextlib
import os
import threading

from numba import types

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source
from numba.core import cgutils
from numba.extending import intrinsic


def library_path() -> str:
    """Path of the ``libmujoco.so.<version>`` that the installed bindings load."""
    import mujoco

    return os.path.join(os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}")


def available() -> str | None:
    """None when the C API can be called from compiled code; else why not (one line)."""
    path = library_path()
    if not os.path.exists(path):
        return f"MuJoCo's library {path} is not where the bindings keep it"
    return None


def _load() -> None:
    import llvmlite.binding as llvm

    if available() is None:
        llvm.load_library_permanently(library_path())  # the bindings' own copy: dlopen returns it


_load()

#: ``void mj_step1(const mjModel* m, mjData* d)``: position and velocity stages (M, qfrc_bias...).
mj_step1 = types.ExternalFunction("mj_step1", types.void(types.voidptr, types.voidptr))
#: ``void mj_step2(const mjModel* m, mjData* d)``: forces from ctrl, acceleration, integration.
mj_step2 = types.ExternalFunction("mj_step2", types.void(types.voidptr, types.voidptr))

#: ``void mj_step(const mjModel* m, mjData* d)``: one whole step.
mj_step = types.ExternalFunction("mj_step", types.void(types.voidptr, types.voidptr))

# the parts of mj_step1 that give M, qfrc_passive and qfrc_bias (no collision, constraints, sensors)
_mj_kinematics = types.ExternalFunction("mj_kinematics", types.void(types.voidptr, types.voidptr))
_mj_comPos = types.ExternalFunction("mj_comPos", types.void(types.voidptr, types.voidptr))
_mj_makeM = types.ExternalFunction("mj_makeM", types.void(types.voidptr, types.voidptr))
_mj_comVel = types.ExternalFunction("mj_comVel", types.void(types.voidptr, types.voidptr))
_mj_passive = types.ExternalFunction("mj_passive", types.void(types.voidptr, types.voidptr))
_mj_rne = types.ExternalFunction("mj_rne", types.void(types.voidptr, types.voidptr, types.intc, types.voidptr))


@intrinsic
def as_ptr(typingctx, address):
    """Inside compiled code: the integer ``address`` (an ``_address`` of the bindings) as ``void*``."""
    sig = types.voidptr(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return sig, codegen


@njit(cache=True)
def dynamics_terms(ma, da, bias, passive):
    """M (``d.M``), ``qfrc_passive`` and ``qfrc_bias`` of the MjData at address ``da`` at its
    qpos, qvel: the part of ``mj_step1`` a controller's model needs (kinematics, CoM positions,
    the inertia, CoM velocities, passive forces, RNE without acceleration), the same functions
    in the same order, without collision, constraints or sensors. ``bias``: that MjData's
    ``qfrc_bias`` view (nv,), written in place; ``passive``: compute ``qfrc_passive`` too (only
    where h subtracts it: it is not an input of M or qfrc_bias). Callable from Python and from
    compiled code."""
    _mj_kinematics(as_ptr(ma), as_ptr(da))
    dynamics_terms_posed(ma, da, bias, passive)


@njit(cache=True)
def dynamics_terms_posed(ma, da, bias, passive):
    """:func:`dynamics_terms` after ``mj_kinematics``: for an MjData whose body and joint poses
    (``xpos``, ``xquat``, ``xmat``, ``xipos``, ``ximat``, ``xanchor``, ``xaxis``) are already
    those of its qpos (copied from a model of the same kinematic tree at the same state:
    :meth:`fts_mj.model.plant.NominalModel.pose_map`). The rest of :func:`dynamics_terms`, the
    same functions in the same order; ``bias`` as there."""
    m = as_ptr(ma)
    d = as_ptr(da)
    _mj_comPos(m, d)
    _mj_makeM(m, d)
    _mj_comVel(m, d)
    if passive:  # qfrc_passive only where h subtracts it (it is not an input of M or qfrc_bias)
        _mj_passive(m, d)
    _mj_rne(m, d, 0, as_ptr(bias.ctypes.data))


_timers_lock = threading.Lock()
_slot: list = []  # the ctypes view of libmujoco's mjcb_time, made once (a dlopen and a lookup)


def _time_slot():
    import ctypes

    if not _slot:
        _slot.append(ctypes.c_void_p.in_dll(ctypes.CDLL(library_path()), "mjcb_time"))
    return _slot[0]


_timers_users = 0
_timers_saved: int | None = None


@contextlib.contextmanager
def timers_off():
    """MuJoCo's profiling timers off inside the block: the global ``mjcb_time`` set to NULL, and
    the previous callback put back when the last block in the process ends.

    The Python bindings install a clock as ``mjcb_time``, so that every ``mj_step`` reads it
    around each of its stages (about twenty ``clock_gettime`` calls: 15-20 % of a step of the
    paper's 2-DoF scene, measured by ``fts-mj bench``). A run never reads ``d.timer``; with
    ``mjcb_time`` NULL MuJoCo skips the timers and changes nothing else (the state is bitwise
    the same). Outside the block, MuJoCo is as the bindings left it (a user's ``d.timer``
    profiling works); ``mjcb_time`` is process-wide, so nested and concurrent blocks count
    their users and the first one in saves what the last one out restores."""
    global _timers_users, _timers_saved
    if available() is not None:  # no library of the bindings' to reach: leave MuJoCo as it is
        yield
        return
    slot = _time_slot()
    with _timers_lock:
        if _timers_users == 0:
            _timers_saved = slot.value
            slot.value = None
        _timers_users += 1
    try:
        yield
    finally:
        with _timers_lock:
            _timers_users -= 1
            if _timers_users == 0:
                slot.value = _timers_saved


def addresses(model, data) -> tuple[int, int]:
    """(model address, data address) [integers] of an ``MjModel`` and its ``MjData``."""
    return int(model._address), int(data._address)


@njit(cache=True)
def _replay(ma, da, controls, ctrl):
    m = as_ptr(ma)
    d = as_ptr(da)
    for k in range(controls.shape[0]):
        for a in range(ctrl.shape[0]):
            ctrl[a] = controls[k, a]
        mj_step(m, d)


def replay(model, data, controls) -> None:
    """Step ``data`` once per row of ``controls`` (steps, nu), each row written to ``data.ctrl``
    first: MuJoCo's own stepping through a given control sequence, from compiled code (no
    Python per step; the benchmark's native figure for a motion)."""
    import numpy as np

    _replay(*addresses(model, data), np.ascontiguousarray(controls, dtype=float), data.ctrl)
