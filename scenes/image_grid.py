"""Figures of images shown at their own pixels: a grid of panels composed in numpy and
placed once on a matplotlib figure (`Figure.figimage`), with titles, notes and tick labels as
figure text and at most one colour bar. No axes per panel and no resampling: a 192 x 192
render is 192 x 192 figure pixels (times an integer factor for small images), and the
figure draws three to four times faster than a grid of image axes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from brdf.errors import InvalidParameterError

MISSING_COLOUR = (153, 153, 153)
"""The colour of a value that is not finite (a missing cell)."""

MIN_PANEL_PX = 160
"""Images smaller than this (their larger side, pixels) are magnified by an integer factor."""

MARGIN_PX = 12
LINE_PX = 13
FONT_SIZE = 8
TICK_PX = 3
TICK_SPACE_PX = 30
"""Room for tick labels and an axis label: left of a panel with left ticks, below a row
with bottom ticks."""


@dataclass(frozen=True)
class Panel:
    """One cell: `pixels` (H, W, 3) uint8 sRGB, or None for a cell with only `text` (a note
    drawn left-aligned in the cell); `title` above the cell (lines split on newlines).
    `left_ticks` are (position from the bottom, label) pairs and `bottom_ticks` (position
    from the left, label) pairs, positions as fractions of the panel's height and width;
    `left_label` and `bottom_label` name those axes."""

    pixels: np.ndarray | None = None
    title: str = ""
    text: str = ""
    left_ticks: tuple[tuple[float, str], ...] = ()
    bottom_ticks: tuple[tuple[float, str], ...] = ()
    left_label: str = ""
    bottom_label: str = ""


@dataclass(frozen=True)
class ColourBar:
    """A colour bar beside the last column of row `row`: `cmap` on `norm` (a matplotlib
    `Normalize`); `extend` as matplotlib's colour bars take it."""

    cmap: str
    norm: object
    label: str
    row: int
    extend: str = "neither"


def heat_pixels(values: np.ndarray, cmap: str, norm, *, bad=MISSING_COLOUR) -> np.ndarray:
    """(H, W) values through colour map `cmap` on `norm` (clipped): (H, W, 3) uint8, with
    colour `bad` where a value is not finite."""
    import matplotlib

    values = np.asarray(values, dtype=np.float64)
    missing = ~np.isfinite(values)
    unit = np.clip(np.ma.getdata(norm(np.where(missing, norm.vmax, values))), 0.0, 1.0)
    pixels = matplotlib.colormaps[cmap](unit, bytes=True)[..., :3]
    pixels[missing] = bad
    return pixels


def image_grid_figure(
    rows: Sequence[Sequence[Panel]],
    *,
    title: str = "",
    colour_bar: ColourBar | None = None,
    gap_px: int = 26,
    dpi: int = 100,
):
    """A matplotlib `Figure` (at `dpi`; save it at that dpi) of `rows` of panels, every image
    panel of the same shape, `gap_px` between columns, with `title` on top and an optional
    `colour_bar`."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.figure import Figure

    shapes = {p.pixels.shape for row in rows for p in row if p.pixels is not None}
    if len(shapes) != 1:
        raise InvalidParameterError(f"image grid panels need one image shape, got {sorted(shapes)}")
    height, width, _ = shapes.pop()
    scale = max(1, math.ceil(MIN_PANEL_PX / max(height, width)))
    tile_h, tile_w = height * scale, width * scale
    columns = max(len(row) for row in rows)
    left_px = TICK_SPACE_PX if any(p.left_ticks for row in rows for p in row[:1]) else 0
    top = MARGIN_PX + (2 * LINE_PX if title else 0)
    row_tops = []
    for row in rows:
        lines = max((p.title.count("\n") + 1 if p.title else 0) for p in row)
        row_tops.append(top + lines * LINE_PX + 4)
        below = TICK_SPACE_PX if any(p.bottom_ticks for p in row) else 0
        top = row_tops[-1] + tile_h + below + gap_px // 2
    bar_px = 70 if colour_bar is not None else 0
    fig_w = 2 * MARGIN_PX + left_px + columns * tile_w + (columns - 1) * gap_px + bar_px
    fig_h = top - gap_px // 2 + MARGIN_PX
    canvas = np.full((fig_h, fig_w, 3), 255, dtype=np.uint8)
    fig = Figure(figsize=(fig_w / dpi, fig_h / dpi), dpi=dpi)

    def text(x_px: float, y_px: float, s: str, size: int = FONT_SIZE, **kwargs) -> None:
        fig.text(x_px / fig_w, 1.0 - y_px / fig_h, s, fontsize=size, **kwargs)

    for r, row in enumerate(rows):
        for c, panel in enumerate(row):
            x = MARGIN_PX + left_px + c * (tile_w + gap_px)
            y = row_tops[r]
            if panel.pixels is not None:
                tile = np.repeat(np.repeat(panel.pixels, scale, axis=0), scale, axis=1)
                canvas[y : y + tile_h, x : x + tile_w] = tile
            if panel.title:
                text(x + tile_w / 2, y - 3, panel.title, ha="center", va="bottom")
            if panel.text:
                text(x, y + tile_h / 2, panel.text, ha="left", va="center")
            for position, label in panel.left_ticks:
                row_px = min(y + round((1.0 - position) * tile_h), y + tile_h - 1)
                canvas[row_px, x - TICK_PX : x] = 0
                text(x - TICK_PX - 2, row_px, label, FONT_SIZE - 1, ha="right", va="center")
            if panel.left_label:
                text(x - TICK_SPACE_PX + 2, y + tile_h / 2, panel.left_label, FONT_SIZE - 1,
                     ha="left", va="center", rotation=90)  # fmt: skip
            for position, label in panel.bottom_ticks:
                column_px = min(x + round(position * tile_w), x + tile_w - 1)
                canvas[y + tile_h : y + tile_h + TICK_PX, column_px] = 0
                text(column_px, y + tile_h + TICK_PX + 1, label, FONT_SIZE - 1, ha="center",
                     va="top")  # fmt: skip
            if panel.bottom_label:
                text(x + tile_w / 2, y + tile_h + TICK_SPACE_PX - 2, panel.bottom_label,
                     FONT_SIZE - 1, ha="center", va="bottom")  # fmt: skip
    fig.figimage(canvas, xo=0, yo=0, origin="upper", zorder=-1)  # under the colour bar
    if title:
        text(fig_w / 2, MARGIN_PX, title, FONT_SIZE + 1, ha="center", va="top")
    if colour_bar is not None:
        y = row_tops[colour_bar.row]
        x = fig_w - MARGIN_PX - bar_px + 10
        axes = fig.add_axes((x / fig_w, 1.0 - (y + tile_h) / fig_h, 12 / fig_w, tile_h / fig_h))
        mappable = ScalarMappable(colour_bar.norm, colour_bar.cmap)
        bar = fig.colorbar(mappable, cax=axes, extend=colour_bar.extend)
        bar.set_label(colour_bar.label, fontsize=FONT_SIZE)
        axes.tick_params(labelsize=FONT_SIZE - 1)
    return fig
