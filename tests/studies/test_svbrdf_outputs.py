"""Texels no light reaches: ``undetermined`` in the fit, filled from their neighbours in the
maps and textures written (never NaN)."""

from __future__ import annotations

import json

import numpy as np

from export.gltf_textures import write_textured_gltf
from fitting.texel_tiles import fit_texels
from fitting.texels import STATUSES, TexelOptions
from studies.svbrdf_outputs import fill_from_neighbours, texture_maps


def test_unreachable_texels_are_undetermined_and_filled_from_neighbours(tmp_path):
    rng = np.random.default_rng(0)
    size, per = 4, 8
    hole = [5, 6]
    texels = [t for t in range(size * size) if t not in hole]
    texel = np.repeat(texels, per)
    wi = rng.normal(size=(texel.size, 3))
    wi[:, 2] = np.abs(wi[:, 2]) + 0.3
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    kd = np.array([0.6, 0.4, 0.2])
    y = kd / np.pi * wi[:, 2:3] * np.ones((1, 3))
    maps = fit_texels("lambert", texel, wi, wi[::-1], y, np.ones(texel.size), size,
                      TexelOptions(compile="quick"))  # fmt: skip
    assert [STATUSES[s] for s in maps.status[hole]] == ["undetermined"] * 2
    assert np.all(np.isnan(maps.params["kd"][hole]))
    textures = texture_maps(maps)
    assert np.all(np.isfinite(textures["kd"]))
    np.testing.assert_allclose(textures["kd"].reshape(-1, 3), np.broadcast_to(kd, (16, 3)), 1e-9)
    gltf = {"base_color": textures["kd"], "metallic": np.zeros((4, 4, 1)),
            "roughness": np.full((4, 4, 1), 0.5)}  # fmt: skip
    path = write_textured_gltf(tmp_path / "a.gltf", "holes", "gltf", gltf)
    assert json.loads(path.read_text())["images"]


def test_fill_spreads_outwards_until_every_texel_is_known():
    values = np.zeros((3, 3, 1))
    values[0, 0] = 2.0
    known = np.zeros((3, 3), bool)
    known[0, 0] = True
    filled = fill_from_neighbours(values, known)
    assert np.all(filled == 2.0)
