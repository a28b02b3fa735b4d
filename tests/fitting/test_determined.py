"""Fits whose data do not determine Schlick's ks / f0 split: the record says so, reports ks f0
(what the data determine) and takes the plausible point of the ridge (`fitting.determined`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS
from brdf.samples import Samples
from fitting import fit

TRUTH = {"kd": (0.5, 0.2, 0.1), "ks": (0.8, 0.8, 0.8), "roughness": 0.2, "f0": (0.04, 0.04, 0.04)}


def _samples(max_theta_deg: float, noise: float, n: int = 4000, seed: int = 1) -> Samples:
    """ggx samples with both directions within `max_theta_deg` of the normal, half of them
    near the mirror direction, with multiplicative Gaussian noise."""
    rng = np.random.default_rng(seed)

    def directions(count):
        theta = np.radians(max_theta_deg) * np.sqrt(rng.uniform(size=count))
        phi = rng.uniform(0, 2 * np.pi, count)
        return np.stack(
            [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1
        )

    wi, wo = directions(n), directions(n)
    wo[: n // 2] = wi[: n // 2] * np.array([-1.0, -1.0, 1.0])  # mirror pairs: the lobe
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in TRUTH.items()}
        values = np.asarray(MODELS["ggx"].eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    values = values * (1.0 + noise * rng.standard_normal(values.shape))
    return Samples(wi, wo, values, np.full(n, 1.0 / n), {"material": "no-grazing"})


@pytest.mark.parametrize("model", ["ggx", "torrance-sparrow"])
def test_an_undetermined_split_is_said_and_taken_at_the_plausible_point(model):
    result = fit(model, _samples(25.0, 0.01), restarts=0)
    assert result.status == "converged"
    assert "f0 not determined by the data" in result.message
    assert "specular reflectance at normal incidence" in result.message
    np.testing.assert_allclose(result.params["f0"], 0.04)
    reflectance = np.asarray(result.params["ks"]) * np.asarray(result.params["f0"])
    if model == "ggx":  # the model's own data: ks f0 recovered (0.8 x 0.04)
        np.testing.assert_allclose(reflectance, 0.032, rtol=0.03)
    assert np.all(np.asarray(result.params["ks"]) <= 1.0)


def test_a_determined_split_is_left_as_fitted():
    """Grazing pairs determine f0: no note, the truth recovered."""
    result = fit("ggx", _samples(85.0, 0.0), restarts=0)
    assert "not determined" not in result.message
    np.testing.assert_allclose(result.params["f0"], TRUTH["f0"], rtol=1e-4)
    np.testing.assert_allclose(result.params["ks"], TRUTH["ks"], rtol=1e-4)
