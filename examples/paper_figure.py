"""The tutorial "A figure for a paper": a run's position figure, restyled for one journal column.

    python examples/paper_figure.py RUN_FOLDER OUT.pdf
"""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no window

from fts_mj.analysis.plots import position_figure  # noqa: E402
from fts_mj.trajectory import Trajectory  # noqa: E402

run, out = Path(sys.argv[1]), Path(sys.argv[2])
trajectory = Trajectory.load(run / "trajectory.npz")
rest = json.loads((run / "metrics.json").read_text())["rest_intervals"]  # [[start, end], ...] [s]

fig = position_figure(trajectory, rest)  # a matplotlib Figure, one panel per joint
fig.set_size_inches(3.5, 2.8)  # one column [in]
for ax in fig.axes:
    ax.tick_params(labelsize=7)
    ax.xaxis.label.set_size(8)
    ax.yaxis.label.set_size(8)
    ax.title.set_size(8)
    legend = ax.get_legend()
    if legend is not None:
        for text in legend.get_texts():
            text.set_fontsize(6)
fig.tight_layout()
fig.savefig(out)
print(f"wrote {out}")
