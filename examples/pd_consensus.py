"""A plug-in law for fts-mj: linear PD consensus with a leader, in one class.

    fts-mj run --set controller.law=examples/pd_consensus.py:PDConsensus --out runs/pd
    fts-mj run --set controller.law=examples/pd_consensus.py:PDConsensus --set controller.params.kp=20 --out runs/pd20

Follower i hears, in one exchange per tick over the graph G, the position and velocity of each
neighbour j the gate delivered (j = 0 is the leader, when i is pinned) and computes

    u_i = - sum_j a_ij [kp (x_i - x_j) + kd (xd_i - xd_j)]      (an acceleration, rad/s^2)
    tau_i = M_i u_i + h_i                                           (its own model cancels C xd + G)

so that each arm behaves as a double integrator in second-order consensus with the leader
(Ren and Atkins, Int. J. Robust Nonlinear Control 17(10-11), 2007). During rest no message is
delivered: u_i = 0 and the arm coasts at its velocity.

The law is written in the array form: two functions over numpy arrays, which the testbed
compiles with numba and runs inside its compiled step (loss, delay, held data and sensors
included).
"""
import numpy as np

from fts_mj.control.law import ArrayLaw, Exchange, Param

X, XD = 0, 1  # the payload's fields, in the order the exchange declares them
U = 0  # the law's memory rows


class PDConsensus(ArrayLaw):
    """Linear PD consensus: tau_i = M_i u_i + h_i, u_i = -sum_j a_ij [kp (x_i - x_j) + kd (xd_i - xd_j)]."""

    name = "PD consensus"  # the law's name in compare.csv and the legends (fts-mj compare, fts-mj study)
    exchanges = (Exchange("G", payload=("x", "xd")),)  # one exchange per tick, over G: x and xd
    params = {"kp": Param(20.0, "gain on position disagreement [1/s^2]", low=0.0),
              "kd": Param(10.0, "gain on velocity disagreement [1/s]", low=0.0)}
    memory = ("u",)  # per follower, (dof,) each; kept between ticks
    log = ("u",)  # saved in trajectory.npz as law_u, shape (rows, N, dof)

    @staticmethod
    def send(k, me, mem, inbox, p, out):
        """What this follower sends its neighbours in exchange k: its own position and velocity."""
        out[X] = me.x
        out[XD] = me.xd

    # the leader sends x0 in a field named "x" and xd0 in "xd" by default

    @staticmethod
    def torque(me, mem, inbox, p):
        """The joint torques (dof,) [N m] from what was delivered this tick (inbox[0])."""
        m = inbox[0]  # per neighbour slot d: m.payload[d, field], m.a[d] (a_ij), m.used[d], m.age[d]
        u = np.zeros_like(me.x)
        for d in range(m.used.shape[0]):
            if m.used[d]:
                u -= m.a[d] * (p.kp * (me.x - m.payload[d, X]) + p.kd * (me.xd - m.payload[d, XD]))
        mem[U] = u
        return me.M @ u + me.h


if __name__ == "__main__":  # the same run from Python
    import fts_mj

    scenario = fts_mj.load_scenario(overrides={"controller.law": "examples/pd_consensus.py:PDConsensus",
                                               "schedule.rest_intervals": []})  # continuous communication
    result = fts_mj.simulate(scenario)
    print(result)
    print("logged u:", result.trajectory.law["law_u"].shape)
