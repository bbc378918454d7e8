"""fts-mj: a MuJoCo testbed for finite-time synchronization of multi-manipulator systems
under aperiodically intermittent communication."""

__version__ = "0.1.0"  # the only place: pyproject.toml reads it (dynamic version)

# Off-screen rendering must be chosen before mujoco or dm_control is imported; EGL works on
# CPU-only machines through Mesa, OSMesa where libEGL is missing (see glbackend.py).
from . import glbackend as _glbackend  # noqa: E402

_glbackend.choose()

from .errors import DivergenceError, FtsMjError, GraphError, ModelError, OutputError, ScenarioError, ScheduleError, TheoryWarning  # noqa: E402
from .scenario import Scenario, load_scenario, parse_override  # noqa: E402
from .simulation import Result, simulate  # noqa: E402
from .trajectory import Trajectory  # noqa: E402

__all__ = ["Scenario", "load_scenario", "parse_override", "simulate", "Result", "Trajectory",
           "FtsMjError", "ScenarioError", "GraphError", "ScheduleError", "ModelError", "OutputError",
           "DivergenceError", "TheoryWarning"]
