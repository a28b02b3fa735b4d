"""Parameter recovery: data made from each model, through the MERL writer and reader.

Default fit (ngan metric, 80 degree grazing cut-off, data-driven start + 2 seeded
restarts), every 3rd MERL cell per axis. The layered models: `test_recovery_layered`.
Tolerances: noiseless 0.5 %, 2 % multiplicative noise 3 %, relative; a parameter whose true
value is 0 (kd = 0) is checked absolutely (|estimate| <= 0.005 noiseless, <= 0.03 noisy, in albedo units).
"""

from __future__ import annotations

import numpy as np
import pytest
from recovery_tables import model_table, relative_errors

from brdf.merl import read_merl, write_merl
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
    "ggx-f82": [  # chromium-like (the F82 dip before grazing), and a dielectric
        {"kd": (0.0, 0.0, 0.0), "ks": (0.9, 0.9, 0.9), "roughness": 0.005,
         "f0": (0.55, 0.55, 0.57), "f82": (0.6, 0.6, 0.65)},
        {"kd": (0.5, 0.3, 0.2), "ks": (0.5, 0.5, 0.5), "roughness": 0.2,
         "f0": (0.04, 0.04, 0.04), "f82": (0.9, 0.9, 0.9)},
    ],
    "gltf": [
        {"base_color": (0.9, 0.6, 0.3), "metallic": 0.0, "roughness": 0.4},
        {"base_color": (1.0, 0.8, 0.4), "metallic": 1.0, "roughness": 0.22},
        {"base_color": (0.5, 0.4, 0.3), "metallic": 0.5, "roughness": 0.7},
    ],
}  # fmt: skip
PARAMS = [(name, i) for name, cases in CASES.items() for i in range(len(cases))]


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
