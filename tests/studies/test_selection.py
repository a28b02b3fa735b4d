"""Scene-aware fitting and model selection on tiny renders and coarse grids."""

from __future__ import annotations

import numpy as np
import pytest

from brdf import MODELS
from brdf.errors import InvalidParameterError
from fitting import FitOptions
from scenes import RenderSettings, resolve_reference
from scenes.mitsuba.usage import compute_usage
from scenes.sources import load_reflectance
from studies.scene_aware import scene_study
from studies.scene_fit import USAGE_FLOOR, fit_for_scene, scene_data, scene_weights
from studies.selection import DEFAULT_TOLERANCE, candidate_order, parse_tolerance, select_model
from studies.shader_cost import SHADER_INSTRUCTIONS, measure_shader_instructions

STRIDE = 6
SMALL_USAGE = {"resolution": (32, 32), "rays_per_pixel": 2, "light_samples": 4}
RENDER = RenderSettings(4, (32, 32), 0)
QUICK = FitOptions(restarts=0, grazing_cutoff_deg=90.0)


def select(material, usage, tolerance, **kwargs):
    """select_model on the strided catalog material, rendered against the material itself."""
    _, samples = load_reflectance(material, stride=STRIDE)
    data = scene_data(material, samples, usage)
    return select_model(data, resolve_reference(material), tolerance, QUICK, settings=RENDER,
                        **kwargs)  # fmt: skip


@pytest.fixture(scope="module")
def three_lights():
    return compute_usage("three-lights", **SMALL_USAGE)


def test_scene_weights_floor_where_unused(three_lights):
    _, samples = load_reflectance("white-diffuse", stride=STRIDE)
    w = scene_weights(samples, three_lights)
    assert w.shape == (len(samples),)
    assert np.all(w >= USAGE_FLOOR)
    used = w > USAGE_FLOOR
    assert 0 < used.sum() < 0.2 * len(w)  # a fixed camera and three lights use little
    # the usage part carries the stated share: its measure-weighted mean is 1 over the grid
    measure = samples.weights
    share = np.sum((w - USAGE_FLOOR) * measure) / np.sum(measure)
    assert share == pytest.approx(
        np.sum(three_lights.error_weights) * (2 * np.pi) ** 2 / np.sum(measure), rel=1e-9
    )


def test_scene_weights_scattered_samples_use_nearest_cell(three_lights):
    _, grid = load_reflectance("white-diffuse", stride=1)
    pick = np.flatnonzero(three_lights.error_weights.reshape(-1) > 0)[:50]
    scattered = grid.subset(pick)
    scattered = type(scattered)(scattered.wi, scattered.wo, scattered.values, scattered.weights, {})
    w = scene_weights(scattered, three_lights)
    assert np.all(w > USAGE_FLOOR)


def test_parse_tolerance_forms_and_errors():
    assert parse_tolerance("35dB").kind == "psnr" and parse_tolerance("35 db").value == 35.0
    assert parse_tolerance("0.05").kind == "relative_l2"
    assert parse_tolerance(0.1).value == 0.1
    for bad in ("35", "abc", "-3dB", "0"):
        with pytest.raises(InvalidParameterError, match="tolerance"):
            parse_tolerance(bad)


def test_fit_for_scene_records_scene_and_differs(three_lights):
    _, samples = load_reflectance("red-plastic", stride=STRIDE)
    data = scene_data("red-plastic", samples, three_lights)
    result = fit_for_scene("blinn-phong", data, QUICK)
    assert result.to_record()["scene"] == "three-lights"
    assert result.extra["usage_floor"] == USAGE_FLOOR
    assert result.status != "failed"


def test_select_model_matte_picks_lambert(three_lights):
    sel = select("white-diffuse", three_lights, "40dB")
    assert sel.chosen == "lambert" and sel.met
    assert [c.model for c in sel.candidates] == ["lambert"]
    # the default candidates, cheapest first by the stated shader cost
    assert sel.untried == ("blinn-phong", "torrance-sparrow", "ggx", "gltf")
    assert [c.cost for c in sel.candidates] == [SHADER_INSTRUCTIONS["lambert"]]
    assert "chosen: lambert" in "\n".join(sel.lines())


def test_selection_orders_by_the_stated_shader_cost_with_registry_ties():
    """Defect 12: cheapest first by what the exported shader costs, not the registry order
    nor a timing; equal costs keep the registry order."""
    assert candidate_order(["ggx", "torrance-sparrow", "blinn-phong", "lambert", "phong"]) == [
        "lambert", "blinn-phong", "phong", "torrance-sparrow", "ggx"]  # fmt: skip
    same = {name: 1.0 for name in MODELS}
    assert candidate_order(["ggx", "phong", "lambert"], same) == ["lambert", "phong", "ggx"]
    assert candidate_order(["phong", "lambert"], {"phong": 1.0, "lambert": 2.0}) == [
        "phong", "lambert"]  # fmt: skip


def test_stated_shader_cost_is_what_the_compiler_counts():
    """The table is the measurement (`python -m studies.shader_cost` regenerates it)."""
    assert set(SHADER_INSTRUCTIONS) == set(MODELS)
    assert measure_shader_instructions() == dict(SHADER_INSTRUCTIONS)


def test_select_model_highlight_rejects_lambert(three_lights):
    sel = select("chrome", three_lights, "30dB")
    assert sel.chosen != "lambert"
    lambert = sel.candidates[0]
    assert lambert.model == "lambert" and not lambert.accepted
    assert "PSNR" in lambert.reason and "< 30 dB" in lambert.reason


@pytest.mark.parametrize("scene", ["grazing", "lowpoly-smooth"])
def test_select_model_default_tolerance_rejects_lambert_for_chrome(scene):
    """Scenes where chrome's highlight covers few pixels: PSNR alone would accept Lambert."""
    usage = compute_usage(scene, **SMALL_USAGE)
    sel = select("chrome", usage, DEFAULT_TOLERANCE, models=["lambert"], costs={"lambert": 1.0})
    (lambert,) = sel.candidates
    assert not lambert.accepted and not sel.met
    assert lambert.errors["relative_l2"] > 0.5


def test_select_model_channels_auto(three_lights):
    grey = select("white-diffuse", three_lights, "40dB", channels="auto")
    assert grey.channels is not None and not grey.channels.needed
    kd = np.asarray(grey.final_fit.params["kd"])
    assert np.ptp(kd) == 0.0
    red = select("red-plastic", three_lights, "0.5", channels="auto")
    assert red.channels.needed and "differ per channel" in red.channels.message


@pytest.mark.slow
def test_scene_study_scene_aware_beats_global():
    study = scene_study(
        ["red-plastic", "white-acrylic", "red-fabric"],
        options=FitOptions(restarts=0), model="torrance-sparrow", stride=STRIDE,
        usage_options=SMALL_USAGE, select_materials=(), settings=RENDER,
    )  # fmt: skip
    for scene in ("three-lights", "grazing"):
        assert study.summary[scene]["fraction_better"] >= 0.8
        assert study.summary[scene]["mean_gain_db"] > 0
