"""The fixed-function pipeline as the hardware draws it, and the d3d9 / opengl fits aimed at it
(issue 34: defects 1 to 5)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from fitted_examples import FITTED, fitted

from brdf import InvalidParameterError
from export import ExportOptions, export_records
from export.d3d9 import FixedFunctionFit, d3d9_document, fit_fixed_function
from export.d3d9_equations import best_spot_falloff, check_d3d_light, d3d_light
from export.fixed_function import (
    Coverage,
    Mesh,
    d3dcolor,
    d3dcolor_rgb,
    draw,
    draw_pixels,
    framebuffer,
    image_errors,
    rasterize,
    srgb_encode,
)
from export.scene_eval import sphere_view
from scenes.raster.pipeline import fixed_function_mesh
from scenes.scene_defs import AMBIENT_LIGHTS, CAMERA, SCENES, THREE_LIGHTS, ConstantLight, get_scene

ROOT = Path(__file__).resolve().parents[2]
SPHERE = fixed_function_mesh(get_scene("three-lights"))
LOWPOLY = fixed_function_mesh(get_scene("lowpoly-smooth"))
SIZE = (48, 48)
SHARP = {"kd": [0.02, 0.02, 0.02], "ks": [0.9, 0.8, 0.6], "exponent": 3000.0}
"""A near-mirror Blinn-Phong lobe: its highlight is far above 1 in three-lights."""


def _quad() -> Coverage:
    """Two pixels, each seeing the middle of one edge of a triangle (weights 1/2, 1/2)."""
    return Coverage(
        np.ones((1, 2), dtype=bool), np.zeros(2, dtype=int), np.array([[0, 1, 2], [0, 1, 2]]),
        np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5]]), np.zeros(3),
    )  # fmt: skip


def test_pipeline_saturates_each_colour_then_interpolates_them_apart():
    diffuse = np.array([[0.2] * 3, [0.6] * 3, [0.1] * 3])
    specular = np.array([[3.0] * 3, [0.0] * 3, [0.0] * 3])  # a highlight on vertex 0 only
    pixels = draw_pixels(_quad(), diffuse, specular, bits=None)
    # vertex 0: sat(0.2) + sat(3.0) = 1.2, halfway to vertex 1: (0.2 + 0.6) / 2 + (1 + 0) / 2
    np.testing.assert_allclose(pixels[:, 0], [0.9, 0.35])
    summed_first = 0.5 * np.minimum(diffuse[0] + specular[0], 1) + 0.5 * diffuse[1]
    assert summed_first[0] == pytest.approx(0.8)  # what adding before interpolating gives
    flat_d3d9 = draw_pixels(_quad(), diffuse, specular, shading="flat", api="d3d9", bits=None)
    flat_gl = draw_pixels(_quad(), diffuse, specular, shading="flat", api="opengl", bits=None)
    np.testing.assert_allclose(flat_d3d9[:, 0], [1.0, 1.0])  # the first vertex, saturated sum
    np.testing.assert_allclose(flat_gl[:, 0], [0.1, 0.1])  # the last vertex


def test_back_buffer_and_d3dcolor_are_eight_bit():
    values = np.linspace(0.0, 1.0, 1001)
    stored = framebuffer(values)
    codes = srgb_encode(stored) * 255
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-9)  # sRGB codes k / 255
    assert np.max(np.abs(srgb_encode(stored) - srgb_encode(values))) <= 0.5 / 255 + 1e-12
    assert d3dcolor((2.0, 0.5, 0.0)) == "0xFFFF8000"
    np.testing.assert_allclose(d3dcolor_rgb((0.3, 1.7, -1.0)), [77 / 255, 1.0, 0.0])


def test_rasterize_sees_the_sphere_as_the_cameras_rays_do():
    coverage = rasterize(SPHERE, CAMERA, (64, 64))
    analytic = sphere_view(CAMERA, (64, 64))
    assert np.sum(coverage.mask != analytic.mask) <= 4  # a few silhouette pixels
    np.testing.assert_allclose(coverage.weights.sum(axis=1), 1.0)
    assert coverage.weights.min() >= -1e-9
    both = coverage.mask[analytic.mask]
    points = coverage.interpolate(SPHERE.positions)[analytic.mask[coverage.mask]]
    assert np.max(np.abs(points - analytic.positions[both])) < 1e-3  # the mesh is close


def _drawn_error(fit: FixedFunctionFit, mesh: Mesh, model: str, params, lights) -> dict:
    from export.d3d9 import target_image

    image = draw(mesh, CAMERA, SIZE, fit.material, fit.lights, fit.ambient, api=fit.api)
    coverage = rasterize(mesh, CAMERA, SIZE)
    target = target_image(model, params, coverage, mesh, lights)
    return image_errors(target, image[coverage.mask], fit.exposure)


@pytest.mark.parametrize("api", ["d3d9", "opengl"])
def test_stated_error_is_the_error_of_what_the_pipeline_draws(api):
    fit = fit_fixed_function(
        "blinn-phong", SHARP, THREE_LIGHTS, CAMERA, SPHERE, api=api, resolution=SIZE
    )
    again = _drawn_error(fit, SPHERE, "blinn-phong", SHARP, THREE_LIGHTS)
    for kind in ("linear", "display"):
        for key in ("relative_l2", "psnr"):
            assert fit.errors[kind][key] == pytest.approx(again[kind][key], rel=1e-9)


def test_sharp_highlight_gets_an_exposure_and_beats_the_unscaled_material():
    fit = fit_fixed_function("blinn-phong", SHARP, THREE_LIGHTS, CAMERA, SPHERE, resolution=SIZE)
    assert fit.exposure > 10.0 and not fit.exact
    assert fit.material["Power"] > 128.0  # D3D9's Power has no upper limit
    unscaled = FixedFunctionFit(
        **{**fit.__dict__, "lights": tuple(d3d_light(x) for x in THREE_LIGHTS), "exposure": 1.0}
    )
    worse = _drawn_error(unscaled, SPHERE, "blinn-phong", SHARP, THREE_LIGHTS)
    assert fit.relative_l2 < 0.5 * worse["linear"]["relative_l2"]
    plain = fit_fixed_function(
        "blinn-phong", FITTED["blinn-phong"], THREE_LIGHTS, CAMERA, SPHERE, resolution=SIZE
    )
    assert plain.close and plain.relative_l2 < 0.06 and "cannot come close" not in plain.note


def test_a_representation_that_cannot_come_close_says_so_with_the_number():
    fit = fit_fixed_function(
        "phong", fitted("phong"), THREE_LIGHTS, CAMERA, LOWPOLY, resolution=SIZE
    )
    assert not fit.close
    assert fit.note.startswith("cannot come close")
    assert f"{fit.relative_l2:.3g}" in fit.note


def test_opengl_section_is_fitted_for_gls_limits(tmp_path):
    """Defect 2: GL_SHININESS <= 128 with a GL_SPECULAR fitted for it, and its own error."""
    options = ExportOptions("three-lights", THREE_LIGHTS, CAMERA, SPHERE, SIZE)
    record = {"material": "mirror", "model": "blinn-phong", "params": SHARP}
    (result,) = export_records([record], "d3d9", tmp_path, options=options)
    doc = json.loads(result.paths[0].read_text())
    gl, d3d = doc["opengl"], doc["D3DMATERIAL9"]
    assert d3d["Power"] > 128 and gl["glMaterial"]["GL_SHININESS"] <= 128
    assert gl["glMaterial"]["GL_SPECULAR"] != d3d["Specular"]
    assert gl["states"]["GL_LIGHT_MODEL_COLOR_CONTROL"] == "GL_SEPARATE_SPECULAR_COLOR"
    spot = [light for light in gl["glLight"] if light["name"] == "rim"][0]
    assert 0 < spot["GL_SPOT_EXPONENT"] <= 128 and spot["GL_SPOT_CUTOFF"] == pytest.approx(14.0)
    fit = FixedFunctionFit(
        "opengl", gl["glMaterial"], tuple(gl["glLight"]),
        tuple(gl["GL_LIGHT_MODEL_AMBIENT"][c] for c in "rgb"), gl["exposure"], False, {}, SIZE,
    )  # fmt: skip
    again = _drawn_error(fit, SPHERE, "blinn-phong", SHARP, THREE_LIGHTS)
    stated = gl["in_scene_error"]
    assert stated["linear"]["relative_l2"] == pytest.approx(again["linear"]["relative_l2"])
    assert stated["display_referred"]["psnr"] == pytest.approx(again["display"]["psnr"])
    assert result.info["opengl"]["relative_l2"] == stated["linear"]["relative_l2"]


def test_d3drs_ambient_is_a_d3dcolor(tmp_path):
    """Defect 3: D3DRS_AMBIENT is 8 bits per channel and saturates at 1; the material's
    Ambient carries the rest, and the pipeline draws the quantised value."""
    bright = (ConstantLight("environment", (2.0, 2.0, 0.3)),)
    kd = {"kd": [0.4, 0.3, 0.2]}
    options = ExportOptions("ambient", bright, CAMERA, SPHERE, SIZE)
    record = {"material": "m", "model": "lambert", "params": kd}
    (result,) = export_records([record], "d3d9", tmp_path, options=options)
    doc = json.loads(result.paths[0].read_text())
    assert doc["render_states"]["D3DRS_AMBIENT"] == "0xFFFFFF4D"  # 0.3 * 255 = 76.5 -> 77
    ambient = doc["D3DMATERIAL9"]["Ambient"]
    assert [ambient[c] for c in "rgb"] == pytest.approx([0.8, 0.6, 0.2 * 0.3 / (77 / 255)])
    assert result.info["relative_l2"] < 0.005  # exact up to the 8-bit back buffer
    default = export_records(
        [record], "d3d9", tmp_path / "b", options=ExportOptions("ambient", AMBIENT_LIGHTS,
                                                                CAMERA, LOWPOLY, SIZE)
    )  # fmt: skip
    assert json.loads(default[0].paths[0].read_text())["render_states"]["D3DRS_AMBIENT"] == (
        "0xFFFFFFFF"
    )


def test_docs_state_the_spot_falloff_the_exports_write():
    """Defect 4: the docs' Falloff is the one `d3d_light` writes for three-lights' spot."""
    text = (ROOT / "docs" / "realtime.md").read_text()
    match = re.search(r"Falloff fitted to Mitsuba's curve \((\d+\.\d+) for", text)
    assert match, "docs/realtime.md names the spot Falloff"
    rim = [light for light in THREE_LIGHTS if light.kind == "spot"][0]
    written = d3d_light(rim)["Falloff"]
    assert written == best_spot_falloff(math.radians(9.0), math.radians(14.0))
    assert match.group(1) == f"{written:.{len(match.group(1).split('.')[1])}f}"


def test_no_export_writes_a_light_setlight_refuses(tmp_path):
    """Defect 5: every light of every scene passes SetLight's checks; a record that would
    fail them (a negative Attenuation0) is refused before a file is written."""
    for spec in SCENES.values():
        for light in spec.lights:
            if light.kind != "constant":
                record = check_d3d_light(d3d_light(light, scale=7.0))
                assert all(record[f"Attenuation{k}"] >= 0 for k in range(3))
                assert not any(math.copysign(1, record[f"Attenuation{k}"]) < 0 for k in range(3))
    good = fit_fixed_function("lambert", FITTED["lambert"], THREE_LIGHTS, CAMERA, LOWPOLY,
                              resolution=(16, 16))  # fmt: skip
    bad_light = {**good.lights[0], "Attenuation0": -0.5}
    bad = FixedFunctionFit(**{**good.__dict__, "lights": (bad_light, *good.lights[1:])})
    with pytest.raises(InvalidParameterError, match="Attenuation0 must be >= 0"):
        d3d9_document({"model": "lambert"}, bad, "three-lights")
    for field, value in (("Attenuation2", 0.0), ("Range", -1.0), ("Theta", 4.0)):
        light = {**good.lights[2], field: value}
        if field == "Attenuation2":
            light["Attenuation0"] = light["Attenuation1"] = 0.0
        with pytest.raises(InvalidParameterError, match="D3DLIGHT9 rim"):
            check_d3d_light(light)


def test_exposure_one_keeps_the_scenes_radiometry_and_clips_the_highlight():
    auto = fit_fixed_function("blinn-phong", SHARP, THREE_LIGHTS, CAMERA, SPHERE, resolution=SIZE)
    one = fit_fixed_function(
        "blinn-phong", SHARP, THREE_LIGHTS, CAMERA, SPHERE, resolution=SIZE, exposure=1.0
    )
    assert one.exposure == 1.0 and one.lights[0]["Diffuse"] == d3d_light(THREE_LIGHTS[0])["Diffuse"]
    assert one.relative_l2 > 2 * auto.relative_l2  # the highlight's radiance clips
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(InvalidParameterError, match="exposure"):
            fit_fixed_function("lambert", FITTED["lambert"], THREE_LIGHTS, CAMERA, LOWPOLY,
                               resolution=(8, 8), exposure=bad)  # fmt: skip
