"""The F82-tint Fresnel of `ggx-f82`: MaterialX's formula, its guarantees and its limits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS, f82_fresnel
from brdf.ggx_f82 import MU_BAR, NONNEGATIVE_F82


@pytest.fixture(autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def materialx_fresnel(f0, f82, mu):
    """``mx_fresnel_hoffman_schlick`` (F90 = 1, exponent 5), transcribed from MaterialX's
    ``mx_microfacet_specular.glsl``, unclamped."""
    cos_theta_factor = 1.0 / (MU_BAR * (1.0 - MU_BAR) ** 6)
    x = np.clip(mu, 0.0, 1.0)[:, None]
    a = (f0 + (1.0 - f0) * (1.0 - MU_BAR) ** 5) * (1.0 - f82) * cos_theta_factor
    return f0 + (1.0 - f0) * (1.0 - x) ** 5 - a * x * (1.0 - x) ** 6


MU = np.linspace(0.0, 1.0, 2001)
GRID = np.linspace(0.0, 1.0, 21)


def test_f82_fresnel_is_materialx_wherever_that_is_non_negative_and_in_0_1():
    """F <= 1 for every f0, f82 in [0, 1]; F >= 0; F equals MaterialX's value except where
    that is negative, which needs f82 < 25/49."""
    for f82 in GRID:
        f0 = GRID
        ours = np.asarray(f82_fresnel(jnp.asarray(f0), jnp.asarray(np.full(21, f82)), MU))
        theirs = materialx_fresnel(f0, f82, MU)
        assert np.all(ours >= 0.0) and np.all(ours <= 1.0 + 1e-15)
        np.testing.assert_allclose(ours, np.maximum(theirs, 0.0), rtol=1e-13, atol=1e-15)
        if f82 >= NONNEGATIVE_F82:
            assert np.all(theirs >= -1e-15), f82
    below = materialx_fresnel(np.zeros(1), NONNEGATIVE_F82 - 0.01, MU)
    assert below.min() < 0.0  # the bound is tight at f0 = 0
    assert materialx_fresnel(np.zeros(1), 0.0, MU).min() == pytest.approx(-0.12677, abs=1e-4)


def test_f82_fresnel_anchors():
    """F(1) = f0, F(0) = 1, F(mu_bar) = f82 S(mu_bar); f82 = 1 is Schlick."""
    f0, f82 = np.array([0.55, 0.55, 0.57]), np.array([0.6, 0.6, 0.65])
    mu = np.array([1.0, 0.0, MU_BAR])
    got = np.asarray(f82_fresnel(jnp.asarray(f0), jnp.asarray(f82), mu))
    schlick_bar = f0 + (1 - f0) * (1 - MU_BAR) ** 5
    np.testing.assert_allclose(got, [f0, np.ones(3), f82 * schlick_bar], rtol=1e-13)
    schlick = f0 + (1 - f0) * (1 - MU[:, None]) ** 5
    np.testing.assert_allclose(
        f82_fresnel(jnp.asarray(f0), jnp.ones(3), MU), schlick, rtol=1e-13, atol=1e-15
    )


def test_f82_fresnel_affine_in_f0_for_a_fixed_f82():
    """F = f0 A(mu) + B(mu) (the clamp inactive): the split variable projection can use."""
    f82 = jnp.full(3, 0.7)
    zero, one = (np.asarray(f82_fresnel(jnp.full(3, v), f82, MU)) for v in (0.0, 1.0))
    f0 = np.array([0.1, 0.5, 0.9])
    np.testing.assert_allclose(
        f82_fresnel(jnp.asarray(f0), f82, MU), f0 * one + (1 - f0) * zero, rtol=1e-12, atol=1e-14
    )


def test_ggx_f82_at_f82_one_is_ggx():
    rng = np.random.default_rng(36)
    wi, wo = rng.normal(size=(2, 500, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    p = {"kd": [0.1, 0.2, 0.3], "ks": [0.9, 0.8, 0.7], "roughness": 0.2, "f0": [0.9, 0.5, 0.04]}
    ggx = MODELS["ggx"].evaluate(MODELS["ggx"].validate(p), wi, wo)
    f82 = MODELS["ggx-f82"].evaluate(MODELS["ggx-f82"].validate({**p, "f82": 1.0}), wi, wo)
    np.testing.assert_allclose(f82, ggx, rtol=1e-13, atol=1e-15)


def test_ggx_f82_closed_form_at_a_mirror_pair():
    """wi = (0.6, 0, 0.8), wo its mirror: h = n, wo.h = 0.8, D = 1/(pi a^2),
    V = 0.5 / (2 c sqrt(c^2 (1 - a^2) + a^2)), c = 0.8."""
    model = MODELS["ggx-f82"]
    kd, ks, alpha = np.array([0.1, 0.2, 0.3]), np.array([0.5, 0.4, 0.3]), 0.3
    f0, f82 = np.array([0.55, 0.55, 0.57]), np.array([0.6, 0.6, 0.65])
    params = model.validate({"kd": kd, "ks": ks, "roughness": alpha, "f0": f0, "f82": f82})
    value = model.evaluate(params, np.array([0.6, 0.0, 0.8]), np.array([-0.6, 0.0, 0.8]))
    mu = 0.8
    s = f0 + (1 - f0) * (1 - mu) ** 5
    a = (f0 + (1 - f0) * (6 / 7) ** 5) * (1 - f82) / ((1 / 7) * (6 / 7) ** 6)
    fresnel = s - a * mu * (1 - mu) ** 6
    visibility = 0.5 / (2 * mu * np.sqrt(mu**2 * (1 - alpha**2) + alpha**2))
    expected = kd / np.pi + ks * fresnel * visibility / (np.pi * alpha**2)
    np.testing.assert_allclose(value, expected, rtol=1e-12)
