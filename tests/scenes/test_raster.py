"""The OpenGL pipeline: D3D9 equations against numpy, raster against Mitsuba, shading modes,
the Mach band measure, the CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fitted_examples import FITTED, fitted

from brdf import MODELS, InvalidParameterError
from export.d3d9_equations import d3d9_colours
from export.fixed_function import draw
from scenes import image_errors, model_bsdf_dict, render
from scenes.raster.gl import OpenGLUnavailableError, gl_context
from scenes.raster.lighting import d3d9_uniforms
from scenes.raster.mach import mach_bands, measure_profile
from scenes.raster.outputs import raster_records
from scenes.raster.pipeline import (
    RasterOptions,
    fixed_function_mesh,
    program_for,
    rasterize,
    vertex_colours,
)
from scenes.scene_defs import get_scene

ROOT = Path(__file__).resolve().parents[2]


def _c(r, g, b):
    return {"r": r, "g": g, "b": b, "a": 1.0}


def _v(x, y, z):
    return {"x": x, "y": y, "z": z}


BASE_LIGHT = {
    "Diffuse": _c(3.0, 2.0, 1.0), "Specular": _c(1.5, 1.5, 2.0), "Ambient": _c(0.05, 0.1, 0.0),
    "Position": _v(0, 0, 0), "Direction": _v(0, 0, 0), "Range": 4.9, "Falloff": 0.0,
    "Attenuation0": 0.2, "Attenuation1": 0.3, "Attenuation2": 0.4, "Theta": 0.0, "Phi": 0.0,
}  # fmt: skip
LIGHTS = {
    "point": {**BASE_LIGHT, "Type": "D3DLIGHT_POINT", "Position": _v(2.5, 2.5, 3.0)},
    "directional": {**BASE_LIGHT, "Type": "D3DLIGHT_DIRECTIONAL", "Direction": _v(1.0, 0.3, -0.6)},
    "spot": {
        **BASE_LIGHT,
        "Type": "D3DLIGHT_SPOT",
        "Position": _v(-3.0, -1.0, 2.5),
        "Direction": _v(2.7, 0.7, -2.5),
        "Theta": math.radians(20),
        "Phi": math.radians(40),
        "Falloff": 2.0,
        "Range": 100.0,
    },  # fmt: skip
}
MATERIAL = {
    "Diffuse": _c(0.6, 0.5, 0.4), "Ambient": _c(0.3, 0.3, 0.3), "Specular": _c(0.5, 0.4, 0.3),
    "Emissive": _c(0.01, 0.02, 0.03), "Power": 24.0,
}  # fmt: skip


@pytest.mark.parametrize("kind", [*LIGHTS, "all"])
@pytest.mark.parametrize("clamp", [True, False])
def test_d3d9_vertex_lighting_matches_numpy(kind, clamp):
    lights = list(LIGHTS.values()) if kind == "all" else [LIGHTS[kind]]
    options = RasterOptions(shading="gouraud", lighting="d3d9")
    vertex, _ = program_for(None, None, options)
    uniforms = d3d9_uniforms(MATERIAL, lights, (0.05, 0.05, 0.1), clamp=clamp)
    camera = get_scene("lowpoly-smooth").camera.origin
    outputs = []
    for varying in ("v_diffuse", "v_specular"):
        positions, normals, colours = vertex_colours(
            "lowpoly-smooth", vertex, uniforms, varying=varying
        )
        outputs.append(colours)
    expected = d3d9_colours(
        positions, normals, camera, MATERIAL, lights, (0.05, 0.05, 0.1), clamp=clamp
    )
    for got, want in zip(outputs, expected, strict=True):
        assert np.abs(got - want).max() <= 1e-5 * max(1.0, np.abs(want).max())
    lit = expected[0] + expected[1] - (0.05 * 0.3 + 0.01)
    assert np.mean(lit.max(axis=1) > 0.05) > 0.1  # the light reaches part of the mesh
    if not clamp and kind == "all":
        assert (expected[0] + expected[1]).max() > 1.0  # the unclamped case exceeds 1


@pytest.mark.parametrize("scene", ["lowpoly-smooth", "three-lights"])
@pytest.mark.parametrize("shading", ["gouraud", "flat"])
def test_d3d9_raster_draws_as_the_fixed_function_reference(scene, shading):
    """Defect 1: the diffuse and the specular colour are saturated per vertex, interpolated
    separately and added per pixel (as D3D9 and Wine do), not added per vertex first."""
    spec = get_scene(scene)
    lights = [LIGHTS["point"], LIGHTS["spot"]]
    bright = {**MATERIAL, "Specular": _c(9.0, 6.0, 3.0), "Power": 12.0}  # saturates
    size = (64, 64)
    reference = draw(
        fixed_function_mesh(spec, shading), spec.camera, size, bright, lights, (0.05,) * 3,
        shading=shading,
    )  # fmt: skip
    options = RasterOptions(size, shading=shading, lighting="d3d9")
    image = rasterize(
        scene, "lambert", FITTED["lambert"], options, d3d9=(bright, lights, (0.05,) * 3)
    )
    diff = np.abs(image.image - reference).max(axis=-1)
    assert np.mean(diff <= 1.01 / 255) > 0.995  # a triangle edge may fall on a pixel centre
    assert np.mean(reference.max(axis=-1) >= 1.0) > 0.005  # the sum saturates somewhere


def test_d3d9_range_and_attenuation_take_effect():
    point = LIGHTS["point"]
    options = RasterOptions(shading="gouraud", lighting="d3d9")
    vertex, _ = program_for(None, None, options)
    near = d3d9_uniforms(MATERIAL, [point], clamp=False)
    far = d3d9_uniforms(MATERIAL, [{**point, "Range": 1e6}], clamp=False)
    _, _, a = vertex_colours("lowpoly-smooth", vertex, near, varying="v_diffuse")
    _, _, b = vertex_colours("lowpoly-smooth", vertex, far, varying="v_diffuse")
    cut = np.any(a != b, axis=1)
    assert 0 < cut.sum() < len(cut)


@pytest.mark.parametrize("name", list(MODELS))
def test_raster_matches_mitsuba_in_three_lights(name):
    size = (64, 64)
    raster = rasterize("three-lights", name, fitted(name), RasterOptions(size, supersample=4))
    mitsuba = render("three-lights", model_bsdf_dict(name, fitted(name)), spp=1024, resolution=size)
    errors = image_errors(mitsuba, raster.image)
    # Mitsuba's direct integrator picks one of the three lights per sample: what is left at
    # 1024 spp is that Monte Carlo noise (it halves from 256 to 1024 spp), not a bias
    assert errors["relative_l2"] < 0.06 and errors["psnr"] > 36.0, errors
    assert raster.image.sum() == pytest.approx(mitsuba.sum(), rel=0.005)


def test_raster_ambient_scene_uses_the_directional_albedo():
    size = (48, 48)
    params = FITTED["blinn-phong"]
    raster = rasterize("ambient", "blinn-phong", params, RasterOptions(size, supersample=2))
    mitsuba = render("ambient", model_bsdf_dict("blinn-phong", params), spp=512, resolution=size)
    assert image_errors(mitsuba, raster.image)["relative_l2"] < 0.05
    assert raster.image.sum() == pytest.approx(mitsuba.sum(), rel=0.01)


def test_raster_silhouette_matches_mitsuba_camera():
    size = (80, 60)
    kd = {"kd": [0.5, 0.5, 0.5]}  # under radiance 1: 0.5 where covered, so image / 0.5 = coverage
    raster = rasterize("ambient", "lambert", kd, RasterOptions(size, supersample=4)).image
    mitsuba = render("ambient", model_bsdf_dict("lambert", kd), spp=256, resolution=size)
    coverage = [img.mean(axis=-1) / 0.5 for img in (raster, mitsuba)]
    ys, xs = np.mgrid[0 : size[1], 0 : size[0]] + 0.5
    for axis in (xs, ys):
        centres = [float((c * axis).sum() / c.sum()) for c in coverage]
        assert centres[0] == pytest.approx(centres[1], abs=0.03)  # pixels
    assert coverage[0].sum() == pytest.approx(coverage[1].sum(), rel=0.005)
    edge = (coverage[0] > 0.05) & (coverage[0] < 0.95)
    assert edge.sum() > 20 and np.abs(coverage[0] - coverage[1])[edge].mean() < 0.05


def test_d3d9_raster_of_lambert_matches_physical_raster():
    size = (48, 48)
    kd = FITTED["lambert"]
    physical = rasterize("grazing", "lambert", kd, RasterOptions(size)).image
    fixed = rasterize(
        "grazing", "lambert", kd, RasterOptions(size, lighting="d3d9", clamp=False)
    ).image
    np.testing.assert_allclose(fixed, physical, atol=1e-5)


def test_shading_modes_differ_as_expected():
    images, profiles = mach_bands("lambert", FITTED["lambert"], resolution=(160, 160))
    flat, gouraud, pixel = (profiles[s].summary() for s in ("flat", "gouraud", "pixel"))
    assert flat["edges"] >= 5
    assert flat["mean_value_jump"] > 50 * gouraud["mean_value_jump"]  # flat: steps
    assert gouraud["mean_slope_jump"] > 1.3 * pixel["mean_slope_jump"]  # Gouraud: kinks
    for a, b in (("flat", "gouraud"), ("gouraud", "pixel"), ("flat", "pixel")):
        assert image_errors(images[a], images[b])["rmse"] > 1e-3


def test_mach_profile_measures_a_known_step_and_kink():
    x = np.arange(64) + 0.5
    row = np.where(x < 20, 0.2 + 0.01 * x, 0.5 + 0.01 * x)  # a 0.3 step at x = 20
    row = np.where(x < 44, row, 0.94 + 0.03 * (x - 44))  # slope 0.01 -> 0.03 at x = 44
    image = np.zeros((3, 64, 3))
    image[1] = row[:, None]
    profile = measure_profile(image, 1, np.array([20.0, 44.0]), "synthetic")
    np.testing.assert_allclose(profile.value_jumps, [0.3, 0.0], atol=1e-9)
    np.testing.assert_allclose(profile.slope_jumps, [0.0, 0.02], atol=1e-9)


def test_raster_options_reject_bad_values():
    with pytest.raises(InvalidParameterError, match="shading"):
        RasterOptions(shading="phong")
    with pytest.raises(InvalidParameterError, match="lighting"):
        RasterOptions(lighting="ray")
    with pytest.raises(InvalidParameterError, match="resolution"):
        RasterOptions(resolution=(0, 10))


def test_missing_moderngl_is_one_line(monkeypatch):
    gl_context()  # the working context comes back after the test
    gl_context.cache_clear()
    monkeypatch.setitem(sys.modules, "moderngl", None)
    try:
        with pytest.raises(OpenGLUnavailableError, match="pip install") as info:
            gl_context()
        assert "\n" not in str(info.value)
    finally:
        gl_context.cache_clear()


def test_raster_records_compare_writes_images_and_errors(tmp_path):
    records = [{"material": "paint", "model": "blinn-phong", "params": FITTED["blinn-phong"]}]
    run = raster_records(
        records, "three-lights", RasterOptions((32, 24), supersample=2), tmp_path, compare=True,
        spp=16,
    )  # fmt: skip
    names = {p.name for p in run.paths}
    assert "three-lights.blinn-phong.pixel.exr" in names
    assert "three-lights.blinn-phong.mitsuba.exr" in names
    assert "three-lights.blinn-phong.pixel.compare.png" in names
    errors = json.loads((tmp_path / "errors.json").read_text())
    keys = {"material", "model", "scene", "psnr", "rmse", "relative_l2", "shading", "raster_s"}
    assert keys <= set(errors[0]) and errors[0]["shading"] == "pixel"
    assert "blinn-phong (pixel)" in (tmp_path / "errors.md").read_text()


def test_cli_raster_in_a_subprocess(tmp_path):
    params = tmp_path / "params.json"
    fit_keys = {"metric": "ngan", "loss": 0.0, "rmse": 0.0, "iterations": 1, "time_s": 0.1}
    record = {"material": "paint", "model": "lambert", "params": FITTED["lambert"]}
    params.write_text(json.dumps([{**record, **fit_keys, "status": "converged"}]))
    code = (
        "import argparse, sys; from cli import cmd_raster; p = argparse.ArgumentParser(); "
        "s = p.add_subparsers(); cmd_raster.register(s); a = p.parse_args(sys.argv[1:]); "
        "sys.exit(a.func(a))"
    )
    out = tmp_path / "r"
    result = subprocess.run(
        [sys.executable, "-c", code, "raster", "--fit", str(params), "--scene", "lowpoly-smooth",
         "--shading", "gouraud", "--lighting", "d3d9", "--resolution", "40x30", "--compare",
         "--spp", "4", "--supersample", "1", "--out-dir", str(out)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "lambert (gouraud.d3d9)" in result.stdout and "PSNR" in result.stdout
    assert (out / "paint" / "lowpoly-smooth.lambert.gouraud.d3d9.exr").exists()
    assert (out / "errors.json").exists()
