"""Plot helpers: each takes an ax and returns it, drawing the data it is given."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from brdf import MODELS, InvalidParameterError
from studies import plots
from studies.report_model import evaluate_model


def polar_ax():
    return Figure().add_subplot(projection="polar")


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
def test_plot_lobe_returns_ax_with_one_line_per_curve(name, log):
    model = MODELS[name]
    params = model.default_params()
    theta_o, wi, wo = plots.incidence_plane_directions(30.0, n_outgoing=61)
    value = plots.channel_mean(evaluate_model(model, params, wi, wo)) * wi[:, 2]
    ax = polar_ax()
    out = plots.plot_lobe(ax, theta_o, value, {name: value * 0.9}, theta_i_deg=30.0, log=log)
    assert out is ax
    labels = [line.get_label() for line in ax.get_lines()]
    assert labels[:2] == ["measured", name]
    measured_line = ax.get_lines()[0]
    radius = measured_line.get_ydata()
    if log:  # log10(value / floor), floor = peak / LOG_DYNAMIC_RANGE
        assert np.isclose(radius.max(), np.log10(plots.LOG_DYNAMIC_RANGE))
    else:
        assert np.allclose(radius, value)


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


def test_plot_slice_returns_ax_and_masks_missing():
    image = np.linspace(0.0, 1.0, 90 * 90).reshape(90, 90)
    image[-1, -1] = np.nan
    ax = Figure().add_subplot()
    norm = plots.slice_norm([image])
    out = plots.plot_slice(ax, image, norm=norm, title="t", region=image < 0.5)
    assert out is ax
    drawn = ax.images[0].get_array()
    assert drawn.mask[-1, -1] and not drawn.mask[0, 0]
    assert ax.get_title() == "t"
    with pytest.raises(InvalidParameterError, match="2-D"):
        plots.plot_slice(ax, image[0], norm=norm, title="t")
