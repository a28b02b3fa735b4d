"""Figures of images at their own pixels: the panels land unresampled where the layout puts
them, small images are magnified by an integer factor, and mixed shapes are refused."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize

from brdf import InvalidParameterError
from scenes.image_grid import MIN_PANEL_PX, ColourBar, Panel, heat_pixels, image_grid_figure


def rendered(fig) -> np.ndarray:
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3]


def test_panels_are_drawn_at_their_own_pixels():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (192, 160, 3), dtype=np.uint8)
    fig = image_grid_figure([[Panel(image, "a"), Panel(image[::-1], "b")]])
    drawn = rendered(fig)
    assert drawn.shape[:2] == (round(fig.get_figheight() * 100), round(fig.get_figwidth() * 100))
    rows, columns = np.nonzero(np.all(drawn == image[0, 0], axis=-1))
    found = [(r, c) for r, c in zip(rows, columns, strict=True)
             if np.array_equal(drawn[r : r + 192, c : c + 160], image)]  # fmt: skip
    assert len(found) == 1


def test_small_images_are_magnified_by_a_whole_factor():
    image = np.zeros((16, 16, 3), dtype=np.uint8)
    image[0, 0] = 255
    factor = -(-MIN_PANEL_PX // 16)
    drawn = rendered(image_grid_figure([[Panel(image)]]))
    white = np.all(drawn == 255, axis=-1) & ~np.all(np.roll(drawn, 1, axis=0) == 255, axis=-1)
    black = np.all(drawn == 0, axis=-1)
    assert black.sum() == factor * factor * (16 * 16 - 1)
    assert white.any()


def test_heat_pixels_clip_to_the_norm_and_mark_missing():
    values = np.array([[-1.0, 0.0, 0.5, 2.0, np.nan]])
    pixels = heat_pixels(values, "gray", Normalize(0.0, 1.0), bad=(1, 2, 3))
    assert tuple(pixels[0, 0]) == tuple(pixels[0, 1]) == (0, 0, 0)  # clipped below
    assert tuple(pixels[0, 3]) == (255, 255, 255) and 120 <= pixels[0, 2, 0] <= 135
    assert tuple(pixels[0, 4]) == (1, 2, 3)


def test_a_colour_bar_is_drawn_and_mixed_shapes_are_refused():
    image = np.full((32, 32, 3), 200, dtype=np.uint8)
    bar = ColourBar("inferno", Normalize(0.0, 4.0), "error", row=0)
    fig = image_grid_figure([[Panel(image, "x")]], title="t", colour_bar=bar)
    assert len(fig.axes) == 1 and fig.axes[0].get_ylabel() == "error"
    with pytest.raises(InvalidParameterError, match="one image shape"):
        image_grid_figure([[Panel(image), Panel(image[:16])]])
