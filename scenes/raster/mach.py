"""Flat, Gouraud and per-pixel shading of the low-poly sphere, and the Mach bands they cause.

The measure: a horizontal intensity profile (mean of RGB, linear) through the middle of the
latitude band just above the equator of the 8 x 12 UV sphere, and at every place where it
crosses a triangle edge (longitude edges and quad diagonals, projected with the raster
camera), a quadratic fitted to the profile on each side of the edge (a few pixels, the pixel
at the edge left out). The ``value jump`` is the difference of the two fits at the edge
(flat shading: a step), the ``slope jump`` the difference of their slopes (Gouraud:
continuous intensity with a kink, which the eye exaggerates into Mach bands; per-pixel
shading: much less). Units: linear intensity, and
intensity per pixel for slopes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..scene_defs import LOWPOLY_SEGMENTS, get_scene
from .pipeline import RasterOptions, rasterize, view_projection

MACH_SCENE = "lowpoly-smooth"
SHADING_ORDER = ("flat", "gouraud", "pixel")
_WINDOW = 6  # pixels fitted (by a quadratic) on each side of an edge


@dataclass(frozen=True)
class MachProfile:
    """One shading's profile along `row`, the edge positions crossed and the jumps there."""

    shading: str
    row: int
    intensity: np.ndarray
    edges: np.ndarray
    value_jumps: np.ndarray
    slope_jumps: np.ndarray

    def summary(self) -> dict:
        return {
            "shading": self.shading,
            "row": self.row,
            "edges": len(self.edges),
            "mean_value_jump": float(np.mean(self.value_jumps)) if len(self.edges) else 0.0,
            "mean_slope_jump": float(np.mean(self.slope_jumps)) if len(self.edges) else 0.0,
            "mean_intensity": float(np.mean(self.intensity[self.intensity > 0]))
            if np.any(self.intensity > 0)
            else 0.0,
        }


def _project(points: np.ndarray, camera, resolution) -> np.ndarray:
    clip = np.c_[points, np.ones(len(points))] @ view_projection(camera, resolution).T
    ndc = clip[:, :3] / clip[:, 3:4]
    w, h = resolution
    return np.stack([(ndc[:, 0] + 1) / 2 * w, (1 - ndc[:, 1]) / 2 * h], axis=-1)


def _vertex(theta: float, phi: float) -> np.ndarray:
    return np.array(
        [math.sin(theta) * math.cos(phi), math.cos(theta), math.sin(theta) * math.sin(phi)]
    )


def profile_row_and_edges(resolution: tuple[int, int]) -> tuple[int, np.ndarray]:
    """The image row through the band above the equator and the x (pixels) of the visible
    triangle edges it crosses."""
    spec = get_scene(MACH_SCENE)
    bands, segments = LOWPOLY_SEGMENTS
    band = bands // 2 - 1
    t0, t1 = math.pi * band / bands, math.pi * (band + 1) / bands
    mid = _vertex(0.5 * (t0 + t1), math.pi / 2) * math.cos(math.pi / segments)
    row_y = _project(mid[None], spec.camera, resolution)[0, 1]
    row = int(row_y)
    y = row + 0.5
    camera = np.asarray(spec.camera.origin, dtype=np.float64)
    xs = []
    for j in range(segments):
        phi, phi_next = 2 * math.pi * j / segments, 2 * math.pi * (j + 1) / segments
        for a, b in (
            (_vertex(t0, phi), _vertex(t1, phi)),
            (_vertex(t0, phi_next), _vertex(t1, phi)),
        ):
            centre = 0.5 * (a + b)
            if np.dot(centre, camera - centre) <= 0:
                continue
            pa, pb = _project(np.stack([a, b]), spec.camera, resolution)
            if (pa[1] - y) * (pb[1] - y) < 0:
                xs.append(pa[0] + (y - pa[1]) / (pb[1] - pa[1]) * (pb[0] - pa[0]))
    return row, np.sort(np.asarray(xs))


def _side_fit(x: np.ndarray, values: np.ndarray, at: float) -> tuple[float, float]:
    """Value and slope at `at` of a quadratic fitted to (x, values)."""
    c2, c1, c0 = np.polyfit(x - at, values, 2)
    return float(c0), float(c1)


def measure_profile(image: np.ndarray, row: int, edges: np.ndarray, shading: str) -> MachProfile:
    """Jumps in value and in slope of the row's intensity at each edge (see module doc)."""
    intensity = np.asarray(image, dtype=np.float64)[row].mean(axis=-1)
    centres = np.arange(len(intensity)) + 0.5
    values, slopes, kept = [], [], []
    for k, xe in enumerate(edges):
        gap_left = xe - edges[k - 1] if k > 0 else np.inf
        gap_right = edges[k + 1] - xe if k + 1 < len(edges) else np.inf
        width = min(_WINDOW, int(min(gap_left, gap_right) / 2) - 1)
        left = (centres < xe - 1) & (centres >= xe - 1 - width)
        right = (centres > xe + 1) & (centres <= xe + 1 + width)
        if width < 3 or left.sum() < 3 or right.sum() < 3:
            continue
        if np.any(intensity[left] <= 0) or np.any(intensity[right] <= 0):
            continue  # at the silhouette
        vl, sl = _side_fit(centres[left], intensity[left], xe)
        vr, sr = _side_fit(centres[right], intensity[right], xe)
        values.append(abs(vr - vl))
        slopes.append(abs(sr - sl))
        kept.append(xe)
    return MachProfile(
        shading, row, intensity, np.asarray(kept), np.asarray(values), np.asarray(slopes)
    )


def mach_bands(
    model: str, params: Mapping, *, resolution: tuple[int, int] = (256, 256), supersample: int = 1
) -> tuple[dict[str, np.ndarray], dict[str, MachProfile]]:
    """Images and profiles of the low-poly sphere under flat, Gouraud and per-pixel shading."""
    row, edges = profile_row_and_edges(resolution)
    images, profiles = {}, {}
    for shading in SHADING_ORDER:
        options = RasterOptions(resolution=resolution, shading=shading, supersample=supersample)
        images[shading] = rasterize(MACH_SCENE, model, params, options).image
        profiles[shading] = measure_profile(images[shading], row, edges, shading)
    return images, profiles


def mach_figure(images: Mapping[str, np.ndarray], profiles: Mapping[str, MachProfile], title: str):
    """flat | Gouraud | pixel images (profile row marked) above the profiles and their slopes."""
    from matplotlib.figure import Figure

    from ..images import tone_map

    fig = Figure(figsize=(10.0, 7.0), layout="constrained")
    grid = fig.add_gridspec(2, 3, height_ratios=(1.0, 0.9))
    for col, shading in enumerate(SHADING_ORDER):
        ax = fig.add_subplot(grid[0, col])
        ax.imshow(tone_map(images[shading]))
        ax.axhline(profiles[shading].row + 0.5, color="cyan", lw=0.6)
        s = profiles[shading].summary()
        ax.set_title(
            f"{shading}\nvalue jump {s['mean_value_jump']:.3g}, "
            f"slope jump {s['mean_slope_jump']:.3g}",
            fontsize=8,
        )
        ax.set_xticks([])
        ax.set_yticks([])
    ax_i = fig.add_subplot(grid[1, :2])
    ax_d = fig.add_subplot(grid[1, 2])
    for shading in SHADING_ORDER:
        p = profiles[shading]
        x = np.arange(len(p.intensity)) + 0.5
        ax_i.plot(x, p.intensity, lw=0.9, label=shading)
        ax_d.plot(x[1:], np.diff(p.intensity), lw=0.8, label=shading)
    for xe in profiles["gouraud"].edges:
        ax_i.axvline(xe, color="grey", lw=0.4, ls=":")
        ax_d.axvline(xe, color="grey", lw=0.4, ls=":")
    ax_i.set_xlabel("x (pixels) along the marked row; dotted: triangle edges", fontsize=8)
    ax_i.set_ylabel("intensity (mean RGB, linear)", fontsize=8)
    ax_d.set_title("d intensity / dx", fontsize=8)
    ax_i.legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    return fig


def write_mach_figure(path: str | os.PathLike, images, profiles, title: str = "") -> None:
    from brdf.outputs import write_figure_png

    write_figure_png(mach_figure(images, profiles, title), path, dpi=100)
