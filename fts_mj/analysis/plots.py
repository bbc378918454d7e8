"""The paper's Figures 3-5 from a trajectory: estimator error, positions, velocities."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fts_mj.atomic import atomic_path

JOINTS = ("joint 1 ($q_1$)", "joint 2 ($q_2$)")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def shade_rest(ax, rest_intervals, *, label: bool = True) -> None:
    for k, (s, e) in enumerate(rest_intervals):
        ax.axvspan(s, e, color="0.85", zorder=0, lw=0, label="rest (no communication)" if (label and k == 0) else None)


def _colors(n: int):
    from fts_mj.model.scene import arm_color

    return [arm_color(i) for i in range(n)]


def _figure(traj, rest, values, leader, ylabel: str, title: str, path: Path, *, log: bool = False,
            leader_label: str = "leader $x_0$") -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True, constrained_layout=True)
    colors = _colors(traj.n_agents)
    for j, ax in enumerate(axes):
        shade_rest(ax, rest, label=(j == 0))
        for i in range(traj.n_agents):
            y = values[:, i, j]
            ax.plot(traj.t, np.abs(y) if log else y, color=colors[i], lw=1.2, label=f"arm {i + 1}")
        if leader is not None:
            ax.plot(traj.t, leader[:, j], "k--", lw=1.4, label=leader_label)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(f"{ylabel}\n{JOINTS[j]}")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(loc="best", fontsize=8, ncol=2)
    axes[-1].set_xlabel("time $t$ [s]")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def paper_figures(traj, rest_intervals, out_dir) -> list[Path]:
    """Write fig3_estimator.png, fig4_position.png, fig5_velocity.png; return their paths."""
    out = Path(out_dir)
    est = traj.vhat - traj.xd0[:, None, :]
    paths = [out / "fig3_estimator.png", out / "fig4_position.png", out / "fig5_velocity.png"]
    _figure(traj, rest_intervals, est, None, r"$|\hat v_i - \dot x_0|$ [rad/s]",
            "Fig. 3: velocity-estimator error (log scale)", paths[0], log=True)
    _figure(traj, rest_intervals, traj.x, traj.x0, r"$x_i$ [rad]", "Fig. 4: positions and the leader", paths[1])
    _figure(traj, rest_intervals, traj.xd, traj.xd0, r"$\dot x_i$ [rad/s]", "Fig. 5: velocities and the leader", paths[2],
            leader_label=r"leader $\dot x_0$")
    return paths
