"""The public law interface: write a follower's controller as one :class:`ArrayLaw` (or :class:`Law`) subclass.

A follower sees its own state only (x, ẋ, its M and h = C ẋ + G) and, of the others, only what
the gate delivered to it. A tick has one or two exchanges (:attr:`Law.exchanges`, each over G,
G_B or both); in exchange k every follower says what it sends to the followers that listen to
it, the leader what the leader sends; then the law returns the torque. Parameters come from
the scenario's ``[controller.params]`` table (:attr:`Law.params`); named quantities
(:attr:`Law.log`) land in ``trajectory.npz`` as ``law_<name>``.

Two forms:

- :class:`ArrayLaw`, the array form: ``send`` and ``torque`` are plain functions over numpy
  arrays (the follower's own state, its memory rows, the inbox as fixed-size arrays per
  neighbour slot, the parameters as numbers). The testbed compiles them with numba and runs
  them inside the compiled step (:mod:`fts_mj.control.plugin`); where numba refuses them, the
  same functions run on the Python runtime and the run says why in one line.
- :class:`Law`, the message form: one object per follower, ``send``/``torque`` over lists of
  :class:`Message`; it always runs on the Python runtime (:mod:`fts_mj.control.runtime`).

``controller.law`` names a law: a shipped one (:data:`SHIPPED`), ``path/to/file.py:Class`` or
``package.module:Class`` (:func:`resolve_law`). Every way it can fail is a one-line
:class:`~fts_mj.errors.LawError` naming ``controller.law``.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType, SimpleNamespace
from typing import Any, ClassVar, Literal, Mapping

import numpy as np

from fts_mj.errors import LawError
from fts_mj.network.gate import LEADER, Message

__all__ = ["Law", "ArrayLaw", "Param", "Exchange", "AgentInfo", "State", "Message", "LEADER", "resolve_law", "bind_params",
           "SHIPPED"]

# the laws shipped with the testbed, by their controller.law name: "module:Class" in fts_mj.control
SHIPPED: dict[str, str] = {
    "paper": "fts_mj.control.baselines:PaperLaw",
    "linear": "fts_mj.control.baselines:LinearLaw",
    "mei_ren_ma": "fts_mj.control.baselines:MeiRenMa",
}

GraphName = Literal["G", "G_B", "G+G_B"]


@dataclass(frozen=True)
class Exchange:
    """One exchange of a tick: which graph carries it. ``"G"``: agent i hears its neighbours of
    G (a_ij > 0, the leader when pinned); ``"G_B"``: those of the estimator graph (b_ij > 0);
    ``"G+G_B"``: both. Exchange k is routed as the gate's exchange k (0 the state, 1 the s of
    the paper's tick)."""

    graph: GraphName = "G"
    name: str = ""  # for messages and the README only
    # the array form (ArrayLaw): the names of the payload's fields, each (dof,) floats, in order
    payload: tuple[str, ...] = ()


@dataclass(frozen=True)
class Param:
    """A law parameter read from ``[controller.params]``: its default, one line of meaning (with
    its unit), and optionally its type (default: the default's type; an int is accepted for a
    float) and inclusive bounds."""

    default: Any
    doc: str = ""
    type: type | None = None
    low: float | None = None
    high: float | None = None

    def kind(self) -> type:
        """The declared type: ``type``, else the default's (float, int, bool, str or tuple)."""
        if self.type is not None:
            return self.type
        return tuple if isinstance(self.default, (list, tuple)) else type(self.default)


@dataclass(frozen=True)
class AgentInfo:
    """What a follower knows of itself when it is built: its id (1..N), joints per arm, the
    control period dt [s], its weights a_ij of G and b_ij of G_B by sender (0 the leader; only
    the links it has), its initial estimate ``vhat0`` (dof,) [rad/s] (``initial.vhat``) and the
    scenario (read-only; the paper's law reads its [gains])."""

    id: int
    dof: int
    dt: float
    weights: Mapping[int, float]  # a_ij of G by sender j, 0 the leader
    estimator_weights: Mapping[int, float]  # b_ij of G_B by sender j
    vhat0: np.ndarray  # (dof,) [rad/s]
    scenario: Any


@dataclass(frozen=True)
class State:
    """A follower's own state at a control tick: time t [s], control period dt [s], x (dof,)
    [rad], ẋ (dof,) [rad/s], M (dof, dof) [kg m²] and h = C ẋ + G (dof,) [N m] of its model."""

    t: float
    dt: float
    x: np.ndarray
    xd: np.ndarray
    M: np.ndarray
    h: np.ndarray


class Law:
    """Base class of a follower's control law; subclass it, one object per follower.

    Class attributes to set:

    - ``exchanges``: one or two :class:`Exchange`; default one exchange over G.
    - ``params``: {name: :class:`Param` or a bare default}; the values, checked, are
      ``self.p.<name>``.
    - ``log``: names of attributes, each a (dof,) array after :meth:`torque`, saved as
      ``law_<name>`` (rows, N, dof). Attributes ``vhat``, ``phi``, ``psi``, ``s`` (dof,), when a
      law has them, fill the trajectory's columns of those names (zeros otherwise).
    - ``name``: how messages name the law (default: the class name).

    Methods: :meth:`send` (every exchange), :meth:`torque`; optional :meth:`setup`,
    :meth:`leader_send`. An inbox is a list of :class:`Message` with
    ``sender`` (0 the leader), ``t`` (the send time [s]: with a delaying gate it may be earlier
    than now) and ``payload`` (whatever the sender's :meth:`send` returned, copied and frozen).
    A payload of None sends nothing."""

    exchanges: ClassVar[tuple[Exchange, ...]] = (Exchange("G"),)
    params: ClassVar[Mapping[str, Any]] = {}
    log: ClassVar[tuple[str, ...]] = ()
    name: ClassVar[str | None] = None
    # the values of controller.discretization the law implements (a law that is not the paper's
    # arithmetic has no implicit form unless it supplies one)
    discretizations: ClassVar[tuple[str, ...]] = ("explicit",)

    def __init__(self, agent: AgentInfo, params: SimpleNamespace):
        self.agent = agent  # AgentInfo: id, dof, dt, weights, estimator_weights, vhat0, scenario
        self.p = params  # the checked [controller.params], as attributes
        self.setup()

    def setup(self) -> None:
        """Called once when the agent is built (``self.agent``, ``self.p`` are set): make state here."""

    def send(self, exchange: int, state: State, inbox: list[list[Message]]) -> Any:
        """The payload this follower sends in ``exchange`` (0-based) to every follower listening
        to it; ``inbox[k]`` holds the messages delivered in the earlier exchanges k < exchange."""
        raise NotImplementedError

    @classmethod
    def leader_send(cls, exchange: int, t: float, x0: np.ndarray, xd0: np.ndarray, params: SimpleNamespace) -> Any:
        """What the leader sends in ``exchange`` at t [s] from x0 (dof,) [rad], ẋ0 (dof,) [rad/s];
        default: ``{"x": x0, "xd": xd0}`` in exchange 0, nothing (None) in exchange 1."""
        return {"x": x0, "xd": xd0} if exchange == 0 else None

    def torque(self, state: State, inbox: list[list[Message]]) -> np.ndarray:
        """The joint torque (dof,) [N m] from this tick's delivered messages, ``inbox[k]`` those of
        exchange k; advance the law's own memory (estimators) here."""
        raise NotImplementedError


class ArrayLaw(Law):
    """Base class of a law in the array form; subclass it and write two static functions over
    numpy arrays. The testbed compiles them with numba (``numba.njit``) and runs them inside
    the compiled step; where numba refuses them they run, unchanged, on the Python runtime
    (the run's ``loop_note`` and a :class:`~fts_mj.fused.FusedLoopWarning` say why, in one line).

    Class attributes to set (besides ``params``, ``log`` and ``name`` as for :class:`Law`):

    - ``exchanges``: one or two :class:`Exchange`, each with ``payload``: the names of what it
      carries, each field (dof,) floats, e.g. ``Exchange("G", payload=("x", "xd"))``.
      A second exchange is compiled over ``"G"`` only.
    - ``memory``: names of the law's per-follower state rows, each (dof,) floats, zeros at the
      start unless :meth:`initial` says otherwise; ``log`` names rows of it. Rows named
      ``vhat``, ``phi``, ``psi``, ``s`` fill the trajectory's columns of those names.

    The functions (``@staticmethod``, no ``self``; numbers and arrays only):

    - ``send(k, me, mem, inbox, p, out)``: fill ``out`` (fields of exchange k, dof) with what
      this follower sends in exchange k (0-based); ``inbox[j]`` for j < k holds what exchange j
      delivered. May update ``mem``.
    - ``torque(me, mem, inbox, p)``: return the torque (dof,) [N m]; update ``mem`` (estimators).

    ``me`` (:class:`fts_mj.control.plugin.Own`): ``t`` [s], ``dt`` [s] the control period, ``id``
    (1..N), ``x`` (dof,) [rad], ``xd`` (dof,) [rad/s], ``M`` (dof, dof) [kg m²], ``h`` = C ẋ + G
    (dof,) [N m]. ``mem`` (len(memory), dof): the rows of ``memory``, in order. ``inbox[k]``
    (:class:`fts_mj.control.plugin.Inbox`): per neighbour slot d (the senders of exchange k's
    graph in id order, 0 the leader; D slots, padded with unused ones): ``payload[d, f]`` (dof,)
    field f, ``a[d]`` a_ij of G, ``b[d]`` b_ij of G_B (0 where the sender is not a neighbour in
    that graph), ``used[d]`` the data of that link is in use this tick (delivered, or held or
    delayed by the channel), ``age[d]`` [s] how old it is (NaN unused), ``sender[d]``.
    ``p``: the parameters by name (``p.kp``), numbers.

    Optional: ``leader_send(k, t, x0, xd0, p, out)`` (static; default: a field named ``x`` gets
    x0, ``xd`` and ``vhat`` get ẋ0, any other 0), and the class methods :meth:`initial` and
    :meth:`constants`, which run once in Python."""

    memory: ClassVar[tuple[str, ...]] = ()
    leader_send = None  # the default leader (see the class docstring), or a static function

    def __init__(self, agent: AgentInfo, params: SimpleNamespace):
        raise TypeError(f"{type(self).__name__} is an ArrayLaw: the testbed runs its static functions, "
                        "it is not instantiated per follower")

    @staticmethod
    def send(k, me, mem, inbox, p, out):
        """Fill ``out`` (fields, dof) with this follower's payload of exchange k."""
        raise NotImplementedError

    @staticmethod
    def torque(me, mem, inbox, p):
        """The torque (dof,) [N m] from this tick's inbox; update ``mem``."""
        raise NotImplementedError

    @classmethod
    def initial(cls, agent: AgentInfo, p) -> np.ndarray:
        """The memory rows (len(memory), dof) at the start (Python, once per follower): zeros."""
        return np.zeros((len(cls.memory), agent.dof))

    @classmethod
    def constants(cls, scenario, p: SimpleNamespace) -> SimpleNamespace:
        """The parameters the functions get as ``p`` (Python, once per run): the checked
        ``[controller.params]``; a law may add numbers read from the scenario (its [gains])."""
        return p


# -- resolving controller.law -------------------------------------------------------------------

_FILE_MODULES: dict[tuple[str, int, int], Any] = {}  # a law file imported once per content


def check_discretization(cls: type, spec: str, discretization: str) -> None:
    """Refuse, in one line naming ``controller.law``, a ``controller.discretization`` the law
    ``cls`` (named ``spec``) does not implement (:attr:`Law.discretizations`)."""
    if discretization not in getattr(cls, "discretizations", ("explicit",)):
        raise LawError(f"controller.discretization = {discretization!r} is not implemented by controller.law = "
                       f"{spec!r} (it offers {', '.join(map(repr, cls.discretizations))})")


def resolve_law(spec: str) -> type:
    """The :class:`Law` class ``controller.law = spec`` names, checked against the interface.

    ``spec``: a name of :data:`SHIPPED`, ``path/to/file.py:Class`` (relative to the working
    directory) or ``package.module:Class``. Raises :class:`LawError` (one line) otherwise."""
    where = f"controller.law = {spec!r}"
    if not isinstance(spec, str) or not spec.strip():
        raise LawError(f"{where}: give a shipped law ({', '.join(SHIPPED)}), FILE.py:CLASS or MODULE:CLASS")
    target = SHIPPED.get(spec, spec)
    source, sep, cls_name = target.rpartition(":")
    if not sep or not source or not cls_name:
        raise LawError(f"{where} is not a shipped law ({', '.join(SHIPPED)}) nor FILE.py:CLASS nor MODULE:CLASS")
    if source.endswith(".py") or "/" in source or "\\" in source:
        module = _import_file(source, where)
    else:
        try:
            module = importlib.import_module(source)
        except ModuleNotFoundError as exc:
            raise LawError(f"{where}: no module {exc.name!r} can be imported (is the package installed, or did you "
                           "mean FILE.py:CLASS?)") from None
        except (Exception, SystemExit) as exc:  # the module itself raised (or exited) while importing
            raise LawError(f"{where}: importing module {source!r} raised {_one_line(exc)}") from None
    cls = getattr(module, cls_name, None)
    if cls is None:
        found = sorted(n for n, v in vars(module).items() if inspect.isclass(v) and issubclass(v, Law) and v is not Law)
        raise LawError(f"{where}: {source} has no class {cls_name!r}"
                       + (f"; its laws: {', '.join(found)}" if found else "; it defines no Law subclass"))
    check_interface(cls, where)
    return cls


def _import_file(path: str, where: str):
    p = Path(path)
    if not p.is_file():
        raise LawError(f"{where}: no file {path!r} (a path relative to the working directory {str(Path.cwd())!r})")
    st = p.resolve().stat()
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    if key in _FILE_MODULES:
        return _FILE_MODULES[key]
    # a name fixed by the path (not hash(), drawn per process): numba's disk cache of a compiled
    # law names the module its functions' globals live in, and imports it by that name
    name = f"fts_mj_law_{hashlib.sha256(key[0].encode()).hexdigest()[:16]}"
    spec = importlib.util.spec_from_file_location(name, p.resolve())
    if spec is None or spec.loader is None:
        raise LawError(f"{where}: {path!r} cannot be imported as a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look a class's module up here
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # a sys.exit() in the file is its import's failure, not ours
        sys.modules.pop(name, None)
        raise LawError(f"{where}: importing {path!r} raised {_one_line(exc)}") from None
    _FILE_MODULES[key] = module
    return module


def check_interface(cls, where: str) -> None:
    """Raise :class:`LawError` unless ``cls`` is a :class:`Law` subclass that overrides send() and
    torque(), with one or two valid exchanges, a params table and log names that are identifiers."""
    if not inspect.isclass(cls) or not issubclass(cls, Law):
        raise LawError(f"{where}: {getattr(cls, '__name__', repr(cls))} is not a law: subclass fts_mj.control.law.Law")
    if issubclass(cls, ArrayLaw):
        _check_array_law(cls, where)
    base = ArrayLaw if issubclass(cls, ArrayLaw) else Law
    missing = [m for m in ("send", "torque") if getattr(cls, m) is getattr(base, m)]
    if missing:
        raise LawError(f"{where}: {cls.__name__} does not meet the law interface: it lacks "
                       f"{' and '.join(m + '()' for m in missing)}")
    ex = cls.exchanges
    if not isinstance(ex, tuple) or not 1 <= len(ex) <= 2 or not all(isinstance(e, Exchange) for e in ex):
        raise LawError(f"{where}: {cls.__name__}.exchanges must be a tuple of one or two Exchange(...), got {ex!r}")
    for e in ex:
        if e.graph not in ("G", "G_B", "G+G_B"):
            raise LawError(f"{where}: {cls.__name__}.exchanges: graph {e.graph!r} is not one of 'G', 'G_B', 'G+G_B'")
    if not isinstance(cls.params, Mapping):
        raise LawError(f"{where}: {cls.__name__}.params must be a dict {{name: Param(...)}}, got {cls.params!r}")
    log = cls.log
    if not isinstance(log, tuple) or not all(isinstance(n, str) and n.isidentifier() for n in log) \
            or len(set(log)) != len(log):
        raise LawError(f"{where}: {cls.__name__}.log must be a tuple of distinct attribute names, got {log!r}")


def _check_array_law(cls, where: str) -> None:
    """An :class:`ArrayLaw`'s declarations: send/torque static, every exchange a payload of
    identifiers, memory rows distinct identifiers, log names among them."""
    for m in ("send", "torque"):
        if not isinstance(inspect.getattr_static(cls, m), staticmethod):
            raise LawError(f"{where}: {cls.__name__}.{m} must be a @staticmethod (an ArrayLaw's functions take "
                           "arrays, not self)")
    lead = inspect.getattr_static(cls, "leader_send")
    if lead is not None and not isinstance(lead, staticmethod):
        raise LawError(f"{where}: {cls.__name__}.leader_send must be a @staticmethod leader_send(k, t, x0, xd0, p, "
                       "out), or left out")
    ex = cls.exchanges
    if isinstance(ex, tuple):
        for k, e in enumerate(ex):
            pl = getattr(e, "payload", ())
            if not isinstance(pl, tuple) or not pl or not all(isinstance(n, str) and n.isidentifier() for n in pl):
                raise LawError(f"{where}: {cls.__name__}.exchanges[{k}] needs payload=(names of its fields, e.g. "
                               f"'x', 'xd'), got {pl!r}")
    mem = cls.memory
    if not isinstance(mem, tuple) or not all(isinstance(n, str) and n.isidentifier() for n in mem) \
            or len(set(mem)) != len(mem):
        raise LawError(f"{where}: {cls.__name__}.memory must be a tuple of distinct names, got {mem!r}")
    if isinstance(cls.log, tuple):
        extra = [n for n in cls.log if n not in mem]
        if extra:
            raise LawError(f"{where}: {cls.__name__}.log names {', '.join(map(repr, extra))}, not rows of its memory "
                           f"{mem!r}")


def law_name(cls) -> str:
    """How messages name a law class: its ``name``, else the class name."""
    return cls.name or cls.__name__


def bind_params(cls, table: Mapping[str, Any], where: str) -> SimpleNamespace:
    """``[controller.params]`` checked against ``cls.params``: every name declared, each value of
    the declared type and within bounds; undeclared names take their defaults. One-line
    :class:`LawError` naming ``controller.params.<name>`` otherwise."""
    declared = {k: v if isinstance(v, Param) else Param(v) for k, v in cls.params.items()}
    name = law_name(cls)
    for key, par in declared.items():
        _check_declared(par, f"{where}: {cls.__name__}.params[{key!r}]")
    for key in table:
        if key not in declared:
            import difflib

            close = difflib.get_close_matches(key, list(declared), n=1, cutoff=0.5)
            known = f"its parameters: {', '.join(declared)}" if declared else "it takes none"
            hint = f"did you mean {close[0]!r}? ({known})" if close else known
            raise LawError(f"controller.params.{key} is not a parameter of {where} ({name}); {hint}")
    values = {}
    for key, par in declared.items():
        value = table.get(key, par.default)
        values[key] = _typed(value, par, f"controller.params.{key}", f"{where} ({name})")
    return SimpleNamespace(**values)


def _check_declared(par: Param, where: str) -> None:
    """A law's own declaration is sound: bounds only on a number, numbers themselves, low <= high."""
    kind = par.kind()
    if par.low is None and par.high is None:
        return
    if kind not in (int, float):
        raise LawError(f"{where} declares bounds (low={par.low!r}, high={par.high!r}) but its type is "
                       f"{kind.__name__} (default {par.default!r}): bounds apply to int or float parameters only")
    for side in ("low", "high"):
        v = getattr(par, side)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v)):
            raise LawError(f"{where}: {side} = {v!r} must be a number")
    if par.low is not None and par.high is not None and par.low > par.high:
        raise LawError(f"{where}: low = {par.low!r} is above high = {par.high!r}")


def _typed(value, par: Param, key: str, law: str):
    kind = par.kind()
    words = {float: "a number", int: "an integer", bool: "true or false", str: "a string", tuple: "a list"}
    bad = LawError(f"{key} = {value!r} must be {words.get(kind, kind.__name__)} for {law}")
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if not math.isfinite(value):  # a number, but not one a law can use (even where no bound is declared)
            raise LawError(f"{key} = {value!r} must be a finite number for {law}; give a finite value"
                           + (f" {_bounds(par)}" if _bounds(par) else ""))
        value = float(value)
    elif kind is int:
        if isinstance(value, bool) or not (isinstance(value, int) or isinstance(value, float) and value.is_integer()):
            raise bad
        value = int(value)
    elif kind is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad
        value = tuple(value)
    elif not isinstance(value, kind):
        raise bad
    if par.low is not None and not value >= par.low or par.high is not None and not value <= par.high:
        raise LawError(f"{key} = {value!r} must be {_bounds(par)} for {law}")
    return value


def _bounds(par: Param) -> str:
    """A parameter's declared bounds in words: "in [0, 1]", ">= 0" or "<= 5" ("" when none);
    a one-sided bound is not written [0, inf], which reads as if inf were allowed."""
    if par.low is not None and par.high is not None:
        return f"in [{par.low}, {par.high}]"
    if par.low is not None:
        return f">= {par.low}"
    return f"<= {par.high}" if par.high is not None else ""


def _one_line(exc: BaseException) -> str:
    """``exc`` as one line: its class and message; a SystemExit as the ``sys.exit(code)`` it was."""
    if isinstance(exc, SystemExit):
        return f"sys.exit({exc.code!r}) (a law's exit is its run's failure)"
    return f"{type(exc).__name__}: {exc}".replace("\n", " ").strip()


def frozen_payload(p):
    """A copy of a payload no later change of the sender's arrays can reach: arrays copied and
    made read-only, dicts, lists and tuples copied element-wise; anything else as is."""
    if isinstance(p, np.ndarray):
        c = p.copy()
        c.flags.writeable = False
        return c
    if isinstance(p, dict):
        return MappingProxyType({k: frozen_payload(v) for k, v in p.items()})
    if isinstance(p, (list, tuple)) and not hasattr(p, "_fields"):
        return tuple(frozen_payload(v) for v in p)
    return p
