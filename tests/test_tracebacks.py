"""Inputs that used to reach the user as a traceback end in one line naming the value and
what is allowed (issue 20 items 6-11)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fts_mj.media import glbackend

REPO = Path(__file__).resolve().parent.parent


# -- item 8: PYOPENGL_PLATFORM disagreeing with MUJOCO_GL --------------------------------------------

def test_a_pyopengl_platform_other_than_the_backend_disables_rendering(monkeypatch):
    monkeypatch.setattr(glbackend, "problem", None)
    monkeypatch.setattr(glbackend, "hint", None)
    have = lambda name: f"lib{name}.so"  # noqa: E731  (every library installed)
    env = {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"}
    assert glbackend.choose(env, have) == "disable" and env["MUJOCO_GL"] == "disable"
    assert glbackend.problem == "MUJOCO_GL=egl but PYOPENGL_PLATFORM=osmesa"
    assert glbackend.hint == "unset PYOPENGL_PLATFORM, or set it to egl"
    env = {"PYOPENGL_PLATFORM": "osmesa"}  # MUJOCO_GL unset: the platform picks the backend
    assert glbackend.choose(env, have) == "osmesa" and glbackend.problem is None
    env = {"PYOPENGL_PLATFORM": " EGL "}  # normalised: dm_control compares it as it is
    assert glbackend.choose(env, have) == "egl" and env["PYOPENGL_PLATFORM"] == "egl"
    env = {"PYOPENGL_PLATFORM": "glx"}
    assert glbackend.choose(env, have) == "disable" and "glx" in glbackend.problem
    env = {"MUJOCO_GL": "glfw", "PYOPENGL_PLATFORM": "glx"}  # an on-screen choice of the user's: kept
    assert glbackend.choose(env, have) == "glfw"


def test_the_simulation_stack_imports_with_a_disagreeing_pyopengl_platform():
    """dm_control's EGL module raised an ImportError at import, taking simulation down."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"}
    code = ("import fts_mj, os, dm_control.mjcf, mujoco; from fts_mj.media import glbackend; "
            "print(os.environ['MUJOCO_GL'], '|', glbackend.problem)")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "disable | MUJOCO_GL=egl but PYOPENGL_PLATFORM=osmesa"
