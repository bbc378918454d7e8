"""The paper's Figures 3-5 from a trajectory: estimator error, positions, velocities.

Each ``*_figure`` function returns a :class:`matplotlib.figure.Figure` (a notebook shows it)
and also writes it when given a path; :func:`paper_figures` writes all three."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fts_mj.analysis.figures import DEFAULT_DPI, grid_layout, new_figure, outside_legend, save_figure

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


def envelope(t: np.ndarray, y: np.ndarray, columns: int | None) -> tuple[np.ndarray, np.ndarray]:
    """A line of samples ``y`` (n,) at times ``t`` (n,) [s], uniformly spaced, as it can show in
    ``columns`` pixel columns: the samples split into ``columns`` runs of equal length, each kept
    as its smallest and its largest sample in time order (the first and last samples kept), so
    the line still reaches every extreme it reaches in each column. At most 2 columns + 2 points;
    ``columns`` None, or a line already that short: the line itself."""
    n = len(t)
    if columns is None or n <= 2 * columns + 2:
        return t, y
    b = -(-n // columns)
    cols = -(-n // b)
    pad = np.concatenate([y, np.full(cols * b - n, y[-1])]).reshape(cols, b)
    base = np.arange(cols)[:, None] * b
    ends = np.sort(np.stack([pad.argmin(axis=1), pad.argmax(axis=1)], axis=1), axis=1) + base
    idx = np.unique(np.concatenate([[0], np.minimum(ends.ravel(), n - 1), [n - 1]]))
    return t[idx], y[idx]


def _canvas(figsize, dpi, reuse=None):
    """A Figure without a layout engine on an Agg canvas at ``dpi``: ``reuse`` (a figure of
    this module, cleared) where given. One canvas keeps one renderer, whose caches of text
    metrics and parsed mathtext then serve every figure drawn on it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if reuse is not None:
        reuse.clear()
        reuse.set_size_inches(figsize)
        fig = reuse
    else:
        fig = new_figure(figsize=figsize, layout=None)
        FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    renderer = fig.canvas.get_renderer()
    if not _MATHTEXT:  # the first canvas's parser, of the kind its renderer uses, serves every canvas
        _MATHTEXT.append(renderer.mathtext_parser)
    renderer.mathtext_parser = _MATHTEXT[0]
    return fig


# One mathtext parser for every canvas of this module. matplotlib caches a parse by the parser
# as well as by string, font and dpi, and each renderer has a parser of its own: with one, a
# string parsed for one figure (or ahead, prepare_text) is not parsed again for the next (a
# parse costs about as much as drawing a panel's lines)
_MATHTEXT: list = []


# what the paper's figures say, by file stem: the y label (above each panel's joint_label),
# the title, the leader's legend entry (None: no leader line), and whether the axis is log
PAPER_TEXT = {
    "fig3_estimator": (r"$|\hat v_i - \dot x_0|$ [rad/s]", "Fig. 3: velocity-estimator error (log scale)", None, True),
    "fig4_position": (r"$x_i$ [rad]", "Fig. 4: positions and the leader", "leader $x_0$", False),
    "fig5_velocity": (r"$\dot x_i$ [rad/s]", "Fig. 5: velocities and the leader", r"leader $\dot x_0$", False),
}
TIME_LABEL = "time $t$ [s]"


def prepare_text(dpi: int = DEFAULT_DPI, *, dof: int = 7, decades: tuple[int, int] = (-20, 4)) -> int:
    """Parse ahead, for this module's canvases at ``dpi``, every mathtext string the paper's
    figures show whatever the run: the y labels of joints 1..``dof``, the time axis's label,
    the leader's legend entries, and the log axis's tick labels 10^k for k in
    ``decades`` (lo, hi), each with the font it is drawn in. What a process that will draw
    the figures can do while it waits for them (the figure worker). Returns how many strings
    it parsed."""
    from fts_mj.analysis.figures import outside_legend

    fig = _canvas((4.0, 3.0), dpi)
    ax = fig.subplots()
    ax.plot([1.0, 2.0], [1.0, 10.0], label="arm 1")
    ax.set_yscale("log")
    legend = outside_legend(ax)
    tick = ax.yaxis.get_major_ticks()[0].label1.get_fontproperties()
    label = ax.yaxis.label.get_fontproperties()
    entry = legend.get_texts()[0].get_fontproperties()
    ticks = ax.yaxis.get_major_formatter().format_ticks(10.0 ** np.arange(decades[0], decades[1] + 1))
    lines = [(t, tick) for t in ticks]
    lines += [(text, label) for text in (TIME_LABEL, *(y for y, *_ in PAPER_TEXT.values()),
                                         *(joint_label(j) for j in range(dof)))]
    lines += [(lead, entry) for _, _, lead, _ in PAPER_TEXT.values() if lead is not None]
    parser = fig.canvas.get_renderer().mathtext_parser
    for text, prop in lines:
        parser.parse(text, dpi, prop)
    return len(lines)


def _figure(traj, rest, values, leader, ylabel: str, title: str, *, log: bool = False,
            leader_label: str | None = None, dpi: int | None = DEFAULT_DPI, reuse=None):
    # wider for the legend beside the axes (it covers no data), and more so for many arms
    extra = 1.6 * max(1, -(-(traj.n_agents + 2) // 12))
    dof = values.shape[2]
    rows, cols = panel_grid(dof)
    width = 8 * (1 + 0.6 * (cols - 1)) + extra  # [in]
    fig = _canvas((width, 6 * max(1.0, rows / 2.5)), DEFAULT_DPI if dpi is None else dpi, reuse)
    # a line has no more pixel columns than the figure at the dpi it is written at: each line
    # drawn as its envelope per column (envelope) looks the same and costs a fraction
    columns = None if dpi is None else int(width * dpi)
    cells = fig.subplots(rows, cols, sharex=True, squeeze=False)
    grid = cells.ravel()
    for ax in grid[dof:]:  # an odd dof leaves one cell empty
        ax.set_visible(False)
    axes = grid[:dof]
    colors = _colors(traj.n_agents)
    legend_at = min(cols, dof) - 1  # the top-right panel carries the legend
    for j, ax in enumerate(axes):
        shade_rest(ax, rest, label=(j == legend_at))
        for i in range(traj.n_agents):
            y = values[:, i, j]
            ax.plot(*envelope(traj.t, np.abs(y) if log else y, columns), color=colors[i], lw=1.2,
                    label=f"arm {i + 1}")
        if leader is not None:
            ax.plot(*envelope(traj.t, leader[:, j], columns), "k--", lw=1.4, label=leader_label)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(f"{ylabel}\n{joint_label(j)}")
        ax.grid(alpha=0.3)
    suptitle = None
    if cols == 1:
        axes[0].set_title(title)
    else:
        suptitle = fig.suptitle(title)
    outside_legend(axes[legend_at])  # beside the top-right panel, clear of every curve
    for ax in grid[max(0, dof - cols):dof]:  # the bottom panel of each column
        ax.set_xlabel(TIME_LABEL)
        ax.xaxis.set_tick_params(labelbottom=True)
    # where constrained layout would put the panels, measured once at the dpi the figure is
    # written at (grid_layout: no layout engine, so the figure is drawn once, not twice)
    grid_layout(fig, cells, fig.canvas.get_renderer(), suptitle=suptitle)
    from matplotlib import rcParams

    fig.set_dpi(rcParams["figure.dpi"])  # shown as any figure; placed for, and written at, ``dpi``
    return fig


def _maybe_save(fig, path, formats, dpi):
    if path is not None:
        save_figure(fig, path, formats=formats, dpi=dpi)
    return fig


def _paper(stem: str, traj, rest_intervals, *, dpi: int | None, reuse=None):
    """The paper's figure ``stem`` (a key of :data:`PAPER_TEXT`) of ``traj``, drawn on ``reuse`` where given."""
    ylabel, title, leader_label, log = PAPER_TEXT[stem]
    values, leader = {"fig3_estimator": (traj.vhat - traj.xd0[:, None, :], None), "fig4_position": (traj.x, traj.x0),
                      "fig5_velocity": (traj.xd, traj.xd0)}[stem]
    return _figure(traj, rest_intervals, values, leader, ylabel, title, log=log, leader_label=leader_label, dpi=dpi,
                   reuse=reuse)


def estimator_figure(traj, rest_intervals, path=None, *, formats=("png",), dpi: int = DEFAULT_DPI):
    """Fig. 3: |v̂_i - ẋ_0| per arm and joint [rad/s], log scale; rest intervals shaded. ``dpi``: the
    resolution it is written at, which also sets how many points of each line are drawn
    (:func:`envelope`, one pair per pixel column; None: every sample) and the text sizes its
    panels are placed for."""
    return _maybe_save(_paper("fig3_estimator", traj, rest_intervals, dpi=dpi), path, formats, dpi)


def position_figure(traj, rest_intervals, path=None, *, formats=("png",), dpi: int = DEFAULT_DPI):
    """Fig. 4: joint angles x_i [rad] and the leader's x_0."""
    return _maybe_save(_paper("fig4_position", traj, rest_intervals, dpi=dpi), path, formats, dpi)


def velocity_figure(traj, rest_intervals, path=None, *, formats=("png",), dpi: int = DEFAULT_DPI):
    """Fig. 5: joint velocities ẋ_i [rad/s] and the leader's ẋ_0."""
    return _maybe_save(_paper("fig5_velocity", traj, rest_intervals, dpi=dpi), path, formats, dpi)


def paper_figures(traj, rest_intervals, out_dir, *, formats=("png",), dpi: int = DEFAULT_DPI,
                  only=None) -> list[Path]:
    """Write fig3_estimator, fig4_position, fig5_velocity (``only``: those of these names) in
    each of ``formats``; return their paths. They are drawn one after the other on one
    figure and canvas (the same pixels as each drawn on its own: ``tests/test_figure_layout.py``)."""
    from fts_mj.runfolder import FIGURES

    out = Path(out_dir)
    written = []
    fig = None
    for stem in FIGURES:
        if only is not None and stem not in only:
            continue
        # a vector file can be zoomed into: its lines keep every sample
        fig = _paper(stem, traj, rest_intervals, dpi=dpi if set(formats) <= {"png"} else None, reuse=fig)
        written += save_figure(fig, out / f"{stem}.png", formats=formats, dpi=dpi)
    return written


# -- figures for a paper ----------------------------------------------------------------------------
# One style for every figure below: serif fonts at the sizes of a printed column, IEEE column
# widths, vector PDF (TrueType fonts embedded), one legend per figure, units on every axis.

WIDTHS = {"single": 3.5, "double": 7.16}  # IEEE single- and double-column widths [in]
PAPER_RC = {
    "font.family": "serif", "font.serif": ["DejaVu Serif", "Times New Roman", "Times"], "mathtext.fontset": "dejavuserif",
    "font.size": 8, "axes.labelsize": 8, "axes.titlesize": 8, "legend.fontsize": 7, "xtick.labelsize": 7,
    "ytick.labelsize": 7, "lines.linewidth": 1.1, "lines.markersize": 3.5, "axes.linewidth": 0.6,
    "grid.linewidth": 0.4, "pdf.fonttype": 42, "ps.fonttype": 42, "legend.frameon": False,
}
# words and unit of each table column a study figure can draw
METRIC_LABELS = {
    "settling_time_position": "settling time, position [s]",
    "settling_time_velocity": "settling time, velocity [s]",
    "settling_time_estimator": "settling time, estimator [s]",
    "final_position_error": "final position error [rad]",
    "final_velocity_error": "final velocity error [rad/s]",
    "final_estimator_error": "final estimator error [rad/s]",
    "tail_position_error": "residual position error [rad]",
    "tail_velocity_error": "residual velocity error [rad/s]",
    "max_abs_torque": r"largest $|\tau|$ [N m]",
    "tail_max_abs_torque": r"largest $|\tau|$ over the tail [N m]",
    "rms_torque": r"RMS torque [N m]",
}
# symbol and unit of each logged array (Trajectory.arrays()) a time series can draw
ARRAY_LABELS = {
    "x": (r"$x_i$", "rad"), "xd": (r"$\dot x_i$", "rad/s"), "vhat": (r"$\hat v_i$", "rad/s"),
    "tau": (r"$\tau_i$", "N m"), "tau_command": (r"$\tau_i$ commanded", "N m"), "phi": (r"$\varphi_i$", "rad/s"),
    "psi": (r"$\psi_i$", "rad/s$^2$"), "s": (r"$s_i$", "rad/s"), "x_measured": (r"$x_i$ measured", "rad"),
    "xd_measured": (r"$\dot x_i$ measured", "rad/s"),
    "position_error": (r"$\max_{i,j} |x_i - x_0|$", "rad"), "velocity_error": (r"$\max_{i,j} |\dot x_i - \dot x_0|$", "rad/s"),
    "estimator_error": (r"$\max_{i,j} |\hat v_i - \dot x_0|$", "rad/s"),
}
SETTLING = ("settling_time_position", "settling_time_velocity", "settling_time_estimator")


def paper_style():
    """A context in which figures are built and saved in the paper style (:data:`PAPER_RC`)."""
    import matplotlib

    return matplotlib.rc_context(PAPER_RC)


def _width(width) -> float:
    if isinstance(width, (int, float)) and not isinstance(width, bool) and width > 0:
        return float(width)
    if width not in WIDTHS:
        from fts_mj.errors import OutputError

        raise OutputError(f"figure width {width!r}: give single (3.5 in), double (7.16 in) or inches")
    return WIDTHS[width]


def save_paper_figure(fig, path, *, formats=("pdf",), dpi: int = 300) -> list[Path]:
    """:func:`~fts_mj.analysis.figures.save_figure` in the paper style (vector PDF keeps its fonts)."""
    with paper_style():
        return save_figure(fig, path, formats=formats, dpi=dpi)


def _records(rows) -> list[dict]:
    """A table as a list of dicts: a pandas DataFrame (NaN read as a missing value) or the rows themselves."""
    import math

    if hasattr(rows, "to_dict"):
        rows = rows.to_dict("records")
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


def log_axis_labels(ax, axis: str = "y") -> None:
    """On a log axis spanning less than a decade, label the minor ticks too (else it shows none)."""
    from matplotlib.ticker import LogFormatterSciNotation, NullFormatter

    lo, hi = ax.get_ylim() if axis == "y" else ax.get_xlim()
    target = ax.yaxis if axis == "y" else ax.xaxis
    if lo > 0 and hi / lo < 10 ** 1.5:
        target.set_minor_formatter(LogFormatterSciNotation(labelOnlyBase=False, minor_thresholds=(2, 1)))
    else:
        target.set_minor_formatter(NullFormatter())


def study_figure(rows, x: str, *, metrics=("settling_time_position", "tail_velocity_error"), by=("law", "case"),
                 width="double", height: float | None = None):
    """Metrics of a study table against the varied key ``x``, one curve per combination of the
    ``by`` columns (law, case, further varied keys; those the table lacks are skipped): the
    median over seeds with markers, min-max shaded. A settling time has a linear axis up to the
    end of the run and a "never" row above it, where runs whose median never settles are marked,
    each curve's marks shifted sideways so that none hides another. Other metrics take a log
    axis. One panel per metric, one legend under them. ``rows``: a DataFrame or a list of dicts
    (the rows of compare.csv or results.csv). Returns the Figure."""
    import math

    import matplotlib
    from fts_mj.scenario import axis_label

    rows = _records(rows)
    if not rows:
        raise ValueError("study_figure: the table has no rows")
    for col in (x, *metrics):
        if col not in rows[0]:
            from fts_mj.errors import OutputError

            raise OutputError(f"the table has no column {col!r}; it has {', '.join(rows[0])}")
    by = [b for b in by if b in rows[0] and len({repr(r[b]) for r in rows}) > 0 and any(r[b] is not None for r in rows)]
    numeric = all(isinstance(r[x], (int, float)) and not isinstance(r[x], bool) for r in rows)
    cats = list(dict.fromkeys(repr(r[x]) for r in rows))
    xpos = (lambda v: float(v)) if numeric else (lambda v: float(cats.index(repr(v))))
    series: dict[tuple, dict] = {}
    for r in rows:
        series.setdefault(tuple(r[b] for b in by), {}).setdefault(repr(r[x]), (r[x], []))[1].append(r)
    with paper_style():
        colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
        markers = "osD^v<>ph*"
        w = _width(width)
        n = len(metrics)
        cols = n if w > 5 else 1
        nrows = -(-n // cols)
        fig = new_figure(figsize=(w, height or (2.3 * nrows + 0.18 * (1 + len(series)))))
        axes = np.atleast_1d(fig.subplots(nrows, cols, squeeze=False).ravel())
        xs_all = sorted({xpos(r[x]) for r in rows})
        span = (xs_all[-1] - xs_all[0]) if len(xs_all) > 1 else 1.0
        t_end = max(float(r["t_final"]) for r in rows if r.get("t_final") is not None) if any(
            r.get("t_final") is not None for r in rows) else None
        for ax, metric in zip(axes, metrics):
            settling = metric in SETTLING
            never_y = (t_end or 1.0) * 1.1
            for k, (label, points) in enumerate(series.items()):
                col, mk = colours[k % len(colours)], markers[k % len(markers)]
                pts = list(points.values())
                xs = np.array([xpos(p[0]) for p in pts])
                st = np.array([_seed_stats([r[metric] for r in p[1]]) for p in pts])
                med = np.where(np.isfinite(st[:, 0]), st[:, 0], np.nan)
                ax.plot(xs, med, "-", marker=mk, color=col, label=_series_text(by, label))
                ax.fill_between(xs, st[:, 1], st[:, 2], color=col, alpha=0.15, lw=0)
                bad = ~np.isfinite(st[:, 0])
                if settling and bad.any():  # side by side in the "never" row: no mark hides another
                    dodge = (k - (len(series) - 1) / 2) * 0.028 * span
                    ax.plot(xs[bad] + dodge, np.full(bad.sum(), never_y), linestyle="none", marker=mk, color=col,
                            mfc="none", mew=1.0, clip_on=False)
            ax.set_ylabel(METRIC_LABELS.get(metric, metric))
            ax.set_xlabel(axis_label(x))
            if not numeric:
                ax.set_xticks(range(len(cats)), [c.strip("'") for c in cats])
            ax.grid(True, which="major", alpha=0.3)
            if settling:
                top = never_y * 1.04
                ax.set_ylim(0, top)
                if t_end is not None:
                    ax.axhline(t_end, color="0.55", lw=0.6, ls=":")
                ticks = [t for t in ax.get_yticks() if 0 <= t <= (t_end or top) * 1.0001]
                ax.set_yticks([*ticks, never_y], [f"{t:g}" for t in ticks] + ["never"])
            else:
                vals = [float(r[metric]) for r in rows if r[metric] is not None and float(r[metric]) > 0]
                if vals:
                    ax.set_yscale("log")
                    lo, hi = min(vals), max(vals)
                    ax.set_ylim(lo / 1.6, hi * 1.6)  # from the data only: nothing far off squashes it
                    log_axis_labels(ax)
            if numeric and len(xs_all) > 1:
                pad = 0.06 * span + 0.028 * span * (len(series) - 1) / 2  # room for the shifted "never" marks
                ax.set_xlim(xs_all[0] - pad, xs_all[-1] + pad)
        for ax in axes[n:]:
            ax.set_visible(False)
        handles, labels = axes[0].get_legend_handles_labels()
        if any(labels):  # columns as wide as the longest entry allows
            longest = max(len(t) for t in labels)
            ncol = max(1, min(len(labels), int(w / (0.3 + 0.055 * longest))))
            fig.legend(handles, labels, loc="outside lower center", ncol=ncol)
    return fig


def _seed_stats(values):
    """median, min, max over seeds of a column; a missing value (never settled) counts as +inf."""
    import math

    arr = np.array([math.inf if v is None else float(v) for v in values])
    finite = arr[np.isfinite(arr)]
    lo = float(finite.min()) if len(finite) else math.nan
    hi = float(finite.max()) if len(finite) else math.nan
    return float(np.median(arr)), lo, hi


def _series_text(by, label) -> str:
    from fts_mj.scenario import axis_label

    parts = []
    for b, v in zip(by, label):
        parts.append(str(v) if b in ("law", "case") else f"{axis_label(b).split(' [')[0]} = {v}")
    return ", ".join(parts)


def _pick(chosen, n: int, what: str) -> list[int]:
    """1-based choices (None: all) as 0-based indices, each checked against ``n``."""
    if chosen is None:
        return list(range(n))
    out = []
    for c in chosen:
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not 1 <= c <= n:
            from fts_mj.errors import OutputError

            raise OutputError(f"{what} {c!r}: choose from 1..{n}")
        out.append(int(c) - 1)
    return out


def series_figure(traj, array: str = "x", rest_intervals=(), *, agents=None, joints=None, width="single",
                  height: float | None = None, leader: bool = True, log: bool | None = None):
    """A logged array against time with the rest intervals shaded: one panel per chosen joint
    (``joints``, 1-based; None: all), one curve per chosen arm (``agents``, 1-based), the
    leader dashed for ``x``/``xd``. ``array``: any name of ``traj.arrays()`` (a plug-in law's
    ``law_<name>`` included) or ``position_error``, ``velocity_error``, ``estimator_error``
    (one panel, log scale). Returns the Figure."""
    from fts_mj.errors import OutputError

    derived = ("position_error", "velocity_error", "estimator_error")
    arrays = traj.arrays()
    if array in derived:
        values = getattr(traj, array)[:, None, None]
    elif array in arrays and np.ndim(arrays[array]) == 3 and arrays[array].shape[0] == len(traj):
        values = arrays[array]
    else:
        names = [k for k, v in arrays.items() if np.ndim(v) == 3 and v.shape[0] == len(traj)] + list(derived)
        raise OutputError(f"--array {array!r} is not a logged array of this run; it has {', '.join(names)}")
    log = (array in derived) if log is None else log
    sym, unit = ARRAY_LABELS.get(array, (array.replace("_", " "), None))
    ags = [0] if array in derived else _pick(agents, traj.n_agents, "--agents")
    jts = [0] if array in derived else _pick(joints, traj.dof, "--joints")
    lead = {"x": traj.x0, "xd": traj.xd0}.get(array) if leader else None
    with paper_style():
        w = _width(width)
        fig = new_figure(figsize=(w, height or (1.0 + 1.25 * len(jts))))
        axes = np.atleast_1d(fig.subplots(len(jts), 1, sharex=True, squeeze=False).ravel())
        colors = _colors(traj.n_agents)
        for ax, j in zip(axes, jts):
            shade_rest(ax, rest_intervals, label=(ax is axes[0]))
            for i in ags:
                y = values[:, i, j]
                ax.plot(traj.t, np.abs(y) if log else y, color="k" if array in derived else colors[i], lw=0.9,
                        label=None if array in derived else f"arm {i + 1}")
            if lead is not None:
                ax.plot(traj.t, lead[:, j], "k--", lw=0.9, label="leader")
            if log:
                ax.set_yscale("log")
                log_axis_labels(ax)
            what = sym if array in derived else f"{sym}, joint {j + 1}"
            ax.set_ylabel(f"{what} [{unit}]" if unit else what)
            ax.grid(alpha=0.3)
            ax.set_xlim(traj.t[0], traj.t[-1])
        axes[-1].set_xlabel("time $t$ [s]")
        handles, labels = axes[0].get_legend_handles_labels()
        if labels:
            fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4 if w < 5 else 7))
    return fig


def torque_figure(traj, *, agents=None, width="single", height: float | None = None):
    """Torque summary of one run: the largest |τ| and the RMS torque [N m] of each chosen arm
    (``agents``, 1-based) at each joint, as grouped bars. Returns the Figure."""
    ags = _pick(agents, traj.n_agents, "--agents")
    peak = np.abs(traj.tau).max(axis=0)  # (N, dof)
    rms = np.sqrt(np.mean(traj.tau ** 2, axis=0))
    with paper_style():
        w = _width(width)
        fig = new_figure(figsize=(w, height or 3.2))
        axes = fig.subplots(2, 1, sharex=True)
        colors = _colors(traj.n_agents)
        joints = np.arange(traj.dof)
        bw = 0.8 / len(ags)
        for ax, values, what in ((axes[0], peak, r"largest $|\tau|$ [N m]"), (axes[1], rms, "RMS torque [N m]")):
            for k, i in enumerate(ags):
                ax.bar(joints + (k - (len(ags) - 1) / 2) * bw, values[i], bw, color=colors[i], label=f"arm {i + 1}")
            ax.set_ylabel(what)
            ax.grid(axis="y", alpha=0.3)
        axes[1].set_xticks(joints, [f"{j + 1}" for j in joints])
        axes[1].set_xlabel("joint")
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4 if w < 5 else 7))
    return fig
