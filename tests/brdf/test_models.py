"""Properties of every registered analytic model."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS, InvalidParameterError, UnknownNameError, get_model, parse_model_list

MODEL_NAMES = list(MODELS)


def random_directions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Unit directions uniform on the upper hemisphere (z > 0)."""
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-3
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_params(model, rng: np.random.Generator) -> dict[str, np.ndarray]:
    params = {}
    for p in model.parameters:
        if p.name == "exponent":
            value = 10.0 ** rng.uniform(0, 4)
        elif p.name == "roughness":
            value = rng.uniform(0.02, 1.0)
        else:
            value = rng.uniform(0.0, 1.0, size=p.shape)
        params[p.name] = np.asarray(value, dtype=np.float64)
    return params


def as_jax(params, dtype=jnp.float64):
    return {k: jnp.asarray(v, dtype=dtype) for k, v in params.items()}


@pytest.fixture(autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


NOT_RECIPROCAL = {
    "gltf-clearcoat": "KHR_materials_clearcoat weights the coat by a Schlick Fresnel of N.V (the "
    "view direction) alone; test_gltf_clearcoat_non_reciprocity_is_exactly_the_coat_fresnel "
    "checks the asymmetry against the formula",
}
"""Models exempt from the reciprocity test, with the reason."""


@pytest.mark.parametrize("name", [n for n in MODEL_NAMES if n not in NOT_RECIPROCAL])
def test_model_reciprocity(name):
    model = MODELS[name]
    rng = np.random.default_rng(1)
    wi, wo = random_directions(rng, 2000), random_directions(rng, 2000)
    for _ in range(3):
        params = as_jax(random_params(model, rng))
        forward = np.asarray(model.eval(params, jnp.asarray(wi), jnp.asarray(wo)))
        backward = np.asarray(model.eval(params, jnp.asarray(wo), jnp.asarray(wi)))
        np.testing.assert_allclose(forward, backward, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_non_negative(name):
    model = MODELS[name]
    rng = np.random.default_rng(2)
    wi, wo = random_directions(rng, 5000), random_directions(rng, 5000)
    for _ in range(5):
        value = np.asarray(model.eval(as_jax(random_params(model, rng)), wi, wo))
        assert value.shape == (5000, 3)
        assert np.all(np.isfinite(value)) and np.all(value >= 0)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_zero_below_horizon(name):
    model = MODELS[name]
    rng = np.random.default_rng(3)
    above = random_directions(rng, 1000)
    below = above * np.array([1.0, 1.0, -1.0])
    on_horizon = above.copy()
    on_horizon[:, 2] = 0.0
    on_horizon /= np.linalg.norm(on_horizon, axis=1, keepdims=True)
    params = as_jax(random_params(model, rng))
    for wi, wo in [(above, below), (below, above), (below, below), (on_horizon, above)]:
        assert np.all(np.asarray(model.eval(params, wi, wo)) == 0.0)
        assert np.all(np.asarray(model.eval(params, wo, wi)) == 0.0)


def directional_albedo(
    model, params, theta_i: float, n_theta=600, n_phi=1200, *, view_side=False
) -> np.ndarray:
    """Integral of f_r cos(theta_o) over the hemisphere (midpoint rule in theta, phi): the
    light-side albedo of light from theta_i. With `view_side`, the integral over wi of
    f_r(wi, wo) cos(theta_i) for a fixed wo at theta_i instead (the same for a reciprocal
    model; a white furnace seen from wo)."""
    theta = (np.arange(n_theta) + 0.5) * (np.pi / 2) / n_theta
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    t, p = np.meshgrid(theta, phi, indexing="ij")
    wo = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    wi = np.broadcast_to([np.sin(theta_i), 0.0, np.cos(theta_i)], wo.shape)
    if view_side:
        wi, wo = wo, wi
    f = model.evaluate(params, wi, wo)  # one compiled call (op by op: seconds each)
    d_omega = np.sin(t) * (np.pi / 2 / n_theta) * (2 * np.pi / n_phi)
    return np.sum(f * (np.cos(t) * d_omega)[..., None], axis=(0, 1))


LOBE_SWEEP = {
    "lambert": [{}],
    "phong": [{"exponent": n} for n in (1.0, 8.0, 100.0, 1000.0)],
    "blinn-phong": [{"exponent": n} for n in (1.0, 8.0, 100.0, 1000.0)],
    "torrance-sparrow": [
        {"roughness": m, "f0": f0} for m, f0 in itertools.product((0.05, 0.3, 1.0), (0.04, 1.0))
    ],
    "ggx": [
        {"roughness": a, "f0": f0}
        for a, f0 in itertools.product((0.05, 0.3, 1.0), ((0.04, 0.5, 1.0), (1.0, 1.0, 1.0)))
    ],
    "ggx-f82": [
        {"roughness": a, "f0": f0, "f82": f82}
        for a, f0, f82 in itertools.product(
            (0.05, 0.3, 1.0), ((0.04, 0.5, 1.0), (1.0, 1.0, 1.0)), ((0.0, 0.6, 1.0),)
        )
    ],
    "gltf": [
        {"base_color": (1.0, 1.0, 1.0), "metallic": 1.0, "roughness": r} for r in (0.22, 0.55, 1.0)
    ],
    "gltf-clearcoat": [
        {"base_color": (1.0, 1.0, 1.0), "metallic": 1.0, "roughness": r, "clearcoat": 1.0,
         "clearcoat_roughness": c}
        for r, c in ((0.22, 0.05), (1.0, 0.3))
    ],
    "ggx-two-lobe": [
        {"kd": (0.6, 0.3, 0.0), "ks": (0.1, 0.4, 0.7), "roughness": a, "f0": (0.04, 0.5, 1.0),
         "coat": 0.3, "coat_roughness": c}
        for a, c in itertools.product((0.1, 0.5), (0.05, 0.3))
    ],
}  # fmt: skip


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_directional_albedo_at_most_one(name):
    """Over the documented energy-conserving range (kd + bound * ks <= 1), albedo <= 1 (for a
    model that is not reciprocal: the view-side albedo, the bound its energy note states)."""
    model = MODELS[name]
    bound = model.specular_albedo_bound
    colour = {"kd": np.array([1.0, 0.4, 0.0])} if "kd" in model.parameter_names else {}
    if "ks" in model.parameter_names:
        colour["ks"] = (1.0 - colour["kd"]) / bound
    for lobe in LOBE_SWEEP[name]:
        params = {**colour, **{k: np.asarray(v) for k, v in lobe.items()}}
        assert model.is_physically_plausible(params)
        for theta_deg in (0, 20, 45, 60, 75, 85, 89):
            albedo = directional_albedo(
                model, params, np.radians(theta_deg), view_side=name in NOT_RECIPROCAL
            )
            assert np.all(albedo <= 1.0 + 1e-3), (lobe, theta_deg, albedo)
    if name == "lambert":
        np.testing.assert_allclose(directional_albedo(model, colour, 0.3), colour["kd"], atol=1e-4)


def test_gltf_dielectric_gains_energy_at_grazing_as_the_specification_writes_it():
    """fresnel_mix weights the diffuse by 1 - F(V.H) of each outgoing direction, not by what
    the specular layer reflects: a white dielectric reflects more than it receives at grazing
    incidence (the specification's formula; metallic = 1 stays <= 1, tested above)."""
    model = MODELS["gltf"]
    params = {"base_color": np.ones(3), "metallic": np.asarray(0.0), "roughness": np.asarray(0.22)}
    assert not model.is_physically_plausible(params)
    assert np.all(directional_albedo(model, params, 0.0) <= 1.0)
    assert np.all(directional_albedo(model, params, np.radians(89.0)) > 1.3)


def coat_fresnel_np(cos_view):
    return 0.04 + 0.96 * (1.0 - np.abs(cos_view)) ** 5


def test_gltf_clearcoat_is_the_specifications_mix_of_gltf_and_the_coat_lobe():
    """f = (1 - k F_c(wo)) gltf(c, m, r) + k F_c(wo) V D(rc^2), F_c of the view cosine; the
    coat lobe V D is gltf's metal with base colour 1 (F = 1) at roughness rc."""
    coated, gltf = MODELS["gltf-clearcoat"], MODELS["gltf"]
    rng = np.random.default_rng(5)
    wi, wo = random_directions(rng, 3000), random_directions(rng, 3000)
    for _ in range(3):
        base = {"base_color": rng.uniform(0, 1, 3), "metallic": np.asarray(rng.uniform()),
                "roughness": np.asarray(rng.uniform(0.05, 1.0))}  # fmt: skip
        k, rc = rng.uniform(), rng.uniform(0.02, 1.0)
        params = {**base, "clearcoat": np.asarray(k), "clearcoat_roughness": np.asarray(rc)}
        lobe_params = {"base_color": np.ones(3), "metallic": np.asarray(1.0),
                       "roughness": np.asarray(rc)}  # fmt: skip
        material = np.asarray(gltf.eval(as_jax(base), wi, wo))
        lobe = np.asarray(gltf.eval(as_jax(lobe_params), wi, wo))
        weight = (k * coat_fresnel_np(wo[:, 2]))[:, None]
        expected = (1 - weight) * material + weight * lobe
        got = np.asarray(coated.eval(as_jax(params), wi, wo))
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
        no_coat = np.asarray(coated.eval(as_jax({**params, "clearcoat": np.asarray(0.0)}), wi, wo))
        np.testing.assert_allclose(no_coat, material, rtol=1e-12, atol=1e-14)


def test_gltf_clearcoat_non_reciprocity_is_exactly_the_coat_fresnel():
    """Base colour 0, metallic 1, clearcoat 1, clearcoat_roughness = roughness: with S = V D
    and w = (1 - wo.h)^5, f(wi, wo) = S (w + F_c(wo) (1 - w)), so
    f(wi, wo) / f(wo, wi) = (w + F_c(cos_o) (1 - w)) / (w + F_c(cos_i) (1 - w))."""
    model = MODELS["gltf-clearcoat"]
    params = as_jax({"base_color": np.zeros(3), "metallic": 1.0, "roughness": 0.6,
                     "clearcoat": 1.0, "clearcoat_roughness": 0.6})  # fmt: skip
    rng = np.random.default_rng(6)
    wi, wo = random_directions(rng, 3000), random_directions(rng, 3000)
    forward = np.asarray(model.eval(params, wi, wo))
    backward = np.asarray(model.eval(params, wo, wi))
    w = (1.0 - np.linalg.norm(wi + wo, axis=1) / 2.0) ** 5
    predicted = (w + coat_fresnel_np(wo[:, 2]) * (1 - w)) / (
        w + coat_fresnel_np(wi[:, 2]) * (1 - w)
    )
    keep = backward[:, 0] > 1e-12
    assert keep.mean() > 0.99
    np.testing.assert_allclose(forward[keep, 0] / backward[keep, 0], predicted[keep], rtol=1e-9)
    assert np.all(forward[:, 0] == forward[:, 2])
    # the asymmetry is large where the cosines differ, and absent where they are equal
    assert np.max(np.abs(predicted - 1.0)) > 1.0
    same_cos = np.stack([-wi[:, 1], wi[:, 0], wi[:, 2]], axis=1)  # wi turned by 90 degrees
    np.testing.assert_allclose(
        model.eval(params, wi, same_cos), model.eval(params, same_cos, wi), rtol=1e-12
    )


def test_gltf_clearcoat_view_side_albedo_bounded_light_side_not():
    """The specification's N.V coat Fresnel makes the view-side albedo a convex mix of two
    albedos <= 1 (tested above), not the light-side one: a white metal (roughness 0.55) under
    a full coat (clearcoat_roughness 0.3) lit at 89 degrees reflects more than it receives."""
    model = MODELS["gltf-clearcoat"]
    params = {"base_color": np.ones(3), "metallic": np.asarray(1.0),
              "roughness": np.asarray(0.55), "clearcoat": np.asarray(1.0),
              "clearcoat_roughness": np.asarray(0.3)}  # fmt: skip
    assert model.is_physically_plausible(params)
    grazing = np.radians(89.0)
    coarse = {"n_theta": 300, "n_phi": 600}
    assert np.all(directional_albedo(model, params, grazing, view_side=True, **coarse) <= 1.0)
    assert np.all(directional_albedo(model, params, grazing, **coarse) > 1.08)


EXTREMES = {
    "kd": [0.0, 1.0],
    "ks": [0.0, 1.0],
    "exponent": [1.0, 1e3, 1e6],
    "roughness": [1e-4, 0.05, 1.0],
    "f0": [0.0, 1.0],
    "f82": [0.0, 1.0],
    "base_color": [0.0, 1.0],
    "metallic": [0.0, 1.0],
    "coat": [0.0, 1.0],
    "coat_roughness": [1e-4, 0.05, 1.0],
    "clearcoat": [0.0, 1.0],
    "clearcoat_roughness": [0.0, 0.05, 1.0],
}


def extreme_directions(dtype) -> tuple[np.ndarray, np.ndarray]:
    """Pairs at the mirror configuration, at normal incidence and within 1e-7 of the horizon."""
    eps = 1e-7
    grazing = np.array([np.sqrt(1 - eps**2), 0.0, eps])
    dirs = [
        (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])),
        (grazing, grazing * np.array([-1, -1, 1])),  # mirror pair at grazing
        (grazing, grazing),  # retro-reflection at grazing
        (grazing, np.array([0.0, 0.0, 1.0])),
        (np.array([0.6, 0.0, 0.8]), np.array([-0.6, 0.0, 0.8])),
        (np.array([0.6, 0.0, 0.8]), np.array([0.0, 0.8, 0.6])),
        (grazing, np.array([0.0, np.sqrt(1 - eps**2), eps])),
    ]
    wi = np.array([d[0] for d in dirs], dtype=dtype)
    wo = np.array([d[1] for d in dirs], dtype=dtype)
    return wi, wo


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_extremes_finite_values_and_gradients(name, dtype):
    model = MODELS[name]
    wi, wo = extreme_directions(dtype)
    grids = [EXTREMES[p.name] for p in model.parameters]

    def total(params):
        return jnp.sum(model.eval(params, jnp.asarray(wi), jnp.asarray(wo)))

    value_and_grad = jax.jit(jax.value_and_grad(total))
    for combo in itertools.product(*grids):
        params = {
            p.name: jnp.full(p.shape, v, dtype=dtype)
            for p, v in zip(model.parameters, combo, strict=True)
        }
        values = model.eval(params, jnp.asarray(wi), jnp.asarray(wo))
        assert values.dtype == dtype
        assert np.all(np.isfinite(np.asarray(values))), combo
        _, grads = value_and_grad(params)
        for pname, g in grads.items():
            assert np.all(np.isfinite(np.asarray(g))), (combo, pname)


def test_lambert_closed_form():
    kd = np.array([0.3, 0.6, 0.9])
    value = MODELS["lambert"].eval(
        as_jax({"kd": kd}), jnp.array([0.6, 0, 0.8]), jnp.array([0, 0.0, 1])
    )
    np.testing.assert_allclose(value, kd / np.pi, rtol=1e-12)


def test_phong_closed_form():
    model = MODELS["phong"]
    kd, ks, n = np.array([0.1, 0.2, 0.3]), np.array([0.5, 0.4, 0.3]), 20.0
    params = as_jax({"kd": kd, "ks": ks, "exponent": n})
    wi = jnp.array([0.6, 0.0, 0.8])
    at_mirror = model.eval(params, wi, jnp.array([-0.6, 0.0, 0.8]))
    np.testing.assert_allclose(at_mirror, kd / np.pi + ks * (n + 2) / (2 * np.pi), rtol=1e-12)
    # wo = normal: r . wo = cos(theta_i) = 0.8
    at_normal = model.eval(params, wi, jnp.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(
        at_normal, kd / np.pi + ks * (n + 2) / (2 * np.pi) * 0.8**n, rtol=1e-12
    )


def test_blinn_phong_closed_form():
    model = MODELS["blinn-phong"]
    kd, ks, n = np.array([0.1, 0.2, 0.3]), np.array([0.5, 0.4, 0.3]), 50.0
    params = as_jax({"kd": kd, "ks": ks, "exponent": n})
    value = model.eval(params, jnp.array([0.6, 0.0, 0.8]), jnp.array([0.0, 0.0, 1.0]))
    cos_h = 1.8 / np.sqrt(0.6**2 + 1.8**2)  # h = normalize((0.6, 0, 1.8))
    np.testing.assert_allclose(
        value, kd / np.pi + ks * (n + 8) / (8 * np.pi) * cos_h**n, rtol=1e-12
    )


def test_torrance_sparrow_closed_form():
    model = MODELS["torrance-sparrow"]
    kd, ks, m, f0 = np.array([0.1, 0.2, 0.3]), np.array([0.5, 0.4, 0.3]), 0.3, 0.2
    params = as_jax({"kd": kd, "ks": ks, "roughness": m, "f0": f0})
    # Normal incidence and view: h = n, D = 1/(pi m^2), G = 1, F = f0.
    value = model.eval(params, jnp.array([0.0, 0.0, 1.0]), jnp.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(value, kd / np.pi + ks * f0 / (4 * np.pi * m**2), rtol=1e-12)
    # Mirror pair at 36.87 degrees: h = n, wo.h = 0.8, G = min(1, 2) = 1.
    value = model.eval(params, jnp.array([0.6, 0.0, 0.8]), jnp.array([-0.6, 0.0, 0.8]))
    fresnel = f0 + (1 - f0) * 0.2**5
    expected = kd / np.pi + ks * fresnel / (np.pi * m**2) / (4 * 0.8 * 0.8)
    np.testing.assert_allclose(value, expected, rtol=1e-12)
    # Off-specular with masking: wi grazing-ish, wo normal -> check Beckmann and G by hand.
    wi = np.array([np.sin(1.2), 0.0, np.cos(1.2)])
    wo = np.array([0.0, 0.0, 1.0])
    h = (wi + wo) / np.linalg.norm(wi + wo)
    c, wo_h = h[2], h @ wo
    d = np.exp(-(1 - c**2) / (c**2 * m**2)) / (np.pi * m**2 * c**4)
    g = min(1.0, 2 * c * wo[2] / wo_h, 2 * c * wi[2] / wo_h)
    fresnel = f0 + (1 - f0) * (1 - wo_h) ** 5
    expected = kd / np.pi + ks * d * g * fresnel / (4 * wi[2] * wo[2])
    np.testing.assert_allclose(
        model.eval(params, jnp.asarray(wi), jnp.asarray(wo)), expected, rtol=1e-12
    )


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_batch_shapes(name):
    model = MODELS[name]
    params = as_jax(model.default_params())
    rng = np.random.default_rng(4)
    wi = random_directions(rng, 24).reshape(2, 3, 4, 3)
    wo = random_directions(rng, 24).reshape(2, 3, 4, 3)
    assert model.eval(params, wi, wo).shape == (2, 3, 4, 3)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_validate_rejects_impossible_parameters(name):
    model = MODELS[name]
    good = model.default_params()
    assert set(model.validate(good)) == set(model.parameter_names)
    bad_values = {"kd": -0.1, "ks": np.nan, "exponent": 0.5, "roughness": 0.0, "f0": 1.5, "f82": 1.5,
                  "base_color": 1.5, "metallic": -0.1, "coat": -0.1,
                  "coat_roughness": 0.0, "clearcoat": 1.5,
                  "clearcoat_roughness": -0.1}  # fmt: skip
    for p in model.parameters:
        with pytest.raises(InvalidParameterError, match=p.name):
            closed = p.name == "roughness" and not p.lower_open  # glTF: roughness 0 is valid
            model.validate({**good, p.name: -0.1 if closed else bad_values[p.name]})
    with pytest.raises(InvalidParameterError, match="missing"):
        model.validate({k: v for k, v in good.items() if k != model.parameter_names[0]})
    with pytest.raises(InvalidParameterError, match="no parameter"):
        model.validate({**good, "sheen": 1.0})


def test_registry_names_and_errors():
    assert MODEL_NAMES[:4] == ["lambert", "phong", "blinn-phong", "torrance-sparrow"]
    assert {"ggx", "gltf", "ggx-two-lobe"} <= set(MODEL_NAMES)
    assert [m.name for m in parse_model_list("phong, torrance-sparrow")] == [
        "phong",
        "torrance-sparrow",
    ]
    with pytest.raises(UnknownNameError, match="choose from lambert, phong"):
        get_model("cook")
    with pytest.raises(UnknownNameError):
        parse_model_list(" , ")


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_evaluate_is_eval_in_float64_as_numpy(name):
    model = MODELS[name]
    rng = np.random.default_rng(5)
    params = random_params(model, rng)
    wi, wo = (
        random_directions(rng, 64).reshape(8, 8, 3),
        random_directions(rng, 64).reshape(8, 8, 3),
    )
    value = model.evaluate(params, wi, wo)
    assert isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (8, 8, 3)
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}
        expected = np.asarray(model.eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    assert np.allclose(value, expected, rtol=1e-13, atol=0)
