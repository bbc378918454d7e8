"""fts-mj: a MuJoCo testbed for finite-time synchronization of multi-manipulator systems
under aperiodically intermittent communication."""

# Off-screen rendering must be chosen before mujoco or dm_control is imported; EGL works on
# CPU-only machines through Mesa, OSMesa where libEGL is missing (see glbackend.py).
from fts_mj.media import glbackend as _glbackend  # noqa: E402

_glbackend.choose()

from fts_mj.errors import DivergenceError, FtsMjError, GraphError, ModelError, OutputError, ScenarioError, ScheduleError, TheoryWarning  # noqa: E402
from fts_mj.scenario import Scenario, load_scenario, parse_override  # noqa: E402
from fts_mj.api import Result, simulate  # noqa: E402
from fts_mj.trajectory import Trajectory  # noqa: E402

__all__ = ["Scenario", "load_scenario", "parse_override", "simulate", "Result", "Trajectory",
           "FtsMjError", "ScenarioError", "GraphError", "ScheduleError", "ModelError", "OutputError",
           "DivergenceError", "TheoryWarning"]
from fts_mj.version import __version__  # noqa: E402
