"""Text drawn into rendered frames: a glyph atlas rasterised once, strings blitted from it.

MuJoCo's off-screen renderer has no text overlay that reaches the pixels it returns, and
rasterising a whole string with PIL per frame costs more than the frame's 3D render. Each
character is rasterised once (DejaVu Sans Mono, shipped with matplotlib) into an alpha mask
of the font's fixed advance width; a string is the masks side by side, composited in numpy.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

FONT = "DejaVuSansMono.ttf"
FONT_BOLD = "DejaVuSansMono-Bold.ttf"


def _font_path(name: str) -> str:
    from pathlib import Path

    import matplotlib

    return str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name)


@dataclass(frozen=True, eq=False)
class GlyphAtlas:
    """Alpha masks (float32, 0..1) of printable ASCII, each ``height`` x ``advance`` pixels."""

    size: int  # font size [px]
    height: int  # line height [px]
    advance: int  # width of every glyph cell [px] (monospace)
    masks: dict

    def mask(self, text: str) -> np.ndarray:
        """(height, advance * len(text)) alpha of ``text``; unknown characters draw as '?'."""
        blank = self.masks[" "]
        return np.concatenate([self.masks.get(c, self.masks["?"]) for c in text] or [blank[:, :0]], axis=1)


@lru_cache(maxsize=8)
def atlas(size: int, bold: bool = False) -> GlyphAtlas:
    """The glyph atlas of DejaVu Sans Mono (bold when ``bold``) at ``size`` [px] (cached)."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.truetype(_font_path(FONT_BOLD if bold else FONT), size)
    ascent, descent = font.getmetrics()
    height = ascent + descent
    advance = int(round(font.getlength("M")))
    masks = {}
    for code in range(32, 127):
        img = Image.new("L", (advance, height), 0)
        ImageDraw.Draw(img).text((0, 0), chr(code), font=font, fill=255)
        masks[chr(code)] = np.asarray(img, dtype=np.float32) / 255.0
    return GlyphAtlas(size, height, advance, masks)


def text_size(text: str, glyphs: GlyphAtlas) -> tuple[int, int]:
    """(width, height) in pixels of ``text`` drawn with ``glyphs``."""
    return glyphs.advance * len(text), glyphs.height


def blend(frame: np.ndarray, alpha: np.ndarray, color, x: int, y: int) -> None:
    """Composite ``color`` (RGB 0..255) with coverage ``alpha`` into ``frame`` at (x, y), clipped."""
    h, w = frame.shape[:2]
    ah, aw = alpha.shape
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + aw, w), min(y + ah, h)
    if x1 <= x0 or y1 <= y0:
        return
    a = alpha[y0 - y:y1 - y, x0 - x:x1 - x, None]
    region = frame[y0:y1, x0:x1].astype(np.float32)
    region += a * (np.asarray(color, dtype=np.float32) - region)
    frame[y0:y1, x0:x1] = np.rint(region).astype(np.uint8)


def fill_rect(frame: np.ndarray, x: int, y: int, w: int, h: int, color, opacity: float = 1.0) -> None:
    """Blend ``color`` (RGB 0..255) at ``opacity`` into the w x h [px] rectangle at (x, y) of ``frame``, clipped."""
    blend(frame, np.full((h, w), opacity, dtype=np.float32), color, x, y)


def draw_text(frame: np.ndarray, text: str, x: int, y: int, glyphs: GlyphAtlas, color=(255, 255, 255)) -> tuple[int, int]:
    """Draw ``text`` with its top-left corner at (x, y); return its (width, height)."""
    blend(frame, glyphs.mask(text), color, x, y)
    return text_size(text, glyphs)


def draw_label(frame: np.ndarray, text: str, x: int, y: int, glyphs: GlyphAtlas, *, color=(255, 255, 255),
               background=(0, 0, 0), opacity: float = 0.6, pad: int = 4) -> tuple[int, int, int, int]:
    """Text on a filled box; return the box (x, y, w, h). The pixels of :func:`fill_rect` of
    the box, then :func:`draw_text` of the text (each blend rounded to whole levels), in one
    pass over the box: every label of every frame's HUD comes here."""
    w, h = text_size(text, glyphs)
    bw, bh = w + 2 * pad, h + 2 * pad
    fh, fw = frame.shape[:2]
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + bw, fw), min(y + bh, fh)
    if x1 > x0 and y1 > y0:
        region = frame[y0:y1, x0:x1].astype(np.float32)
        region += np.float32(opacity) * (np.asarray(background, dtype=np.float32) - region)
        np.rint(region, out=region)  # the box's blend, rounded as fill_rect's result is
        alpha = np.zeros((bh, bw), dtype=np.float32)
        alpha[pad:pad + h, pad:pad + w] = glyphs.mask(text)
        region += alpha[y0 - y:y1 - y, x0 - x:x1 - x, None] * (np.asarray(color, dtype=np.float32) - region)
        frame[y0:y1, x0:x1] = np.rint(region).astype(np.uint8)
    return x, y, bw, bh
