"""Parameter recovery of the layered models (ggx-two-lobe, gltf-clearcoat), whose joint
search is the costliest fit: through the MERL writer and reader, the default starts without
seeded restarts. Tolerances as `test_recovery`: noiseless 0.5 %, 2 % noise 3 %, relative."""

from __future__ import annotations

import numpy as np
import pytest
from recovery_tables import model_table, relative_errors

from brdf.merl import read_merl, write_merl
from fitting import fit

TWO_LOBE = {"kd": (0.05, 0.04, 0.02), "ks": (0.6, 0.4, 0.2), "roughness": 0.3,
            "f0": (1.0, 0.7, 0.3), "coat": 0.2, "coat_roughness": 0.03}  # fmt: skip
"""A gold-like metal under a sharp coat; f0's red channel on its upper bound."""
CLEARCOAT = {"base_color": (0.8, 0.1, 0.05), "metallic": 0.2, "roughness": 0.45,
             "clearcoat": 0.8, "clearcoat_roughness": 0.1}  # fmt: skip
"""A red paint under a glossy coat (alpha 0.2 base, 0.01 coat)."""


@pytest.mark.parametrize("noise,tolerance", [(0.0, 0.005), (0.02, 0.03)])
def test_recovery_ggx_two_lobe_through_merl_files(noise, tolerance, directions, tmp_path):
    """Every 4th cell per axis (23k rows: the search sees them all), the starts from the
    one-lobe ggx fit and the data-driven one; f0's red channel is on its bound."""
    path = tmp_path / "two-lobe.binary"
    write_merl(model_table("ggx-two-lobe", TWO_LOBE, directions, noise, seed=0), path)
    result = fit("ggx-two-lobe", read_merl(path).to_samples(stride=4), restarts=0)
    assert result.status == "converged", result.message
    for k, err in relative_errors(result, TWO_LOBE).items():
        assert np.all(err <= tolerance), f"{k}: true {TWO_LOBE[k]}, got {result.params[k]}"


def test_recovery_gltf_clearcoat_through_merl_files(directions, tmp_path):
    """A gltf-clearcoat table through the MERL writer and reader, every 6th cell per axis,
    the data-driven start only: noiseless to 0.5 %, 2 % noise to 3 %.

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
