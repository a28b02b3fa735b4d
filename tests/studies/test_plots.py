"""Plot helpers: each takes an ax and returns it, drawing the data it is given."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from brdf import MODELS, InvalidParameterError
from scenes.image_grid import MISSING_COLOUR
from studies import plots
from studies.report_model import evaluate_model


@pytest.mark.parametrize("theta_i", plots.LOBE_INCIDENCE_DEG)
def test_incidence_plane_directions_mirror_at_plus_theta_i(theta_i):
    theta_o, wi, wo = plots.incidence_plane_directions(theta_i, n_outgoing=181)
    assert np.allclose(np.linalg.norm(wi, axis=1), 1) and np.allclose(np.linalg.norm(wo, axis=1), 1)
    assert np.all(wo[:, 2] > 0) and np.all(np.abs(wo[:, 1]) == 0)
    mirror = wi * np.array([-1.0, -1.0, 1.0])
    closest = theta_o[np.argmax(np.sum(wo * mirror, axis=1))]
    assert abs(closest - theta_i) <= 0.5


def test_incidence_plane_directions_rejects_grazing():
    with pytest.raises(InvalidParameterError, match="theta_i_deg"):
        plots.incidence_plane_directions(90.0)


@pytest.mark.parametrize("log", [False, True])
@pytest.mark.parametrize("name", list(MODELS))
def test_plot_lobe_draws_each_curve_at_its_radius_and_angle(name, log):
    model = MODELS[name]
    params = model.default_params()
    theta_o, wi, wo = plots.incidence_plane_directions(30.0, n_outgoing=61)
    value = plots.channel_mean(evaluate_model(model, params, wi, wo)) * wi[:, 2]
    ax = Figure().add_subplot()
    out = plots.plot_lobe(ax, theta_o, value, {name: value * 0.9}, theta_i_deg=30.0, log=log)
    assert out is ax
    curves = [line for line in ax.get_lines() if not line.get_label().startswith("_")]
    assert [line.get_label() for line in curves] == ["measured", name]
    x, y = curves[0].get_xdata(), curves[0].get_ydata()
    radius = np.hypot(x, y)
    assert np.allclose(np.degrees(np.arctan2(x, y))[radius > 0], theta_o[radius > 0])
    if log:  # log10(value / floor), floor = peak / LOG_DYNAMIC_RANGE
        assert np.isclose(radius.max(), np.log10(plots.LOG_DYNAMIC_RANGE))
    else:
        assert np.allclose(radius, value)
        assert np.allclose(np.hypot(*curves[1].get_data()), 0.9 * value)


def test_slice_norm_shares_the_top_of_the_region():
    a = np.array([[1.0, 8.0], [np.nan, 27.0]])
    b = np.array([[64.0, 0.0], [0.0, 0.0]])
    norm = plots.slice_norm([a, b], scale="cbrt")
    assert norm.vmax == 64.0 and norm(27.0) == pytest.approx(3.0 / 4.0)
    region = np.array([[False, True], [True, True]])
    assert plots.slice_norm([a, b], region=region).vmax == 27.0
    log = plots.slice_norm([a, b], scale="log")
    assert isinstance(log, LogNorm) and log.vmin == pytest.approx(64.0 / plots.LOG_DYNAMIC_RANGE)
    with pytest.raises(InvalidParameterError, match="scale"):
        plots.slice_norm([a], scale="linear")


def test_slice_pixels_put_theta_h_zero_at_the_bottom_and_mark_missing_and_region():
    image = np.zeros((90, 90))
    image[0, :] = 1.0  # theta_h bin 0: the bottom row of pixels
    image[-1, -1] = np.nan
    region = np.zeros((90, 90), dtype=bool)
    region[:45, :45] = True
    pixels = plots.slice_pixels(image, norm=plots.slice_norm([image]), region=region)
    assert pixels.shape == (180, 180, 3) and pixels.dtype == np.uint8
    assert tuple(pixels[0, -1]) == MISSING_COLOUR == tuple(pixels[1, -2])
    cyan = np.all(pixels == plots.REGION_COLOUR, axis=-1)
    assert cyan[179 - 89, 10] and cyan[170, 89] and not cyan[150, 40] and not cyan[20, 120]
    top_of_scale = tuple(pixels[179, 100])  # theta_h bin 0, outside the region
    assert top_of_scale != tuple(pixels[100, 100]) and tuple(pixels[178, 100]) == top_of_scale
    with pytest.raises(InvalidParameterError, match="2-D"):
        plots.slice_pixels(image[0], norm=plots.slice_norm([image]))


def test_slice_ticks_are_square_root_spaced_for_theta_h():
    theta_h = plots.slice_ticks(90, plots.SLICE_THETA_H_TICKS_DEG, square_root=True)
    assert theta_h[2] == (pytest.approx(np.sqrt(10.0 / 90.0)), "10") and theta_h[-1][0] == 1.0
    assert plots.slice_ticks(90, (30.0,), square_root=False) == ((30.0 / 90.0, "30"),)
    assert plots.slice_ticks(45, (30.0,), square_root=False) == ()
