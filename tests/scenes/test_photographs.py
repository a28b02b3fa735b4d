"""Photographs: decoding, checks, pixel reasons, samples of the image model, renders by prb."""

from __future__ import annotations

import math

import numpy as np
import pytest
from image_files import declared_png, exr_bytes, with_data_window
from scene_files import point_light_xml

from brdf import DataFormatError, InvalidParameterError, get_model
from scenes import model_bsdf_dict, render, write_exr
from scenes.photo.diff_render import RenderFitSettings, RenderView, fit_by_rendering
from scenes.photo.photographs import read_photograph, srgb_to_linear
from scenes.photo.pixels import (
    REASONS,
    centre_values,
    classify,
    mask_image,
    photo_samples,
    predicted_lambert,
    reason_counts,
    trace_view,
)
from scenes.photo.views import render_view

BLINN = {"kd": [0.3, 0.2, 0.1], "ks": 0.4, "exponent": 60.0}
SIZE = (32, 32)


@pytest.fixture(scope="module")
def xml_scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "lamp.xml"
    path.write_text(point_light_xml())
    return str(path)


@pytest.fixture(scope="module")
def lamp_image(xml_scene):
    return render_view(xml_scene, model_bsdf_dict("blinn-phong", BLINN), SIZE, spp=64)


def test_srgb_to_linear_known_values():
    np.testing.assert_allclose(srgb_to_linear([0.0, 0.04045, 1.0]), [0.0, 0.04045 / 12.92, 1.0])
    assert srgb_to_linear(0.5) == pytest.approx(0.21404, abs=1e-5)


def test_read_photograph_png_decoded_as_srgb(tmp_path):
    from PIL import Image

    codes = np.zeros((4, 5, 3), dtype=np.uint8)
    codes[0, 0] = (128, 255, 10)
    Image.fromarray(codes).save(tmp_path / "p.png")
    photo = read_photograph(tmp_path / "p.png")
    assert photo.encoding == "srgb" and photo.size == (5, 4) and photo.saturation == 1.0
    np.testing.assert_allclose(photo.pixels[0, 0], srgb_to_linear(np.array([128, 255, 10]) / 255))
    assert photo.saturated()[0, 0] and not photo.saturated()[1, 1]


def test_read_photograph_exr_is_linear(tmp_path):
    image = np.random.default_rng(0).random((6, 7, 3)).astype(np.float32)
    write_exr(tmp_path / "i.exr", image)
    photo = read_photograph(tmp_path / "i.exr")
    assert photo.encoding == "linear" and photo.saturation is None
    np.testing.assert_array_equal(photo.pixels, image)


@pytest.mark.parametrize(
    "pixels,problem",
    [
        (np.full((4, 4, 3), np.nan), "NaN"),
        (np.zeros((4, 4, 3)), "all zero"),
        (-np.ones((4, 4, 3)), "negative"),
    ],
)
def test_read_photograph_refuses_unusable_values(pixels, problem):
    with pytest.raises(DataFormatError, match=problem):
        read_photograph(pixels)


def test_read_photograph_refuses_unknown_type(tmp_path):
    (tmp_path / "x.tif").write_bytes(b"II*\0")
    with pytest.raises(DataFormatError, match="unknown image type"):
        read_photograph(tmp_path / "x.tif")


@pytest.mark.parametrize(
    "name,data,problem",
    [
        ("big.png", declared_png(12000, 12000), "more than 8192 on a side"),
        ("bomb.png", declared_png(20000, 20000), "too many pixels to decode"),
        ("wide.png", declared_png(8192, 4000), "more than the 16777216 allowed"),
        ("big.exr", with_data_window(exr_bytes(np.ones((4, 5, 3))), 9000, 10), "on a side"),
        ("many.exr", with_data_window(exr_bytes(np.ones((4, 5, 3))), 4096, 4097), "allowed"),
        ("film.png", declared_png(40, 30, rows=30), "the film of the scene is 32x32"),
        ("film.exr", exr_bytes(np.ones((30, 40, 3))), "the film of the scene is 32x32"),
    ],
)
def test_declared_size_is_refused_before_decoding(tmp_path, monkeypatch, name, data, problem):
    """Defects 10 and 11: the header's size is checked against the bounds and the scene's
    film before any pixel is decoded (a 0.5 MB PNG may declare 12000 x 12000 pixels)."""
    from scenes import images
    from scenes.photo import photographs

    def never(path):
        raise AssertionError(f"{path} was decoded")

    monkeypatch.setattr(photographs, "_read_srgb", never)
    monkeypatch.setattr(images, "read_exr", never)
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(DataFormatError, match=problem) as caught:
        read_photograph(path, film=SIZE)
    assert "\n" not in str(caught.value)


def test_linear_plateau_is_saturation():
    image = np.linspace(0.1, 1.0, 300).reshape(10, 10, 3)
    assert read_photograph(image).saturation is None
    clipped = np.minimum(image, 0.5)
    assert read_photograph(clipped).saturation == pytest.approx(0.5)


def test_classify_reasons_cover_every_pixel(lamp_image, xml_scene):
    photo = read_photograph(lamp_image)
    view = trace_view(xml_scene, photo.size)
    codes = classify(view, photo)
    counts = reason_counts(codes)
    assert sum(counts.values()) == SIZE[0] * SIZE[1]
    for reason in ("used", "background", "silhouette", "shadow"):
        assert counts[reason] > 0, reason
    assert counts["several lights"] == 0 and counts["saturated"] == 0
    assert mask_image(codes).shape == (*SIZE[::-1], 3)
    # the shadowed side is dark (but for the terminator, lit from part of the pixel)
    flat = lamp_image.reshape(-1, 3).mean(axis=1)
    assert np.median(flat[codes.reshape(-1) == 3]) < 1e-6 < flat[codes.reshape(-1) == 0].min()


def test_classify_several_lights_in_three_lights_scene():
    image = render("three-lights", model_bsdf_dict("lambert", {"kd": 0.5}), spp=4,
                   resolution=SIZE)  # fmt: skip
    photo = read_photograph(image)
    codes = classify(trace_view("three-lights", photo.size), photo)
    assert reason_counts(codes)["several lights"] > 0
    calibration = classify(trace_view("three-lights", photo.size), photo, mode="calibration")
    assert reason_counts(calibration)["several lights"] == 0


def test_photo_samples_follow_the_model(lamp_image, xml_scene):
    photo = read_photograph(lamp_image)
    view = trace_view(xml_scene, photo.size)
    codes = classify(view, photo)
    samples = photo_samples(view, photo, codes)
    assert len(samples) == reason_counts(codes)["used"]
    assert samples.weights.sum() == pytest.approx((2 * math.pi) ** 2)
    assert np.all(samples.wi[:, 2] > 0) and np.all(samples.wo[:, 2] > 0)
    model = get_model("blinn-phong")
    import jax

    with jax.enable_x64(True):
        expected = np.asarray(model.eval(model.validate(BLINN), samples.wi, samples.wo))
    ratio = samples.values / expected
    assert np.median(np.abs(ratio - 1)) < 0.01
    exposed = photo_samples(view, photo.scaled(2.0), codes, exposure=2.0)
    np.testing.assert_allclose(exposed.values, samples.values, rtol=1e-12)


def test_centre_correction_removes_curvature_bias():
    view = type("V", (), {"film": (5, 5), "covered": np.ones(25, dtype=bool)})()
    y, x = np.mgrid[0:5, 0:5].astype(float)
    pixels = np.repeat(((x - 2) ** 2 + 1 / 12)[..., None], 3, axis=2)  # box mean of (x-2)^2
    np.testing.assert_allclose(centre_values(pixels, view)[1:-1, 1:-1, 0], (x - 2)[1:-1, 1:-1] ** 2)


def test_predicted_lambert_matches_render(xml_scene):
    image = render_view(xml_scene, {"type": "diffuse"}, SIZE, spp=16)  # reflectance 0.5
    photo = read_photograph(image)
    view = trace_view(xml_scene, photo.size)
    used = classify(view, photo, mode="calibration").reshape(-1) == 0
    ratio = image.reshape(-1, 3)[used] / predicted_lambert(view, 0.5)[used]
    assert np.median(ratio) == pytest.approx(1.0, abs=2e-3)


def test_wrong_image_size_refused(xml_scene):
    with pytest.raises(DataFormatError, match="film"):
        trace_view(xml_scene, (40, 32))


def test_missing_object_refused(tmp_path):
    path = tmp_path / "two.xml"
    path.write_text(point_light_xml(wall=True))
    with pytest.raises(InvalidParameterError, match="no shape with id 'teapot'"):
        trace_view(str(path), SIZE, object_id="teapot")
    assert trace_view(str(path), SIZE, object_id="ball").covered.any()


def test_saturated_image_refused(lamp_image, xml_scene):
    photo = read_photograph(np.minimum(lamp_image, 0.01))
    assert photo.saturation == pytest.approx(0.01)
    with pytest.raises(DataFormatError, match="saturated"):
        classify(trace_view(xml_scene, photo.size), photo)


def test_samples_method_refuses_environment_light():
    image = render("ambient", {"type": "diffuse"}, spp=4, resolution=SIZE)
    photo = read_photograph(image)
    view = trace_view("ambient", photo.size)
    with pytest.raises(InvalidParameterError, match="--method render"):
        photo_samples(view, photo, classify(view, photo))


def test_fit_by_rendering_lowers_the_loss_and_reports_status(lamp_image, xml_scene):
    photo = read_photograph(lamp_image)
    view = trace_view(xml_scene, photo.size)
    mask = classify(view, photo, mode="render") == REASONS.index("used")
    settings = RenderFitSettings(steps=40, spp=4, progress=False)
    outcome = fit_by_rendering("blinn-phong", [RenderView(xml_scene, lamp_image, mask)], settings)
    assert outcome.status in ("converged", "max_steps") and outcome.steps == 40
    assert outcome.losses[-1] < 0.2 * outcome.losses[0]
    assert outcome.relative_error < 0.2
    np.testing.assert_allclose(outcome.params["kd"][0], 0.3, rtol=0.15)
