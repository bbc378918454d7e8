"""One exception family: the CLI turns any of these into a one-line message, exit status 2."""


class FtsMjError(Exception):
    """Base class of every error fts-mj raises on purpose."""


class ScenarioError(FtsMjError, ValueError):
    """A scenario value is missing, misspelt, of the wrong type or out of range."""


class GraphError(ScenarioError):
    """The communication graph is malformed or violates Assumption 2.1."""


class ScheduleError(ScenarioError):
    """The rest intervals are malformed (overlapping, unsorted, empty, past the end)."""


class LawError(ScenarioError):
    """``controller.law`` cannot be used: missing, not a law, a bad parameter, or it raised or
    returned a bad torque during the run (the message names the law, the agent and the time)."""


class ModelError(FtsMjError):
    """An MJCF file is missing or MuJoCo refused it."""


class OutputError(FtsMjError):
    """An output location cannot be used (e.g. it holds a different run)."""


class TrajectoryError(FtsMjError):
    """A trajectory file is missing, corrupt, truncated or incomplete."""


class ExecutorError(FtsMjError):
    """A process pool or a Dask scheduler cannot be used."""


class DivergenceError(FtsMjError):
    """The simulation produced a non-finite or out-of-bounds quantity."""

    def __init__(self, message: str, *, time: float, agent: int | None, quantity: str):
        super().__init__(message)
        self.time = time
        self.agent = agent
        self.quantity = quantity


class TheoryWarning(UserWarning):
    """The run is legal but outside what the paper's theorems cover."""


class ReferencePathWarning(UserWarning):
    """The run uses the per-agent reference runtime although controller.implementation asks for
    the compiled kernel (a feature only the reference has, e.g. links.delay or links.stale = "hold")."""


class RequirementError(ScenarioError):
    """A requirement (``[[requirements]]``) is malformed: a bad name, a formula that does not
    parse, an interval out of order, or a signal the run does not have."""
