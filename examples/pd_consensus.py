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
"""
import numpy as np

from fts_mj.control.law import Exchange, Law, Param


class PDConsensus(Law):
    """Linear PD consensus: tau_i = M_i u_i + h_i, u_i = -sum_j a_ij [kp (x_i - x_j) + kd (xd_i - xd_j)]."""

    name = "PD consensus"  # the law's name in compare.csv and the legends (fts-mj compare, fts-mj study)
    exchanges = (Exchange("G"),)  # one exchange per tick, over G: each follower sends its x and xd
    params = {"kp": Param(20.0, "gain on position disagreement [1/s^2]", low=0.0),
              "kd": Param(10.0, "gain on velocity disagreement [1/s]", low=0.0)}
    log = ("u",)  # saved in trajectory.npz as law_u, shape (rows, N, dof)

    def setup(self):
        """Called once per follower: self.agent (id, dof, dt, weights...) and self.p are set."""
        self.u = np.zeros(self.agent.dof)

    def send(self, exchange, state, inbox):
        """What this follower sends its neighbours: its own position and velocity."""
        return {"x": state.x, "xd": state.xd}

    # the leader sends {"x": x0, "xd": xd0} by default (Law.leader_send), the same keys

    def torque(self, state, inbox):
        """The joint torques (dof,) [N m] from the messages delivered this tick (inbox[0])."""
        u = np.zeros(self.agent.dof)
        for m in inbox[0]:  # m.sender (0 = leader), m.t (send time), m.payload (what it sent)
            a = self.agent.weights[m.sender]  # a_ij of G
            u -= a * (self.p.kp * (state.x - m.payload["x"]) + self.p.kd * (state.xd - m.payload["xd"]))
        self.u = u
        return state.M @ u + state.h


if __name__ == "__main__":  # the same run from Python
    import fts_mj

    scenario = fts_mj.load_scenario(overrides={"controller.law": "examples/pd_consensus.py:PDConsensus",
                                               "schedule.rest_intervals": []})  # continuous communication
    result = fts_mj.simulate(scenario)
    print(result)
    print("logged u:", result.trajectory.law["law_u"].shape)
