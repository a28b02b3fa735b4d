"""Finite values and gradients at the extremes, for every registered model, float32 and float64.

Tested bounds (the README's claim, widened): every parameter combination of `EXTREMES`
(kd, ks in {0, 1}; exponent 1 to 1e6; roughness 1e-4 to 1; f0, f82 in {0, 1}) at direction pairs
from exactly on the horizon, 1e-12 rad above it (below the models' cosine floor of 1e-9) and
1e-7 rad (the README's claim) up to normal incidence (`ELEVATIONS`): mirror, retro-reflection,
normal/grazing, crossed and near-mirror pairs, plus seeded random pairs near the horizon. Values, parameter gradients and direction gradients (w.r.t. wi and wo) must
all be finite. Issue 16: float32 Torrance-Sparrow with roughness 1e-4 at mirror pairs 1e-6 rad
above the horizon gave ``jax.grad`` w.r.t. wi of ``[nan nan -inf]``.
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS

EXTREMES = {
    "kd": [0.0, 1.0],
    "ks": [0.0, 1.0],
    "exponent": [1.0, 1e3, 1e6],
    "roughness": [1e-4, 1e-3, 0.05, 1.0],
    "f0": [0.0, 1.0],
    "f82": [0.0, 1.0],
    "base_color": [0.0, 1.0],
    "metallic": [0.0, 1.0],
    "coat": [0.0, 1.0],
    "coat_roughness": [1e-4, 0.05, 1.0],
    "clearcoat": [0.0, 1.0],
    "clearcoat_roughness": [0.0, 1e-3, 1.0],
}
ELEVATIONS = (0.0, 1e-12, 1e-10, 1e-9, 1e-8, 1e-7, 3e-7, 1e-6, 1e-5, 1e-3, 0.1, 0.7, math.pi / 2)
"""Elevations above the horizon (rad) of the grazing direction of each pair."""
AZIMUTHS = 6


@pytest.fixture(autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def _direction(elevation: float, azimuth: float) -> np.ndarray:
    c = math.cos(elevation)
    return np.array([c * math.cos(azimuth), c * math.sin(azimuth), math.sin(elevation)])


def extreme_pairs() -> tuple[np.ndarray, np.ndarray]:
    """(wi, wo) float64 (N, 3): every configuration at every elevation and a few azimuths."""
    normal = np.array([0.0, 0.0, 1.0])
    pairs = []
    for e, k in itertools.product(ELEVATIONS, range(AZIMUTHS)):
        phi = 2 * math.pi * k / AZIMUTHS + 0.1
        w = _direction(e, phi)
        pairs += [
            (w, w * np.array([-1.0, -1.0, 1.0])),  # mirror
            (w, w),  # retro-reflection
            (w, normal),
            (normal, w),
            (w, _direction(e, phi + math.pi / 2)),  # crossed, both grazing
        ]
        for delta in (1e-6, 1e-3):  # near-mirror: the lobe's steep flank
            pairs.append((w, _direction(e + delta, phi + math.pi + delta)))
    rng = np.random.default_rng(16)  # random pairs, elevations log-uniform in [1e-12, 1]
    for _ in range(64):
        e_i, e_o = 10.0 ** rng.uniform(-12, 0, 2)
        phi = rng.uniform(0, 2 * math.pi)
        turn = math.pi + rng.choice([0.0, 1e-6, 1e-3, 0.5]) * rng.choice([-1, 1])
        pairs.append((_direction(e_i, phi), _direction(e_o, phi + turn)))
    wi, wo = (np.array(side) for side in zip(*pairs, strict=True))
    return wi, wo


def parameter_grid(model, dtype):
    for combo in itertools.product(*(EXTREMES[p.name] for p in model.parameters)):
        yield (
            combo,
            {
                p.name: jnp.full(p.shape, v, dtype=dtype)
                for p, v in zip(model.parameters, combo, strict=True)
            },
        )


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("name", list(MODELS))
def test_model_extremes_values_and_all_gradients_finite(name, dtype):
    model = MODELS[name]
    wi64, wo64 = extreme_pairs()
    wi, wo = jnp.asarray(wi64, dtype=dtype), jnp.asarray(wo64, dtype=dtype)

    def total(params, a, b):
        return jnp.sum(model.eval(params, a, b))

    evaluate = jax.jit(model.eval)
    value_and_grads = jax.jit(jax.value_and_grad(total, argnums=(0, 1, 2)))
    for combo, params in parameter_grid(model, dtype):
        values = np.asarray(evaluate(params, wi, wo))
        assert values.dtype == dtype
        bad = ~np.all(np.isfinite(values), axis=1)
        assert not bad.any(), (combo, "value", wi64[bad][:3], wo64[bad][:3])
        _, (g_params, g_wi, g_wo) = value_and_grads(params, wi, wo)
        for pname, g in g_params.items():
            assert np.all(np.isfinite(np.asarray(g))), (combo, pname)
        for side, g in (("wi", g_wi), ("wo", g_wo)):
            bad = ~np.all(np.isfinite(np.asarray(g)), axis=1)
            assert not bad.any(), (combo, side, wi64[bad][:3], wo64[bad][:3])


@pytest.mark.parametrize("roughness", [1e-4, 1e-3, 1e-2])
@pytest.mark.parametrize("elevation", [1e-7, 1e-6, 1e-4])
def test_torrance_sparrow_float32_mirror_gradient_matches_closed_form(roughness, elevation):
    """At a mirror pair h = n: G = 1, D = 1/(pi m^2), F = 1 (f0 = 1), so f_r = D / (4 cos_i
    cos_o) and d f_r / d wi_z = -f_r / cos_i (wi_z enters only through cos_i there)."""
    model = MODELS["torrance-sparrow"]
    w = _direction(elevation, 0.3)
    wi = jnp.asarray(w, dtype=jnp.float32)
    wo = jnp.asarray(w * np.array([-1.0, -1.0, 1.0]), dtype=jnp.float32)
    params = {
        "kd": jnp.zeros(3, jnp.float32),
        "ks": jnp.ones(3, jnp.float32),
        "roughness": jnp.float32(roughness),
        "f0": jnp.float32(1.0),
    }
    grad = jax.grad(lambda a: model.eval(params, a, wo)[0])(wi)
    cos = float(np.float32(math.sin(elevation)))
    value = 1.0 / (math.pi * roughness**2) / (4.0 * cos * cos)
    assert np.all(np.isfinite(np.asarray(grad)))
    np.testing.assert_allclose(float(grad[2]), -value / cos, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(grad[:2]), 0.0, atol=1e-6 * value / cos)
