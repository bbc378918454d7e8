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

from fts_mj.control.law import ArrayLaw, Exchange, Param

X, XD = 0, 1  # the fields of the exchange's payload, in the order it declares them
U = 0  # the rows of the law's memory, in the order it declares them


class SaturatedPD(ArrayLaw):
    """PD consensus with the leader, its acceleration command clipped to +-u_max per joint."""

    exchanges = (Exchange("G", payload=("x", "xd")),)  # one exchange per tick, over the graph G
    params = {"kp": Param(20.0, "gain on position disagreement [1/s^2]", low=0.0),
              "kd": Param(10.0, "gain on velocity disagreement [1/s]", low=0.0),
              "u_max": Param(20.0, "largest commanded acceleration per joint [rad/s^2]", low=0.0)}
    memory = ("u",)  # per follower, (dof,) floats each, zeros at the start
    log = ("u",)  # saved in trajectory.npz as law_u, shape (rows, N, dof)

    @staticmethod
    def send(k, me, mem, inbox, p, out):
        """What this follower sends its neighbours: its own position and velocity."""
        out[X] = me.x  # the leader sends x0 and xd0 in the fields named "x" and "xd"
        out[XD] = me.xd

    @staticmethod
    def torque(me, mem, inbox, p):
        """The joint torques (dof,) [N m] from what was delivered this tick (inbox[0])."""
        m = inbox[0]  # per neighbour slot d: m.payload[d, field], m.a[d] (a_ij of G), m.used[d], m.age[d]
        u = np.zeros_like(me.x)
        for d in range(m.used.shape[0]):
            if m.used[d]:  # the data of this link is in use this tick (delivered, held or delayed)
                u -= m.a[d] * (p.kp * (me.x - m.payload[d, X]) + p.kd * (me.xd - m.payload[d, XD]))
        mem[U] = np.clip(u, -p.u_max, p.u_max)
        return me.M @ mem[U] + me.h
