"""Parameter recovery: data made from each model, through the MERL writer and reader.

Default fit (ngan metric, 80 degree grazing cut-off, data-driven start + 2 seeded
restarts; ggx-two-lobe also from its one-lobe ggx fit), every 3rd MERL cell per axis.
Tolerances: noiseless 0.5 %, 2 % multiplicative noise 3 %, relative; a parameter whose true
value is 0 (kd = 0) is checked absolutely (|estimate| <= 0.005 noiseless, <= 0.03 noisy, in albedo units).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS
from brdf.merl import MERLTable, grid_directions, read_merl, write_merl
from fitting import fit

STRIDE = 3
CASES = {
    "lambert": [{"kd": (0.0, 0.3, 0.9)}],
    "phong": [
        {"kd": (0.5, 0.3, 0.2), "ks": (0.04, 0.03, 0.02), "exponent": 2.0},
        {"kd": (0.0, 0.0, 0.0), "ks": (0.9, 0.8, 0.7), "exponent": 1e4},
        {"kd": (0.9, 0.6, 0.3), "ks": (0.5, 0.5, 0.5), "exponent": 100.0},
    ],
    "blinn-phong": [
        {"kd": (0.5, 0.3, 0.2), "ks": (0.04, 0.03, 0.02), "exponent": 2.0},
        {"kd": (0.0, 0.0, 0.0), "ks": (0.9, 0.8, 0.7), "exponent": 1e4},
        {"kd": (0.9, 0.6, 0.3), "ks": (0.5, 0.5, 0.5), "exponent": 100.0},
    ],
    "torrance-sparrow": [
        {"kd": (0.5, 0.3, 0.2), "ks": (0.04, 0.03, 0.02), "roughness": 0.7, "f0": 0.9},
        {"kd": (0.0, 0.0, 0.0), "ks": (0.9, 0.8, 0.7), "roughness": 0.01, "f0": 0.05},
        {"kd": (0.9, 0.6, 0.3), "ks": (0.5, 0.5, 0.5), "roughness": 0.2, "f0": 0.5},
    ],
    "ggx": [
        {"kd": (0.5, 0.3, 0.2), "ks": (0.2, 0.15, 0.1), "roughness": 0.5, "f0": (0.9, 0.5, 0.2)},
        {"kd": (0.0, 0.0, 0.0), "ks": (0.9, 0.8, 0.7), "roughness": 0.05, "f0": (1.0, 1.0, 1.0)},
        {"kd": (0.1, 0.1, 0.1), "ks": (0.9, 0.8, 0.7), "roughness": 1e-3, "f0": (1.0, 0.8, 0.3)},
        {"kd": (0.9, 0.6, 0.3), "ks": (0.5, 0.5, 0.5), "roughness": 0.2, "f0": (0.04, 0.04, 0.04)},
    ],
    "gltf": [
        {"base_color": (0.9, 0.6, 0.3), "metallic": 0.0, "roughness": 0.4},
        {"base_color": (1.0, 0.8, 0.4), "metallic": 1.0, "roughness": 0.22},
        {"base_color": (0.5, 0.4, 0.3), "metallic": 0.5, "roughness": 0.7},
    ],
    "ggx-two-lobe": [
        {"kd": (0.05, 0.04, 0.02), "ks": (0.6, 0.4, 0.2), "roughness": 0.3, "f0": (1.0, 0.7, 0.3),
         "coat": 0.2, "coat_roughness": 0.03},
    ],
}  # fmt: skip
PARAMS = [(name, i) for name, cases in CASES.items() for i in range(len(cases))]


@pytest.fixture(scope="module")
def directions():
    return grid_directions("centre")


def model_table(name, params, directions, noise, seed):
    wi, wo = directions
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}
        values = np.asarray(MODELS[name].eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    if noise:
        values = values * (1.0 + noise * np.random.default_rng(seed).standard_normal(values.shape))
    return MERLTable(np.maximum(values, 0.0), {"material": f"{name}-synthetic"})


def relative_errors(result, truth):
    errors = {}
    for k, true in truth.items():
        est, true = np.asarray(result.params[k]), np.asarray(true)
        errors[k] = np.where(
            true > 0, np.abs(est / np.where(true > 0, true, 1.0) - 1.0), np.abs(est)
        )
    return errors


@pytest.mark.parametrize(
    "noise,tolerance,zero_tolerance", [(0.0, 0.005, 0.005), (0.02, 0.03, 0.03)]
)
@pytest.mark.parametrize("name,case", PARAMS)
def test_recovery_through_merl_files(
    name, case, noise, tolerance, zero_tolerance, directions, tmp_path
):
    truth = CASES[name][case]
    path = tmp_path / "synthetic.binary"
    write_merl(model_table(name, truth, directions, noise, seed=case), path)
    result = fit(name, read_merl(path).to_samples(stride=STRIDE))
    assert result.status == "converged", result.message
    for k, err in relative_errors(result, truth).items():
        true = np.asarray(truth[k])
        limit = np.where(true > 0, tolerance, zero_tolerance)
        assert np.all(err <= limit), f"{name} {k}: true {truth[k]}, got {result.params[k]}"


@pytest.mark.slow
def test_recovery_full_resolution_blinn_phong(directions, tmp_path):
    truth = CASES["blinn-phong"][2]
    path = tmp_path / "full.binary"
    write_merl(model_table("blinn-phong", truth, directions, 0.02, seed=7), path)
    result = fit("blinn-phong", read_merl(path))
    assert result.status == "converged"
    assert result.extra["n_samples"] > 500_000
    for k, err in relative_errors(result, truth).items():
        assert np.all(err <= 0.03), k


CLEARCOAT = {"base_color": (0.8, 0.1, 0.05), "metallic": 0.2, "roughness": 0.45,
             "clearcoat": 0.8, "clearcoat_roughness": 0.1}  # fmt: skip
"""A red paint under a glossy coat (alpha 0.2 base, 0.01 coat)."""


def test_recovery_gltf_clearcoat_through_merl_files(directions, tmp_path):
    """A gltf-clearcoat table through the MERL writer and reader, every 6th cell per axis,
    the data-driven start only: noiseless to 0.5 %, 2 % noise to 3 %, as the cases above.

    The MERL grid folds phi_d into [0, pi), so a cell stores one of f(wi, wo) and f(wo, wi);
    the table is written and fitted at the same (wi, wo) per cell (`grid_directions`), so
    the non-reciprocal model is fitted on exactly the values it wrote."""
    for noise, tolerance in ((0.0, 0.005), (0.02, 0.03)):
        path = tmp_path / f"clearcoat-{noise}.binary"
        write_merl(model_table("gltf-clearcoat", CLEARCOAT, directions, noise, seed=3), path)
        result = fit("gltf-clearcoat", read_merl(path).to_samples(stride=6), restarts=0)
        assert result.status == "converged", result.message
        for k, err in relative_errors(result, CLEARCOAT).items():
            assert np.all(err <= tolerance), f"{k}: true {CLEARCOAT[k]}, got {result.params[k]}"
