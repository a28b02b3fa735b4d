"""Per-texel fits: the JAX features, recovery of every texel's parameters, statuses, the tile
API, sharding over simulated devices, and agreement with the whole-data engine fit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import get_model
from brdf.samples import Samples
from fitting import FitOptions, fit
from fitting.separable import SEPARABLE_FORMS
from fitting.texel_features import features
from fitting.texel_model import min_samples
from fitting.texel_tiles import assemble, fit_texels, make_tiles, tile_arrays
from fitting.texels import STATUSES, TexelOptions, Tile, fit_tile

ROOT = Path(__file__).resolve().parents[2]
TRUTH = {
    "lambert": {"kd": [0.5, 0.3, 0.2]},
    "blinn-phong": {"kd": [0.3, 0.2, 0.1], "ks": [0.2, 0.25, 0.3], "exponent": 40.0},
    "ggx": {"kd": [0.3, 0.2, 0.1], "ks": [0.5, 0.5, 0.5], "f0": [0.9, 0.6, 0.3], "roughness": 0.3},
    "gltf": {"base_color": [0.6, 0.3, 0.2], "metallic": 0.3, "roughness": 0.5},
}


def directions(n: int, seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.2
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def rendered(model: str, params: dict, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """f_r cos(theta_i) of the model at (wi, wo) (N, 3), float64."""
    m = get_model(model)
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v) for k, v in m.validate(params).items()}
        f = np.asarray(m.eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    return f * wi[:, 2:3]


@pytest.mark.parametrize("model", list(SEPARABLE_FORMS))
def test_jax_features_are_the_numpy_forms(model):
    wi, wo = directions(64, 1), directions(64, 2)
    expected = SEPARABLE_FORMS[model].features(wi, wo)
    with jax.enable_x64(True):
        got = features(model, jnp.asarray(wi), jnp.asarray(wo))
    assert set(got) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(np.asarray(got[name]), value, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("model", list(TRUTH))
def test_every_texel_recovers_its_parameters(model):
    texels, count = 8, 16
    wi = directions(texels * count, 3).reshape(texels, count, 3)
    wo = directions(texels * count, 4).reshape(texels, count, 3)
    y = np.stack([rendered(model, TRUTH[model], a, b) for a, b in zip(wi, wo, strict=True)])
    a = np.ones((texels, count))
    a[-1] = 0.0  # a texel no light reaches
    a[-2, max(min_samples(model) - 1, 1) :] = 0.0  # one with too few (Lambert: one is enough)
    out = fit_tile(model, Tile(wi, wo, y, a), TexelOptions(compile="quick"))
    truth = get_model(model).validate(TRUTH[model])
    for name, value in truth.items():
        np.testing.assert_allclose(
            out.params[name][:-2],
            np.broadcast_to(value, out.params[name][:-2].shape),
            rtol=2e-4,
            atol=2e-5,
        )
    few = "converged" if min_samples(model) == 1 else "too few samples"
    assert [STATUSES[s] for s in out.status[-2:]] == [few, "undetermined"]
    assert np.all(out.status[:-2] == 0) and np.all(out.count[:-2] == count)
    assert np.all(np.isfinite(out.stderr[next(iter(truth))][:-2]))


def test_normals_are_recovered_with_the_lobe():
    """A light stage's data: the camera near the zenith, the lights over the dome, each
    texel's normal tilted; the fit finds the normal and the lobe."""
    texels, count = 4, 16
    rng = np.random.default_rng(5)
    tilt = np.column_stack([rng.uniform(-0.3, 0.3, (texels, 2)), np.ones(texels)])
    normals = tilt / np.linalg.norm(tilt, axis=1, keepdims=True)
    wo = np.tile(np.array([0.05, -0.03, 1.0]) / np.linalg.norm([0.05, -0.03, 1.0]), (count, 1))
    wi = directions(count, 6)
    y = np.zeros((texels, count, 3))
    for k, n in enumerate(normals):
        s = np.array([1.0, 0.0, 0.0]) - n * n[0]
        frame = np.stack([s / np.linalg.norm(s), np.cross(n, s / np.linalg.norm(s)), n])
        local_i, local_o = wi @ frame.T, wo @ frame.T
        up = (local_i[:, 2:] > 0) & (local_o[:, 2:] > 0)
        y[k] = np.where(up, np.nan_to_num(rendered("gltf", TRUTH["gltf"], local_i, local_o)), 0.0)
    tile = Tile(
        np.broadcast_to(wi, (texels, count, 3)),
        np.broadcast_to(wo, (texels, count, 3)),
        y,
        np.ones((texels, count)),
    )
    out = fit_tile("gltf", tile, TexelOptions(normals=True, compile="quick"))
    angle = np.degrees(np.arccos(np.clip(np.sum(out.normal * normals, axis=1), -1.0, 1.0)))
    assert np.all(angle < 0.01), angle
    np.testing.assert_allclose(out.params["roughness"], 0.5, atol=1e-4)


def test_tiles_assemble_every_texel_and_pad_by_sample_count():
    texel = np.array([0, 0, 3, 3, 3, 5])
    tiles = make_tiles(texel, 9, TexelOptions(chunk=1))
    assert [t.texels.tolist() for t in tiles] == [[3], [0], [5]]  # most samples first
    assert tiles[0].rows.shape == (1, 8) and (tiles[0].rows >= 0).sum() == 3
    wi = np.tile([0.0, 0.0, 1.0], (6, 1))
    tile = tile_arrays(tiles[1], wi, wi, np.ones((6, 3)), np.ones(6))
    assert tile.a.tolist() == [[1, 1, 0, 0, 0, 0, 0, 0]]


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_uniform_material_per_texel_matches_the_whole_data_fit(noise):
    """The engine's fit of all samples together (`fitting.fit`) and the per-texel fits of a
    uniform material agree: noiseless, every texel finds what the whole fit finds; with 1 %
    noise, within its standard errors and, on average, closer still."""
    model, texels, count = "gltf", 16, 16
    wi, wo = directions(texels * count, 7), directions(texels * count, 8)
    y = rendered(model, TRUTH[model], wi, wo)
    y = y * (1 + noise * np.random.default_rng(9).normal(size=y.shape))
    texel = np.repeat(np.arange(texels), count)
    maps = fit_texels(
        model, texel, wi, wo, y, np.ones(texels * count), 4, TexelOptions(compile="quick")
    )
    samples = Samples(wi, wo, y / wi[:, 2:3], np.ones(len(wi)), {"material": "uniform"})
    whole = fit(model, samples, FitOptions(grazing_cutoff_deg=90.0, restarts=0))
    for name in ("base_color", "metallic", "roughness"):
        texel_values, whole_value = maps.params[name], np.asarray(whole.params[name])
        if noise == 0:
            np.testing.assert_allclose(
                texel_values, np.broadcast_to(whole_value, texel_values.shape), atol=1e-6
            )
        else:
            assert np.all(np.abs(texel_values - whole_value) < 5 * maps.stderr[name] + 1e-6), name
            assert np.all(np.abs(texel_values.mean(axis=0) - whole_value) < 0.02), name
    assert maps.status_counts()["converged"] == texels


def test_texels_shard_over_simulated_devices(tmp_path):
    script = tmp_path / "sharded.py"
    script.write_text(
        "import jax, numpy as np\n"
        "assert len(jax.devices()) == 4\n"
        "from fitting.texel_tiles import fit_texels\n"
        "from fitting.texels import TexelOptions\n"
        "rng = np.random.default_rng(0)\n"
        "wi = rng.normal(size=(400, 3)); wi[:, 2] = abs(wi[:, 2]) + .3\n"
        "wi /= np.linalg.norm(wi, axis=1, keepdims=True)\n"
        "y = 0.2 * wi[:, 2:3] * np.array([1.0, 0.5, 0.25])\n"
        "t = np.repeat(np.arange(25), 16)\n"
        "o = TexelOptions(compile='quick')\n"
        "one = fit_texels('lambert', t, wi, wi[::-1], y, np.ones(400), 5, o, devices=jax.devices()[:1])\n"
        "four = fit_texels('lambert', t, wi, wi[::-1], y, np.ones(400), 5, o)\n"
        "assert np.allclose(one.params['kd'], four.params['kd'], rtol=1e-12)\n"
        "print('ok', len(jax.devices()))\n"
    )
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
        "PYTHONPATH": str(ROOT),
    }
    run = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "ok 4" in run.stdout


def test_assemble_marks_texels_without_samples_undetermined():
    maps = assemble("lambert", 2, [], [])
    assert maps.status_counts()["undetermined"] == 4 and np.all(np.isnan(maps.params["kd"]))
