"""Plot helpers for reports: `plot_lobe` draws on a matplotlib `ax` and returns it; the
slices are pixels (`slice_pixels`) for `scenes.image_grid`.

No backend is selected here: the report draws on `matplotlib.figure.Figure` objects, which
render with Agg without touching pyplot's global state (no display needed). Conventions:

- Lobe plots live in the plane of incidence. The light comes from azimuth pi (x < 0), so the
  mirror direction of an incidence angle theta_i sits at signed theta_o = +theta_i and the
  back-scattering side at negative theta_o. The plotted quantity is the channel mean of
  f_r * cos(theta_i) (1/sr), the quantity the fitting metrics compare.
- Half/difference slices are images over the MERL grid's (theta_h, theta_d) bins at one
  phi_d bin, two pixels per bin each way; the theta_h axis is in bin index (square-root
  spaced, dense near the specular peak) with tick labels in degrees (`slice_ticks`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import matplotlib.colors as mcolors
import numpy as np
from matplotlib.ticker import MaxNLocator

from brdf.errors import InvalidParameterError

LOBE_INCIDENCE_DEG: tuple[float, ...] = (0.0, 30.0, 60.0, 75.0)
"""Incidence angles (degrees) of the report's lobe plots."""

SLICE_SCALES: tuple[str, ...] = ("cbrt", "log")
LOG_DYNAMIC_RANGE = 1e4
"""On a log colour scale, values below max / LOG_DYNAMIC_RANGE are drawn at the floor."""

MERL_BINS = 90
MEASURED_STYLE = {"color": "black", "linewidth": 2.2, "linestyle": "-"}
FIT_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def incidence_plane_directions(
    theta_i_deg: float, n_outgoing: int = 181
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Direction pairs along the plane of incidence for one incidence angle.

    Returns (theta_o_deg (n,), wi (n, 3), wo (n, 3)), with theta_o signed and spanning
    (-90, 90) degrees exclusive of the horizon; wi = (-sin theta_i, 0, cos theta_i).
    """
    if not 0.0 <= theta_i_deg < 90.0:
        raise InvalidParameterError(f"theta_i_deg={theta_i_deg} is outside [0, 90)")
    if n_outgoing < 2:
        raise InvalidParameterError(f"n_outgoing={n_outgoing} must be at least 2")
    half_step = 90.0 / n_outgoing
    theta_o_deg = np.linspace(-90.0 + half_step, 90.0 - half_step, n_outgoing)
    theta_i = np.radians(theta_i_deg)
    theta_o = np.radians(theta_o_deg)
    wi = np.tile([-np.sin(theta_i), 0.0, np.cos(theta_i)], (n_outgoing, 1))
    wo = np.stack([np.sin(theta_o), np.zeros_like(theta_o), np.cos(theta_o)], axis=-1)
    return theta_o_deg, wi, wo


def channel_mean(rgb: np.ndarray) -> np.ndarray:
    """Mean over the last (RGB) axis; NaN stays NaN."""
    return np.mean(np.asarray(rgb, dtype=np.float64), axis=-1)


def plot_lobe(
    ax,
    theta_o_deg: np.ndarray,
    measured: np.ndarray | None,
    fitted: Mapping[str, np.ndarray],
    *,
    theta_i_deg: float,
    log: bool = False,
    title: str | None = None,
):
    """Polar plot of f_r cos(theta_i) against signed theta_o in the plane of incidence.

    Drawn on a plain (Cartesian) `ax`: a curve point of radius r at theta_o sits at
    (r sin theta_o, r cos theta_o), the normal pointing up, positive theta_o to the right,
    on a half disc with its grid (arcs at the radial ticks, spokes every 30 deg) drawn as
    lines. `measured` and each of `fitted` (label -> values) are arrays of shape (n,)
    aligned with `theta_o_deg`; NaN (missing) points leave gaps. With ``log=True`` the radius
    is log10 of the value over ``LOG_DYNAMIC_RANGE`` decades below the largest plotted
    value. The incident direction is drawn as a grey line at -theta_i.
    """
    curves = {"measured": measured} if measured is not None else {}
    curves.update(fitted)
    finite = [np.asarray(v, float)[np.isfinite(v)] for v in curves.values()]
    peak = max((float(v.max()) for v in finite if v.size), default=0.0)
    floor = peak / LOG_DYNAMIC_RANGE if peak > 0 else 1.0

    def radius(values: np.ndarray) -> np.ndarray:
        values = np.asarray(values, dtype=np.float64)
        if not log:
            return values
        return np.log10(np.maximum(values, floor) / floor)

    angles = np.radians(theta_o_deg)
    sin_o, cos_o = np.sin(angles), np.cos(angles)
    r_max = float(radius(np.array([peak]))[0]) if peak > 0 else 1.0
    r_max = r_max if r_max > 0 else 1.0
    if log:
        ticks = np.arange(0, int(np.log10(LOG_DYNAMIC_RANGE)) + 1, 2, dtype=float)
        tick_labels = [f"{floor * 10.0**t:.0e}" for t in ticks]
    else:
        ticks = MaxNLocator(4).tick_values(0.0, r_max)
        ticks = ticks[(ticks >= 0.0) & (ticks <= r_max)]
        tick_labels = [f"{t:g}" for t in ticks]
    outer = 1.05 * r_max
    _lobe_grid(ax, outer, ticks, tick_labels)
    ax.plot([-outer * math.sin(math.radians(theta_i_deg)), 0.0],
            [outer * math.cos(math.radians(theta_i_deg)), 0.0],
            color="0.55", linewidth=1.0, zorder=1)  # fmt: skip
    if measured is not None:
        r = radius(measured)
        ax.plot(r * sin_o, r * cos_o, label="measured", zorder=3, **MEASURED_STYLE)
    for k, (label, values) in enumerate(fitted.items()):
        r = radius(values)
        ax.plot(r * sin_o, r * cos_o, label=label, color=FIT_COLOURS[k % len(FIT_COLOURS)],
                linewidth=1.3, linestyle="--", zorder=4)  # fmt: skip
    ax.set_aspect("equal")
    ax.set_xlim(-1.22 * outer, 1.22 * outer)
    ax.set_ylim(-0.14 * outer, 1.16 * outer)
    ax.axis("off")
    # a fixed y: matplotlib places a title by measuring what the axes holds (slow)
    ax.set_title(
        title if title is not None else f"theta_i = {theta_i_deg:g} deg", fontsize=9, y=1.0
    )
    return ax


LOBE_SPOKES_DEG = (-90, -60, -30, 0, 30, 60, 90)


def _lobe_grid(ax, outer: float, ticks: np.ndarray, tick_labels: Sequence[str]) -> None:
    """The half disc of `plot_lobe` (radius `outer`): grey arcs at the radial `ticks` and
    spokes, as one collection; the black rim and baseline; the spokes' angle labels and the
    tick labels (under the left half of the baseline, at their radii)."""
    from matplotlib.collections import LineCollection

    half = np.linspace(-np.pi / 2, np.pi / 2, 91)
    segments = [
        np.column_stack([r * np.sin(half), r * np.cos(half)]) for r in ticks if 0 < r < outer
    ]
    for spoke in np.radians(LOBE_SPOKES_DEG[1:-1]):
        segments.append(np.array([[0.0, 0.0], [outer * np.sin(spoke), outer * np.cos(spoke)]]))
    ax.add_collection(LineCollection(segments, colors="0.75", linewidths=0.8, zorder=0))
    rim = np.column_stack([outer * np.sin(half), outer * np.cos(half)])
    ax.plot([*rim[:, 0], rim[0, 0]], [*rim[:, 1], rim[0, 1]], color="black", linewidth=1.0,
            zorder=2)  # fmt: skip
    for degrees in LOBE_SPOKES_DEG:
        if abs(degrees) == 90:  # beside the baseline's ends, clear of the radial labels
            x, y = math.copysign(1.03 * outer, degrees), 0.0
            align = "left" if degrees > 0 else "right"
        else:
            a = math.radians(degrees)
            x, y, align = 1.1 * outer * math.sin(a), 1.06 * outer * math.cos(a), "center"
        ax.text(x, y, f"{degrees}°", fontsize=7, ha=align, va="center")
    for r, text in zip(ticks, tick_labels, strict=True):
        ax.text(-r, -0.04 * outer, text, fontsize=6, ha="center", va="top")


def slice_norm(
    images: Sequence[np.ndarray], *, scale: str = "cbrt", region: np.ndarray | None = None
) -> mcolors.Normalize:
    """One colour normalisation shared by `images` (non-negative values, NaN ignored).

    The top of the scale is the largest value inside `region` (a boolean mask of the image
    shape, e.g. the cells a fit uses; default everywhere); larger values saturate.
    ``scale="cbrt"``: cube-root scale from 0 to the top; ``scale="log"``: log scale over
    ``LOG_DYNAMIC_RANGE`` decades below the top.
    """
    if scale not in SLICE_SCALES:
        raise InvalidParameterError(f"scale={scale!r} (choose from {', '.join(SLICE_SCALES)})")
    peaks = []
    for image in images:
        image = np.asarray(image, dtype=np.float64)
        inside = image if region is None else image[np.broadcast_to(region, image.shape)]
        if np.any(np.isfinite(inside)):
            peaks.append(float(np.nanmax(inside)))
    vmax = max(peaks) if peaks and max(peaks) > 0 else 1.0
    if scale == "log":
        return mcolors.LogNorm(vmin=vmax / LOG_DYNAMIC_RANGE, vmax=vmax, clip=True)
    return mcolors.FuncNorm((np.cbrt, lambda y: y**3), vmin=0.0, vmax=vmax, clip=True)


SLICE_THETA_H_TICKS_DEG = (0.0, 2.0, 10.0, 30.0, 60.0, 90.0)
SLICE_THETA_D_TICKS_DEG = (0.0, 30.0, 60.0, 90.0)
REGION_COLOUR = (0, 255, 255)


def slice_pixels(
    image: np.ndarray,
    *,
    norm: mcolors.Normalize,
    cmap: str = "magma",
    region: np.ndarray | None = None,
) -> np.ndarray:
    """A (theta_h bins, theta_d bins) image as (2 n_h, 2 n_d, 3) uint8 pixels, two per cell
    each way, theta_h = 0 at the bottom and theta_d = 0 at the left, as on the MERL grid.

    Colours: `cmap` on `norm`; NaN cells (missing data) grey. `region` (boolean, same shape),
    when given and neither empty nor everything, is outlined in cyan on its inner edge (e.g.
    the fitted cells).
    """
    from scenes.image_grid import heat_pixels

    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 2:
        raise InvalidParameterError(f"slice image must be 2-D, got shape {image.shape}")
    if isinstance(norm, mcolors.LogNorm):
        image = np.where(np.isfinite(image), np.maximum(image, norm.vmin), np.nan)
    pixels = heat_pixels(_cells(image), cmap, norm)
    if region is not None and np.any(region) and not np.all(region):
        inside = _cells(np.asarray(region, dtype=bool))
        padded = np.pad(inside, 1, mode="edge")
        interior = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
        pixels[inside & ~interior] = REGION_COLOUR
    return pixels


def _cells(grid: np.ndarray) -> np.ndarray:
    """A (rows, columns) grid as pixels: two per cell each way, the first row at the bottom."""
    return np.repeat(np.repeat(grid[::-1], 2, axis=0), 2, axis=1)


def slice_ticks(bins: int, degrees: Sequence[float], *, square_root: bool) -> tuple:
    """(position, label) ticks of a slice axis of `bins` MERL bins over 0-90 deg: positions
    as fractions of the axis, square-root spaced for theta_h; none for another bin count."""
    if bins != MERL_BINS:
        return ()
    return tuple((float(np.sqrt(d / 90.0)) if square_root else d / 90.0, f"{d:g}") for d in degrees)
