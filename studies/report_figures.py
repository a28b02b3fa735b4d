"""The report's figures: polar lobes in the plane of incidence and theta_h x theta_d slices,
measured against fitted."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from brdf.errors import InvalidParameterError
from fitting.metrics import DEFAULT_GRAZING_CUTOFF_DEG

from . import plots
from .report_model import LOBE_SCALES, SLICE_PHI_D_INDEX, evaluate_model


def lobe_figure(table, fits: Sequence, *, scale: str = "both", title: str = ""):
    """Figure of measured vs fitted f_r cos(theta_i) in the plane of incidence.

    One column per incidence angle of `plots.LOBE_INCIDENCE_DEG`; one row per radial scale
    ("linear", "log", or both). Measured values are the table's nearest-bin values.
    """
    from matplotlib.figure import Figure

    from brdf.merl import lookup

    if scale not in LOBE_SCALES:
        raise InvalidParameterError(f"lobe scale {scale!r} (choose from {', '.join(LOBE_SCALES)})")
    rows = ("linear", "log") if scale == "both" else (scale,)
    angles = plots.LOBE_INCIDENCE_DEG
    height = 2.2 * len(rows) + 0.9
    fig = Figure(figsize=(3.1 * len(angles), height), dpi=100)
    axes = fig.subplots(len(rows), len(angles), squeeze=False)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.45 / height, top=1.0 - 0.45 / height,
                        wspace=0.04, hspace=0.25)  # fmt: skip
    for col, theta_i in enumerate(angles):
        theta_o, wi, wo = plots.incidence_plane_directions(theta_i)
        cos_i = wi[:, 2]
        measured = plots.channel_mean(lookup(table, wi, wo)) * cos_i
        fitted = {
            f.model: plots.channel_mean(evaluate_model(f.model, f.params, wi, wo)) * cos_i
            for f in fits
        }
        for row, row_scale in enumerate(rows):
            plots.plot_lobe(
                axes[row, col],
                theta_o,
                measured,
                fitted,
                theta_i_deg=theta_i,
                log=row_scale == "log",
                title=f"theta_i = {theta_i:g} deg ({row_scale})",
            )
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncols=len(labels), fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def slice_images(
    table,
    fits: Sequence,
    *,
    phi_d_index: int = SLICE_PHI_D_INDEX,
    grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Channel-mean f_r (90 theta_h, 90 theta_d) at one phi_d bin, measured and each fit,
    and the (90, 90) mask of the cells inside the grazing cut-off (the fitted ones)."""
    from brdf.merl import directions_from_half_diff, grid_angles

    theta_h, theta_d, phi_d = grid_angles(table.bin_position)
    wi, wo = directions_from_half_diff(theta_h[:, None], theta_d[None, :], phi_d[phi_d_index])
    cos_cut = math.cos(math.radians(grazing_cutoff_deg))
    region = (wi[..., 2] >= cos_cut) & (wo[..., 2] >= cos_cut)
    images = {"measured": plots.channel_mean(table.values[:, :, phi_d_index])}
    for f in fits:
        images[f.model] = plots.channel_mean(evaluate_model(f.model, f.params, wi, wo))
    return images, region


def slice_figure(table, fits: Sequence, *, scale: str = "cbrt", title: str = ""):
    """theta_h x theta_d slices at phi_d = 90 deg: measured and each fit (top row), each fit's
    |fit - measured| (bottom row), all on one colour scale with one colour bar, each MERL
    cell 2 x 2 pixels (`scenes.image_grid`). The scale tops out at the largest value inside
    the grazing cut-off (outlined); beyond it saturates."""
    from scenes.image_grid import ColourBar, Panel, image_grid_figure

    images, region = slice_images(table, fits)
    measured = images["measured"]
    differences = {m: np.abs(images[m] - measured) for m in images if m != "measured"}
    norm = plots.slice_norm([*images.values(), *differences.values()], scale=scale, region=region)
    n_h, n_d = measured.shape
    theta_h = plots.slice_ticks(n_h, plots.SLICE_THETA_H_TICKS_DEG, square_root=True)
    theta_d = plots.slice_ticks(n_d, plots.SLICE_THETA_D_TICKS_DEG, square_root=False)

    def panel(image, label, *, left=False, bottom=False) -> Panel:
        return Panel(
            plots.slice_pixels(image, norm=norm, region=region), label,
            left_ticks=theta_h if left else (), left_label="theta_h (deg)" if left else "",
            bottom_ticks=theta_d if bottom else (), bottom_label="theta_d (deg)" if bottom else "",
        )  # fmt: skip

    top = [panel(image, label, left=k == 0, bottom=k == 0)
           for k, (label, image) in enumerate(images.items())]  # fmt: skip
    note = Panel(text=(
        "f_r (1/sr), mean of RGB\nphi_d = 90 deg\n"
        f"{'cube-root' if scale == 'cbrt' else 'log'} colour scale\nshared by all panels\n"
        f"cyan: theta_i, theta_o <= {DEFAULT_GRAZING_CUTOFF_DEG:g} deg\n(the fitted cells)\n"
        "grey: missing cells"
    ))  # fmt: skip
    bottom = [note] + [panel(d, f"|{label} - measured|", bottom=True)
                       for label, d in differences.items()]  # fmt: skip
    bar = ColourBar("magma", norm, "f_r (1/sr)", row=0, extend="max")
    return image_grid_figure([top, bottom], title=title, colour_bar=bar, gap_px=30)
