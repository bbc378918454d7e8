"""Choose MuJoCo's off-screen OpenGL backend before mujoco (or dm_control) is imported.

MuJoCo reads ``MUJOCO_GL`` once, at import, and PyOpenGL binds its platform at the same
moment, so the choice cannot be revised in-process afterwards: it is made here, from which
libraries the system has, without importing OpenGL. Worse, ``import mujoco`` itself fails
(with an AttributeError from PyOpenGL, not an ImportError) when the chosen library is
missing, which would take simulation down with rendering. So a backend whose library is not
installed is replaced by ``disable``: simulation works, and the renderer raises a one-line
error that says what to install (:func:`fts_mj.media.render.open_renderer`).
"""
from __future__ import annotations

import ctypes.util
import os
from typing import Callable, MutableMapping

# backend -> the shared library it needs (ctypes.util.find_library names), in order of preference:
# EGL renders on CPU-only machines through Mesa's llvmpipe and on GPUs alike
LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}
# what to install when no backend works (Debian / Ubuntu package names)
INSTALL_HINT = ("install Mesa's EGL (apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
                "(apt-get install libosmesa6)")
DISABLED = ("disable", "disabled", "off", "false", "0")
KNOWN = {"glfw", *DISABLED}  # the other values mujoco accepts

# why rendering is unavailable, when choose() had to disable it (None: nothing known)
problem: str | None = None
# what the user should do about it, where installing a library is not the answer (None: INSTALL_HINT)
hint: str | None = None
# the fix when the user's own MUJOCO_GL is what disabled rendering: the libraries may well be there
SETTING_HINT = "unset MUJOCO_GL, or set it to egl or osmesa"


def choose(environ: MutableMapping[str, str] | None = None,
           find_library: Callable[[str], str | None] = ctypes.util.find_library) -> str:
    """Set ``MUJOCO_GL`` in ``environ`` (default ``os.environ``) and return it.

    Unset: ``egl`` if libEGL is installed, else ``osmesa`` if libOSMesa is, else ``disable``.
    Set by the user: kept (normalised: case and surrounding spaces dropped, " EGL " -> "egl"),
    unless it names egl or osmesa and that library is missing. ``PYOPENGL_PLATFORM``, when
    set, must name the same backend (unset ``MUJOCO_GL``: it picks egl or osmesa), else
    ``disable``, with the reason in :data:`problem` and the fix in :data:`hint`.
    """
    global problem, hint
    problem = hint = None
    env = os.environ if environ is None else environ
    chosen = env.get("MUJOCO_GL", "").strip().lower()
    # PyOpenGL's platform must agree: mujoco's and dm_control's EGL and OSMesa modules raise an
    # ImportError at import for any other (dm_control's even for " EGL "), which would take
    # simulation down with rendering
    raw_platform = env.get("PYOPENGL_PLATFORM", "")
    platform = raw_platform.strip().lower()
    if platform in LIBRARIES:
        env["PYOPENGL_PLATFORM"] = platform
    by = "MUJOCO_GL"  # which of the two variables made the choice, for the messages
    if platform and (chosen in LIBRARIES or not chosen):
        if not chosen and platform in LIBRARIES:
            chosen, by = platform, "PYOPENGL_PLATFORM"  # it picks the backend, if its library is there
        if platform != chosen:
            problem = (f"MUJOCO_GL={chosen} but PYOPENGL_PLATFORM={raw_platform}" if chosen else
                       f"PYOPENGL_PLATFORM={raw_platform} is not an off-screen platform (egl, osmesa)")
            hint = (f"unset PYOPENGL_PLATFORM, or set it to {chosen}" if chosen else
                    "unset PYOPENGL_PLATFORM, or set it to egl or osmesa")
            env["MUJOCO_GL"] = "disable"
            return "disable"
    if chosen:
        # mujoco compares the raw value: " EGL " would be refused at import, so pass it on normalised
        env["MUJOCO_GL"] = chosen
        lib = LIBRARIES.get(chosen)
        if lib is not None and not find_library(lib):
            problem = f"{by}={chosen} but lib{lib} is not installed"
            env["MUJOCO_GL"] = "disable"
        elif chosen in DISABLED:
            problem, hint = f"MUJOCO_GL={chosen} disables OpenGL", SETTING_HINT
        elif lib is None and chosen not in KNOWN:
            # mujoco itself raises a RuntimeError at import for a value it does not know,
            # which would take simulation down too: disable rendering and say why
            problem = f"MUJOCO_GL={chosen} is not one of {', '.join(sorted(KNOWN | set(LIBRARIES)))}"
            hint = SETTING_HINT
            env["MUJOCO_GL"] = "disable"
        return env["MUJOCO_GL"]
    for backend, lib in LIBRARIES.items():
        if find_library(lib):
            env["MUJOCO_GL"] = backend
            return backend
    problem = "neither libEGL nor libOSMesa is installed"
    env["MUJOCO_GL"] = "disable"
    return "disable"
