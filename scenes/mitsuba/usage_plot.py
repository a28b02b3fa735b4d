"""The plot of a scene's usage: its theta_half x theta_diff marginal on a log colour scale."""

from __future__ import annotations

import math
import os

import numpy as np

from brdf.merl import MERL_SHAPE
from brdf.outputs import write_figure_png

from .usage import SceneUsage


def plot_usage(usage: SceneUsage, ax):
    """theta_half x theta_diff marginal (summed over phi_diff) on a log colour scale; returns ax.

    Axes in degrees at the cells' centres (theta_half's bins are non-uniform: the image is
    drawn on the true bin edges). Cells with no usage are left blank.
    """
    from matplotlib.colors import LogNorm

    marginal = usage.marginal()
    edges_h = np.degrees((np.arange(MERL_SHAPE[0] + 1) / MERL_SHAPE[0]) ** 2 * (math.pi / 2))
    edges_d = np.linspace(0.0, 90.0, MERL_SHAPE[1] + 1)
    positive = marginal[marginal > 0]
    masked = np.ma.masked_less_equal(marginal, 0.0)
    vmin = float(positive.min()) if positive.size else 1e-12
    vmax = float(positive.max()) if positive.size else 1.0
    mesh = ax.pcolormesh(
        edges_d, edges_h, masked, norm=LogNorm(vmin=vmin, vmax=max(vmax, vmin * 10)), cmap="viridis"
    )
    ax.set_xlabel("theta_diff (deg)")
    ax.set_ylabel("theta_half (deg)")
    ax.set_title(f"usage of {usage.scene} (sum over phi_diff, log scale)", fontsize=9)
    ax.figure.colorbar(mesh, ax=ax, label="fraction of image contribution")
    return ax


def write_usage_plot(usage: SceneUsage, path: str | os.PathLike, *, force: bool = True) -> None:
    """`plot_usage` saved as PNG at `path`, atomically."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 4.2), layout="constrained")
    plot_usage(usage, fig.subplots())
    write_figure_png(fig, path, dpi=110, force=force)
