"""Figures as objects and files: one place for the formats, the resolution and the atomic write.

Figures are built as :class:`matplotlib.figure.Figure` objects, not through pyplot, so that
building one selects no backend (a notebook keeps its inline display, a headless run needs
no display) and nothing is left open in pyplot's global list."""
from __future__ import annotations

import argparse
from pathlib import Path

FORMATS = ("png", "pdf", "svg")
DEFAULT_DPI = 120


def parse_formats(text: str) -> tuple[str, ...]:
    """``"png,pdf"`` -> ``("png", "pdf")``; anything but png, pdf, svg is refused (argparse type)."""
    formats = tuple(dict.fromkeys(f.strip().lower().lstrip(".") for f in text.split(",") if f.strip()))
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise argparse.ArgumentTypeError(f"figure formats are a comma-separated list of {', '.join(FORMATS)}; "
                                         f"got {text!r}")
    return formats


# the finest raster figures: print quality is 300-600 dpi; a 13 x 9 in figure at 1200 dpi is
# already 15600 x 10800 px (670 MB of RGBA), and matplotlib refuses 2^16 px a side only after
# allocating part of it
MAX_DPI = 1200


def parse_dpi(text: str) -> int:
    """``--dpi``: an integer in 1..MAX_DPI (argparse type; refused before any figure is drawn)."""
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or not 1 <= v <= MAX_DPI:
        raise argparse.ArgumentTypeError(f"expected an integer from 1 to {MAX_DPI} dots per inch, got {text!r}")
    return v


def new_figure(**kwargs):
    """A Figure with constrained layout (``layout=None``: none), outside pyplot (see the
    module's docstring)."""
    from matplotlib.figure import Figure

    kwargs.setdefault("layout", "constrained")
    return Figure(**kwargs)


def grid_layout(fig, grid, renderer, *, suptitle=None, passes: int = 2) -> None:
    """Place the axes of ``grid`` (an array (rows, cols) of Axes, one per cell of one GridSpec
    that fills ``fig``; hidden ones keep no room) where matplotlib's constrained layout puts
    them, without a layout engine: each cell's margins are what its axes' decorations (tick
    labels, axis labels, title, legend) take beyond the axes, measured with ``renderer``
    (the canvas the figure is drawn on, at the dpi it is written at), plus constrained
    layout's pads (``figure.constrained_layout.w_pad``/``h_pad`` [in], ``wspace``/``hspace``
    [fraction of the figure]); the inner cells are equal and the columns and rows touch, so
    the margins fix the rest. ``suptitle``: the figure's suptitle (a Text), placed above the
grid as constrained layout places it. ``passes``: how
    often to measure and place (constrained layout does it twice: the first placement can
    change the tick labels).

    Why: constrained layout measures every decoration twice, then the figure is drawn once
    more without rendering before it is drawn; a grid of equal cells needs none of its
    solver, and a figure placed here is drawn once (about half the cost of writing it)."""
    import matplotlib as mpl
    import numpy as np

    rows, cols = grid.shape
    width, height = fig.get_size_inches()
    w_pad = mpl.rcParams["figure.constrained_layout.w_pad"] / width  # [fraction of the figure]
    h_pad = mpl.rcParams["figure.constrained_layout.h_pad"] / height
    wspace = mpl.rcParams["figure.constrained_layout.wspace"] / 2 / cols
    hspace = mpl.rcParams["figure.constrained_layout.hspace"] / 2 / rows
    # the outer ("cb") margins: a pad, or half the space between cells where that is more
    left_cb = np.array([wspace if (c > 0 and wspace > w_pad) else w_pad for c in range(cols)])
    right_cb = np.array([wspace if (c < cols - 1 and wspace > w_pad) else w_pad for c in range(cols)])
    top_cb = np.array([hspace if (r > 0 and hspace > h_pad) else h_pad for r in range(rows)])
    bottom_cb = np.array([hspace if (r < rows - 1 and hspace > h_pad) else h_pad for r in range(rows)])
    to_fig = fig.transFigure.inverted()
    sup = suptitle
    for _ in range(passes):
        left, right, bottom, top = np.zeros(cols), np.zeros(cols), np.zeros(rows), np.zeros(rows)
        for (r, c), ax in np.ndenumerate(grid):
            tight = ax.get_tightbbox(renderer, for_layout_only=True) if ax.get_visible() else None
            if tight is None:
                continue
            pos, bb = ax.get_position(original=True), tight.transformed(to_fig)
            left[c] = max(left[c], pos.x0 - bb.x0)
            right[c] = max(right[c], bb.x1 - pos.x1)
            bottom[r] = max(bottom[r], pos.y0 - bb.y0)
            top[r] = max(top[r], bb.y1 - pos.y1)
        fig_top = 0.0
        if sup is not None and sup.get_text():
            sup.set_position((sup.get_position()[0], 1 - h_pad))
            fig_top = sup.get_tightbbox(renderer).transformed(to_fig).height + 2 * h_pad
        lm, rm = left + left_cb, right + right_cb
        tm, bm = top + top_cb, bottom + bottom_cb
        w = (1 - (lm + rm).sum()) / cols  # every cell's inner width
        h = (1 - fig_top - (tm + bm).sum()) / rows
        if w <= 0 or h <= 0:
            return  # decorations larger than the figure: leave the axes where they are
        x0 = np.concatenate([[0.0], np.cumsum(lm + w + rm)[:-1]]) + lm
        y1 = 1 - fig_top - np.concatenate([[0.0], np.cumsum(tm + h + bm)[:-1]]) - tm
        for (r, c), ax in np.ndenumerate(grid):
            ax.set_position(mpl.transforms.Bbox.from_bounds(x0[c], y1[r] - h, w, h))
        if sup is not None and sup.get_text():
            sup.set_position((sup.get_position()[0], 1 - fig_top + h_pad))
            sup.set_verticalalignment("bottom")


# zlib's level for PNG files: level 1 writes the same pixels as PIL's default 6 in about two
# thirds of the time, into files about 17 % larger (the paper's figures: 84-91 kB against 70-78 kB)
PNG_LEVEL = 1


def save_figure(fig, path, *, formats=("png",), dpi: int | None = DEFAULT_DPI) -> list[Path]:
    """Write ``fig`` once per format, at ``path`` with that suffix (``fig4.png``, ``fig4.pdf``);
    each file appears complete or not at all. Returns the paths written."""
    from fts_mj.atomic import atomic_path

    path = Path(path)
    written = []
    for fmt in formats:
        target = path.with_suffix("." + fmt)
        extra = {"pil_kwargs": {"compress_level": PNG_LEVEL}} if fmt == "png" else {}
        with atomic_path(target) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, **extra)
        written.append(target)
    return written


def outside_legend(ax, *, fontsize: float = 8, max_rows: int = 12, **kwargs):
    """A legend to the right of the axes, so it covers no data; entries go into columns of at
    most ``max_rows`` (a compact legend for many arms)."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    ncol = max(1, -(-len(handles) // max_rows))
    return ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     fontsize=fontsize, ncol=ncol, **kwargs)
