"""The law of the tutorial "Your first own law": PD consensus whose command is saturated.

    fts-mj run --set controller.law=examples/my_law.py:SaturatedPD --set sim.t_final=8 --no-video --out runs/my-law

Follower i hears, in one exchange per tick over the graph G, the position and velocity of every
neighbour j the gate delivered (j = 0 is the leader, when i is pinned), and commands the
acceleration

    u_i = clip(- sum_j a_ij [kp (x_i - x_j) + kd (xd_i - xd_j)], -u_max, u_max)   [rad/s^2]
    tau_i = M_i u_i + h_i                                                         [N m]

(h_i = C_i xd_i + G_i, from the plant, so each arm behaves as a double integrator). The clip
bounds the torque the disagreement can ask for; during rest nothing is delivered, u_i = 0 and
the arm coasts at its own velocity.
"""
import numpy as np

from fts_mj.control.law import Exchange, Law, Param


class SaturatedPD(Law):
    """PD consensus with the leader, its acceleration command clipped to +-u_max per joint."""

    exchanges = (Exchange("G"),)  # one exchange per tick, over the graph G
    params = {"kp": Param(20.0, "gain on position disagreement [1/s^2]", low=0.0),
              "kd": Param(10.0, "gain on velocity disagreement [1/s]", low=0.0),
              "u_max": Param(20.0, "largest commanded acceleration per joint [rad/s^2]", low=0.0)}
    log = ("u",)  # saved in trajectory.npz as law_u, shape (rows, N, dof)

    def setup(self):
        """Called once per follower: self.agent (id, dof, dt, weights...) and self.p are set."""
        self.u = np.zeros(self.agent.dof)

    def send(self, exchange, state, inbox):
        """What this follower sends its neighbours: its own position and velocity."""
        return {"x": state.x, "xd": state.xd}  # the leader sends {"x": x0, "xd": xd0}, the same keys

    def torque(self, state, inbox):
        """The joint torques (dof,) [N m] from the messages delivered this tick (inbox[0])."""
        u = np.zeros(self.agent.dof)
        for m in inbox[0]:  # m.sender (0 = leader), m.t (send time), m.payload (what it sent)
            a = self.agent.weights[m.sender]  # a_ij of G
            u -= a * (self.p.kp * (state.x - m.payload["x"]) + self.p.kd * (state.xd - m.payload["xd"]))
        self.u = np.clip(u, -self.p.u_max, self.p.u_max)
        return state.M @ self.u + state.h
