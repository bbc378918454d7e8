"""The environments' engine: a run of a scenario, stepped one control tick at a time from outside.

:class:`SyncCore` builds the run exactly as :func:`fts_mj.simulation.run` does
(:func:`~fts_mj.simulation.setup`, :func:`~fts_mj.simulation.run_parts`: the same gate, the
same channel tables, the same bundles) and drives the same stages in the same order as the
Python loop (docs/architecture.md): at a control tick ``mj_step1``, the sensors, the channel
(:func:`~fts_mj.network.delivery.deliver`), then it stops and hands out what the channel
delivered; the torque it gets back goes through the divergence check, the actuator
(:func:`~fts_mj.fused.actuate`), the log (:func:`~fts_mj.fused.log_step`) and ``mj_step2``,
and the steps between ticks are stepped with the command held. Only the law is replaced:
by an action.

The observation of follower i is built from the tick's :class:`~fts_mj.network.delivery.Delivery`
alone: for each of its in-links in G (slot 0 the leader, then its neighbours in G's link
order, padded to the largest in-degree) the payload (x, ẋ) of the data the link has in use
(the send tick's, from a payload ring as the law kernel reads it), whether data is in use,
whether a new message arrived at this tick, and the data's age. What the gate withholds is
not observable: a slot with no data in use is zeros.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fts_mj.envs import advance as _adv
from fts_mj.envs.rewards import tracking_reward
from fts_mj.errors import DivergenceError, ScenarioError
from fts_mj.scenario import Scenario, load_scenario

__all__ = ["SyncCore", "Tick", "as_scenario", "tracking_reward"]


def as_scenario(scenario) -> Scenario:
    """A :class:`~fts_mj.scenario.Scenario` from a Scenario, a TOML path or a shipped name
    (``"jaco"``), or the paper's when None."""
    if scenario is None or isinstance(scenario, (str, bytes)) or hasattr(scenario, "__fspath__"):
        return load_scenario(scenario)
    if isinstance(scenario, Scenario):
        return scenario
    raise ScenarioError(f"scenario {scenario!r} is not a Scenario, a TOML path or a shipped scenario's name "
                        "(paper, jaco, hetero)")


@dataclass
class Tick:
    """What the law of a run reads at the current control tick (:meth:`SyncCore.law_inputs`):
    ``t`` [s], its ``src`` (:func:`fts_mj.simulation.law_source`), the channel's delivery
    ``dl``, the leader ``x0``, ``xd0`` (dof,), and ``tick_log`` (1, 7, N, dof), the row the law
    writes (v̂, φ, ψ, s) and the log keeps."""

    t: float
    src: tuple
    dl: object
    x0: np.ndarray
    xd0: np.ndarray
    tick_log: np.ndarray


class _Router:
    """MuJoCo's warning handler while environments live in this process: a warning raised while an
    environment's compiled step runs goes to that episode's list (``target``), as
    :meth:`~fts_mj.model.plant.MujocoPlant.watch_warnings` collects a run's; any other goes to
    the handler that was set before (MuJoCo's own printing when none was: a Python
    RuntimeWarning). Installed once by a reset, not per step: setting MuJoCo's handler costs
    more than the rest of a step's Python."""

    def __init__(self):
        import weakref

        self.target: list | None = None
        self.previous = None
        self.users = weakref.WeakSet()  # the cores that reset and did not close: the handler stays while any does

    def __call__(self, message: str) -> None:
        if self.target is not None:
            self.target.append(message)
        elif self.previous is not None:
            self.previous(message)
        else:
            import warnings

            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)

    def install(self, user) -> None:
        """Route MuJoCo's warnings here while ``user`` (a core) lives or until it closes."""
        import mujoco

        current = mujoco.get_mju_user_warning()
        if current is not self:  # another handler was set since (or none yet): chain to it
            self.previous = current
            mujoco.set_mju_user_warning(self)
        self.users.add(user)

    def uninstall(self, user=None) -> None:
        """``user`` closed: the handler set before comes back when no other core needs this one.
        Without a user: it comes back if no live core needs this one (a core dropped without
        closing leaves the set when it is collected, and left the router installed)."""
        import mujoco

        if user is not None:
            self.users.discard(user)
        if not self.users and mujoco.get_mju_user_warning() is self:
            mujoco.set_mju_user_warning(self.previous)
            self.previous = None


_ROUTER = _Router()


class SyncCore:
    """One scenario's run, stepped one control tick at a time (see the module docstring).

    ``scenario``: a :class:`~fts_mj.scenario.Scenario`, a TOML path or a shipped name (None:
    the paper's). ``reward(x, xd, x0, xd0, tau) -> (N,)``: :func:`tracking_reward` by default.
    Call :meth:`reset` first."""

    def __init__(self, scenario=None, *, reward=None):
        self.scenario = as_scenario(scenario)
        self.reward_fn = reward or tracking_reward
        self.seed = int(self.scenario.sim.seed)
        self._setups: dict[int, object] = {}
        self.episode = 0  # counts resets: a policy that keeps state rebuilds it on a new episode
        self.st = None
        self._entry = None  # the compiled step's entry point, once its argument types are known
        self._shape()

    # ---- shapes -------------------------------------------------------------------------
    def _shape(self) -> None:
        """N, dof, the slot table and the torque bound, from the scenario's setup (its seed)."""
        from fts_mj.model.scene import torque_limits

        st = self._setup(self.seed)
        sc = self.scenario
        self.n, self.dof = sc.network.n_agents, st.dof
        e = st.graph.edges
        self.send, self.recv = np.asarray(e.send, dtype=np.int64), np.asarray(e.recv, dtype=np.int64)
        lim = torque_limits(sc, self.dof)
        # the action's bound: the motors' limit, else the divergence bound (a larger |tau| stops the run)
        self.torque_bound = np.full(self.dof, float(sc.sim.max_torque)) if lim is None else np.asarray(lim, float)
        self.hold = int(round(sc.control.period / sc.sim.dt)) if sc.control.period is not None else 1
        self.steps = int(round(sc.sim.t_final / sc.sim.dt))

    def slots(self, st) -> tuple[np.ndarray, int]:
        """(slot_edge (N, S) int64: G's link feeding follower i's slot s, -1 for a padded slot;
        S = 1 + the largest number of followers feeding one follower). Slot 0 is the leader's
        link (-1 when the follower is not pinned), slots 1.. its follower neighbours in G's
        link order. Depends on the graph, so on the seed for a random topology."""
        e = st.graph.edges
        send, recv = np.asarray(e.send), np.asarray(e.recv)
        n = self.scenario.network.n_agents
        deg = max([int(((recv == i + 1) & (send != 0)).sum()) for i in range(n)] + [0])
        table = np.full((n, 1 + deg), -1, dtype=np.int64)
        for i in range(n):
            mine = [int(k) for k in np.flatnonzero(recv == i + 1)]
            lead = [k for k in mine if send[k] == 0]
            if lead:
                table[i, 0] = lead[0]
            for s, k in enumerate(k for k in mine if send[k] != 0):
                table[i, 1 + s] = k
        return table, 1 + deg

    # ---- episodes -----------------------------------------------------------------------
    def _setup(self, seed: int):
        """The :class:`~fts_mj.simulation.Setup` of the scenario with ``sim.seed = seed``, built
        once per seed (setup is the expensive part; each episode gets fresh bundles and state)."""
        from fts_mj.simulation import setup

        if seed not in self._setups:
            if len(self._setups) > 4:  # a long-lived env reset with many seeds keeps a few
                self._setups.pop(next(iter(self._setups)))
            sc = self.scenario if seed == self.scenario.sim.seed else self.scenario.replace(sim={"seed": seed})
            self._setups[seed] = setup(sc)
        return self._setups[seed]

    def reset(self, seed: int | None = None) -> None:
        """Start an episode at t = 0: seed ``seed`` replaces ``sim.seed`` (every stream the run
        draws from: random graphs and initial states, loss, delay, sensor noise), None keeps the
        last one. Then the first control tick's stages up to the channel run."""
        from fts_mj.network.delivery import new_ring
        from fts_mj.simulation import Leader, run_parts

        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ScenarioError(f"reset(seed={seed!r}): a seed is a non-negative integer (sim.seed)")
            self.seed = int(seed)
        st = self._setup(self.seed)
        self.st = st
        self.p = p = run_parts(st)
        self.slot_edge, self.n_slots = self.slots(st)
        st.plant.reset(st.x_init, st.xd_init)
        self.lead = Leader(st.scenario, st.dof)
        self.ring = new_ring(p.wire.depth, self.n, self.dof)[:, :2]  # x, ẋ of the leader and each follower
        n, dof = self.n, self.dof
        self.eye_q = np.arange(dof * n, dtype=np.intp).reshape(n, dof)
        self.eye_M = np.arange(dof * dof * n, dtype=np.intp).reshape(n, dof, dof)
        self.k = 0
        self.peak = 0.0
        self.error: DivergenceError | None = None
        self.done = False
        self.episode += 1
        self.law = None  # the controller of a LawPolicy driving this episode (its tick row is logged)
        self._src = None
        d = getattr(st.plant, "data", None)
        self._warn = np.zeros(1, dtype=np.int64) if d is None else d.warning.number  # a view of the counters
        self._warn_base = int(self._warn.sum())
        self._alarms: list[str] = []
        self._plain = getattr(st.plant, "watch_warnings", None) is None  # an analytic plant: no MuJoCo warnings
        self._obs_tables()
        self._fast = self._compiled_bundle() if not self._plain else None
        if self._fast is None:
            self._caught(self._before_law)
            return
        _ROUTER.install(self)
        self._t1 = -1  # no block of leader states and noise drawn yet
        self._advance(True, None)

    # ---- the stages ---------------------------------------------------------------------
    def _warned(self, t: float) -> bool:
        """MuJoCo raised a warning since the episode began (this MjData's counters): the run stops
        at t [s], as run()'s does, with the warning's text when this env's handler caught it."""
        if self._warn.sum() == self._warn_base:
            return False
        plant = self.st.plant
        self.error = plant.warning_error((self._alarms or plant.warnings() or ["MuJoCo warning"])[0], t)
        return True

    def _caught(self, stage) -> None:
        """Run ``stage()`` with MuJoCo's warnings collected in this episode's list instead of
        printed (as run() does: MujocoPlant.watch_warnings); the handler is process-wide, so it
        is this env's only while its own stages run."""
        if self._plain:
            stage()
            return
        import mujoco

        previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self._alarms.append)
        try:
            stage()
        finally:
            mujoco.set_mju_user_warning(previous)

    def close(self) -> None:
        """Give MuJoCo's warning handler back (the compiled step's router, :class:`_Router`)."""
        _ROUTER.uninstall(self)

    def _true(self):
        x, xd = self.st.plant.state()
        return x, xd, (np.ascontiguousarray(x).reshape(-1), np.ascontiguousarray(xd).reshape(-1), self.eye_q,
                       self.eye_q)

    def _before_law(self) -> None:
        """At control tick k: ``mj_step1``, the sensors, the leader, the channel; then the
        tick's own payloads (x, ẋ measured; the leader's x0, ẋ0) go into the ring."""
        from fts_mj.network.delivery import deliver

        st, p, k = self.st, self.p, self.k
        t = k * p.cfg.dt
        st.plant.prepare()
        if self._warned(t):
            self.done = True
            return
        x, xd, _ = self._true()
        self.xm, self.xdm = (x, xd) if p.sensors is None else p.sensors.measure(x, xd)
        self._src = None
        self.lead.at(t)
        deliver(k, p.wire, p.dl)
        r = self.ring[p.dl.slot[0]]
        r[0, 0], r[1, 0] = self.lead.x0, self.lead.xd0
        r[0, 1:], r[1, 1:] = self.xm, self.xdm

    def law_inputs(self) -> Tick:
        """What a run's law reads at this tick (for :mod:`fts_mj.envs.policies`)."""
        from fts_mj.simulation import law_source

        if self._src is None:  # M, h only when a law asks (a learning policy does not read them)
            self._src = law_source(self.st, self.xm, self.xdm, self.eye_q, self.eye_M)
        return Tick(self.k * self.p.cfg.dt, self._src, self.p.dl, self.lead.x0, self.lead.xd0, self.p.tick_log)

    def step(self, tau: np.ndarray) -> None:
        """Apply the torques ``tau`` (N, dof) [N m] from this tick to the next one (or to the end
        of the run): the divergence check (|tau| not finite or above ``sim.max_torque``), the
        actuator, the log, ``mj_step2``; the steps between ticks with the command held; then the
        next tick's stages up to the channel. Sets :attr:`done` and :attr:`error`."""
        if self.done:
            raise ScenarioError("step() after the episode ended (truncated at sim.t_final or terminated): "
                                "call reset()")
        if self._fast is not None:
            tau = np.ascontiguousarray(tau, dtype=float)
            if tau.shape != (self.n, self.dof):
                raise ScenarioError(f"torques of shape {tau.shape}: give ({self.n}, {self.dof}), one row per arm")
            self._advance(False, tau)
            return
        self._caught(lambda: self._step(tau))

    def _step(self, tau) -> None:
        from fts_mj.fused import actuate, log_step, row_of
        from fts_mj.simulation import _divergence

        st, p = self.st, self.p
        cfg, out, act = p.cfg, p.out, p.act
        plant = st.plant
        tau = np.ascontiguousarray(tau, dtype=float)
        if tau.shape != (self.n, self.dof):
            raise ScenarioError(f"torques of shape {tau.shape}: give ({self.n}, {self.dof}), one row per arm")
        k = self.k
        t = k * cfg.dt
        x, xd, true = self._true()
        row = row_of(k, cfg.every, cfg.steps, cfg.rows)
        peak = float(np.abs(tau).max()) if np.isfinite(tau).all() else float("nan")
        if not peak <= cfg.limit:
            self.error = _divergence(t, tau, x, xd, cfg.limit)
            if row >= 0:  # the failing tick's row, as run() logs it
                log_step(row, k, true, p.meas, p.tick_log[0], tau, tau, cfg, out, p.dl, p.wire)
            self.done = True
            return
        applied = actuate(tau, act)
        self.peak = max(self.peak, applied)
        while True:  # this step, then the steps to the next tick with the command held
            if row >= 0:
                log_step(row, k, true, p.meas, p.tick_log[0], act.tau_out, act.tau_cmd, cfg, out, p.dl, p.wire)
            plant.apply(act.tau_out)
            if self._warned(k * cfg.dt):
                self.done = True
                return
            k += 1
            self.k = k
            if k >= cfg.steps:
                self.done = True
                return
            if k % cfg.hold == 0:
                break
            plant.prepare()
            if self._warned(k * cfg.dt):
                self.done = True
                return
            x, xd, true = self._true()
            row = row_of(k, cfg.every, cfg.steps, cfg.rows)
        self._before_law()
        if not self.done and not np.isfinite(self.xm).all():
            self.error = _divergence(self.k * cfg.dt, act.tau_out, *plant.state(), cfg.limit)
            self.done = True

    # ---- the compiled step (MuJoCo's plant): fts_mj.envs.advance --------------------------
    def _compiled_bundle(self):
        """The bundle :func:`fts_mj.envs.advance.advance` steps through, over this episode's
        parts (the same arrays the Python stages write); None when the compiled stages cannot
        run (MuJoCo's native entry points unavailable): the episode takes the Python stages."""
        from fts_mj.fused import _NO_SENSOR, Mj, mj_views
        from fts_mj.model.native import addresses, available
        from fts_mj.model.sensors import SensorState

        if available() is not None:
            return None
        st, p, n, dof = self.st, self.p, self.n, self.dof
        plant, scene = st.plant, st.scene
        d = plant.data
        true = (d.qpos, d.qvel, np.ascontiguousarray(scene.qpos_adr, dtype=np.int64),
                np.ascontiguousarray(scene.dof_adr, dtype=np.int64))
        if p.sensors is not None:
            sens = (p.sensors.model, p.sensors.state)
        else:
            sens = (_NO_SENSOR, SensorState(np.zeros(n * dof), np.zeros(n * dof), np.zeros((n, dof)),
                                            np.zeros((n, dof)), np.zeros(1, dtype=np.int64)))
        self.ring = np.ascontiguousarray(self.ring)
        self.xm, self.xdm = np.zeros((n, dof)), np.zeros((n, dof))  # the tick's measured state, written compiled
        self._xt, self._xdt = np.zeros((n, dof)), np.zeros((n, dof))  # the true state at the last step
        self._noise = np.zeros((1, n, 2, dof))
        self._view = tuple(np.ascontiguousarray(a) for a in (self._edge, self._valid, self._sender, self._col))
        return (p.cfg, Mj(*addresses(plant.model, d), **mj_views(plant)), true, p.meas, p.wire, p.dl, p.out, p.act,
                p.tick_log[0], sens, self.ring, self.xm, self.xdm)

    def _blocks(self, tick: int) -> None:
        """The leader's x0, ẋ0 (as :meth:`~fts_mj.simulation.Leader.at` gives them) and the sensor
        noise of the :data:`~fts_mj.envs.advance.BLOCK` ticks from control tick ``tick`` on."""
        cfg = self.p.cfg
        ticks = -(-cfg.steps // cfg.hold)
        t1 = min(tick + _adv.BLOCK, ticks)
        x0s, xd0s = self.lead.series(np.arange(tick, t1) * cfg.hold * cfg.dt)
        self._lead_block = (np.ascontiguousarray(x0s), np.ascontiguousarray(xd0s))
        if self.p.sensors is not None:  # the agents' streams read in order: the same numbers as tick by tick
            self._noise = self.p.sensors.draw(t1 - tick)
        self._t0, self._t1 = tick, t1

    def _advance(self, start: bool, tau) -> None:
        """One compiled call (:func:`fts_mj.envs.advance.advance`) from tick k with ``tau`` to the
        next tick (``start``: the first tick's stages only); the observation it gathers is kept
        for :meth:`observe`; an end, a divergence or a warning sets :attr:`done`, :attr:`error`."""
        cfg = self.p.cfg
        k = self.k
        tick = 0 if start else k // cfg.hold + 1  # the control tick this call may reach
        if tick >= self._t1 and tick * cfg.hold < cfg.steps:
            self._blocks(tick)
        n, s, dof = self.n, self.n_slots, self.dof
        obs = (np.empty((n, 2, dof)), np.empty((n, s, 2, dof)), np.empty((n, s), np.int8), np.empty((n, s), np.int8),
               np.empty((n, s)), self._xt, self._xdt, np.empty(n))
        args = (start, k, np.zeros((n, dof)) if start else tau, self._warn_base, self._fast, self._t0,
                self._lead_block, self._noise, self._view, obs, self.reward_fn is tracking_reward)
        _ROUTER.target = self._alarms
        try:
            status, k = (self._entry or _adv.advance)(*args)
        finally:
            _ROUTER.target = None
        if self._entry is None:
            # the compiled function for these argument types, called without the dispatcher: its type
            # resolution of the nested bundles costs several times the step itself. The types depend on
            # the scenario only (the same arrays' dtypes, layouts and the same tuples for every seed).
            self._entry = _adv.advance.overloads[tuple(_adv.advance.typeof_pyval(a) for a in args)].entry_point
        self.k = k
        self.peak = float(self.p.out.peak[0])
        self._obs = obs
        self._src = None
        if status == _adv.TICK:
            r = k // cfg.hold - self._t0
            self.lead.x0, self.lead.xd0 = self._lead_block[0][r], self._lead_block[1][r]
            return
        from fts_mj.simulation import _divergence

        self.done = True
        if status == _adv.DIVERGED:
            self.error = _divergence(k * cfg.dt, tau, self._xt, self._xdt, cfg.limit)
        elif status == _adv.WARNED:
            self._warned(k * cfg.dt)
        elif status == _adv.NONFINITE:
            self.error = _divergence(k * cfg.dt, self.p.act.tau_out, self._xt, self._xdt, cfg.limit)
        else:
            assert status == _adv.END

    # ---- what an agent sees -------------------------------------------------------------
    @property
    def truncated(self) -> bool:
        """The run reached sim.t_final (no error)."""
        return self.done and self.error is None

    def _obs_tables(self) -> None:
        """What :meth:`observe` gathers through, once per episode: each slot's link, sender and
        link column (0 for a padded slot, masked by ``_valid``)."""
        se = self.slot_edge
        self._valid = se >= 0
        self._edge = np.where(self._valid, se, 0)
        self._sender = self.send[self._edge]
        self._col = self.p.wire.cols[self._edge]

    def observe(self) -> dict[str, np.ndarray]:
        """The tick's observations of all followers, fresh arrays (see the module docstring):
        ``state`` (N, 2, dof) own measured x [rad], ẋ [rad/s]; ``payload`` (N, S, 2, dof) the data
        in use per slot; ``in_use`` (N, S) int8 1 where a slot has data in use; ``fresh`` (N, S)
        int8 1 where a new message arrived this tick; ``age`` (N, S) [s] the data's age (0 where
        none is in use)."""
        if self._fast is not None:  # gathered by the compiled step; fresh arrays each step
            state, payload, use, fresh, age = self._obs[:5]
            return {"state": state, "payload": payload, "in_use": use, "fresh": fresh, "age": age}
        p, edge, valid = self.p, self._edge, self._valid
        dl = p.dl
        use = dl.mask[edge] & valid
        payload = self.ring[dl.gslot[edge], :, self._sender]  # (N, S, 2, dof), a copy
        payload *= use[:, :, None, None]
        if p.wire.in_use.shape[0]:  # a channel: the send tick of the data in use
            k = min(self.k, p.cfg.steps - 1)
            age = np.where(use, (k - p.wire.in_use[k, self._col, 0]) * p.cfg.dt, 0.0)
        else:
            age = np.zeros(use.shape)
        state = np.empty((self.n, 2, self.dof))
        if self.done:  # the end of the run: own state as it is now, the last tick's data
            state[:, 0], state[:, 1] = self.st.plant.state()
        else:
            state[:, 0], state[:, 1] = self.xm, self.xdm
        return {"state": state, "payload": payload, "in_use": use.view(np.int8),
                "fresh": (dl.got[edge] & valid).view(np.int8), "age": age}

    def rewards(self) -> np.ndarray:
        """(N,) the reward function at the current state (true x, ẋ) and leader."""
        if self._fast is not None and not self.done and self.reward_fn is tracking_reward:
            return self._obs[7]  # the compiled step's, at this tick
        x, xd = (self._xt, self._xdt) if self._fast is not None else self.st.plant.state()
        if self.done:  # between ticks the leader is where the last tick put it
            self.lead.at(self.k * self.p.cfg.dt)
        return np.asarray(self.reward_fn(np.asarray(x), np.asarray(xd), self.lead.x0, self.lead.xd0,
                                         self.p.act.tau_out), dtype=float).reshape(self.n)

    def trajectory(self):
        """The episode's log so far as a :class:`~fts_mj.trajectory.Trajectory`, as
        :func:`fts_mj.simulation.run` returns it (the same rows for the same torques). v̂, φ, ψ
        and s are the law's when a :class:`~fts_mj.envs.policies.LawPolicy` drove the episode
        (None for those its law lacks), else None."""
        from fts_mj.simulation import Leader, run_trajectory

        traj = run_trajectory(self.st, self.p, int(self.p.out.count[0]), Leader(self.st.scenario, self.dof),
                              control=self.law)
        if self.law is None:  # no law ran (the actions came from elsewhere): no v̂, φ, ψ, s to log
            traj.vhat = traj.phi = traj.psi = traj.s = None
        return traj
