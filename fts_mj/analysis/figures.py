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
    """A Figure with constrained layout, outside pyplot (see the module's docstring)."""
    from matplotlib.figure import Figure

    kwargs.setdefault("layout", "constrained")
    return Figure(**kwargs)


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
