"""The reference runtime of a plug-in :class:`~fts_mj.control.law.Law`: one object per follower,
every message through the gate.

Per tick, for each of the law's exchanges k: every follower's ``send(k, ...)`` and the leader's
``leader_send(k, ...)`` give payloads; one :class:`~fts_mj.network.gate.Message` per link of the
exchange's graph (receiver i <- sender j, stamped with the send time t) goes through
``route(gate, msgs, exchange=k)``, once per exchange; then every follower's ``torque``. The
runtime checks what comes back: a law that raises, or returns a torque of the wrong shape or a
non-finite one from a finite state, is a one-line :class:`~fts_mj.errors.LawError` naming
``controller.law``, the agent and the time.
"""
from __future__ import annotations

import numpy as np

from fts_mj.control.law import (AgentInfo, ArrayLaw, Law, State, _one_line, bind_params, check_discretization,
                                frozen_payload, law_name, resolve_law)
from fts_mj.errors import FtsMjError, LawError
from fts_mj.network.gate import LEADER, Gate, Message, route

# columns of the trajectory a law fills from its attributes of these names (zeros when absent)
STANDARD = ("vhat", "phi", "psi", "s")


class LawRuntime:
    """Every follower as its own ``law_cls`` object; messages routed through ``gate``.

    ``graph`` G and ``estimator_graph`` G_B (:class:`fts_mj.network.graph.Graph`), ``vhat0``
    (N, dof) [rad/s] the initial estimates, ``dt`` [s] the control period; ``spec`` the
    controller.law text, for messages."""

    def __init__(self, law_cls: type[Law], params, scenario, graph, estimator_graph, gate: Gate,
                 vhat0: np.ndarray, dt: float, *, spec: str | None = None):
        self.cls, self.params, self.gate, self.dt = law_cls, params, gate, dt
        self.where = f"controller.law = {spec or law_name(law_cls)!r}"
        self.name = law_name(law_cls)
        vhat0 = np.asarray(vhat0, dtype=float)
        self.n, self.dof = vhat0.shape
        self.agents: list[Law] = []
        self.listen: list[list[list[int]]] = []  # [exchange][receiver index] -> senders, in id order
        per_graph = {}
        infos = []
        for i in range(1, graph.n + 1):
            w = {j: graph.weight(i, j) for j in [0, *graph.neighbours(i)] if graph.weight(i, j) > 0}
            wb = {j: estimator_graph.weight(i, j) for j in [0, *estimator_graph.neighbours(i)]
                  if estimator_graph.weight(i, j) > 0}
            per_graph.setdefault("G", []).append(sorted(w))
            per_graph.setdefault("G_B", []).append(sorted(wb))
            per_graph.setdefault("G+G_B", []).append(sorted(set(w) | set(wb)))
            infos.append(AgentInfo(i, self.dof, dt, w, wb, vhat0[i - 1].copy(), scenario))
        self.listen = [per_graph[e.graph] for e in law_cls.exchanges]
        if issubclass(law_cls, ArrayLaw):  # its functions over arrays, behind the message interface
            from fts_mj.control.plugin import ArrayAgent, leader_payload

            p = array_params(law_cls, scenario, params)
            width = tuple(max([1] + [len(s) for s in ls]) for ls in self.listen)
            self.agents = [self._call(a.id, 0.0, "initial", ArrayAgent, law_cls, a, p, width) for a in infos]
            self._leader = lambda k, t, x0, xd0: leader_payload(law_cls, k, t, x0, xd0, p)
        else:
            self.agents = [self._call(a.id, 0.0, "__init__", law_cls, a, params) for a in infos]
            self._leader = lambda k, t, x0, xd0: law_cls.leader_send(k, t, x0, xd0, params)
        self.log_names = tuple(law_cls.log)
        self.extras = np.zeros((self.n, len(self.log_names), self.dof)) if self.log_names else None
        self.last_inbox: list[dict[int, list[Message]]] = []

    def _call(self, agent: int, t: float, what: str, fn, *args):
        """``fn(*args)``, a law's exception turned into one line naming the law, agent and time."""
        try:
            return fn(*args)
        except FtsMjError:
            raise
        except (Exception, SystemExit) as exc:  # sys.exit() in a law ends its run, not the process
            raise LawError(f"{self.where}: {self.name}.{what}() of agent {agent} raised at t = {t:.4f} s: "
                           f"{_one_line(exc)}") from None

    def _stack(self, name: str) -> np.ndarray:
        # a law without an estimate logs NaN as its v̂ (no estimate, not a zero one: the metrics
        # then report no estimator instead of an error of |ẋ0|); φ, ψ, s it lacks are zeros
        out = np.full((self.n, self.dof), np.nan if name == "vhat" else 0.0)
        for k, ag in enumerate(self.agents):
            v = getattr(ag, name, None)
            if v is not None:
                out[k] = v
        return out

    vhat = property(lambda self: self._stack("vhat"))
    phi = property(lambda self: self._stack("phi"))
    phi_dot = property(lambda self: self._stack("phi_dot"))
    psi = property(lambda self: self._stack("psi"))
    s = property(lambda self: self._stack("s"))

    def torque_at(self, t: float, x: np.ndarray, xd: np.ndarray, M: np.ndarray, h: np.ndarray,
                  x0: np.ndarray, xd0: np.ndarray) -> np.ndarray:
        """One control tick at t [s]: the law's exchanges, then the torques (N, dof) [N m].

        ``x``, ``xd``, ``h`` (N, dof), ``M`` (N, dof, dof); the leader's ``x0``, ``xd0`` (dof,)."""
        agents, dof = self.agents, self.dof
        # a law gets read-only copies: writing into its state must neither move the plant nor
        # rewrite the log row the loop fills from the same arrays
        x, xd, M, h = (_read_only(a) for a in (x, xd, M, h))
        states = [State(t, self.dt, x[k], xd[k], M[k], h[k]) for k in range(self.n)]
        inbox: list[list[list[Message]]] = [[] for _ in agents]
        self.last_inbox = []
        for k in range(len(self.cls.exchanges)):
            sent = [frozen_payload(self._call(ag.agent.id, t, "send", ag.send, k, states[n], inbox[n]))
                    for n, ag in enumerate(agents)]
            lead = frozen_payload(self._call(0, t, "leader_send", self._leader, k, t, x0.copy(), xd0.copy()))
            msgs = []
            for n, senders in enumerate(self.listen[k]):
                for j in senders:
                    payload = lead if j == LEADER else sent[j - 1]
                    if payload is not None:
                        msgs.append(Message(j, n + 1, t, payload))
            routed = route(self.gate, msgs, exchange=k)
            self.last_inbox.append(routed)
            for n in range(self.n):
                inbox[n].append(routed.get(n + 1, []))
        tau = np.empty((self.n, dof))
        for n, ag in enumerate(agents):
            out = self._call(ag.agent.id, t, "torque", ag.torque, states[n], inbox[n])
            arr = np.asarray(out, dtype=float) if _numeric(out) else None
            if arr is None or arr.shape != (dof,):
                shape = "not an array of numbers" if arr is None else f"shape {arr.shape}"
                raise LawError(f"{self.where}: {self.name}.torque() of agent {ag.agent.id} returned {shape} at "
                               f"t = {t:.4f} s; expected ({dof},), one torque per joint [N m]")
            if not np.isfinite(arr).all() and all(np.isfinite(a).all() for a in (x[n], xd[n], M[n], h[n])):
                raise LawError(f"{self.where}: {self.name}.torque() of agent {ag.agent.id} returned a non-finite "
                               f"torque {arr.tolist()} at t = {t:.4f} s from a finite state")
            tau[n] = arr
            sound = all(np.isfinite(a).all() for a in (x[n], xd[n], M[n], h[n]))
            for name in STANDARD:  # a NaN estimate would turn the estimator's metrics into None, unsaid
                v = getattr(ag, name, None)
                if v is not None and sound and _numeric(v) and not np.isfinite(np.asarray(v, dtype=float)).all():
                    raise LawError(f"{self.where}: agent {ag.agent.id}'s .{name} is not finite at t = {t:.4f} s "
                                   f"({np.asarray(v, dtype=float).tolist()}) from a finite state; a law without "
                                   f"{'an estimate' if name == 'vhat' else 'this quantity'} leaves .{name} unset")
            for c, name in enumerate(self.log_names):
                v = getattr(ag, name, None)
                va = np.asarray(v, dtype=float) if _numeric(v) else None
                if va is None or va.shape != (dof,):
                    raise LawError(f"{self.where}: {self.name}.log names {name!r}, but agent {ag.agent.id}'s "
                                   f".{name} at t = {t:.4f} s is {'missing' if v is None else repr(v)}; expected "
                                   f"an array of shape ({dof},)")
                self.extras[n, c] = va
        return tau


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only copy of ``a`` (its views, handed to a law, cannot be made writable)."""
    c = np.array(a, dtype=float, copy=True)
    c.flags.writeable = False
    return c


def _numeric(v) -> bool:
    """An array of numbers: floats or integers. Booleans are not torques (True would pass as
    1 N m), nor are objects or strings."""
    try:
        return v is not None and np.asarray(v).dtype.kind in "fiu"
    except (TypeError, ValueError):
        return False


class LawTick:
    """A law on the Python runtime as the loop's controller: ``__call__(t, src, dl, x0, xd0, log,
    row)`` returns max |τ| [N m] (NaN when not finite); :attr:`tau` (N, dof) the last torques;
    :attr:`extras` (N, len(log_names), dof) the last tick's logged quantities, or None. The
    runtime routes every message through the gate itself: the deliveries ``dl`` are the loop's
    to log, not the law's to read."""

    def __init__(self, runtime: LawRuntime):
        self.runtime = runtime
        self.tau = np.zeros((runtime.n, runtime.dof))
        self.extras = runtime.extras
        self.log_names = runtime.log_names
        self.failure: LawError | None = None  # why the law stopped the run (it raised, exited, returned NaN)

    @property
    def absent(self) -> tuple[str, ...]:
        """The paper's quantities φ, ψ, s that no agent of this law has: the run does not log
        them (zeros would read as the paper's variables vanishing)."""
        return tuple(name for name in STANDARD[1:]
                     if all(getattr(ag, name, None) is None for ag in self.runtime.agents))

    def __call__(self, t, src, dl, x0, xd0, log, row):
        """One tick from the step's buffers ``src`` = (xs, vs, Ms, hs, qidx, didx, Midx). A law's
        failure (:class:`LawError`) is kept in :attr:`failure` and returned as a NaN peak: the
        loop then stops as for a divergence, and the trajectory up to this tick is kept."""
        xs, vs, Ms, hs, qidx, didx, Midx = src
        x, xd, M, h = xs[qidx], vs[didx], Ms[Midx], hs[didx]
        r = self.runtime
        vhat = r.vhat
        try:
            tau = r.torque_at(t, x, xd, M, h, x0, xd0)
        except LawError as exc:
            self.failure = exc
            tau = np.full((r.n, r.dof), np.nan)  # no torque came: the row logs the state it failed in
        self.tau = tau
        if row >= 0:
            log[row] = (x, xd, vhat, tau, r.phi, r.psi, r.s)
        return np.abs(tau).max() if np.isfinite(tau).all() else np.nan


class KernelTick:
    """The paper's compiled kernel (:class:`fts_mj.control.compiled.CompiledFollowers`) as the
    loop's controller; it reads the deliveries ``dl`` and its payload ring."""

    failure = None
    absent = ()
    extras = None
    log_names = ()

    def __init__(self, kernel):
        from fts_mj.control.compiled import TAU

        self.kernel = kernel
        self.tau = kernel.work[TAU]  # a view: always the last tick's

    def __call__(self, t, src, dl, x0, xd0, log, row):
        """:meth:`~fts_mj.control.compiled.CompiledFollowers.step`; returns max |τ| [N m]."""
        return self.kernel.step(src, dl, x0, xd0, log, row)


class CompiledTick:
    """A compiled plug-in law (:class:`fts_mj.control.plugin.CompiledLaw`) as the loop's
    controller: its stage on its :class:`~fts_mj.control.plugin.PlugIn` part ``part``, which the
    fused loop runs as well."""

    def __init__(self, law, part):
        self.law, self.part = law, part
        self.tau = part.tau
        self.log_names = tuple(law.cls.log)
        self.extras = part.extras if self.log_names else None
        self.extra_log = part.extra_log if self.log_names else None
        self.absent = tuple(name for name in STANDARD[1:] if name not in law.cls.memory)

    def __call__(self, t, src, dl, x0, xd0, log, row):
        """The stage at t [s] (it writes the run's tick row itself); returns max |τ| [N m], NaN
        when the law's code raised (then :attr:`failure` says so)."""
        try:
            return self.law.stage(src, dl, x0, xd0, self.part, t)
        except FtsMjError:
            raise
        except Exception as exc:
            self.raised(exc)
            return np.nan

    @property
    def time(self) -> float:
        """t [s] of the last tick the stage began."""
        return float(self.part.ring_t.max(initial=0.0))

    def raised(self, exc: BaseException) -> None:
        """Keep ``exc``, raised by the law's compiled code at the last tick, as :attr:`failure`."""
        self._raised = LawError(f"{self.law.where}: {law_name(self.law.cls)}'s compiled code raised at "
                                f"t = {self.time:.4f} s: {_one_line(exc)}")

    _raised: LawError | None = None

    @property
    def failure(self) -> LawError | None:
        """Why the law stopped the run (it raised; a wrong shape, a non-finite torque from a
        finite state), or None."""
        return self._raised or self.law.failure(self.part, self.time)


def array_params(cls, scenario, params):
    """The ``p`` an :class:`~fts_mj.control.law.ArrayLaw`'s functions get: its
    :meth:`~fts_mj.control.law.ArrayLaw.constants` as a named tuple."""
    from fts_mj.control.plugin import params_type

    ns = cls.constants(scenario, params)
    return params_type(cls, ns)(**vars(ns))


def law_controller(scenario, graph, estimator_graph, gate, vhat0, dt: float, *, implementation: str, depth: int = 1,
                   rows: int = 1, tick_log=None):
    """(controller, note) of ``controller.law``: an :class:`~fts_mj.control.law.ArrayLaw`
    compiled (:class:`CompiledTick`) when ``implementation`` is "compiled" and numba accepts
    it, else the law on :class:`LawRuntime` (:class:`LawTick`); ``note`` why numba refused it,
    or None. ``dt`` [s] the control period, ``depth``/``rows``/``tick_log`` as
    :func:`fts_mj.simulation.make_controller`."""
    spec = scenario.controller.law
    where = f"controller.law = {spec!r}"
    cls = resolve_law(spec)
    params = bind_params(cls, scenario.controller.params, where)
    check_discretization(cls, spec, scenario.controller.discretization)
    note = None
    if implementation == "compiled" and issubclass(cls, ArrayLaw):
        from fts_mj.control.plugin import CompiledLaw
        from fts_mj.network.delivery import new_delivery

        vhat0 = np.asarray(vhat0, dtype=float)
        n, dof = vhat0.shape
        try:
            law = CompiledLaw(cls, cls.constants(scenario, params), spec)
            part = None if law.refused else law.part(graph, estimator_graph, vhat0, dt, depth=depth, rows=rows,
                                                     tick_log=np.zeros((1, 7, n, dof)) if tick_log is None else tick_log,
                                                     scenario=scenario)
        except FtsMjError:
            raise
        except (Exception, SystemExit) as exc:
            raise LawError(f"{where}: setting up {law_name(cls)} raised {_one_line(exc)}") from None
        if part is not None:
            eye = np.arange(n * dof, dtype=np.int64).reshape(n, dof)
            src = (np.zeros(n * dof), np.zeros(n * dof), np.zeros(n * dof * dof), np.zeros(n * dof), eye, eye,
                   np.arange(n * dof * dof, dtype=np.int64).reshape(n, dof, dof))
            probe = (src, new_delivery(len(graph.edges), len(estimator_graph.edges)), np.zeros(dof), np.zeros(dof),
                     part, 0.0)
            if law.check(probe) is None:
                return CompiledTick(law, part), None
        note = law.refused
    return LawTick(LawRuntime(cls, params, scenario, graph, estimator_graph, gate, vhat0, dt, spec=spec)), note


def paper_reference(law, graph, estimator_graph, gate, vhat0: np.ndarray) -> LawRuntime:
    """The paper's law on the per-agent runtime: every follower a
    :class:`~fts_mj.control.baselines.PaperLaw` with the constants ``law``
    (:class:`~fts_mj.control.params.LawParams`), every message through ``gate``. The
    independent check of the compiled kernel (:mod:`fts_mj.control.compiled`)."""
    from types import SimpleNamespace

    from fts_mj.control.baselines import PaperLaw

    return LawRuntime(PaperLaw, SimpleNamespace(law=law), None, graph, estimator_graph, gate, vhat0, law.dt,
                      spec="paper")
