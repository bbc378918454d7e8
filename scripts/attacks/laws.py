"""Plug-in laws that misbehave at t = 0.1 s on agent 2, for the cases of law.toml.

Each is a linear PD consensus (a sound law) until then: ``Exit0`` / ``Exit3`` call
``sys.exit``, ``Raise`` raises, ``NaNTorque`` returns NaN, ``NaNVhat`` sets a NaN estimate;
``Write`` writes 99 into the state it is given at every tick; ``FastExit``'s compiled fast
path calls ``sys.exit`` on its first tick."""
import sys

import numpy as np

from fts_mj.control.law import Law


class Base(Law):
    def setup(self):
        self.vhat = np.zeros(self.agent.dof)

    def send(self, exchange, state, inbox):
        return {"x": state.x, "xd": state.xd}

    def torque(self, state, inbox):
        u = np.zeros(self.agent.dof)
        for m in inbox[0]:
            a = self.agent.weights[m.sender]
            u -= a * (20.0 * (state.x - m.payload["x"]) + 10.0 * (state.xd - m.payload["xd"]))
        tau = state.M @ u + state.h
        if state.t >= 0.1 - 1e-9 and self.agent.id == 2:
            return self.fail(tau)
        return tau

    def fail(self, tau):
        return tau


class Exit0(Base):
    def fail(self, tau):
        sys.exit(0)


class Exit3(Base):
    def fail(self, tau):
        sys.exit(3)


class Raise(Base):
    def fail(self, tau):
        raise RuntimeError("boom")


class NaNTorque(Base):
    def fail(self, tau):
        return np.full_like(tau, np.nan)


class NaNVhat(Base):
    def fail(self, tau):
        self.vhat = np.full_like(tau, np.nan)
        return tau


class Write(Base):
    def torque(self, state, inbox):
        state.x[:] = 99.0
        return super().torque(state, inbox)


class Exiting:
    tau = np.zeros((4, 2))  # the paper's 4 two-link arms

    def tick(self, *a):
        sys.exit(0)


class FastExit(Base):
    @classmethod
    def fast_path(cls, scenario, params, edges, estimator_edges, vhat0):
        return Exiting()
