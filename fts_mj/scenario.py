"""Scenario files: TOML validated into frozen dataclasses.

A scenario is everything a run needs, in sections (``[gains]``, ``[network]``...). The paper's
Section 4 ships as ``fts_mj/scenarios/paper.toml`` and is the default. Every key is typed by
the dataclass annotations below and described by its field's metadata (:func:`key`): one line
of meaning, unit, allowed range, axis label. The same metadata drives the range checks and
``fts-mj keys``, so the listing and the validation cannot disagree. Unknown keys are errors
that suggest the closest valid key.
"""
from __future__ import annotations

import difflib
import functools
import math
import types
import typing
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Literal, Mapping

from fts_mj.errors import ScenarioError, ScheduleError
from fts_mj.parts import LEADER, LOSS

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SCENARIOS_DIR = Path(__file__).with_name("scenarios")
PAPER_SCENARIO = SCENARIOS_DIR / "paper.toml"


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in fts_mj/scenarios/ (``--config NAME``): paper, jaco, hetero..."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml"))


def scenario_file(config: str | Path) -> Path:
    """``--config``'s file: a bare name without suffix or folder (``jaco``) is a shipped
    scenario, anything else a path."""
    text = str(config)
    if not Path(text).suffix and "/" not in text and "\\" not in text and not Path(text).exists():
        shipped = SCENARIOS_DIR / f"{text}.toml"
        if not shipped.exists():
            raise ScenarioError(f"--config {text!r} is neither a file nor a shipped scenario; shipped: "
                                f"{', '.join(shipped_scenarios())} (or give a path to a TOML file)")
        return shipped
    return Path(text)

Pair = tuple[float, float]


class Table(Mapping):
    """A free-form TOML table, frozen and hashable (``[controller.params]``): names to numbers,
    strings, booleans or lists of them. Its keys are checked by whoever reads it (the law)."""

    def __init__(self, data: Mapping[str, Any] | None = None):
        self._d = {str(k): _frozen(v) for k, v in sorted(dict(data or {}).items())}

    def __getitem__(self, name: str) -> Any:
        return self._d[name]

    def __iter__(self):
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __hash__(self) -> int:
        return hash(tuple(self._d.items()))

    def __eq__(self, other) -> bool:
        return isinstance(other, Mapping) and dict(self._d) == dict(other)

    def __repr__(self) -> str:
        return f"Table({self._d!r})"


def _frozen(v: Any) -> Any:
    """Lists as tuples, tables as :class:`Table`: a value a frozen dataclass can hash."""
    if isinstance(v, (list, tuple)):
        return tuple(_frozen(x) for x in v)
    if isinstance(v, Mapping):
        return Table(v)
    return v


# -- the schema: ranges and key metadata -------------------------------------------------------

def _all_at_least(value: Any, low: float, *, strict: bool = False) -> bool:
    """A number, or a non-empty list of numbers, all finite and >= low (> low when strict)."""
    vals = list(value) if isinstance(value, (tuple, list)) else [value]
    return bool(vals) and all(math.isfinite(v) and (v > low if strict else v >= low) for v in vals)


def _finite_all(value: Any) -> bool:
    """Every number in a number, a pair or a list of pairs is finite (strings pass: "random")."""
    if isinstance(value, str):
        return True
    if isinstance(value, (tuple, list)):
        return all(_finite_all(v) for v in value)
    return math.isfinite(value)


@dataclass(frozen=True)
class Range:
    """An allowed range of one key: ``text`` for ``fts-mj keys``, ``test`` for validation and
    ``message`` for the error ("scenario key 'K' <message>, got V"). None always passes: it is
    the sentinel of an optional key, whose own rule is in its doc."""

    text: str
    test: Callable[[Any], bool]
    message: str
    error: type = ScenarioError

    def check(self, dotted: str, value: Any) -> None:
        """Raise ``error`` naming the key ``dotted`` unless ``value`` (None passes) meets the range."""
        if value is not None and not self.test(value):
            raise self.error(f"scenario key '{dotted}' {self.message}, got {_plain(value)!r}")


POSITIVE = Range("> 0, finite", lambda v: math.isfinite(v) and v > 0, "must be a positive finite number")
OPEN_UNIT = Range("(0, 1)", lambda v: 0.0 < v < 1.0, "must lie in the open interval (0, 1)")
UNIT = Range("[0, 1]", lambda v: 0.0 <= v <= 1.0, "must lie in [0, 1]")
FINITE = Range("finite", _finite_all, "must be finite")
AT_LEAST_1 = Range("integer >= 1", lambda v: v >= 1, "must be an integer >= 1")
# the most arms a scenario may have: the graph's matrices are dense (n, n) (134 MB each at
# 4096) and its eigen-decomposition O(n^3); the scene composes 1024 arms in about two seconds
MAX_AGENTS = 4096
AGENTS = Range(f"integer in 1..{MAX_AGENTS}", lambda v: 1 <= v <= MAX_AGENTS,
               f"must be an integer from 1 to {MAX_AGENTS} (the graph's matrices are dense n x n)")
NON_NEGATIVE_INT = Range("integer >= 0", lambda v: v >= 0, "must be a non-negative integer")
SIG_DELTA = Range(">= 0, finite (0 = exact sig)", lambda v: math.isfinite(v) and v >= 0,
                  "must be >= 0 (0 = exact sig)")
NON_NEGATIVE = Range(">= 0, finite", lambda v: math.isfinite(v) and v >= 0, "must be a finite number >= 0")
REST_RATIO = Range("[0, 1)", lambda v: math.isfinite(v) and 0.0 <= v < 1.0, "must lie in [0, 1)", ScheduleError)
LOSS_RATE = Range("[0, 1)", lambda v: math.isfinite(v) and 0.0 <= v < 1.0, "must lie in [0, 1)")
BURST = Range(">= 1, finite", lambda v: math.isfinite(v) and v >= 1.0, "must be a number of messages >= 1")
SECONDS = Range("> 0, finite", lambda v: math.isfinite(v) and v > 0,
                "must be a positive number of seconds", ScheduleError)


@dataclass(frozen=True)
class Needs:
    """When a key has an effect at all: ``active(scenario)`` is true when the scenario reads
    the key, and ``text`` says which setting that is, in words naming the key(s) it depends on
    (e.g. "links.loss = 'bernoulli' or 'gilbert_elliott'"). A key whose value differs from its
    resting values (the schema default, and the paper scenario's value that every file is
    merged on) while ``active`` is false would be recorded and ignored: it is refused
    (:func:`_check_needs`), and ``fts-mj keys`` lists the text."""

    text: str
    active: Callable[[Any], bool]

    def current(self, s: Any) -> str:
        """The keys ``text`` names, with this scenario's values: "links.loss = 'none'"."""
        import re

        names = dict.fromkeys(re.findall(r"\b([a-z_]+\.[a-z_]+)\b", self.text))
        shown = []
        for name in names:
            section, _, k = name.partition(".")
            if section in SECTIONS and k in {f.name for f in fields(SECTIONS[section])}:
                shown.append(f"{name} = {_word(s, name)}")
        return ", ".join(shown)


def _word(s: Any, dotted: str) -> str:
    """A key's value in scenario ``s`` as a file writes it ("off", 'none', [0.0, 2.5])."""
    section, _, k = dotted.partition(".")
    f = {f.name: f for f in fields(SECTIONS[section])}[k]
    return _word_of(f, getattr(getattr(s, section), k))


def key(default: Any, doc: str, *, unit: str | None = None, range: Range | None = None, label: str | None = None,
        rule: str | None = None, none: str | None = None, needs: Needs | None = None) -> Any:
    """A scenario key: a dataclass field whose metadata is the schema.

    ``doc``: one line of meaning; ``unit``: e.g. "rad/s"; ``range``: checked by
    :func:`_check_ranges`; ``label``: words for figure axes (default: ``doc``); ``rule``: a
    cross-key rule checked in code, shown by ``fts-mj keys``; ``none``: the TOML word that
    stands for None (TOML has no null), so that a resolved scenario.toml holds every key;
    ``needs``: the setting without which the key does nothing (:class:`Needs`)."""
    meta = {"doc": doc, "unit": unit, "range": range, "label": label, "rule": rule, "none": none, "needs": needs}
    return field(default=default, metadata=meta)


# settings several keys depend on (declared once, used in the fields below)
_MUJOCO_PLANT = Needs("plant.kind = 'mujoco'", lambda s: s.plant.kind == "mujoco")
_SINE = Needs("leader.kind = 'sine'", lambda s: s.leader.kind == "sine")
_GENERATED = Needs("schedule.rest_ratio set (a generated schedule)", lambda s: s.schedule.rest_ratio is not None)
_LOSSY = Needs(f"links.loss = {' or '.join(map(repr, LOSS.kinds[1:]))}", lambda s: s.links.loss != "none")
_BURSTY = Needs("links.loss = 'gilbert_elliott' or 'jamming'", lambda s: s.links.loss in ("gilbert_elliott", "jamming"))
_DELAYED = Needs("links.delay = 'constant' or 'uniform'", lambda s: s.links.delay != "none")


@dataclass(frozen=True)
class ModelConfig:
    """Where the MJCF files are and how the arms are laid out in the scene."""

    arm: str | tuple[str, ...] = key(
        "arm.xml", "MJCF of the arm, or a list of one per agent (same dof); relative paths are looked up in the "
        "project's models/ folder; PACKAGE:PATH is a file inside an installed package "
        "(dm_control:third_party/kinova/jaco_arm.xml)", rule="a list has one entry per agent (network.n_agents)",
        label="arm")
    scene: str = key("scene.xml", "MJCF of the scene the arms are attached to (floor, lights, camera)")
    spacing: float = key(2.5, "distance between neighbouring arm bases (grid in the x-z plane)", unit="m",
                         range=POSITIVE, label="base spacing")
    base_height: float = key(1.3, "height of the lowest row of bases above the floor", unit="m",
                             range=NON_NEGATIVE, label="base height")
    layout: Literal["grid", "row"] = key("grid", "grid: bases on a near-square grid in the x-z plane; row: one row "
                                         "along x at base_height (arms standing on the floor)", label="base layout")


@dataclass(frozen=True)
class PaperModelConfig:
    """The coefficients of the paper's printed model (34)-(36)."""

    a1: float = key(2.25, "coefficient a1 of the printed M(x) (34)", unit="kg m^2", range=FINITE, label="a₁")
    a2: float = key(0.1, "coefficient a2 of the printed model (34)-(35)", unit="kg m^2", range=FINITE, label="a₂")
    a3: float = key(0.04, "coefficient a3 of the printed model (34)-(35)", unit="kg m^2", range=FINITE, label="a₃")
    # printed as kg m^2; as a gravity coefficient it is kg m
    a4: float = key(0.2, "gravity coefficient a4 of the printed G(x) (36) (printed as kg m^2)", unit="kg m",
                    range=FINITE, label="a₄")
    a5: float = key(1.0, "gravity coefficient a5 of the printed G(x) (36)", unit="kg m", range=FINITE, label="a₅")
    g: float = key(9.8, "gravitational acceleration of the printed G(x) (36)", unit="m/s^2", range=FINITE,
                   label="gravity g")


@dataclass(frozen=True)
class PlantConfig:
    """[plant]: what is simulated (MuJoCo or an analytic model) and its gravity."""

    kind: Literal["mujoco", "analytic", "paper"] = key(
        "mujoco", "what is simulated: MuJoCo, the consistent analytic model, or the printed (34)-(36)",
        label="plant")
    # physical: MuJoCo's gravity of the MJCF arm; none: no gravity; paper: the printed
    # G(x) of (36) applied as a generalized force, gravity off (plant obeys (1) literally)
    gravity: Literal["physical", "none", "paper"] = key(
        "physical", "physical: the MJCF arm's gravity; none: off; paper: the printed G(x) of (36) as a force",
        needs=Needs("plant.kind = 'mujoco' or 'analytic', or controller.model = 'consistent' or 'nominal' (the printed "
                    "model (34)-(36) has its own G)",
                    lambda s: s.plant.kind != "paper" or s.controller.model not in ("plant", "paper")),
        label="gravity model")
    # the law's h: MuJoCo's bias C x' + G alone, or minus its passive forces (joint damping,
    # springs), which the paper's model does not have; friction loss and limits are
    # constraints and stay invisible to the controller either way
    compensate: Literal["bias", "bias+passive"] = key(
        "bias", "h of the law on MuJoCo: qfrc_bias (C x' + G), or qfrc_bias - qfrc_passive (also cancels damping "
        "and springs)", needs=Needs("plant.kind = 'mujoco' and controller.model = 'plant' or 'nominal' (the law's h "
                                    "comes from MuJoCo)",
                                    lambda s: s.plant.kind == "mujoco" and s.controller.model in ("plant", "nominal")),
        label="compensated forces")
    # model error and unmodelled friction: applied to the simulated plant only, never to
    # the controller's nominal model (controller.model = "nominal")
    payload: float | tuple[float, ...] = key(
        0.0, "point mass at each arm's tool tip (site 'tip', else the arm's last body), one value or one per agent",
        unit="kg", range=Range(">= 0, finite", lambda v: _all_at_least(v, 0.0),
                               "must be a finite mass >= 0, or a list of them"),
        rule="a list has one value per agent (network.n_agents)", needs=_MUJOCO_PLANT, label="payload")
    mass_scale: float = key(1.0, "factor on every link's mass and inertia, in the plant only", range=POSITIVE,
                            needs=_MUJOCO_PLANT, label="link mass scale")
    joint_damping: float = key(0.0, "viscous damping added to every arm joint of the plant (not compensated)",
                               unit="N m s/rad", range=NON_NEGATIVE, needs=_MUJOCO_PLANT,
                               label="added joint damping")
    frictionloss: float = key(0.0, "dry friction added to every arm joint of the plant (not compensated)",
                              unit="N m", range=NON_NEGATIVE, needs=_MUJOCO_PLANT,
                              label="added friction loss")


@dataclass(frozen=True)
class ActuatorConfig:
    """[actuator]: what the motors can deliver."""

    # set as each motor's forcerange (divided by its gear) when the scene is compiled, and
    # clipped alike in the analytic plants; the law does not know it
    torque_limit: float | tuple[float, ...] | None = key(
        None, "largest |joint torque| a motor delivers, one value or one per joint; \"off\": no limit", unit="N m",
        range=Range("> 0, finite", lambda v: _all_at_least(v, 0.0, strict=True),
                    "must be a positive finite torque, or a list of them"),
        none="off", rule="a list has one value per joint of the arm", label="torque limit")


@dataclass(frozen=True)
class ControlConfig:
    """[control]: when the law runs."""

    # the law runs every period / sim.dt physics steps with its Euler step set to the period;
    # the torque is held in between (zero-order hold) and the gate sampled at the ticks
    period: float | None = key(None, "control period; \"step\": every physics step (sim.dt)", unit="s",
                               range=POSITIVE, none="step", rule="a whole multiple of sim.dt, <= sim.t_final / 2",
                               label="control period")


@dataclass(frozen=True)
class SensorConfig:
    """[sensor]: what the controller measures of its own arm (the log keeps the true state too)."""

    position_noise: float = key(0.0, "std of the Gaussian noise on measured joint angles (seeded by sim.seed)",
                                unit="rad", range=NON_NEGATIVE, label="position noise")
    velocity_noise: float = key(0.0, "std of the Gaussian noise on measured joint velocities (seeded by sim.seed)",
                                unit="rad/s", range=NON_NEGATIVE, label="velocity noise")
    encoder_resolution: float = key(0.0, "measured angles are rounded to whole multiples of it; 0: exact",
                                    unit="rad", range=NON_NEGATIVE, label="encoder resolution")
    velocity: Literal["true", "difference"] = key(
        "true", "measured velocity: the true one (plus noise), or differenced measured angles over the period",
        label="velocity measurement")
    velocity_cutoff: float | None = key(None, "cutoff of a first-order filter on the measured velocity; \"off\": none",
                                        unit="Hz", range=POSITIVE, none="off", label="velocity filter cutoff")


@dataclass(frozen=True)
class LeaderConfig:
    """[leader]: the leader's trajectory x0(t): the paper's ramp (3), or a sine per joint."""

    # ramp: x0 = position + velocity t, the paper's (3); sine: x0 = offset + amplitude
    # sin(2 pi frequency t + phase) per joint, a time-varying velocity outside the theory
    kind: Literal[LEADER.kinds] = key("ramp", f"the leader's trajectory: {LEADER.describe()}", label="leader kind")
    velocity: tuple[float, ...] = key((0.2, 0.3), "the leader's constant velocity Q of (3), per joint (ramp)",
                                      unit="rad/s", range=FINITE, rule="one value per joint of the arm",
                                      label="leader velocity Q")
    position: tuple[float, ...] = key((0.0, 0.0), "the leader's position x0(0), per joint (ramp)", unit="rad",
                                      range=FINITE, rule="one value per joint of the arm",
                                      label="leader position x₀(0)")
    offset: tuple[float, ...] = key((), "centre of the sine leader, per joint (sine)", unit="rad", range=FINITE,
                                    rule="one value per joint of the arm", needs=_SINE, label="sine offset")
    amplitude: tuple[float, ...] = key((), "amplitude of the sine leader, per joint (sine)", unit="rad",
                                       range=FINITE, rule="one value per joint of the arm", needs=_SINE, label="sine amplitude")
    frequency: tuple[float, ...] = key((), "frequency of the sine leader, per joint (sine)", unit="Hz",
                                       range=FINITE, rule="one value per joint of the arm", needs=_SINE, label="sine frequency")
    phase: tuple[float, ...] = key((), "phase of the sine leader, per joint (sine)", unit="rad", range=FINITE,
                                   rule="one value per joint of the arm", needs=_SINE, label="sine phase")


@dataclass(frozen=True)
class NetworkConfig:
    """[network]: the followers, the graph G, the leader's pins, and the estimator graph G_B of (19)."""

    n_agents: int = key(4, "number of follower arms N", range=AGENTS, label="number of arms N")
    topology: Literal["ring", "path", "star", "complete", "grid", "random", "custom"] = key(
        "ring", "communication graph G among the followers", label="topology")
    edges: tuple[tuple[int, int], ...] = key(
        (), "follower pairs [i, j] (1-based) of topology = \"custom\"", rule="each i, j in 1..n_agents",
        needs=Needs("network.topology = 'custom'", lambda s: s.network.topology == "custom"), label="edges")
    pins: tuple[int, ...] | str = key(
        (1,), "followers the leader talks to (1-based), or \"first K\"", rule="each in 1..n_agents",
        label="pinned followers")
    edge_probability: float = key(0.3, "probability of each extra edge of topology = \"random\"", range=UNIT,
                                  needs=Needs("network.topology = 'random'", lambda s: s.network.topology == "random"),
                                  label="edge probability")
    # estimator graph G_B of (19); None means G_B = G (the paper's reading)
    estimator_edges: tuple[tuple[int, int], ...] | None = key(
        None, "edges of the estimator graph G_B of (19); \"same\": G's edges", none="same",
        rule="each i, j in 1..n_agents", label="estimator edges")
    estimator_pins: tuple[int, ...] | None = key(
        None, "pins of the estimator graph G_B of (19); \"same\": network.pins", none="same",
        rule="each in 1..n_agents", label="estimator pins")


@dataclass(frozen=True)
class ScheduleConfig:
    """[schedule]: the rest intervals of the intermittent communication, given or generated."""

    # rest intervals [s_m, t_{m+1}) in seconds; communication elsewhere
    rest_intervals: tuple[Pair, ...] = key(
        (), "rest intervals [s_m, t_{m+1}) (no communication); communication elsewhere", unit="s",
        rule="sorted, disjoint, 0 < start < end <= sim.t_final (unless clip_to_run), each >= sim.dt long",
        needs=Needs("schedule.rest_ratio = \"off\", or links.schedule = 'per_link' (otherwise a generated schedule "
                    "replaces them)", lambda s: s.schedule.rest_ratio is None or s.links.schedule == "per_link"),
        label="rest intervals")
    # when rest_ratio is set, a random aperiodic schedule is generated instead
    rest_ratio: float | None = key(
        None, "target maximum rest ratio ε of a generated schedule (replaces rest_intervals); \"off\": use "
        "rest_intervals", range=REST_RATIO, none="off", label="rest ratio ε")
    rho: float | None = key(None, "shortest communication interval ρ of a generated schedule; \"auto\": 0.1 μ "
                            "(at most (1 − ε) μ)",
                            unit="s", range=SECONDS, none="auto", needs=_GENERATED,
                            label="shortest communication ρ")
    # the generator's defaults (fts_mj.network.generator.default_targets): with rho given, an
    # auto mu of 2 s could be shorter than rho itself, so it scales with rho instead
    mu: float | None = key(None, "longest cycle μ of a generated schedule; \"auto\": 2 s, or max(10 ρ, ρ / (1 − ε)) "
                           "when schedule.rho is set", unit="s",
                           range=SECONDS, none="auto", needs=_GENERATED,
                           label="longest cycle μ")
    # rest intervals reaching past sim.t_final are cut there (dropped when they start after
    # it, or when the cut leaves less than one step), so a short run of a long scenario just
    # works; false makes them an error instead
    clip_to_run: bool = key(True, "cut rest intervals that reach past sim.t_final at the end of the run "
                            "(false: refuse them)",
                            needs=Needs("listed rest intervals: schedule.rest_intervals (with schedule.rest_ratio = "
                                        "\"off\" or links.schedule = 'per_link') or links.rest_intervals",
                                        lambda s: bool((s.schedule.rest_ratio is None or s.links.schedule == "per_link")
                                                       and s.schedule.rest_intervals or s.links.rest_intervals)),
                            label="clip schedule to the run")


class LinkIntervals(tuple):
    """[links.rest_intervals]: ((\"i-j\", ((start, end), ...)), ...) sorted by link key, i < j
    (0 the leader); a TOML table keyed \"i-j\" in files and in :meth:`Scenario.to_dict`."""

    def as_dict(self) -> dict[str, list[list[float]]]:
        """{"i-j": [[start, end], ...]} [s], as TOML writes it."""
        return {k: [list(p) for p in v] for k, v in self}


@dataclass(frozen=True)
class LinksConfig:
    """[links]: networks as they are: per-link schedules and packet loss (off by default: the
    paper's global schedule, every message delivered while it communicates)."""

    schedule: Literal["global", "per_link"] = key(
        "global", "global: the [schedule] opens and closes every link at once; per_link: each undirected link "
        "i-j also gets its own schedule drawn from schedule.rest_ratio/rho/mu, seeded by (sim.seed, link), and "
        "[schedule].rest_intervals stays the global one", label="link schedules")
    loss: Literal[LOSS.kinds] = key("none", f"packet loss per link and message: {LOSS.describe()}",
                                    label="loss model")
    loss_rate: float = key(0.0, "mean loss probability per message", range=LOSS_RATE, needs=_LOSSY,
                           label="loss rate")
    burst_length: float = key(1.0, "mean burst length of gilbert_elliott, the burst of jamming, in messages",
                              range=BURST, rule=">= loss_rate / (1 - loss_rate) (gilbert_elliott)", needs=_BURSTY,
                              label="mean burst length")
    max_burst: int | None = key(None, "longest run of lost messages on a link; \"off\": no cap",
                                range=AT_LEAST_1, none="off", needs=_LOSSY, label="longest burst")
    # a message carries its send time and is used once it has arrived (send tick + delay
    # steps); one arriving after a newer one was used is discarded
    delay: Literal["none", "constant", "uniform"] = key(
        "none", "delivery delay per message: none; constant (links.delay_min); uniform in [delay_min, delay_max] "
        "in whole steps, drawn per (sim.seed, link, tick, exchange)", label="delay model")
    delay_min: float = key(0.0, "the constant delay, or the shortest uniform one", unit="s", range=NON_NEGATIVE,
                           rule="a whole number of steps of sim.dt", needs=_DELAYED, label="delay")
    delay_max: float | None = key(None, "the longest uniform delay; \"same\": links.delay_min", unit="s",
                                  range=NON_NEGATIVE, none="same",
                                  rule="a whole number of steps of sim.dt, >= links.delay_min", needs=_DELAYED,
                                  label="longest delay")
    stale: Literal["drop", "hold"] = key(
        "drop", "a link with no new message at a tick: drop (its term vanishes, as in the paper's rest); hold "
        "(the last message received is used again, its age logged)", label="stale data")
    # explicit rest intervals of single links, combined with the global schedule (and the
    # generated per-link ones): a link delivers only when all of its schedules are up
    rest_intervals: LinkIntervals = key(
        LinkIntervals(), "rest intervals of single links, a table keyed \"i-j\" (0 the leader) of [[start, end], ...]", unit="s",
        rule="each key a link of G or G_B; intervals as schedule.rest_intervals", label="link rest intervals")


@dataclass(frozen=True)
class GainsConfig:
    """[gains]: gains of the law (16)-(19), (25)."""

    k1: float = key(8.0, "control gain k1 of (16)-(18)", range=POSITIVE, label="gain k₁")
    k2: float = key(3.0, "control gain k2 of (16)-(18)", range=POSITIVE, label="gain k₂")
    k3: float = key(3.0, "control gain k3 of (16)-(18)", range=POSITIVE, label="gain k₃")
    k4: float = key(2.0, "control gain k4 of (16)-(18)", range=POSITIVE, label="gain k₄")
    a: float = key(0.5, "control gain a of (16)-(18)", range=POSITIVE, label="gain a")
    y: float = key(1.2, "control gain y of (16)-(18)", range=POSITIVE, label="gain y")
    y1: float = key(1.2, "estimator gain of (19) (the paper prints one y)", range=POSITIVE, label="estimator gain y₁")
    u: float = key(0.7, "estimator exponent u of (19)", range=OPEN_UNIT, label="estimator exponent u")
    alpha: float = key(0.3, "exponent α of (16), (17)", range=OPEN_UNIT, label="exponent α")


@dataclass(frozen=True)
class ControllerConfig:
    """[controller]: how the law is computed: implementation, model, boundary layers, φ' of (25)."""

    # compiled: all followers in one numba kernel (fast path); reference: one FollowerAgent
    # object per follower, messages routed one by one through the gate. Both compute the
    # same torques (to 1e-12, tested).
    implementation: Literal["compiled", "reference"] = key(
        "compiled", "compiled: one numba kernel for all followers; reference: one object per follower, "
        "messages routed one by one (same torques to 1e-12)", label="implementation")
    # where the controller's M, C x', G come from: the plant it runs on, or an analytic model
    model: Literal["plant", "consistent", "paper", "nominal"] = key(
        "plant", "where the controller's M, C x', G come from: the plant, an analytic model, or nominal: a "
        "separately compiled copy of the arms without plant.payload, mass_scale, joint_damping, frictionloss",
        label="controller model")
    # boundary layer on sig(z)^alpha of (16), (17): |z| < sig_delta is replaced by its
    # linear chord. 0 is the paper's exact law.
    sig_delta: float = key(0.0, "boundary layer of sig(z)^α in (16), (17): |z| below it uses the linear chord",
                           range=SIG_DELTA, label="boundary layer δ")
    # the same for sig(.)^u of the estimator (19); its exact discrete-time limit cycle is
    # ~1e-10 at dt = 1 ms, so the paper's law is kept by default
    estimator_sig_delta: float = key(0.0, "the same boundary layer for sig(.)^u of the estimator (19)",
                                     range=SIG_DELTA, label="estimator boundary layer")
    # phi' in (25): analytic one-sided derivative, with |z|^(alpha-1) floored at
    # phi_dot_floor, or a backward difference of phi (zero on the first tick of a
    # communication interval, where phi jumps)
    phi_dot: Literal["analytic", "backward"] = key(
        "analytic", "φ' in (25): analytic one-sided derivative, or a backward difference of φ",
        needs=Needs("controller.discretization = 'explicit' (implicit steps φ itself)",
                    lambda s: s.controller.discretization == "explicit"), label="φ' treatment")
    phi_dot_floor: float = key(1e-3, "floor on |z| in the analytic φ' (the exact α|z|^(α-1) is singular at 0)",
                               unit="rad", range=POSITIVE,
                               needs=Needs("controller.phi_dot = 'analytic' and controller.discretization = 'explicit'",
                                           lambda s: s.controller.phi_dot == "analytic"
                                           and s.controller.discretization == "explicit"), label="φ' floor")
    # which law the followers run (fts_mj.control.law): resolved and checked when a run is set up
    law: str = key("paper", "the followers' law: paper (16)-(19), (25); a shipped baseline (linear, mei_ren_ma); "
                   "FILE.py:CLASS or MODULE:CLASS, a subclass of fts_mj.control.law.Law", label="law")
    params: Table = key(Table(), "the law's own parameters, a table [controller.params] (NAME = value); each "
                        "law declares its names and types (the paper's law reads [gains] instead)",
                        rule="names and types the law declares", label="law parameters")
    # explicit: every sig term at the current sample (the law as printed); implicit: the
    # estimator, s and φ of each agent by backward Euler, neighbours held, one scalar equation
    # per joint (docs/discretization.md); phi_dot is then unused. Implicit removes the
    # chattering on the paper's ring but fails on dense graphs and with uncancelled friction
    # (README, "The exact law without chattering")
    discretization: Literal["explicit", "implicit"] = key(
        "explicit", "explicit: the law sampled as printed (forward Euler); implicit: backward Euler of the "
        "estimator (19), s (17)-(18) and φ (16) of each agent, neighbours held", label="discretization")


@dataclass(frozen=True)
class TheoryConfig:
    """[theory]: l1, l2 of Theorem 2's conditions and the bounds."""

    l1: float = key(2.1, "l1 of the theory's bounds (Theorems 1, 2)", range=POSITIVE, label="l₁")
    l2: float = key(1.6, "l2 of the theory's bounds (Theorems 1, 2)", range=POSITIVE, label="l₂")


@dataclass(frozen=True)
class InitialConfig:
    """[initial]: initial angles, velocities and velocity estimates, given or drawn."""

    x: tuple[tuple[float, ...], ...] | Literal["random"] = key(
        "random", "initial joint angles, one list of dof values per arm; \"random\": drawn from sim.seed",
        unit="rad", range=FINITE, rule="one list per agent (network.n_agents), one value per joint",
        label="initial angles")
    xd: tuple[tuple[float, ...], ...] | Literal["random"] = key(
        "random", "initial joint velocities, one list of dof values per arm; \"random\": drawn from sim.seed",
        unit="rad/s", range=FINITE, rule="one list per agent (network.n_agents), one value per joint",
        label="initial velocities")
    vhat: tuple[tuple[float, ...], ...] | Literal["zeros"] = key(
        "zeros", "initial velocity estimates v̂(0), one list of dof values per arm", unit="rad/s", range=FINITE,
        rule="one list per agent (network.n_agents), one value per joint", label="initial estimates")
    x_range: Pair = key((0.0, 2.5), "uniform range [low, high] of drawn initial angles", unit="rad", range=FINITE,
                        rule="low <= high", needs=Needs("initial.x = \"random\"", lambda s: s.initial.x == "random"),
                        label="range of initial angles")
    xd_range: Pair = key((0.0, 1.0), "uniform range [low, high] of drawn initial velocities", unit="rad/s",
                         range=FINITE, rule="low <= high",
                         needs=Needs("initial.xd = \"random\"", lambda s: s.initial.xd == "random"),
                         label="range of initial velocities")


@dataclass(frozen=True)
class SimConfig:
    """[sim]: time step, duration, logging, seed and torque limit."""

    dt: float = key(1e-3, "physics and control step", unit="s", range=POSITIVE, rule="<= sim.t_final",
                    label="time step dt")
    t_final: float = key(15.0, "simulated duration", unit="s", range=POSITIVE,
                         rule="a whole number of steps of sim.dt", label="duration")
    log_every: int = key(1, "log one step in log_every", range=AT_LEAST_1, label="log interval")
    seed: int = key(0, "seed of everything drawn (initial states, random graphs, generated schedules)",
                    range=NON_NEGATIVE_INT, label="seed")
    max_torque: float = key(1e6, "a larger |τ| stops the run as diverged", unit="N m", range=POSITIVE,
                            label="torque limit")


@dataclass(frozen=True)
class MetricsConfig:
    """[metrics]: settling tolerances of the position, velocity and estimator errors."""

    tol_position: float = key(1e-2, "settling tolerance of the position error", unit="rad", range=POSITIVE,
                              label="position tolerance")
    tol_velocity: float = key(1e-2, "settling tolerance of the velocity error", unit="rad/s", range=POSITIVE,
                              label="velocity tolerance")
    tol_estimator: float = key(1e-6, "settling tolerance of the estimator error", unit="rad/s", range=POSITIVE,
                               label="estimator tolerance")
    requirement_step: float = key(
        1e-2, "sampling step of the signals the requirements ([[requirements]]) are judged on (each sample "
        "the largest error or torque up to the next)", unit="s", range=POSITIVE, rule="rounded to a whole number (>= 1) of logged steps",
        label="requirement sampling step")


@dataclass(frozen=True)
class Requirement:
    """One ``[[requirements]]`` entry: a name and a formula in signal temporal logic over the
    run's signals (:func:`requirement_signals`), e.g. ``always[8, end] (e_x <= 0.01)``."""

    name: str
    formula: str


def requirement_signals(n_agents: int) -> dict[str, str]:
    """The signals a requirement may name, each with its meaning and unit: the largest errors
    and torque over agents and joints, the same per agent (suffix _1 .. _N, agent 1-based), the
    saturation fraction and the global schedule's state."""
    out = {"e_x": "max over agents and joints of |x_i - x0| [rad]",
           "e_v": "max over agents and joints of |x_i' - x0'| [rad/s]",
           "e_vhat": "max over agents and joints of |v̂_i - x0'| [rad/s] (laws with an estimator)",
           "tau": "max over agents and joints of |τ| applied [N m]",
           "sat": "fraction of all joints whose commanded |τ| exceeds actuator.torque_limit (0 without a limit)",
           "schedule_up": "1 while the global schedule communicates, 0 during its rest"}
    for i in range(1, n_agents + 1):
        out[f"e_x_{i}"] = f"max over joints of |x_{i} - x0| [rad]"
        out[f"e_v_{i}"] = f"max over joints of |x_{i}' - x0'| [rad/s]"
        out[f"e_vhat_{i}"] = f"max over joints of |v̂_{i} - x0'| [rad/s]"
        out[f"tau_{i}"] = f"max over joints of agent {i}'s |τ| [N m]"
    return out


SECTIONS: dict[str, type] = {
    "model": ModelConfig,
    "paper_model": PaperModelConfig,
    "plant": PlantConfig,
    "actuator": ActuatorConfig,
    "control": ControlConfig,
    "sensor": SensorConfig,
    "leader": LeaderConfig,
    "network": NetworkConfig,
    "schedule": ScheduleConfig,
    "gains": GainsConfig,
    "controller": ControllerConfig,
    "theory": TheoryConfig,
    "initial": InitialConfig,
    "sim": SimConfig,
    "metrics": MetricsConfig,
    "links": LinksConfig,
}


@dataclass(frozen=True)
class Scenario:
    """A fully validated scenario. Build with :func:`load_scenario` or :meth:`replace`."""

    model: ModelConfig = field(default_factory=ModelConfig)
    paper_model: PaperModelConfig = field(default_factory=PaperModelConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    theory: TheoryConfig = field(default_factory=TheoryConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    links: LinksConfig = field(default_factory=LinksConfig)
    requirements: tuple[Requirement, ...] = ()  # [[requirements]], in file order
    source: str = field(default="<defaults>", compare=False)

    def __post_init__(self) -> None:
        _check_ranges(self)
        _check_requirements(self)
        # the graphs and the schedule validate themselves (Assumption 2.1, interval order), built
        # by the same builder as the run's (so per_link checks the listed global schedule it
        # runs); nothing built here is kept: the run's Setup builds its own, once
        from fts_mj.network.build import run_schedule

        _check_network(self.network, self.sim.seed)
        _check_against_dt(run_schedule(self), self.sim.dt)

    # -- conversions -------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict of every key (tuples become lists; None becomes the key's TOML
        word for it, e.g. ``"off"``, since TOML has no null)."""
        out: dict[str, dict[str, Any]] = {}
        for name in SECTIONS:
            section = getattr(self, name)
            out[name] = {}
            for f in fields(section):
                value = getattr(section, f.name)
                if value is None:
                    value = f.metadata["none"]
                    if value is None:  # pragma: no cover - tested: every optional key has a word
                        raise TypeError(f"{name}.{f.name} is None but its schema names no word for it")
                out[name][f.name] = _plain(value)
        if self.requirements:  # absent when none: the TOML (and a sweep's run keys) stay as they were
            out["requirements"] = [{"name": r.name, "formula": r.formula} for r in self.requirements]
        return out

    def to_toml(self) -> str:
        """The resolved scenario as TOML text, every key written, with a header comment."""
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
            if key == REQUIREMENTS:  # the whole list: [{"name": ..., "formula": ...}, ...]
                data[key] = list(value)
                continue
            _set_dotted(data, key, value)
        changed = [*(f"{n}.{k}" for n, v in sections.items() for k in dict(v)), *(overrides or {})]
        # the origin, truthfully: not the file's name alone once keys of it were replaced
        source = f"{self.source} with {', '.join(changed)} replaced" if changed else self.source
        return scenario_from_dict(data, source=source)

    def get(self, dotted: str) -> Any:
        """Value of a dotted key, e.g. ``scenario.get("gains.k1")``."""
        section, _, key = dotted.partition(".")
        _check_key(section, key)
        return getattr(getattr(self, section), key)


# -- loading -----------------------------------------------------------------------------

def load_scenario(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load a scenario TOML file (the paper's Section 4 when ``path`` is None); a bare name
    such as ``"jaco"`` is a scenario shipped in fts_mj/scenarios/ (:func:`scenario_file`).

    Keys a file leaves out take the values of the paper's scenario, so a file need only say
    what differs from it.
    """
    base = _read_toml(PAPER_SCENARIO)
    source = str(PAPER_SCENARIO)
    if path is not None:
        path = scenario_file(path)
        user = _read_toml(path)
        for section, values in user.items():
            if section == REQUIREMENTS:  # an array of tables, not a section of keys: the file's list replaces
                base[section] = values
                continue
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
    """A validated Scenario from {section: {key: value}}; sections and keys left out take the schema defaults."""
    built = {}
    requirements = _requirements(data.get(REQUIREMENTS, []))
    for section, values in data.items():
        if section == REQUIREMENTS:
            continue
        if section not in SECTIONS:
            raise ScenarioError(_unknown(section, list(SECTIONS), "section"))
        cls = SECTIONS[section]
        hints = _hints(cls)
        kwargs = {}
        words = {f.name: f.metadata.get("none") for f in fields(cls)}
        for key, value in values.items():
            _check_key(section, key)
            kwargs[key] = _convert(value, hints[key], f"{section}.{key}", none=words[key])
        built[section] = cls(**kwargs)
    return Scenario(**built, requirements=requirements, source=source)


REQUIREMENTS = "requirements"  # the TOML array of tables [[requirements]]


def _requirements(value: Any) -> tuple[Requirement, ...]:
    """``[[requirements]]`` as Requirements: each a table of exactly ``name`` and ``formula``,
    names unique (the formulas are checked against the run's signals by the Scenario)."""
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(f"requirements must be an array of tables [[requirements]] with name and formula, "
                            f"got {value!r}")
    out, seen = [], set()
    for k, entry in enumerate(value):
        if isinstance(entry, Requirement):
            entry = {"name": entry.name, "formula": entry.formula}
        if not isinstance(entry, Mapping) or set(entry) != {"name", "formula"}:
            got = sorted(entry) if isinstance(entry, Mapping) else entry
            raise ScenarioError(f"requirements[{k}] must be a table with exactly the keys name and formula, "
                                f"got {got!r}")
        name, formula = entry["name"], entry["formula"]
        if name in seen:
            raise ScenarioError(f"requirement {name!r} is named twice: each requirement needs its own name")
        seen.add(name)
        out.append(Requirement(name, formula))
    return tuple(out)


def _check_requirements(s: "Scenario") -> None:
    """Each requirement's name, formula and signals (one line naming the requirement)."""
    from fts_mj import stl

    known = requirement_signals(s.network.n_agents)
    for r in s.requirements:
        stl.check(r.name, r.formula, known, s.sim.t_final)


def all_keys() -> list[str]:
    """Every dotted scenario key, e.g. "gains.k1", in schema order."""
    return [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in fields(cls)]


def schema() -> list[dict[str, Any]]:
    """Every scenario key as the validation sees it: ``key``, ``type`` (words), ``default``
    (the paper's scenario's value, which a key left out of a file takes, as TOML writes it), ``range`` (checked generically), ``rule`` (cross-key, checked in
    code), ``needs`` (the setting without which the key does nothing, :class:`Needs`), ``unit``, ``label``
    (figure axes) and ``doc`` (one line of meaning)."""
    paper = load_scenario().to_dict()  # what a key left out of a file takes
    out = []
    for section, cls in SECTIONS.items():
        hints = _hints(cls)
        for f in fields(cls):
            m = f.metadata
            default = paper[section][f.name]
            out.append({"key": f"{section}.{f.name}",
                        "type": _type_name(hints[f.name], none=m["none"]).removeprefix("a ").removeprefix("an "),
                        "default": _plain(default), "range": m["range"].text if m["range"] else None,
                        "rule": m["rule"], "needs": m["needs"].text if m["needs"] else None, "unit": m["unit"],
                        "label": m["label"] or m["doc"], "doc": m["doc"]})
    return out


def axis_label(dotted: str) -> str:
    """Words and unit of a key for a figure axis, e.g. "rest ratio ε" or "time step dt [s]";
    the key itself when it is not a scenario key."""
    section, _, name = dotted.partition(".")
    cls = SECTIONS.get(section)
    f = {f.name: f for f in fields(cls)}.get(name) if cls else None
    if f is None:
        return dotted
    label = f.metadata["label"] or f.metadata["doc"]
    return f"{label} [{f.metadata['unit']}]" if f.metadata["unit"] else label


# the most a scenario file may hold [B]: a scenario is a few KiB of TOML (listed states and
# rest intervals of a thousand arms stay well under this); more is a wrong file, or an endless
# one (/dev/zero, a pipe), which would otherwise be read until memory runs out
MAX_CONFIG_BYTES = 4 * 2**20
_CHUNK = 2**16  # read in pieces: Ctrl-C and SIGTERM are seen between them


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:  # a FIFO blocks here until written to; a signal still ends it
            chunks, size = [], 0
            while size <= MAX_CONFIG_BYTES and (chunk := fh.read(_CHUNK)):
                chunks.append(chunk)
                size += len(chunk)
        if size > MAX_CONFIG_BYTES:
            raise ScenarioError(f"scenario file {str(path)!r} holds more than {MAX_CONFIG_BYTES // 2**20} MiB (or never "
                                "ends, as /dev/zero or a pipe): a scenario is a few KiB of TOML; give a scenario file")
        return tomllib.loads(b"".join(chunks).decode("utf-8"))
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
    name, sub, param = key.partition(".")
    if section == "controller" and name == "params" and sub:  # one entry of the free-form table
        if not param:
            raise ScenarioError(f"scenario key {dotted!r} must be controller.params.NAME (e.g. controller.params.kp)")
        table = dict(data.setdefault(section, {}).get("params") or {})
        table[param] = value
        data[section]["params"] = table
        return
    _check_key(section, key)
    data.setdefault(section, {})[key] = value


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, LinkIntervals):
        return value.as_dict()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


@functools.cache
def _hints(cls) -> dict[str, Any]:
    """The resolved annotations of a schema section's class (``typing.get_type_hints``: it
    compiles each string annotation again on every call, half of validating a scenario)."""
    return typing.get_type_hints(cls)


def _type_name(tp: Any, none: str | None = None) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a, none) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            inner = typing.get_args(args[0])
            if typing.get_origin(args[0]) is tuple and len(inner) == 2 and inner[1] is Ellipsis:
                return "a list of lists of numbers"
            if typing.get_origin(args[0]) is tuple:
                return "a list of [" + ", ".join(_type_name(a).removeprefix("a ").removeprefix("an ")
                                                for a in typing.get_args(args[0])) + "] pairs"
            return f"a list of {_type_name(args[0]).removeprefix('a ').removeprefix('an ')}s"
        if all(a is float for a in args):
            return f"a list of {len(args)} numbers"
        return f"a list of {len(args)} integers" if all(a is int for a in args) else "a list"
    if tp is Table:
        return "a table"
    if tp is LinkIntervals:
        return 'a table of "i-j" = [[start, end], ...]'
    if tp is type(None):
        return f'"{none}"' if none else "absent"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _link_intervals(value: Any, key: str) -> LinkIntervals:
    """A TOML table {"i-j": [[start, end], ...]} as :class:`LinkIntervals` (keys as "low-high")."""
    if isinstance(value, LinkIntervals):
        return value
    if not isinstance(value, Mapping):
        raise ScenarioError(f"scenario key '{key}' must be a table of \"i-j\" = [[start, end], ...] "
                            f"(e.g. [links.rest_intervals] \"1-2\" = [[2.0, 3.5]]), got {value!r}")
    out = {}
    for name, pairs in value.items():
        a, sep, b = str(name).partition("-")
        if not (sep and a.strip().isdigit() and b.strip().isdigit()) or int(a) == int(b):
            raise ScenarioError(f"scenario key '{key}' has the key {name!r}: a link is \"i-j\", two different "
                                "node numbers (0 the leader, 1..N the followers)")
        i, j = sorted((int(a), int(b)))
        pk = f"{key}.{name}"
        conv = _convert(pairs, tuple[tuple[float, float], ...], pk)
        if f"{i}-{j}" in out:
            raise ScenarioError(f"scenario key '{key}' names link {i}-{j} twice")
        out[f"{i}-{j}"] = conv
    return LinkIntervals(sorted(out.items(), key=lambda kv: tuple(int(v) for v in kv[0].split("-"))))


def _convert(value: Any, tp: Any, key: str, *, none: str | None = None) -> Any:
    """Convert a TOML value to the annotated type, or raise naming the key and the type.
    ``none`` is the key's TOML word for None (e.g. "off")."""
    origin = typing.get_origin(tp)
    # the message is made only when raised: words for the type cost more than the conversion
    def bad() -> ScenarioError:
        return ScenarioError(f"scenario key '{key}' must be {_type_name(tp, none)}, got {value!r}")

    if tp is LinkIntervals:
        return _link_intervals(value, key)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            if arg is type(None):
                if value is None or (none is not None and value == none):
                    return None
                continue
            try:
                return _convert(value, arg, key)
            except ScenarioError:
                pass
        raise bad()
    if origin is Literal:
        if value in typing.get_args(tp):
            return value
        raise bad()
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad()
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            if "edges[" in key:  # the one fixed-length list a user writes by hand most
                raise ScenarioError(f"scenario key '{key}' = {value!r}: an edge is a pair [i, j] of followers, "
                                    f"got {len(value)} numbers")
            raise bad()
        return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad()
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise bad()
        return value
    if tp is str:
        if not isinstance(value, str):
            raise bad()
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise bad()
        return value
    if tp is Table:
        if not isinstance(value, Mapping):
            raise bad()
        return Table(value)
    raise bad()  # pragma: no cover - an annotation this converter does not know


# -- range checks (types are already right here) -----------------------------------------

@functools.lru_cache(maxsize=64)
def _check_network(network: NetworkConfig, seed: int) -> None:
    """G and G_B of ``network`` meet Assumption 2.1 (raises GraphError). Cached on the frozen
    config: replace() on any other key does not check the (N x N) graph again."""
    from fts_mj.network.build import build_graphs

    build_graphs(network, seed=seed)


def _check_against_dt(schedule, dt: float) -> None:
    """An interval shorter than a control step could be skipped by the sampled gate."""
    from fts_mj.errors import ScheduleError

    for t_m, s_m, e_m in schedule.cycles:
        for what, length in (("communication interval", s_m - t_m), ("rest interval", e_m - s_m)):
            if length < dt * (1 - 1e-9):
                a, b = (t_m, s_m) if what[0] == "c" else (s_m, e_m)
                raise ScheduleError(f"the {what} [{a!r}, {b!r}] s is shorter than sim.dt = {dt!r} s: "
                                    "the gate, sampled once a step, could miss it")


@functools.lru_cache(maxsize=1)
def _paper_values() -> dict[str, Any]:
    """{dotted key: value} of the keys paper.toml sets, converted as the schema types them."""
    out = {}
    for section, values in _read_toml(PAPER_SCENARIO).items():
        cls = SECTIONS[section]
        hints = _hints(cls)
        words = {f.name: f.metadata.get("none") for f in fields(cls)}
        for name, value in values.items():
            out[f"{section}.{name}"] = _convert(value, hints[name], f"{section}.{name}", none=words[name])
    return out


def _check_needs(s: Scenario) -> None:
    """The one rule for keys that act only with another setting (their :class:`Needs`): such a
    key may keep a resting value (its schema default, or the paper scenario's value, which every
    file inherits) while the setting is off; any other value would be recorded in the run and
    ignored by it, so it is refused, naming the key and the key it depends on."""
    paper = _paper_values()
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            needs = f.metadata.get("needs")
            if needs is None:
                continue
            dotted = f"{section}.{f.name}"
            value = getattr(getattr(s, section), f.name)
            resting = [f.default if f.default_factory is MISSING else f.default_factory()]
            if dotted in paper:
                resting.append(paper[dotted])
            if any(value == r for r in resting) or needs.active(s):
                continue
            raise ScenarioError(f"scenario key '{dotted}' = {_word(s, dotted)} has no effect with {needs.current(s)}: "
                                f"it is read only with {needs.text}; set that, or leave '{dotted}' at "
                                f"{_word_of(f, resting[-1])}")


def _word_of(f, value: Any) -> str:
    """The value ``value`` of the key (field) ``f`` as a file writes it, cut to ~60 characters."""
    if value is None:
        return f'"{f.metadata.get("none")}"'
    value = _plain(value)
    text = repr(value) if isinstance(value, str) else str(value).replace("True", "true").replace("False", "false")
    if len(text) > 60 and isinstance(value, list):  # a list of states: its first entry says what it is
        text = f"[{value[0]}, ...] ({len(value)} entries)"
    return text


def _check_ranges(s: Scenario) -> None:
    # one key at a time, from the schema's ranges (what ``fts-mj keys`` lists)
    for section in SECTIONS:
        for f in fields(SECTIONS[section]):
            if f.metadata.get("range") is not None:
                f.metadata["range"].check(f"{section}.{f.name}", getattr(getattr(s, section), f.name))
    # keys that do nothing without another key's setting (the schema's ``needs``)
    _check_needs(s)
    # cross-key rules (listed as "rule" by ``fts-mj keys``)
    if s.sim.dt > s.sim.t_final:
        raise ScenarioError(f"scenario key 'sim.dt' ({s.sim.dt}) must not exceed sim.t_final ({s.sim.t_final})")
    steps = s.sim.t_final / s.sim.dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError(f"sim.t_final = {s.sim.t_final:g} s is not a whole number of steps of sim.dt = {s.sim.dt:g} s "
                            f"({steps:.6g} steps)")
    if s.control.period is not None:
        k = s.control.period / s.sim.dt
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            raise ScenarioError(f"scenario key 'control.period' = {s.control.period!r} s must be a whole multiple of "
                                f"sim.dt = {s.sim.dt!r} s (got {k:.6g} steps)")
        if s.control.period > s.sim.t_final / 2:
            # one tick at t = 0 and its torque held to the end: no feedback at all (period = 20 s
            # in a 1 s run ended 91 rad off, silently)
            raise ScenarioError(f"scenario key 'control.period' = {s.control.period!r} s leaves fewer than 2 control "
                                f"ticks in sim.t_final = {s.sim.t_final!r} s (the first torque would be held to the "
                                f"end): use a period <= {s.sim.t_final / 2:g} s, or \"step\"")
    payload = s.plant.payload
    if isinstance(payload, tuple) and len(payload) != s.network.n_agents:
        raise ScenarioError(f"scenario key 'plant.payload' lists {len(payload)} masses but network.n_agents = "
                            f"{s.network.n_agents}: give one value for all agents, or one per agent")
    if s.controller.model == "nominal" and s.plant.kind != "mujoco":
        raise ScenarioError(f"controller.model = 'nominal' is a copy of the MuJoCo scene, but plant.kind = "
                            f"{s.plant.kind!r}: use plant.kind = 'mujoco'")
    for key in ("initial.x_range", "initial.xd_range"):
        lo, hi = s.get(key)
        if lo > hi:
            raise ScenarioError(f"scenario key '{key}' must be [low, high] with low <= high, got {[lo, hi]}")
    for key in ("initial.x", "initial.xd", "initial.vhat"):
        value = s.get(key)
        if isinstance(value, str):
            continue
        if len(value) != s.network.n_agents:
            default = "zeros" if key == "initial.vhat" else "random"
            raise ScenarioError(
                f"scenario key '{key}' must have one [q1, q2, ...] list per agent "
                f"(network.n_agents = {s.network.n_agents}), got {len(value)}; or set it to \"{default}\"")
        if len({len(v) for v in value}) > 1:
            raise ScenarioError(f"scenario key '{key}' must give every agent the same number of joint values "
                                f"(one per joint), got lengths {[len(v) for v in value]}")
    arm = s.model.arm
    if not isinstance(arm, str) and len(arm) != s.network.n_agents:
        raise ScenarioError(f"scenario key 'model.arm' lists {len(arm)} arms but network.n_agents = "
                            f"{s.network.n_agents}: give one file for all agents, or one per agent")
    lead = s.leader
    if lead.kind == "sine":
        lengths = {k: len(getattr(lead, k)) for k in ("offset", "amplitude", "frequency", "phase")}
        if len(set(lengths.values())) != 1 or not lengths["offset"]:
            raise ScenarioError(f"leader.kind = 'sine' needs leader.offset, amplitude, frequency and phase with one "
                                f"value per joint each, got lengths {lengths}")
    if s.plant.kind == "paper" or s.controller.model == "paper":
        _check_paper_inertia(s.paper_model, "plant.kind" if s.plant.kind == "paper" else "controller.model")
    lk = s.links
    if lk.loss == "gilbert_elliott" and lk.loss_rate > 0 and lk.burst_length < lk.loss_rate / (1 - lk.loss_rate):
        raise ScenarioError(f"scenario key 'links.burst_length' = {lk.burst_length:g} is too short for links.loss_rate "
                            f"= {lk.loss_rate:g}: Gilbert-Elliott needs burst_length >= loss_rate / (1 - loss_rate) "
                            f"= {lk.loss_rate / (1 - lk.loss_rate):g}")
    _check_delays(lk, s.sim.dt, s.sim.t_final)
    if (lk.delay != "none" or lk.stale == "hold") and s.control.period is not None \
            and int(round(s.control.period / s.sim.dt)) > 1:
        # the channel tabulates a message per link and physics step; with a slower control
        # period messages leave at ticks only, which it does not model yet: refuse, not guess
        what = f"links.delay = {lk.delay!r}" if lk.delay != "none" else "links.stale = 'hold'"
        raise ScenarioError(f"{what} needs control.period = \"step\" (a tick every sim.dt), got control.period = "
                            f"{s.control.period!r} s: delayed and held messages are modelled per step only")
    if lk.rest_intervals:
        from fts_mj.network.schedule import schedule_from_intervals

        for name, pairs in lk.rest_intervals:
            schedule_from_intervals(pairs, s.sim.t_final, clip=s.schedule.clip_to_run, dt=s.sim.dt,
                                    name=f"links.rest_intervals.{name}")
    if lk.schedule == "per_link" and s.schedule.rest_ratio is None:
        raise ScenarioError("links.schedule = 'per_link' draws each link's schedule from schedule.rest_ratio (and "
                            "rho, mu): set schedule.rest_ratio")


def _check_delays(lk: LinksConfig, dt: float, t_final: float) -> None:
    """links.delay_min and delay_max [s]: whole steps of ``dt`` [s], min <= max; a constant
    delay has one value (delay_max "same" or equal to delay_min); and the shortest delay is
    shorter than the run ``t_final`` [s], or no message could ever arrive."""
    for name in ("delay_min", "delay_max"):
        v = getattr(lk, name)
        if v is None:
            continue
        k = v / dt
        if abs(k - round(k)) > 1e-6 * max(1.0, k):
            raise ScenarioError(f"scenario key 'links.{name}' = {v!r} s is not a whole number of steps of sim.dt = "
                                f"{dt!r} s ({k:.6g} steps): messages arrive at ticks")
    hi = lk.delay_min if lk.delay_max is None else lk.delay_max
    if hi < lk.delay_min:
        raise ScenarioError(f"scenario key 'links.delay_max' = {hi!r} s is below links.delay_min = {lk.delay_min!r} s: "
                            "the uniform delay lies in [delay_min, delay_max]")
    if lk.delay == "constant" and hi != lk.delay_min:
        raise ScenarioError(f"links.delay = 'constant' takes one value, links.delay_min = {lk.delay_min!r} s, but "
                            f"links.delay_max = {hi!r} s: set delay_max = \"same\", or links.delay = 'uniform'")
    if lk.delay != "none" and lk.delay_min >= t_final:
        raise ScenarioError(f"scenario key 'links.delay_min' = {lk.delay_min!r} s is not shorter than sim.t_final = "
                            f"{t_final!r} s: no message would arrive before the run ends")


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

