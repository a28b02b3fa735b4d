"""The metrics' arithmetic: the cube root the cbrt metric takes, against numpy's."""

from __future__ import annotations

import jax
import numpy as np

from fitting.metrics import CBRT_EPS, cube_root, metric_residual


def test_cube_root_matches_numpy_over_the_range_and_sign():
    x = np.concatenate([np.geomspace(1e-280, 1e300, 20001), -np.geomspace(1e-9, 1e9, 101), [0.0]])
    with jax.enable_x64(True):
        got = np.asarray(jax.jit(cube_root)(x))
        slope = np.asarray(jax.vmap(jax.grad(cube_root))(np.geomspace(1e-6, 1e6, 101)))
    expected = np.cbrt(x)
    assert np.all(np.abs(got - expected) <= 2e-15 * np.abs(expected)) and got[-1] == 0.0
    assert np.allclose(slope, np.geomspace(1e-6, 1e6, 101) ** (-2.0 / 3.0) / 3.0, rtol=1e-14)


def test_the_cbrt_residual_is_the_difference_of_cube_roots():
    rng = np.random.default_rng(0)
    measured, fitted = rng.random((3, 50)) * 5, rng.random((3, 50)) * 5
    cos_i, root_w = rng.random(50), rng.random(50)
    with jax.enable_x64(True):
        r = np.asarray(metric_residual("cbrt", measured, fitted, cos_i, root_w))
    expected = root_w * (np.cbrt(measured * cos_i + CBRT_EPS) - np.cbrt(fitted * cos_i + CBRT_EPS))
    assert np.allclose(r, expected, rtol=0, atol=1e-15)
