"""The catalog of stand-in materials."""

from __future__ import annotations

import json

import numpy as np
import pytest

from brdf.errors import UnknownNameError
from scenes.catalog import CATALOG, FAMILIES, get_material
from scenes.mitsuba.gonio import eval_bsdf, sample_pairs


def test_catalog_size_and_families():
    assert len(CATALOG) >= 12
    assert {m.family for m in CATALOG.values()} == set(FAMILIES)
    for name, material in CATALOG.items():
        assert material.name == name and material.description
        assert material.family in FAMILIES


def test_catalog_merl_names_and_chrome_roughness():
    for name in ("chrome", "gold-metallic-paint", "blue-acrylic", "red-fabric"):
        assert name in CATALOG
    chrome = get_material("chrome").bsdf
    assert chrome["type"] == "roughconductor" and chrome["alpha"] <= 0.01
    for metal in ("gold", "nickel", "aluminium", "copper"):
        assert get_material(metal).bsdf["type"] == "roughconductor"


def test_catalog_paints_have_two_lobes():
    for material in CATALOG.values():
        if material.family == "paint":
            bsdf = material.bsdf
            two = bsdf["type"] == "blendbsdf" or bsdf.get("clearcoat", 0) > 0
            assert two, material.name


def test_catalog_dicts_frozen_and_json():
    material = get_material("white-diffuse")
    with pytest.raises(TypeError):
        material.bsdf["type"] = "plastic"
    plain = material.to_dict()
    plain["type"] = "plastic"
    assert get_material("white-diffuse").bsdf["type"] == "diffuse"
    for m in CATALOG.values():
        assert json.loads(json.dumps(m.to_dict())) == m.to_dict()


def test_get_material_unknown_lists_names():
    with pytest.raises(UnknownNameError, match="unknown material 'velvet'.*chrome.*white-diffuse"):
        get_material("velvet")


@pytest.mark.parametrize("name", list(CATALOG))
def test_catalog_material_loads_and_synthesises(name):
    wi, wo = sample_pairs(2000, strategy="stratified", seed=1)
    values = eval_bsdf(name, wi, wo)
    assert values.shape == (2000, 3)
    assert np.all(np.isfinite(values)) and np.all(values >= 0)
    assert np.mean(values) > 1e-4
    # reciprocal: also checks that the cosine Mitsuba includes is divided out correctly
    keep = (wi[:, 2] > 0.05) & (wo[:, 2] > 0.05)
    back = eval_bsdf(name, wo, wi)
    assert np.allclose(values[keep], back[keep], rtol=1e-4, atol=1e-6)
