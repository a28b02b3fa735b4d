"""Fits from photographs: parameter recovery, noise, exposure calibration, the render method."""

from __future__ import annotations

import numpy as np
import pytest
from scene_files import point_light_xml

from brdf import InvalidParameterError
from fitting import FitResult
from scenes import model_bsdf_dict
from scenes.photo.diff_render import RenderFitSettings
from scenes.photo.views import render_view
from studies.image_fit import ImageFitSettings, calibrate_exposure, fit_images

TRUTH = {"kd": [0.3, 0.2, 0.1], "ks": 0.4, "exponent": 60.0}
SIZE = (48, 48)
LIGHTS = ((3.0, 3.0, 3.0), (-3.0, 1.0, 4.0))


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scenes")
    paths = []
    for i, position in enumerate(LIGHTS):
        path = folder / f"lamp{i}.xml"
        path.write_text(point_light_xml(SIZE, position))
        paths.append(str(path))
    return ["grazing", *paths]


def photographs(scenes, bsdf, *, spp=64):
    return [(render_view(s, bsdf, SIZE, spp=spp, seed=3), s) for s in scenes]


@pytest.fixture(scope="module")
def truth_images(scenes):
    return photographs(scenes, model_bsdf_dict("blinn-phong", TRUTH))


def assert_params_close(params, truth, rtol):
    for name, value in truth.items():
        expected = np.broadcast_to(value, np.shape(params[name]))
        np.testing.assert_allclose(params[name], expected, rtol=rtol, err_msg=name)


def test_fit_images_recovers_parameters_from_noise_free_renders(truth_images):
    outcome = fit_images(truth_images, ["blinn-phong"])
    (result,) = outcome.results
    assert isinstance(result, FitResult) and result.status == "converged"
    assert_params_close(result.params, TRUTH, rtol=0.01)
    assert result.extra["method"] == "samples"
    assert result.extra["scenes"] == [s for _, s in truth_images]
    assert result.extra["exposure"] == 1.0
    assert result.extra["pixels_used"] == sum(v.counts["used"] for v in outcome.views)
    assert outcome.mask().shape == (SIZE[1], 3 * SIZE[0] + 2 * 4, 3)
    assert "used" in outcome.report_lines()[1]


def test_fit_images_with_one_percent_noise_within_three_percent(truth_images):
    rng = np.random.default_rng(11)
    noisy = [(im * (1 + 0.01 * rng.standard_normal(im.shape)), s) for im, s in truth_images]
    (result,) = fit_images(noisy, ["blinn-phong"]).results
    assert result.status == "converged"
    assert_params_close(result.params, TRUTH, rtol=0.03)


def test_white_reference_gives_the_exposure_within_one_percent(scenes, truth_images):
    exposure = 3.7
    white = photographs(scenes[1:2], {"type": "diffuse", "reflectance": 0.99}, spp=16)[0]
    value, view = calibrate_exposure(white[0] * exposure, white[1])
    assert value == pytest.approx(exposure, rel=0.01)
    assert view.counts["used"] > 100
    scaled = [(im * exposure, s) for im, s in truth_images]
    outcome = fit_images(scaled, ["lambert"], white_reference=(white[0] * exposure, white[1]))
    assert outcome.exposure == pytest.approx(exposure, rel=0.01)
    assert outcome.results[0].extra["exposure_source"].startswith("white reference")


def test_fit_images_render_method_returns_a_fit_result(scenes, truth_images):
    small = [(im[::2, ::2], s) for im, s in truth_images[:1]]  # grazing at 24x24
    settings = ImageFitSettings(render=RenderFitSettings(steps=30, spp=4, progress=False))
    outcome = fit_images(small, ["lambert"], method="render", settings=settings)
    (result,) = outcome.results
    assert result.metric == "image-mse" and result.iterations == 30
    assert result.status in ("converged", "max_steps") and result.restarts == 1
    assert np.isfinite(result.loss) and result.extra["method"] == "render"


@pytest.mark.parametrize(
    "kwargs,problem",
    [
        ({"method": "guess"}, "method must be one of"),
        ({"exposure": 2.0, "white_reference": np.ones((4, 4, 3))}, "not both"),
        ({"exposure": -1.0}, "exposure must be"),
    ],
)
def test_fit_images_bad_arguments(truth_images, kwargs, problem):
    with pytest.raises(InvalidParameterError, match=problem):
        fit_images(truth_images[:1], ["lambert"], **kwargs)


def test_report_notes_an_image_that_does_not_match_its_scene(scenes, truth_images):
    swapped = [(truth_images[1][0], scenes[2])]
    lines = fit_images(swapped, ["lambert"]).report_lines()
    assert any("is this the image's scene" in line for line in lines)
    assert not any("note" in line for line in fit_images(truth_images, ["lambert"]).report_lines())


AREA_XML = """<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="30"/>
    <transform name="to_world"><lookat origin="0,0,4.2" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/>
      <rfilter type="box"/></film>
  </sensor>
  <shape type="sphere" id="ball"><bsdf type="diffuse"/></shape>
  <shape type="rectangle" id="panel">
    <transform name="to_world"><scale value="0.6"/>
      <lookat origin="2.5,2.5,3" target="0,0,0" up="0,1,0"/></transform>
    <emitter type="area"><rgb name="radiance" value="12"/></emitter>
  </shape>
</scene>"""


def test_render_method_fits_under_an_area_light_the_samples_method_refuses(tmp_path):
    path = tmp_path / "area.xml"
    path.write_text(AREA_XML)
    bsdf = model_bsdf_dict("blinn-phong", TRUTH)
    image = render_view(str(path), bsdf, (32, 32), spp=256, seed=1, object_id="ball")
    settings = ImageFitSettings(
        object_id="ball", render=RenderFitSettings(steps=80, spp=8, progress=False)
    )
    with pytest.raises(InvalidParameterError, match="--method render"):
        fit_images([(image, str(path))], ["blinn-phong"], settings=settings)
    outcome = fit_images([(image, str(path))], ["blinn-phong"], method="render", settings=settings)
    assert_params_close(outcome.results[0].params, TRUTH, rtol=0.05)


OWN_PARAMS = {
    "lambert": {"kd": [0.5, 0.3, 0.2]},
    "phong": {"kd": [0.3, 0.2, 0.1], "ks": [0.3, 0.3, 0.3], "exponent": 30.0},
    "blinn-phong": TRUTH,
    "torrance-sparrow": {"kd": [0.3, 0.2, 0.1], "ks": [0.6, 0.6, 0.6], "roughness": 0.2,
                         "f0": 0.4},
    "ggx": {"kd": [0.3, 0.2, 0.1], "ks": [0.6, 0.6, 0.6], "f0": [0.9, 0.6, 0.3],
            "roughness": 0.2},
}  # fmt: skip
OWN_TOLERANCE = {"ggx": 0.02}
"""ggx's ks and f0 trade off at this image size (ks 1.3 % off, measured); the classic models
are within 1 %. The joint-search models (gltf, ggx-two-lobe) are not recovered from images
within the default step budget and are left out here."""


@pytest.fixture(scope="module")
def scenes_96(tmp_path_factory):
    """The three scenes at 96 x 96: Torrance-Sparrow's ks and f0 (through Schlick's grazing
    rise) need the finer sampling of the limb."""
    folder = tmp_path_factory.mktemp("scenes96")
    paths = []
    for i, position in enumerate(LIGHTS):
        path = folder / f"lamp{i}.xml"
        path.write_text(point_light_xml((96, 96), position))
        paths.append(str(path))
    return ["grazing", *paths]


@pytest.mark.parametrize("model", list(OWN_PARAMS))
def test_fit_images_recovers_every_models_own_plugin(scenes_96, model):
    truth = OWN_PARAMS[model]
    bsdf = model_bsdf_dict(model, truth)
    images = [(render_view(s, bsdf, (96, 96), spp=32, seed=3), s) for s in scenes_96]
    (result,) = fit_images(images, [model]).results
    assert result.status == "converged", result.message
    assert_params_close(result.params, truth, rtol=OWN_TOLERANCE.get(model, 0.01))
