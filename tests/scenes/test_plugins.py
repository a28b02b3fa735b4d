"""Mitsuba plugins of the registry models and the MERL table: values, sampling, registration."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS, InvalidParameterError
from scenes import load_mitsuba
from scenes.mitsuba.plugins import (
    TABLE_PLUGIN,
    merl_index,
    model_bsdf_dict,
    plugin_name,
    register_plugins,
    table_bsdf_dict,
)

# Moderate lobes: chi-square bins resolve them and float32 pow stays accurate to ~1e-6.
PARAMS = {
    "lambert": {"kd": [0.6, 0.4, 0.2]},
    "phong": {"kd": [0.3, 0.2, 0.1], "ks": [0.5, 0.5, 0.4], "exponent": 20.0},
    "blinn-phong": {"kd": [0.3, 0.2, 0.1], "ks": [0.5, 0.5, 0.4], "exponent": 40.0},
    "torrance-sparrow": {"kd": [0.2, 0.2, 0.3], "ks": [0.8, 0.7, 0.6], "roughness": 0.3, "f0": 0.5},
    "ggx": {"kd": [0.2, 0.2, 0.3], "ks": [0.8, 0.7, 0.6], "roughness": 0.3, "f0": [0.9, 0.5, 0.1]},
    "ggx-f82": {"kd": [0.2, 0.2, 0.3], "ks": [0.8, 0.7, 0.6], "roughness": 0.3,
                "f0": [0.55, 0.55, 0.57], "f82": [0.6, 0.3, 0.0]},
    "gltf": {"base_color": [0.9, 0.6, 0.3], "metallic": 0.4, "roughness": 0.5},
    "gltf-clearcoat": {"base_color": [0.9, 0.6, 0.3], "metallic": 0.4, "roughness": 0.5,
                       "clearcoat": 0.8, "clearcoat_roughness": 0.3},
    "ggx-two-lobe": {"kd": [0.2, 0.2, 0.3], "ks": [0.5, 0.4, 0.3], "roughness": 0.4,
                     "f0": [0.9, 0.5, 0.1], "coat": 0.3, "coat_roughness": 0.1},
}  # fmt: skip


@pytest.fixture(scope="module")
def mi():
    module = load_mitsuba()
    register_plugins()
    return module


def random_directions(rng, n, *, upper=True):
    v = rng.normal(size=(n, 3))
    if upper:
        v[:, 2] = np.abs(v[:, 2])
    return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)


def plugin_eval(mi, bsdf, wi, wo):
    import drjit as dr

    si = dr.zeros(mi.SurfaceInteraction3f, len(wi))
    si.wi = mi.Vector3f(wi.T)
    value, pdf = bsdf.eval_pdf(mi.BSDFContext(), si, mi.Vector3f(wo.T))
    return np.array(value).T, np.array(pdf), si


def test_registry_covers_every_model():
    assert set(PARAMS) == set(MODELS)


def test_register_plugins_idempotent(mi):
    names = register_plugins()
    assert names == register_plugins()
    assert set(names) == {plugin_name(m) for m in MODELS} | {TABLE_PLUGIN}


@pytest.mark.parametrize("model_name", list(MODELS))
def test_plugin_matches_jax_model(mi, model_name):
    """Dr.Jit twin vs JAX model, both float32, same directions: 1e-5 relative.

    Mitsuba's ``si.wi`` is the camera side, the model's `wo`; Mitsuba's ``wo`` the light
    side, the model's `wi` (this matters for gltf-clearcoat, which is not reciprocal).
    Near-zero values (lobe tails below 1e-5 of the maximum) are compared in absolute terms.
    """
    rng = np.random.default_rng(1)
    camera, light = random_directions(rng, 20000), random_directions(rng, 20000)
    model = MODELS[model_name]
    bsdf = mi.load_dict(model_bsdf_dict(model_name, PARAMS[model_name]))
    value, _, _ = plugin_eval(mi, bsdf, camera, light)
    f_r = value / light[:, 2:3]
    params = {k: jnp.asarray(v, jnp.float32) for k, v in PARAMS[model_name].items()}
    expected = np.asarray(model.eval(params, jnp.asarray(light), jnp.asarray(camera)))
    scale = np.abs(expected).max()
    np.testing.assert_allclose(f_r, expected, rtol=1e-5, atol=1e-5 * scale)


@pytest.mark.parametrize("model_name", list(MODELS))
def test_plugin_takes_a_scalar_for_an_rgb_parameter(mi, model_name):
    """Defect 8: as Mitsuba's own plugins, a float (or an ``rgb`` colour) wherever a colour is
    expected; a wrong value is refused naming the plugin and the parameter."""
    model = MODELS[model_name]
    colours = [p.name for p in model.parameters if p.colour]
    scalar = {**PARAMS[model_name], **{name: 0.5 for name in colours}}
    rgb = {**PARAMS[model_name], **{name: {"type": "rgb", "value": [0.5] * 3} for name in colours}}
    listed = model_bsdf_dict(model_name, {**PARAMS[model_name], **{n: [0.5] * 3 for n in colours}})
    rng = np.random.default_rng(3)
    camera, light = random_directions(rng, 256), random_directions(rng, 256)
    expected, _, _ = plugin_eval(mi, mi.load_dict(listed), camera, light)
    for params in (scalar, rgb):
        bsdf = mi.load_dict({"type": plugin_name(model_name), **params})
        np.testing.assert_array_equal(plugin_eval(mi, bsdf, camera, light)[0], expected)
    for bad, message in (("x", "must be a number"), ({"type": "checkerboard"}, "no texture")):
        with pytest.raises(Exception, match=message) as caught:
            mi.load_dict({"type": plugin_name(model_name), colours[0]: bad})
        assert plugin_name(model_name) in str(caught.value)


@pytest.mark.parametrize("model_name", list(MODELS))
def test_plugin_zero_below_horizon(mi, model_name):
    rng = np.random.default_rng(2)
    wi = random_directions(rng, 2000, upper=False)
    wo = random_directions(rng, 2000, upper=False)
    bsdf = mi.load_dict(model_bsdf_dict(model_name, PARAMS[model_name]))
    value, pdf, _ = plugin_eval(mi, bsdf, wi, wo)
    below = (wi[:, 2] <= 0) | (wo[:, 2] <= 0)
    assert below.any() and (~below).any()
    assert np.all(value[below] == 0) and np.all(pdf[below] == 0)
    assert np.all(value[~below] >= 0)


@pytest.mark.parametrize("model_name", list(MODELS))
def test_plugin_sample_consistent_with_eval_pdf(mi, model_name):
    """sample() returns pdf(bs.wo) and weight eval(bs.wo) / pdf(bs.wo)."""
    import drjit as dr

    rng = np.random.default_rng(3)
    n = 5000
    wi = random_directions(rng, n)
    bsdf = mi.load_dict(model_bsdf_dict(model_name, PARAMS[model_name]))
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(wi.T)
    bs, weight = bsdf.sample(
        mi.BSDFContext(),
        si,
        mi.Float(rng.random(n, dtype=np.float32)),
        mi.Point2f(rng.random((2, n), dtype=np.float32)),
    )
    wo = np.array(bs.wo).T
    value, pdf, _ = plugin_eval(mi, bsdf, wi, wo)
    np.testing.assert_allclose(np.array(bs.pdf), pdf, rtol=1e-5)
    ok = pdf > 0
    assert ok.mean() > 0.8
    np.testing.assert_allclose(np.array(weight).T[ok], value[ok] / pdf[ok, None], rtol=1e-4)
    assert np.all(np.array(weight).T[~ok] == 0)


def chi2_passes(mi, sample_dict, pdf_dict, theta_deg, tmp_path, monkeypatch):
    from mitsuba import chi2

    monkeypatch.chdir(tmp_path)  # a failing test writes chi2_data.py into the cwd
    wi = mi.Vector3f(math.sin(math.radians(theta_deg)), 0.0, math.cos(math.radians(theta_deg)))
    sample_func, _ = chi2.BSDFAdapter(sample_dict["type"], sample_dict, wi=wi)
    _, pdf_func = chi2.BSDFAdapter(pdf_dict["type"], pdf_dict, wi=wi)
    test = chi2.ChiSquareTest(
        domain=chi2.SphericalDomain(),
        sample_func=sample_func,
        pdf_func=pdf_func,
        sample_dim=3,
        sample_count=1_000_000,
        res=64,
        ires=6,
    )
    return test.run(0.01, quiet=True)


@pytest.mark.parametrize("theta_deg", [10.0, 45.0, 70.0])
@pytest.mark.parametrize("model_name", list(MODELS))
def test_plugin_sampling_chi2(mi, model_name, theta_deg, tmp_path, monkeypatch):
    """Mitsuba's chi-square test of sampled directions against pdf (1% significance)."""
    bsdf = model_bsdf_dict(model_name, PARAMS[model_name])
    assert chi2_passes(mi, bsdf, bsdf, theta_deg, tmp_path, monkeypatch)


def test_gonio_of_the_clearcoat_plugin_is_the_model_not_its_transpose(mi):
    """The virtual gonioreflectometer (si.wi = view) measures f(wi, wo) of the plugin of a
    model that is not reciprocal, and that differs from f(wo, wi) by far more than float32."""
    from scenes.mitsuba.gonio import eval_bsdf

    rng = np.random.default_rng(7)
    wi, wo = random_directions(rng, 4000), random_directions(rng, 4000)
    keep = (wi[:, 2] > 0.05) & (wo[:, 2] > 0.05)
    wi, wo = wi[keep].astype(np.float64), wo[keep].astype(np.float64)
    params = PARAMS["gltf-clearcoat"]
    measured = eval_bsdf(model_bsdf_dict("gltf-clearcoat", params), wi, wo)
    p = {k: jnp.asarray(v, jnp.float32) for k, v in params.items()}
    model = MODELS["gltf-clearcoat"]
    forward = np.asarray(model.eval(p, jnp.asarray(wi, jnp.float32), jnp.asarray(wo, jnp.float32)))
    transposed = np.asarray(
        model.eval(p, jnp.asarray(wo, jnp.float32), jnp.asarray(wi, jnp.float32))
    )
    scale = np.abs(forward).max()
    np.testing.assert_allclose(measured, forward, rtol=1e-5, atol=1e-5 * scale)
    assert np.max(np.abs(transposed / forward - 1.0)) > 0.1


def test_chi2_rejects_mismatched_pdf(mi, tmp_path, monkeypatch):
    """The chi-square test has power: sampling exponent 40 against a pdf of exponent 25 fails."""
    sampled = model_bsdf_dict("blinn-phong", PARAMS["blinn-phong"])
    wrong = model_bsdf_dict("blinn-phong", {**PARAMS["blinn-phong"], "exponent": 25.0})
    assert not chi2_passes(mi, sampled, wrong, 30.0, tmp_path, monkeypatch)


def test_model_bsdf_dict_rejects_bad_params():
    with pytest.raises(InvalidParameterError, match="exponent"):
        model_bsdf_dict("phong", {"kd": [0.1] * 3, "ks": [0.1] * 3, "exponent": 0.5})
    with pytest.raises(InvalidParameterError, match="kd"):
        model_bsdf_dict("lambert", {"kd": [float("nan")] * 3})


def test_merl_index_matches_reference_reader(mi):
    """Dr.Jit float32 index math vs brdf.merl.merl_indices (float64): same cell almost always."""
    from brdf.merl import MERL_SHAPE, merl_indices

    rng = np.random.default_rng(4)
    wi, wo = random_directions(rng, 50000), random_directions(rng, 50000)
    i_th, i_td, i_pd = merl_indices(wi.astype(np.float64), wo.astype(np.float64))
    expected = (i_th * MERL_SHAPE[1] + i_td) * MERL_SHAPE[2] + i_pd
    got = np.array(merl_index(mi, mi.Vector3f(wi.T), mi.Vector3f(wo.T)))
    # float32 vs float64 can only disagree on a bin boundary: the neighbouring cell
    assert np.mean(got == expected) > 0.999


def test_table_plugin_looks_up_cells_and_zeroes_missing(mi):
    """A table whose cells hold their own index renders that index; missing cells give 0."""
    from brdf.merl import MERL_SHAPE, MERLTable, merl_indices

    n_cells = math.prod(MERL_SHAPE)
    values = np.repeat(np.arange(n_cells, dtype=np.float64)[:, None] % 1000 + 1.0, 3, axis=1)
    values[::7] = np.nan
    table = MERLTable(values.reshape(*MERL_SHAPE, 3))
    bsdf = mi.load_dict(table_bsdf_dict(table))
    rng = np.random.default_rng(5)
    wi, wo = random_directions(rng, 20000), random_directions(rng, 20000)
    value, pdf, _ = plugin_eval(mi, bsdf, wi, wo)
    i_th, i_td, i_pd = merl_indices(wi.astype(np.float64), wo.astype(np.float64))
    flat = (i_th * MERL_SHAPE[1] + i_td) * MERL_SHAPE[2] + i_pd
    expected = np.nan_to_num(values[flat, 0], nan=0.0)
    same = np.abs(value[:, 0] / wo[:, 2] - expected) <= 1e-3 * np.maximum(expected, 1.0)
    assert same.mean() > 0.999
    assert np.any(expected == 0) and np.all(value[expected == 0][:, 0][same[expected == 0]] == 0)
    np.testing.assert_allclose(pdf, wo[:, 2] / np.pi, rtol=1e-6)
