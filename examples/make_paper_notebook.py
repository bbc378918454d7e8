#!/usr/bin/env python
"""Write examples/paper.ipynb (without outputs) from the cells below.

The notebook is generated, not edited by hand, so that its source lives in one reviewable
file; tests/test_notebook.py checks that the committed notebook is what this script writes
and executes it.

    python examples/make_paper_notebook.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import nbformat

NOTEBOOK = Path(__file__).with_name("paper.ipynb")

CELLS = [
    ("md", """# fts-mj: the paper's scenario, a law of your own, a comparison and a figure

Four two-link arms follow a virtual leader under aperiodically intermittent communication
(the paper's Section 4). This notebook runs the paper's scenario long enough to synchronize,
writes a law of its own (a plug-in class in a file), compares it with the paper's law with
ideal links and under 20 % message loss and a 2 ms delay, and draws a figure for a paper.
Every key a scenario accepts is listed by `fts-mj keys`."""),
    ("code", """%matplotlib inline
import fts_mj
from fts_mj.analysis.plots import series_figure, study_figure

# the paper's scenario, all 15 s of it: the arms synchronize with the leader at about 6.5 s
scenario = fts_mj.load_scenario()
result = fts_mj.simulate(scenario)
result"""),
    ("code", """# the largest position error over arms and joints, rest intervals shaded (IEEE single column)
series_figure(result.trajectory, "position_error", result.metrics["rest_intervals"])"""),
    ("md", """## A law of your own

A law is a class with `send` (what a follower tells its neighbours) and `torque`; its `name`
is how tables and legends call it. This one is linear PD consensus, written to a file so that
the worker processes of a comparison can import it."""),
    ("code", """%%writefile my_law.py
import numpy as np

from fts_mj.control.law import Exchange, Law, Param


class PD(Law):
    \"\"\"tau_i = M_i u_i + h_i, u_i = -sum_j a_ij [kp (x_i - x_j) + kd (xd_i - xd_j)] over the messages delivered.\"\"\"

    name = "PD consensus"
    exchanges = (Exchange("G"),)
    params = {"kp": Param(20.0, "gain on position disagreement [1/s^2]", low=0.0),
              "kd": Param(10.0, "gain on velocity disagreement [1/s]", low=0.0)}

    def send(self, exchange, state, inbox):
        return {"x": state.x, "xd": state.xd}

    def torque(self, state, inbox):
        u = np.zeros(self.agent.dof)
        for m in inbox[0]:  # nothing is delivered during rest: the arm coasts
            a = self.agent.weights[m.sender]
            u -= a * (self.p.kp * (state.x - m.payload["x"]) + self.p.kd * (state.xd - m.payload["xd"]))
        return state.M @ u + state.h"""),
    ("md", """## The two laws compared, with ideal and with impaired links

`fts_mj.compare` is `fts-mj compare` in Python: the same keywords, the same table (a pandas
DataFrame, one row per run). Cases run alongside the varied key: each case at each rest ratio,
its keys applied together. The runs stay in `out`, so running the cell again computes nothing."""),
    ("code", """table, records = fts_mj.compare(
    laws=["paper", "my_law.py:PD"],
    vary={"schedule.rest_ratio": [0.3, 0.6]},
    cases={"ideal": {}, "impaired": {"links.loss": "bernoulli", "links.loss_rate": 0.2,
                                     "links.delay": "constant", "links.delay_min": 0.002}},
    overrides={"sim.t_final": 8.0}, tail=2.0, out="runs/notebook-compare", progress=False)
table[["law", "case", "schedule.rest_ratio", "settling_time_position", "tail_velocity_error", "rms_torque"]]"""),
    ("code", """# the figure for the paper: settling time and residual against the rest ratio, per law and case
# (a run that never settles is marked in the "never" row); saved as a vector PDF as well
from fts_mj.analysis.plots import save_paper_figure

fig = study_figure(table, "schedule.rest_ratio", width="double")
save_paper_figure(fig, "laws.pdf")
fig"""),
]


def build() -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src)
                for kind, src in CELLS]
    for k, cell in enumerate(nb.cells):  # stable ids, so that a rerun of this script changes nothing
        cell["id"] = f"cell-{k}"
    return nb


def main() -> int:
    text = nbformat.writes(build())
    NOTEBOOK.write_text(text)
    print(f"wrote {NOTEBOOK}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
