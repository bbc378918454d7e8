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
    ("md", """# fts-mj: the paper's scenario in a notebook

Four two-link arms follow a virtual leader under aperiodically intermittent communication
(the paper's Section 4). This notebook runs a shortened version (2 s instead of 15 s, so it
executes in seconds), plots it, changes the communication topology, and sweeps one gain over
two values. Every key a scenario accepts is listed by `fts-mj keys`."""),
    ("code", """%matplotlib inline
import warnings

import fts_mj
from fts_mj.analysis.plots import estimator_figure, position_figure

# plotting functions return matplotlib Figures, which the notebook shows inline;
# a 2 s run rests for 3/4 of its first cycle, beyond what Theorem 2 covers: fts-mj says so
# with a TheoryWarning, which is expected here
warnings.simplefilter("ignore", fts_mj.TheoryWarning)

# the paper's scenario, shortened: rest intervals past the end are cut there
scenario = fts_mj.load_scenario(overrides={"sim.t_final": 2.0})
result = fts_mj.simulate(scenario)
result"""),
    ("code", """# Fig. 4 of the paper: joint angles and the leader (rest intervals shaded)
position_figure(result.trajectory, result.metrics["rest_intervals"])"""),
    ("code", """# the same run on a complete graph: every follower hears every other
complete = fts_mj.simulate(scenario.replace({"network.topology": "complete"}))
for name, r in (("ring", result), ("complete", complete)):
    print(f"{name:8s} final position error {r.metrics['final_position_error']:.3e} rad, "
          f"lambda_min(H) = {r.metrics['lambda_min_H']:.3f}")"""),
    ("code", """# a sweep of two values of the gain k1 (what `fts-mj sweep --vary gains.k1=4,8` runs, here in-process)
rows = []
for k1 in (4.0, 8.0):
    m = fts_mj.simulate(scenario.replace({"gains.k1": k1})).metrics
    rows.append((k1, m["final_position_error"], m["max_abs_torque"]))
    print(f"k1 = {k1:g}: final position error {m['final_position_error']:.3e} rad, max |tau| {m['max_abs_torque']:.1f} N m")
assert len(rows) == 2"""),
    ("code", """# Fig. 3: the velocity estimator's error (log scale); given a path, the figure is also saved
estimator_figure(result.trajectory, result.metrics["rest_intervals"])"""),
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
