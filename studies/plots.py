"""Plot helpers for reports: each takes a matplotlib `ax` (plus data) and returns the `ax`.

No backend is selected here: the report draws on `matplotlib.figure.Figure` objects, which
render with Agg without touching pyplot's global state (no display needed). Conventions:

- Lobe plots live in the plane of incidence. The light comes from azimuth pi (x < 0), so the
  mirror direction of an incidence angle theta_i sits at signed theta_o = +theta_i and the
  back-scattering side at negative theta_o. The plotted quantity is the channel mean of
  f_r * cos(theta_i) (1/sr), the quantity the fitting metrics compare.
- Half/difference slices are images over the MERL grid's (theta_h, theta_d) bins at one
  phi_d bin; the theta_h axis is in bin index (square-root spaced, dense near the specular
  peak) with tick labels in degrees.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib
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

    `ax` must be a polar axes. `measured` and each of `fitted` (label -> values) are arrays
    of shape (n,) aligned with `theta_o_deg`; NaN (missing) points leave gaps. With
    ``log=True`` the radius is log10 of the value over ``LOG_DYNAMIC_RANGE`` decades below
    the largest plotted value. The incident direction is drawn as a grey line at -theta_i.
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
    if measured is not None:
        ax.plot(angles, radius(measured), label="measured", **MEASURED_STYLE)
    for k, (label, values) in enumerate(fitted.items()):
        ax.plot(
            angles,
            radius(values),
            label=label,
            color=FIT_COLOURS[k % len(FIT_COLOURS)],
            linewidth=1.3,
            linestyle="--",
        )
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ax.set_thetamin(-90)
    ax.set_thetamax(90)
    r_max = float(radius(np.array([peak]))[0]) if peak > 0 else 1.0
    ax.set_rlim(0.0, 1.05 * r_max if r_max > 0 else 1.0)
    ax.plot(
        [-np.radians(theta_i_deg)] * 2, [0.0, 1.05 * r_max], color="0.55", linewidth=1.0, zorder=0
    )
    if log:
        ticks = np.arange(0, int(np.log10(LOG_DYNAMIC_RANGE)) + 1, 2)
        ax.set_rticks(ticks, [f"{floor * 10.0**t:.0e}" for t in ticks])
    else:
        ax.yaxis.set_major_locator(MaxNLocator(4))
    ax.tick_params(axis="y", labelsize=6)
    ax.tick_params(axis="x", labelsize=7)
    # a fixed y: matplotlib's automatic title placement measures every tick label (slow)
    ax.set_title(
        title if title is not None else f"theta_i = {theta_i_deg:g} deg", fontsize=9, y=0.9
    )
    return ax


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


def plot_slice(
    ax,
    image: np.ndarray,
    *,
    norm: mcolors.Normalize,
    title: str,
    cmap: str = "magma",
    region: np.ndarray | None = None,
):
    """A (theta_h bins, theta_d bins) image; NaN cells (missing data) drawn grey.

    Rows are theta_h bins (bottom = 0), columns theta_d bins (left = 0), as on the MERL grid.
    `region` (boolean, same shape), when given, is outlined in cyan (e.g. the fitted cells).
    """
    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 2:
        raise InvalidParameterError(f"slice image must be 2-D, got shape {image.shape}")
    colour_map = matplotlib.colormaps[cmap].with_extremes(bad="0.6")
    if isinstance(norm, mcolors.LogNorm):
        image = np.where(np.isfinite(image), np.maximum(image, norm.vmin), np.nan)
    ax.imshow(
        np.ma.masked_invalid(image),
        origin="lower",
        norm=norm,
        cmap=colour_map,
        interpolation="nearest",
        aspect="auto",
    )
    if region is not None and np.any(region) and not np.all(region):
        ax.contour(np.asarray(region, dtype=float), levels=[0.5], colors="cyan", linewidths=0.8)
    n_h, n_d = image.shape
    if n_h == MERL_BINS:
        degrees = np.array([0.0, 2.0, 10.0, 30.0, 60.0, 90.0])
        ax.set_yticks(np.sqrt(degrees / 90.0) * MERL_BINS - 0.5)
        ax.set_yticklabels([f"{d:g}" for d in degrees])
    if n_d == MERL_BINS:
        degrees = np.array([0.0, 30.0, 60.0, 90.0])
        ax.set_xticks(degrees - 0.5)
        ax.set_xticklabels([f"{d:g}" for d in degrees])
    ax.tick_params(labelsize=7)
    ax.set_xlabel("theta_d (deg)", fontsize=7)
    ax.set_ylabel("theta_h (deg)", fontsize=7)
    ax.set_title(title, fontsize=9, y=1.0)  # fixed y: no search over the tick labels
    return ax
