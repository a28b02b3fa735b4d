"""Spatially varying materials: their maps, the textured plugins and the texture convention."""

from __future__ import annotations

import numpy as np
import pytest

from brdf import UnknownNameError, get_model
from scenes.mitsuba.loader import load_mitsuba
from scenes.mitsuba.plugins import model_bsdf_dict, register_plugins
from scenes.svbrdf import SV_MATERIALS, SVMaps, get_sv_material, material_maps, textured_bsdf_dict
from scenes.svbrdf.plugin import bitmap_dict, normal_map_dict


@pytest.mark.parametrize("name", list(SV_MATERIALS))
def test_material_maps_cover_the_model_in_range(name):
    maps = material_maps(name, 16)
    model = get_model(get_sv_material(name).model)
    assert set(maps.params) == {p.name for p in model.parameters}
    for p in model.parameters:
        values = maps.params[p.name]
        assert values.shape == (16, 16, 3 if p.colour else 1)
        assert np.all(values >= p.lower) and np.all(values <= p.upper)
    assert len(SV_MATERIALS) >= 5
    if get_sv_material(name).normal_map:
        n = maps.normal
        assert np.allclose(np.linalg.norm(n, axis=-1), 1.0)
        tilt = np.degrees(np.arccos(n[..., 2]))
        assert 5.0 < tilt.max() < 30.0
    else:
        assert maps.normal is None


def test_materials_vary_and_are_deterministic():
    a, b = material_maps("wood-grain", 32), material_maps("wood-grain", 32)
    assert np.array_equal(a.params["base_color"], b.params["base_color"])
    late = a.params["roughness"][..., 0] > 0.6  # dark late wood is the rough wood
    assert late.any() and (~late).any()
    assert a.params["base_color"][late].mean() < a.params["base_color"][~late].mean()
    streaks = material_maps("streaked-metal", 32).params["roughness"][..., 0]
    assert np.ptp(streaks[:, 0]) > 0.2 and np.ptp(streaks[0, :]) < 0.03  # nearly constant along u
    with pytest.raises(UnknownNameError, match="brdf-fit materials --spatial"):
        get_sv_material("marble")


def test_bitmap_row_zero_is_v_zero():
    mi = load_mitsuba()
    import drjit as dr

    image = np.zeros((4, 4, 3), np.float32)
    image[0, :, 0] = 1.0  # the first row: red
    image[:, 0, 1] = 1.0  # the first column: green
    texture = mi.load_dict(bitmap_dict(image))
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.uv = mi.Point2f([0.1, 0.9, 0.1], [0.1, 0.1, 0.9])
    rgb = np.array(texture.eval(si)).T  # one row per lookup
    assert rgb.tolist() == [[1.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]  # row 0: v = 0
    scene = mi.load_dict({"type": "scene", "r": {"type": "rectangle"}})
    hit = scene.ray_intersect(mi.Ray3f(mi.Point3f(-0.5, 0.5, 2.0), mi.Vector3f(0, 0, -1)))
    assert np.allclose(np.array(hit.uv).ravel(), [0.25, 0.75])  # [-1, 1]^2 -> [0, 1]^2
    assert np.allclose(np.array(hit.sh_frame.s).ravel(), [1, 0, 0])  # T = dp/du


def _eval(bsdf, uv, wi, wo):
    mi = load_mitsuba()
    import drjit as dr

    loaded = mi.load_dict(bsdf)
    si = dr.zeros(mi.SurfaceInteraction3f, len(uv))
    si.uv = mi.Point2f(*uv.T.astype(np.float32))
    si.wi = mi.Vector3f(*wi.T.astype(np.float32))
    ctx = mi.BSDFContext()
    direction = mi.Vector3f(*wo.T.astype(np.float32))
    return np.array(loaded.eval(ctx, si, direction)).T, np.array(loaded.pdf(ctx, si, direction))


def _directions(n, seed):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.2
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("model", ["ggx", "gltf-clearcoat"])
def test_textured_plugin_matches_the_uniform_plugin(model):
    register_plugins()
    params = get_model(model).default_params()
    maps = SVMaps(
        model, {k: np.broadcast_to(np.atleast_1d(v), (4, 4, np.size(v))) for k, v in params.items()}
    )
    uv = np.random.default_rng(0).random((16, 2))
    wi, wo = _directions(16, 1), _directions(16, 2)
    textured = _eval(textured_bsdf_dict(maps), uv, wi, wo)
    uniform = _eval(model_bsdf_dict(model, params), uv, wi, wo)
    assert np.allclose(textured[0], uniform[0], rtol=1e-6, atol=1e-7)
    assert np.allclose(textured[1], uniform[1], rtol=1e-6, atol=1e-7)


def test_normal_map_is_the_brdf_in_the_perturbed_frame():
    n = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    image = np.tile((0.5 + 0.5 * n).astype(np.float32), (4, 4, 1))
    bsdf = normal_map_dict({"type": "diffuse"}, bitmap_dict(image))
    wo = _directions(8, 3)
    value, _ = _eval(bsdf, np.full((8, 2), 0.5), np.tile([0.0, 0.0, 1.0], (8, 1)), wo)
    expected = 0.5 / np.pi * np.maximum(wo @ n, 0.0)  # diffuse default reflectance 0.5
    assert np.allclose(value[:, 0], expected, rtol=1e-5)
