"""The paper's Figures 3-5 from a trajectory: estimator error, positions, velocities.

Each ``*_figure`` function returns a :class:`matplotlib.figure.Figure` (a notebook shows it)
and also writes it when given a path; :func:`paper_figures` writes all three."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fts_mj.analysis.figures import DEFAULT_DPI, new_figure, outside_legend, save_figure

def joint_label(j: int) -> str:
    """Axis label of joint j (0-based): "joint 1 ($q_1$)"."""
    return f"joint {j + 1} ($q_{{{j + 1}}}$)"


def panel_grid(dof: int) -> tuple[int, int]:
    """(rows, columns) of one panel per joint: a column for the paper's two joints, then two
    columns (a 6-DoF arm is 3 x 2, a 7-DoF one 4 x 2)."""
    cols = 1 if dof <= 2 else 2
    return -(-dof // cols), cols


def shade_rest(ax, rest_intervals, *, label: bool = True) -> None:
    """Shade each rest interval (start, end) [s] grey on ``ax``; the first is labelled when ``label``."""
    for k, (s, e) in enumerate(rest_intervals):
        ax.axvspan(s, e, color="0.85", zorder=0, lw=0, label="rest (no communication)" if (label and k == 0) else None)


def _colors(n: int):
    from fts_mj.model.scene import arm_color

    return [arm_color(i) for i in range(n)]


def _figure(traj, rest, values, leader, ylabel: str, title: str, *, log: bool = False,
            leader_label: str = "leader $x_0$"):
    # wider for the legend beside the axes (it covers no data), and more so for many arms
    extra = 1.6 * max(1, -(-(traj.n_agents + 2) // 12))
    dof = values.shape[2]
    rows, cols = panel_grid(dof)
    fig = new_figure(figsize=(8 * (1 + 0.6 * (cols - 1)) + extra, 6 * max(1.0, rows / 2.5)))
    grid = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False).ravel())
    for ax in grid[dof:]:  # an odd dof leaves one cell empty
        ax.set_visible(False)
    axes = grid[:dof]
    colors = _colors(traj.n_agents)
    legend_at = min(cols, dof) - 1  # the top-right panel carries the legend
    for j, ax in enumerate(axes):
        shade_rest(ax, rest, label=(j == legend_at))
        for i in range(traj.n_agents):
            y = values[:, i, j]
            ax.plot(traj.t, np.abs(y) if log else y, color=colors[i], lw=1.2, label=f"arm {i + 1}")
        if leader is not None:
            ax.plot(traj.t, leader[:, j], "k--", lw=1.4, label=leader_label)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(f"{ylabel}\n{joint_label(j)}")
        ax.grid(alpha=0.3)
    if cols == 1:
        axes[0].set_title(title)
    else:
        fig.suptitle(title)
    outside_legend(axes[legend_at])  # beside the top-right panel, clear of every curve
    for ax in grid[max(0, dof - cols):dof]:  # the bottom panel of each column
        ax.set_xlabel("time $t$ [s]")
        ax.xaxis.set_tick_params(labelbottom=True)
    return fig


def _maybe_save(fig, path, formats, dpi):
    if path is not None:
        save_figure(fig, path, formats=formats, dpi=dpi)
    return fig


def estimator_figure(traj, rest_intervals, path=None, *, formats=("png",), dpi: int = DEFAULT_DPI):
    """Fig. 3: |v̂_i - ẋ_0| per arm and joint [rad/s], log scale; rest intervals shaded."""
    est = traj.vhat - traj.xd0[:, None, :]
    fig = _figure(traj, rest_intervals, est, None, r"$|\hat v_i - \dot x_0|$ [rad/s]",
                  "Fig. 3: velocity-estimator error (log scale)", log=True)
    return _maybe_save(fig, path, formats, dpi)


def position_figure(traj, rest_intervals, path=None, *, formats=("png",), dpi: int = DEFAULT_DPI):
    """Fig. 4: joint angles x_i [rad] and the leader's x_0."""
    fig = _figure(traj, rest_intervals, traj.x, traj.x0, r"$x_i$ [rad]", "Fig. 4: positions and the leader")
    return _maybe_save(fig, path, formats, dpi)


def velocity_figure(traj, rest_intervals, path=None, *, formats=("png",), dpi: int = DEFAULT_DPI):
    """Fig. 5: joint velocities ẋ_i [rad/s] and the leader's ẋ_0."""
    fig = _figure(traj, rest_intervals, traj.xd, traj.xd0, r"$\dot x_i$ [rad/s]", "Fig. 5: velocities and the leader",
                  leader_label=r"leader $\dot x_0$")
    return _maybe_save(fig, path, formats, dpi)


def paper_figures(traj, rest_intervals, out_dir, *, formats=("png",), dpi: int = DEFAULT_DPI) -> list[Path]:
    """Write fig3_estimator, fig4_position, fig5_velocity in each of ``formats``; return their paths."""
    out = Path(out_dir)
    written = []
    for make, stem in ((estimator_figure, "fig3_estimator"), (position_figure, "fig4_position"),
                       (velocity_figure, "fig5_velocity")):
        fig = make(traj, rest_intervals)
        written += save_figure(fig, out / f"{stem}.png", formats=formats, dpi=dpi)
    return written
