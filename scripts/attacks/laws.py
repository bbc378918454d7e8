"""Plug-in laws that misbehave at t = 0.1 s on agent 2, for the cases of law.toml.

Each is a linear PD consensus (a sound law) until then: ``Exit0`` / ``Exit3`` call
``sys.exit``, ``Raise`` raises, ``NaNTorque`` returns NaN, ``NaNVhat`` sets a NaN estimate;
``Write`` writes 99 into the state it is given at every tick; ``CompiledRaise`` (the array
form, compiled) raises on its first tick."""
import sys

import numpy as np

from fts_mj.control.law import ArrayLaw, Exchange, Law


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


class CompiledRaise(ArrayLaw):
    """A law in the array form whose compiled torque raises at its first tick."""

    exchanges = (Exchange("G", payload=("x", "xd")),)

    @staticmethod
    def send(k, me, mem, inbox, p, out):
        out[0] = me.x
        out[1] = me.xd

    @staticmethod
    def torque(me, mem, inbox, p):
        if me.t >= 0.0:
            raise ValueError("a compiled law raised")
        return me.h
