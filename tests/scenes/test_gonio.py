"""The virtual gonioreflectometer (Mitsuba llvm_ad_rgb) and the data sources built on it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from brdf.errors import DataFormatError, InvalidParameterError, UnknownNameError
from brdf.inputs import InputWarning
from brdf.merl import (
    MERL_SHAPE,
    MERLTable,
    directions_from_half_diff,
    grid_directions,
    half_diff_angles,
    lookup,
    merl_indices,
    write_merl,
)
from brdf.samples import Samples, write_samples
from scenes.mitsuba.gonio import (
    eval_bsdf,
    measure_merl,
    measure_samples,
    resolve_bsdf,
    sample_pairs,
)
from scenes.sources import load_data, load_reflectance, load_table

CONDUCTOR = {"type": "roughconductor", "material": "Au", "alpha": 0.2, "distribution": "ggx"}


def diffuse(rho: float) -> dict:
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [rho, rho, rho]}}


def random_pairs(n: int, seed: int, min_cos: float = 0.0):
    wi, wo = sample_pairs(4 * n, seed=seed)
    keep = (wi[:, 2] > min_cos) & (wo[:, 2] > min_cos)
    return wi[keep][:n], wo[keep][:n]


@pytest.fixture(scope="module")
def conductor_table():
    return measure_merl(CONDUCTOR)


def test_measure_merl_diffuse_is_rho_over_pi():
    rho = 0.37
    table = measure_merl(diffuse(rho))
    wi, wo = grid_directions("centre")
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    valid = np.all(np.isfinite(table.values), axis=-1)
    assert np.array_equal(valid, above)  # missing exactly where a direction is below
    assert np.max(np.abs(table.values[valid] - rho / math.pi)) < 1e-6
    assert table.metadata["bin_position"] == "centre"
    assert table.metadata["bsdf"]["type"] == "diffuse"


def test_measure_merl_conductor_cells_are_eval_at_their_pairs(conductor_table):
    wi, wo = random_pairs(2000, seed=4, min_cos=0.05)
    i, j, k = merl_indices(wi, wo)
    grid_wi, grid_wo = grid_directions("centre")
    direct_at_cell = eval_bsdf(CONDUCTOR, grid_wi[i, j, k], grid_wo[i, j, k])
    looked_up = lookup(conductor_table, wi, wo)
    ok = np.all(np.isfinite(looked_up), axis=1)
    assert ok.mean() > 0.9
    assert np.allclose(looked_up[ok], direct_at_cell[ok], rtol=1e-12, atol=0)


def test_measure_merl_conductor_within_nearest_bin_error(conductor_table):
    """|lookup - eval| at random pairs is bounded by the spread of eval over the cell."""
    wi, wo = random_pairs(1500, seed=9, min_cos=0.1)
    i, j, k = merl_indices(wi, wo)
    theta_h_edges = (np.arange(91) / 90) ** 2 * math.pi / 2
    theta_d_edges = np.arange(91) / 90 * math.pi / 2
    phi_d_edges = np.arange(181) / 180 * math.pi
    corners = []
    for a in (i, i + 1):
        for b in (j, j + 1):
            for c in (k, k + 1):
                cwi, cwo = directions_from_half_diff(
                    theta_h_edges[a], theta_d_edges[b], phi_d_edges[c]
                )
                corners.append(eval_bsdf(CONDUCTOR, cwi, cwo))
    corners = np.stack(corners)  # (8, N, 3)
    keep = np.all(np.isfinite(corners), axis=(0, 2))
    spread = np.max(corners, axis=0) - np.min(corners, axis=0)
    direct = eval_bsdf(CONDUCTOR, wi, wo)
    looked_up = lookup(conductor_table, wi, wo)
    error = np.abs(looked_up - direct)[keep]
    assert keep.mean() > 0.8
    assert np.all(error <= 1.01 * spread[keep] + 1e-5 * np.abs(direct[keep]))
    # and the bound is tight enough to mean something: a few percent typical error
    assert np.median(error / direct[keep]) < 0.05


def test_eval_bsdf_reciprocal_cosine_convention():
    wi, wo = random_pairs(500, seed=1, min_cos=0.05)
    forward = eval_bsdf(CONDUCTOR, wi, wo)
    assert np.allclose(forward, eval_bsdf(CONDUCTOR, wo, wi), rtol=1e-5)
    # dividing by the wrong cosine would break reciprocity by cos_i / cos_o
    assert np.max(np.abs(wi[:, 2] / wo[:, 2] - 1)) > 0.5


def test_eval_bsdf_compiles_one_kernel_for_any_count_and_address():
    """Dr.Jit compiles a kernel per alignment and size literal it sees; the measurement's
    chunks (every count of cells above the horizon, numpy's addresses) must share one."""
    import drjit as dr

    wi, wo = random_pairs(900, seed=5)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # empties it
        for count in (900, 641, 333, 899):
            assert np.all(np.isfinite(eval_bsdf(CONDUCTOR, wi[:count], wo[:count])))
        kernels = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert [k["size"] for k in kernels] == [900, 641, 333, 899]
    assert len({k["hash"] for k in kernels}) == 1


def test_eval_bsdf_accepts_every_spec_form(tmp_path):
    wi, wo = random_pairs(100, seed=2)
    path = tmp_path / "gold.json"
    path.write_text(json.dumps(CONDUCTOR))
    from_dict = eval_bsdf(CONDUCTOR, wi, wo)
    assert np.array_equal(eval_bsdf(json.dumps(CONDUCTOR), wi, wo), from_dict)
    assert np.array_equal(eval_bsdf(str(path), wi, wo), from_dict)
    assert resolve_bsdf(str(path))[0] == "gold"
    assert resolve_bsdf("chrome")[0] == "chrome"
    below = np.array([[0.0, 0.6, -0.8]])
    assert np.all(np.isnan(eval_bsdf("white-diffuse", below, wo[:1])))


@pytest.mark.parametrize(
    ("spec", "error", "message"),
    [
        ("no-such-material", UnknownNameError, "unknown material 'no-such-material'.*chrome"),
        ('{"type": "diffuse",', InvalidParameterError, "malformed JSON"),
        ('{"reflectance": 0.5}', InvalidParameterError, "needs a 'type' key"),
        ('{"type": "no-such-plugin"}', InvalidParameterError, "Mitsuba cannot load"),
        ('{"type": "sphere"}', InvalidParameterError, "not a BSDF"),
        ("missing.json", InvalidParameterError, "no such BSDF JSON file"),
    ],
)
def test_resolve_bsdf_rejects_bad_spec(spec, error, message):
    with pytest.raises(error, match=message):
        resolve_bsdf(spec)


def test_measure_samples_realism_seeded_and_recorded():
    kwargs = dict(noise=0.1, missing_fraction=0.2, clamp=0.3, seed=5)
    a = measure_samples(diffuse(0.9), 1000, **kwargs)
    b = measure_samples(diffuse(0.9), 1000, **kwargs)
    c = measure_samples(diffuse(0.9), 1000, **{**kwargs, "seed": 6})
    assert np.array_equal(a.values, b.values, equal_nan=True)
    assert not np.array_equal(a.values, c.values, equal_nan=True)
    missing = ~np.all(np.isfinite(a.values), axis=1)
    assert missing.sum() == 200
    assert np.nanmax(a.values) == 0.3
    clean = a.values[~missing & np.all(a.values < 0.3, axis=1)]
    ratio = clean / (0.9 / math.pi)
    assert 0.05 < np.std(np.log(ratio)) < 0.15
    for key, value in kwargs.items():
        assert a.metadata[key] == value
    assert a.metadata["strategy"] == "uniform" and a.metadata["n_samples"] == 1000


def test_measure_merl_realism_recorded_and_representable(tmp_path):
    table = measure_merl("red-plastic", bin_position="edge", noise=0.05, missing_fraction=0.1,
                         clamp=50.0, seed=3)  # fmt: skip
    for key, value in dict(bin_position="edge", noise=0.05, missing_fraction=0.1, clamp=50.0,
                           seed=3, material="red-plastic").items():  # fmt: skip
        assert table.metadata[key] == value
    assert np.nanmax(table.values) <= 50.0
    path = tmp_path / "red.binary"
    write_merl(table, path)
    name, samples = load_reflectance(str(path), bin_position="edge", stride=2)
    assert name == "red-plastic"
    assert np.array_equal(samples.values, table.values[::2, ::2, ::2].reshape(-1, 3),
                          equal_nan=True)  # fmt: skip
    assert samples.metadata["noise"] == 0.05


@pytest.mark.parametrize("strategy", ["uniform", "stratified"])
def test_sample_pairs_cover_hemisphere_pairs(strategy):
    n = 4096
    wi, wo = sample_pairs(n, strategy=strategy, seed=0)
    assert np.allclose(np.linalg.norm(wi, axis=1), 1) and np.allclose(np.linalg.norm(wo, axis=1), 1)
    assert np.all(wi[:, 2] > 0) and np.all(wo[:, 2] > 0)
    # uniform in solid angle: cos theta is uniform on (0, 1]
    assert abs(np.mean(wi[:, 2]) - 0.5) < 0.02 and abs(np.mean(wo[:, 2]) - 0.5) < 0.02
    strata = np.floor((1 - wi[:, 2]) * n).astype(int)
    if strategy == "stratified":
        assert np.array_equal(np.sort(strata), np.arange(n))
    else:
        assert len(np.unique(strata)) < n
    samples = measure_samples("white-diffuse", n, strategy=strategy, seed=0)
    assert samples.weights.sum() == pytest.approx(4 * math.pi**2)
    assert np.allclose(samples.values, 0.8 / math.pi, atol=1e-6)


def test_load_reflectance_sources(tmp_path):
    name, samples = load_reflectance("white-diffuse", stride=4)
    assert name == "white-diffuse" and len(samples) == 23 * 23 * 45
    assert np.allclose(samples.values[samples.valid], 0.8 / math.pi, atol=1e-6)
    scattered = measure_samples("chrome", 300, seed=1)
    path = tmp_path / "chrome.npz"
    write_samples(scattered, path)
    name, back = load_reflectance(str(path), stride=3)
    assert name == "chrome" and len(back) == 100
    assert back.weights.sum() == pytest.approx(scattered.weights.sum())
    assert load_table("white-diffuse").values.shape == (*MERL_SHAPE, 3)
    with pytest.raises(UnknownNameError, match="unknown material"):
        load_reflectance("gold-leaf")
    with pytest.raises(DataFormatError, match="no such file"):
        load_reflectance(str(tmp_path / "absent.binary"))
    with pytest.raises(InvalidParameterError, match="stride"):
        load_reflectance("chrome", stride=0)


def test_load_data_keeps_a_whole_table_as_it_is(tmp_path):
    name, table = load_data("white-diffuse")
    assert name == "white-diffuse" and isinstance(table, MERLTable)
    path = tmp_path / "white.binary"
    write_merl(table, path)
    _, read = load_data(str(path), bin_position="centre")  # the table's own position
    assert isinstance(read, MERLTable)
    assert np.array_equal(read.values, table.values, equal_nan=True)
    _, strided = load_data(str(path), stride=4)
    assert isinstance(strided, Samples) and len(strided) == 23 * 23 * 45
    with pytest.warns(InputWarning, match="read as 'edge'"):
        _, moved = load_data(str(path), bin_position="edge")
    assert isinstance(moved, Samples) and moved.metadata["bin_position"] == "edge"


def test_half_diff_angles_invert_directions_from_half_diff():
    rng = np.random.default_rng(0)
    th, td, pd = rng.uniform(0.01, 1.5, 200), rng.uniform(0.01, 1.5, 200), rng.uniform(0, 3, 200)
    wi, wo = directions_from_half_diff(th, td, pd)
    back_th, back_ph, back_td, back_pd = half_diff_angles(wi, wo)
    assert np.allclose(back_th, th) and np.allclose(back_td, td) and np.allclose(back_pd, pd)
    assert np.allclose(back_ph, 0.0)
