"""Policies that run a law of fts-mj from what an environment's channel delivered.

:class:`LawPolicy` is the run's own controller (:func:`fts_mj.simulation.make_controller`:
the paper's compiled kernel, the per-agent reference, a plug-in law) fed at each tick with the
environment's :class:`~fts_mj.envs.core.Tick`: the agents' measured states and their own M, h,
and the tick's :class:`~fts_mj.network.delivery.Delivery`. A law that exchanges more than the
state (the paper's law sends v̂ with x, ẋ, then s in a second exchange) keeps those payloads
in its own ring, and reads each link's from the slot the environment's channel gives it: the
same masks and slots, so it hears exactly what the channel delivered, on both exchanges.
"""
from __future__ import annotations

import numpy as np


class LawPolicy:
    """``policy(observations) -> actions``: ``scenario``'s ``controller.law`` for every agent of
    ``env`` (a :class:`~fts_mj.envs.SyncParallelEnv` or its :class:`~fts_mj.envs.core.SyncCore`).
    The law's state is rebuilt at each new episode of the environment."""

    def __init__(self, env):
        self.core = getattr(env, "core", env)
        self._episode = None

    def _build(self) -> None:
        from fts_mj.control.params import LawParams
        from fts_mj.simulation import make_controller

        st = self.core.st
        law = LawParams.from_scenario(st.scenario)
        # a compiled plug-in law writes its tick row into the tick_log it is built with
        self.control, _, _ = make_controller(st.scenario, st, law, depth=self.core.p.wire.depth,
                                             tick_log=self.core.p.tick_log)
        self.last_tau = lambda: self.control.tau
        self._episode = self.core.episode
        self.core.law = self.control  # the episode's log holds this law's v̂, φ, ψ, s

    def torques(self) -> np.ndarray:
        """The law's torques (N, dof) [N m] at the environment's current tick (the law's tick
        row goes into the environment's log, as in a run)."""
        if self._episode != self.core.episode:
            self._build()
        tk = self.core.law_inputs()
        self.control(tk.t, tk.src, tk.dl, tk.x0, tk.xd0, tk.tick_log, 0)
        return np.array(self.last_tau(), dtype=float)

    def __call__(self, observations=None) -> dict:
        """Actions keyed ``arm_1`` .. ``arm_N``: each agent's row of :meth:`torques`."""
        tau = self.torques()
        return {f"arm_{i + 1}": tau[i] for i in range(tau.shape[0])}
