"""Scenario files: TOML validated into frozen dataclasses.

A scenario is everything a run needs, in sections (``[gains]``, ``[network]``...). The paper's
Section 4 ships as ``fts_mj/scenarios/paper.toml`` and is the default. Every key is typed by
the dataclass annotations below; unknown keys are errors that suggest the closest valid key.
"""
from __future__ import annotations

import difflib
import math
import types
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, Mapping

from fts_mj.errors import ScenarioError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

PAPER_SCENARIO = Path(__file__).with_name("scenarios") / "paper.toml"

Pair = tuple[float, float]


@dataclass(frozen=True)
class ModelConfig:
    """Where the MJCF files are and how the arms are laid out in the scene."""

    arm: str = "arm.xml"  # relative paths are looked up in the project's models/ folder
    scene: str = "scene.xml"
    spacing: float = 2.5  # [m] between neighbouring arm bases (grid in the x-z plane)
    base_height: float = 1.3  # [m] height of the lowest row of bases above the floor


@dataclass(frozen=True)
class PaperModelConfig:
    """The coefficients of the paper's printed model (34)-(36)."""

    a1: float = 2.25  # [kg m^2]
    a2: float = 0.1
    a3: float = 0.04
    a4: float = 0.2  # printed as kg m^2; as a gravity coefficient it is kg m
    a5: float = 1.0
    g: float = 9.8  # [m/s^2]


@dataclass(frozen=True)
class PlantConfig:
    kind: Literal["mujoco", "analytic", "paper"] = "mujoco"
    # physical: MuJoCo's gravity of the MJCF arm; none: no gravity; paper: the printed
    # G(x) of (36) applied as a generalized force, gravity off (plant obeys (1) literally)
    gravity: Literal["physical", "none", "paper"] = "physical"


@dataclass(frozen=True)
class LeaderConfig:
    velocity: Pair = (0.2, 0.3)  # Q [rad/s]
    position: Pair = (0.0, 0.0)  # x0(0) [rad]


@dataclass(frozen=True)
class NetworkConfig:
    n_agents: int = 4
    topology: Literal["ring", "path", "star", "complete", "grid", "random", "custom"] = "ring"
    edges: tuple[tuple[int, int], ...] = ()  # follower pairs (1-based), for topology="custom"
    pins: tuple[int, ...] | str = (1,)  # followers the leader talks to, or "first K"
    edge_probability: float = 0.3  # extra-edge probability of topology="random"
    # estimator graph G_B of (19); None means G_B = G (the paper's reading)
    estimator_edges: tuple[tuple[int, int], ...] | None = None
    estimator_pins: tuple[int, ...] | None = None


@dataclass(frozen=True)
class ScheduleConfig:
    # rest intervals [s_m, t_{m+1}) in seconds; communication elsewhere
    rest_intervals: tuple[Pair, ...] = ()
    # when rest_ratio is set, a random aperiodic schedule is generated instead
    rest_ratio: float | None = None
    rho: float | None = None  # shortest communication interval [s]
    mu: float | None = None  # longest cycle [s]
    # rest intervals reaching past sim.t_final are cut there (dropped when they start after
    # it, or when the cut leaves less than one step), so a short run of a long scenario just
    # works; false makes them an error instead
    clip_to_run: bool = True


@dataclass(frozen=True)
class GainsConfig:
    k1: float = 8.0
    k2: float = 3.0
    k3: float = 3.0
    k4: float = 2.0
    a: float = 0.5
    y: float = 1.2
    y1: float = 1.2  # estimator gain of (19); the paper prints one y
    u: float = 0.7  # estimator exponent, in (0, 1)
    alpha: float = 0.3  # exponent of (16), (17), in (0, 1)


@dataclass(frozen=True)
class ControllerConfig:
    # compiled: all followers in one numba kernel (fast path); reference: one FollowerAgent
    # object per follower, messages routed one by one through the gate. Both compute the
    # same torques (to 1e-12, tested).
    implementation: Literal["compiled", "reference"] = "compiled"
    # where the controller's M, C x', G come from: the plant it runs on, or an analytic model
    model: Literal["plant", "consistent", "paper"] = "plant"
    # boundary layer on sig(z)^alpha of (16), (17): |z| < sig_delta is replaced by its
    # linear chord. 0 is the paper's exact law.
    sig_delta: float = 0.0
    # the same for sig(.)^u of the estimator (19); its exact discrete-time limit cycle is
    # ~1e-10 at dt = 1 ms, so the paper's law is kept by default
    estimator_sig_delta: float = 0.0
    # phi' in (25): analytic one-sided derivative, with |z|^(alpha-1) floored at
    # phi_dot_floor, or a backward difference of phi (zero on the first tick of a
    # communication interval, where phi jumps)
    phi_dot: Literal["analytic", "backward"] = "analytic"
    phi_dot_floor: float = 1e-3


@dataclass(frozen=True)
class TheoryConfig:
    l1: float = 2.1
    l2: float = 1.6


@dataclass(frozen=True)
class InitialConfig:
    x: tuple[Pair, ...] | Literal["random"] = "random"  # (n_agents, 2) [rad]; "random": drawn from sim.seed
    xd: tuple[Pair, ...] | Literal["random"] = "random"  # (n_agents, 2) [rad/s]
    vhat: tuple[Pair, ...] | Literal["zeros"] = "zeros"  # estimator state vhat(0)
    x_range: Pair = (0.0, 2.5)  # uniform range of drawn positions [rad]
    xd_range: Pair = (0.0, 1.0)  # uniform range of drawn velocities [rad/s]


@dataclass(frozen=True)
class SimConfig:
    dt: float = 1e-3  # [s] physics and control step
    t_final: float = 15.0  # [s] simulated duration
    log_every: int = 1  # log one step in log_every
    seed: int = 0
    max_torque: float = 1e6  # [N m] a larger |tau| stops the run as diverged


@dataclass(frozen=True)
class MetricsConfig:
    tol_position: float = 1e-2  # [rad]
    tol_velocity: float = 1e-2  # [rad/s]
    tol_estimator: float = 1e-6  # [rad/s]


SECTIONS: dict[str, type] = {
    "model": ModelConfig,
    "paper_model": PaperModelConfig,
    "plant": PlantConfig,
    "leader": LeaderConfig,
    "network": NetworkConfig,
    "schedule": ScheduleConfig,
    "gains": GainsConfig,
    "controller": ControllerConfig,
    "theory": TheoryConfig,
    "initial": InitialConfig,
    "sim": SimConfig,
    "metrics": MetricsConfig,
}


@dataclass(frozen=True)
class Scenario:
    """A fully validated scenario. Build with :func:`load_scenario` or :meth:`replace`."""

    model: ModelConfig = field(default_factory=ModelConfig)
    paper_model: PaperModelConfig = field(default_factory=PaperModelConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    theory: TheoryConfig = field(default_factory=TheoryConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    source: str = field(default="<defaults>", compare=False)

    def __post_init__(self) -> None:
        _check_ranges(self)
        # the graph and the schedule validate themselves (Assumption 2.1, interval order)
        from fts_mj.network.build import build_schedule
        from fts_mj.network.graph import build_graph, estimator_graph

        estimator_graph(self.network, build_graph(self.network, seed=self.sim.seed), seed=self.sim.seed)
        _check_against_dt(build_schedule(self.schedule, t_final=self.sim.t_final, seed=self.sim.seed, dt=self.sim.dt),
                          self.sim.dt)

    # -- conversions -------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (tuples become lists, None values are left out)."""
        out: dict[str, dict[str, Any]] = {}
        for name in SECTIONS:
            section = getattr(self, name)
            out[name] = {
                f.name: _plain(getattr(section, f.name))
                for f in fields(section)
                if getattr(section, f.name) is not None
            }
        return out

    def to_toml(self) -> str:
        import tomli_w

        header = "# fts-mj scenario, fully resolved (every key, defaults included)\n"
        return header + tomli_w.dumps(self.to_dict())

    def replace(self, overrides: Mapping[str, Any] | None = None, /, **sections: Mapping[str, Any]) -> "Scenario":
        """A new, re-validated scenario.

        ``overrides`` maps dotted keys to values (``{"gains.k1": 10, "sim.dt": 5e-4}``);
        keyword arguments replace keys of one section (``gains={"k1": 10}``).
        """
        data = self.to_dict()
        for name, values in sections.items():
            if name not in SECTIONS:
                raise ScenarioError(_unknown(name, list(SECTIONS), "section"))
            for key, value in dict(values).items():
                _set_dotted(data, f"{name}.{key}", value)
        for key, value in (overrides or {}).items():
            _set_dotted(data, key, value)
        return scenario_from_dict(data, source=self.source)

    def get(self, dotted: str) -> Any:
        """Value of a dotted key, e.g. ``scenario.get("gains.k1")``."""
        section, _, key = dotted.partition(".")
        _check_key(section, key)
        return getattr(getattr(self, section), key)


# -- loading -----------------------------------------------------------------------------

def load_scenario(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load a scenario TOML file (the paper's Section 4 when ``path`` is None).

    Keys a file leaves out take the values of the paper's scenario, so a file need only say
    what differs from it.
    """
    base = _read_toml(PAPER_SCENARIO)
    source = str(PAPER_SCENARIO)
    if path is not None:
        user = _read_toml(Path(path))
        for section, values in user.items():
            if section not in SECTIONS:
                raise ScenarioError(_unknown(section, list(SECTIONS), "section", where=str(path)))
            if not isinstance(values, dict):
                raise ScenarioError(f"{path}: [{section}] must be a table of keys, got {values!r}")
            for key, value in values.items():
                _check_key(section, key, where=str(path))
                base.setdefault(section, {})[key] = value
        source = str(path)
    for key, value in (overrides or {}).items():
        _set_dotted(base, key, value)
    return scenario_from_dict(base, source=source)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key=value`` from the command line; the value is read as TOML, else a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set expects KEY=VALUE (e.g. gains.k1=10), got {text!r}")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word such as plant.kind=analytic
    return key, value


def scenario_from_dict(data: Mapping[str, Any], *, source: str = "<dict>") -> Scenario:
    built = {}
    for section, values in data.items():
        if section not in SECTIONS:
            raise ScenarioError(_unknown(section, list(SECTIONS), "section"))
        cls = SECTIONS[section]
        hints = typing.get_type_hints(cls)
        kwargs = {}
        for key, value in values.items():
            _check_key(section, key)
            kwargs[key] = _convert(value, hints[key], f"{section}.{key}")
        built[section] = cls(**kwargs)
    return Scenario(**built, source=source)


def all_keys() -> list[str]:
    return [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in fields(cls)]


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} is not UTF-8 text (byte {exc.object[exc.start:exc.start + 1]!r} "
                            f"at offset {exc.start}): TOML files are UTF-8") from None
    except OSError as exc:  # a folder, no permission...
        raise ScenarioError(f"scenario file {str(path)!r} cannot be read: {exc.strerror}") from None


def _unknown(name: str, valid: list[str], what: str, where: str = "") -> str:
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else f"; valid: {', '.join(valid)}"
    prefix = f"{where}: " if where else ""
    return f"{prefix}unknown {what} {name!r}{hint}"


def _check_key(section: str, key: str, where: str = "") -> None:
    if section not in SECTIONS:
        raise ScenarioError(_unknown(section, list(SECTIONS), "section", where))
    names = [f.name for f in fields(SECTIONS[section])]
    if key not in names:
        close = difflib.get_close_matches(key, names, n=1, cutoff=0.5)
        if not close:  # maybe the key exists in another section
            close = [k for k in difflib.get_close_matches(f"{section}.{key}", all_keys(), n=1, cutoff=0.6)]
            hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys of [{section}]: {', '.join(names)}"
        else:
            hint = f"; did you mean '{section}.{close[0]}'?"
        prefix = f"{where}: " if where else ""
        raise ScenarioError(f"{prefix}unknown scenario key '{section}.{key}'{hint}")


def _set_dotted(data: dict[str, dict[str, Any]], dotted: str, value: Any) -> None:
    section, sep, key = dotted.partition(".")
    if not sep:
        raise ScenarioError(f"scenario key {dotted!r} must be SECTION.KEY (e.g. gains.k1)")
    _check_key(section, key)
    data.setdefault(section, {})[key] = value


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            if typing.get_origin(args[0]) is tuple:
                return "a list of [" + ", ".join(_type_name(a).removeprefix("a ").removeprefix("an ")
                                                for a in typing.get_args(args[0])) + "] pairs"
            return f"a list of {_type_name(args[0]).removeprefix('a ').removeprefix('an ')}s"
        if all(a is float for a in args):
            return f"a list of {len(args)} numbers"
        return f"a list of {len(args)} integers" if all(a is int for a in args) else "a list"
    if tp is type(None):
        return "absent"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _convert(value: Any, tp: Any, key: str) -> Any:
    """Convert a TOML value to the annotated type, or raise naming the key and the type."""
    origin = typing.get_origin(tp)
    bad = ScenarioError(f"scenario key '{key}' must be {_type_name(tp)}, got {value!r}")
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            if arg is type(None):
                if value is None:
                    return None
                continue
            try:
                return _convert(value, arg, key)
            except ScenarioError:
                pass
        raise bad
    if origin is Literal:
        if value in typing.get_args(tp):
            return value
        raise bad
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            if "edges[" in key:  # the one fixed-length list a user writes by hand most
                raise ScenarioError(f"scenario key '{key}' = {value!r}: an edge is a pair [i, j] of followers, "
                                    f"got {len(value)} numbers")
            raise bad
        return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise bad
        return value
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    raise bad  # pragma: no cover - an annotation this converter does not know


# -- range checks (types are already right here) -----------------------------------------

def _check_against_dt(schedule, dt: float) -> None:
    """An interval shorter than a control step could be skipped by the sampled gate."""
    from fts_mj.errors import ScheduleError

    for t_m, s_m, e_m in schedule.cycles:
        for what, length in (("communication interval", s_m - t_m), ("rest interval", e_m - s_m)):
            if length < dt * (1 - 1e-9):
                a, b = (t_m, s_m) if what[0] == "c" else (s_m, e_m)
                raise ScheduleError(f"the {what} [{a!r}, {b!r}] s is shorter than sim.dt = {dt!r} s: "
                                    "the gate, sampled once a step, could miss it")


def _check_ranges(s: Scenario) -> None:
    def positive(key: str) -> None:
        value = s.get(key)
        if not (math.isfinite(value) and value > 0):
            raise ScenarioError(f"scenario key '{key}' must be a positive finite number, got {value!r}")

    for key in ("gains.k1", "gains.k2", "gains.k3", "gains.k4", "gains.a", "gains.y", "gains.y1",
                "sim.dt", "sim.t_final", "sim.max_torque", "theory.l1", "theory.l2",
                "metrics.tol_position", "metrics.tol_velocity", "metrics.tol_estimator",
                "model.spacing", "controller.phi_dot_floor"):
        positive(key)
    for key in ("gains.u", "gains.alpha"):
        value = s.get(key)
        if not 0.0 < value < 1.0:
            raise ScenarioError(f"scenario key '{key}' must lie in the open interval (0, 1), got {value!r}")
    for key in ("controller.sig_delta", "controller.estimator_sig_delta"):
        if not (math.isfinite(s.get(key)) and s.get(key) >= 0):
            raise ScenarioError(f"scenario key '{key}' must be >= 0 (0 = exact sig), got {s.get(key)!r}")
    if s.sim.dt > s.sim.t_final:
        raise ScenarioError(f"scenario key 'sim.dt' ({s.sim.dt}) must not exceed sim.t_final ({s.sim.t_final})")
    steps = s.sim.t_final / s.sim.dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError(f"sim.t_final = {s.sim.t_final:g} s is not a whole number of steps of sim.dt = {s.sim.dt:g} s "
                            f"({steps:.6g} steps)")
    if s.sim.log_every < 1:
        raise ScenarioError(f"scenario key 'sim.log_every' must be an integer >= 1, got {s.sim.log_every}")
    if s.sim.seed < 0:
        raise ScenarioError(f"scenario key 'sim.seed' must be a non-negative integer, got {s.sim.seed}")
    if s.network.n_agents < 1:
        raise ScenarioError(f"scenario key 'network.n_agents' must be an integer >= 1, got {s.network.n_agents}")
    if not 0.0 <= s.network.edge_probability <= 1.0:
        raise ScenarioError(f"scenario key 'network.edge_probability' must lie in [0, 1], got {s.network.edge_probability}")
    for key in ("leader.velocity", "leader.position", "initial.x_range", "initial.xd_range"):
        if not all(math.isfinite(v) for v in s.get(key)):
            raise ScenarioError(f"scenario key '{key}' must be finite, got {list(s.get(key))}")
    for key in ("initial.x_range", "initial.xd_range"):
        lo, hi = s.get(key)
        if lo > hi:
            raise ScenarioError(f"scenario key '{key}' must be [low, high] with low <= high, got {[lo, hi]}")
    if not s.model.base_height > 1.0:  # the arm reaches l1 + l2 = 1 m below its base
        raise ScenarioError(f"scenario key 'model.base_height' must exceed 1 m (the arm's reach), got {s.model.base_height!r}")
    for key in ("initial.x", "initial.xd", "initial.vhat"):
        value = s.get(key)
        if isinstance(value, str):
            continue
        if len(value) != s.network.n_agents:
            default = "zeros" if key == "initial.vhat" else "random"
            raise ScenarioError(
                f"scenario key '{key}' must have one [q1, q2] pair per agent "
                f"(network.n_agents = {s.network.n_agents}), got {len(value)}; or set it to \"{default}\"")
        if not all(math.isfinite(v) for pair in value for v in pair):
            raise ScenarioError(f"scenario key '{key}' must be finite, got {[list(p) for p in value]}")
    for key in ("paper_model.a1", "paper_model.a2", "paper_model.a3", "paper_model.a4",
                "paper_model.a5", "paper_model.g"):
        if not math.isfinite(s.get(key)):
            raise ScenarioError(f"scenario key '{key}' must be finite, got {s.get(key)!r}")
    if s.plant.kind == "paper" or s.controller.model == "paper":
        _check_paper_inertia(s.paper_model, "plant.kind" if s.plant.kind == "paper" else "controller.model")


def _check_paper_inertia(pm, used_by: str) -> None:
    """The printed M of (34), [[a1 + a2 + 4 a3 c, a2 + 2 a3 c], [a2 + 2 a3 c, a2]] with
    c = cos q2 in [-1, 1], must be positive definite at every q2: its determinant is
    a1 a2 - 4 a3^2 c^2, so (Sylvester, with M22 = a2) that holds iff a2 > 0 and a1 a2 > 4 a3^2."""
    if not pm.a2 > 0:
        raise ScenarioError(f"paper_model.a2 = {pm.a2!r} must be > 0: it is M22 of the printed inertia (34), "
                            f"which {used_by} = 'paper' uses and which must be positive definite")
    if not pm.a1 * pm.a2 > 4 * pm.a3 ** 2:
        raise ScenarioError(
            f"paper_model a1 = {pm.a1!r}, a2 = {pm.a2!r}, a3 = {pm.a3!r} make the printed inertia (34) singular or "
            f"indefinite at q2 = 0 or pi (det M = a1 a2 - 4 a3^2 cos^2 q2 = {pm.a1 * pm.a2 - 4 * pm.a3 ** 2:.6g}); "
            f"{used_by} = 'paper' needs a1 a2 > 4 a3^2")

