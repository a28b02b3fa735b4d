"""The MERL format: reference semantics, round trips, lookup, weights and bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from brdf.errors import DataFormatError, InvalidParameterError, OutputError
from brdf.merl import (
    BIN_POSITIONS,
    MERL_FILE_BYTES,
    MERL_SCALES,
    MERL_SHAPE,
    MERLTable,
    cell_weights,
    grid_directions,
    lookup,
    merl_indices,
    read_merl,
    representable,
    sidecar_path,
    write_merl,
)

SCALES = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])


def independent_read(path: Path) -> np.ndarray:
    """A MERL reader written straight from BRDFRead.cpp: (90, 90, 180, 3), NaN if negative."""
    dims = np.fromfile(path, dtype=np.int32, count=3)
    assert dims.tolist() == [90, 90, 180]
    raw = np.fromfile(path, dtype=np.float64, offset=12).reshape(3, 90 * 90 * 180)
    values = raw * SCALES[:, None]
    values[raw < 0] = np.nan
    return values.T.reshape(90, 90, 180, 3)


def reference_index(wi: np.ndarray, wo: np.ndarray) -> tuple[int, int, int]:
    """Scalar port of BRDFRead.cpp's std_coords_to_half_diff_coords + index functions."""

    def rotate(v, axis, angle):
        c, s = math.cos(angle), math.sin(angle)
        dot = sum(a * b for a, b in zip(axis, v, strict=True))
        cross = (
            axis[1] * v[2] - axis[2] * v[1],
            axis[2] * v[0] - axis[0] * v[2],
            axis[0] * v[1] - axis[1] * v[0],
        )
        return [v[i] * c + axis[i] * dot * (1 - c) + cross[i] * s for i in range(3)]

    half = [(a + b) / 2 for a, b in zip(wi, wo, strict=True)]
    norm = math.sqrt(sum(x * x for x in half))
    half = [x / norm for x in half]
    theta_half = math.acos(half[2])
    phi_half = math.atan2(half[1], half[0])
    tmp = rotate(list(wi), (0.0, 0.0, 1.0), -phi_half)
    diff = rotate(tmp, (0.0, 1.0, 0.0), -theta_half)
    theta_diff = math.acos(diff[2])
    phi_diff = math.atan2(diff[1], diff[0])
    if theta_half <= 0:
        i_th = 0
    else:
        i_th = min(max(int(math.sqrt(theta_half / (math.pi / 2) * 90 * 90)), 0), 89)
    i_td = min(max(int(theta_diff / (math.pi * 0.5) * 90), 0), 89)
    if phi_diff < 0:
        phi_diff += math.pi
    i_pd = min(max(int(phi_diff / math.pi * 360 / 2), 0), 179)
    return i_th, i_td, i_pd


def random_pairs(n: int, seed: int, min_cos: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(2):
        v = rng.normal(size=(4 * n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        v[:, 2] = np.abs(v[:, 2])
        out.append(v)
    keep = (out[0][:, 2] > min_cos) & (out[1][:, 2] > min_cos)
    return out[0][keep][:n], out[1][keep][:n]


@pytest.fixture(scope="module")
def stored() -> np.ndarray:
    """Stored (unscaled) payload: log-normal values, some exactly -1 (missing)."""
    rng = np.random.default_rng(7)
    raw = rng.lognormal(0.0, 2.0, size=(3, *MERL_SHAPE))
    raw[rng.random(raw.shape) < 0.01] = -1.0
    return raw


@pytest.fixture(scope="module")
def merl_file(tmp_path_factory, stored) -> Path:
    path = tmp_path_factory.mktemp("merl") / "synthetic.binary"
    with open(path, "wb") as f:
        f.write(np.array([90, 90, 180], dtype=np.int32).tobytes())
        f.write(stored.tobytes())
    return path


def test_read_merl_matches_independent_reader(merl_file, stored):
    table = read_merl(merl_file)
    expected = independent_read(merl_file)
    assert np.array_equal(table.values, expected, equal_nan=True)
    # the reference index: phi_d + theta_d * 180 + theta_h * 180 * 90, channel-major
    flat = stored.reshape(3, -1)
    for i, j, k in [(0, 0, 0), (3, 50, 17), (89, 89, 179), (45, 2, 90)]:
        for c in range(3):
            raw = flat[c, k + j * 180 + i * 180 * 90]
            got = table.values[i, j, k, c]
            assert np.isnan(got) if raw < 0 else got == raw * MERL_SCALES[c]
    assert table.metadata["material"] == "synthetic"
    assert table.metadata["bin_position"] == "centre"  # no sidecar: centre assumed


def test_write_merl_round_trip_bit_exact(merl_file, tmp_path):
    table = read_merl(merl_file)
    out = tmp_path / "copy.binary"
    write_merl(table, out)
    assert out.stat().st_size == MERL_FILE_BYTES
    again = read_merl(out)
    assert np.array_equal(again.values.view(np.int64), table.values.view(np.int64))
    # a file our writer made is reproduced byte for byte
    out2 = tmp_path / "copy2.binary"
    write_merl(again, out2)
    assert out.read_bytes() == out2.read_bytes()
    # missing cells are stored as -1
    raw = np.fromfile(out, dtype=np.float64, offset=12)
    assert np.all(raw[np.isnan(table.values.transpose(3, 0, 1, 2).reshape(-1))] == -1.0)


def test_representable_values_write_read_exact(tmp_path):
    rng = np.random.default_rng(3)
    values = representable(rng.lognormal(-2.0, 3.0, size=(*MERL_SHAPE, 3)))
    values[0, 0, :5] = np.nan
    table = MERLTable(values, {"material": "random", "bin_position": "edge", "seed": 3})
    path = tmp_path / "random.binary"
    write_merl(table, path)
    back = read_merl(path)
    assert np.array_equal(back.values, table.values, equal_nan=True)
    assert back.metadata["bin_position"] == "edge"
    assert back.metadata["seed"] == 3
    assert back.metadata["source"] == str(path)
    assert sidecar_path(path).read_text().lstrip().startswith("{")


def test_write_merl_refuses_overwrite_and_bad_values(merl_file, tmp_path):
    table = read_merl(merl_file)
    with pytest.raises(OutputError, match="already exists"):
        write_merl(table, merl_file)
    values = np.array(table.values)
    values[1, 2, 3, 0] = np.inf
    target = tmp_path / "bad.binary"
    with pytest.raises(InvalidParameterError):
        write_merl(MERLTable(values, {}), target)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bin_position", BIN_POSITIONS)
def test_grid_directions_own_cell(bin_position):
    wi, wo = grid_directions(bin_position)
    assert np.allclose(np.linalg.norm(wi, axis=-1), 1.0)
    i_th, i_td, i_pd = merl_indices(wi, wo)
    grid = np.meshgrid(*(np.arange(n) for n in MERL_SHAPE), indexing="ij")
    assert np.array_equal(i_th, grid[0])
    assert np.array_equal(i_td, grid[1])
    assert np.array_equal(i_pd, grid[2])


@pytest.mark.parametrize("bin_position", BIN_POSITIONS)
def test_grid_directions_are_those_of_the_cells_angles(bin_position):
    from brdf.merl_grid import directions_from_half_diff, grid_angles

    angles = np.meshgrid(*grid_angles(bin_position), indexing="ij")
    for built, expected in zip(
        grid_directions(bin_position), directions_from_half_diff(*angles), strict=True
    ):
        assert np.array_equal(built, expected)  # bit for bit


@pytest.mark.parametrize("bin_position", BIN_POSITIONS)
def test_cell_directions_are_the_grids_at_those_cells(bin_position):
    from brdf.merl_grid import N_CELLS, cell_directions

    wi, wo = (a.reshape(-1, 3) for a in grid_directions(bin_position))
    scattered = np.random.default_rng(0).integers(0, N_CELLS, 5000)
    cuts = [slice(5, 17), slice(16199, 16201), slice(100000, 362144), slice(N_CELLS - 7, None),
            slice(3, 1000, 7), slice(0, 0)]  # fmt: skip
    for cells in [scattered, *cuts]:
        got_wi, got_wo = cell_directions(bin_position, cells)
        assert np.array_equal(got_wi, wi[cells]) and np.array_equal(got_wo, wo[cells])


def test_grid_arrays_are_shared_while_held_and_freed_after(monkeypatch):
    import gc
    import weakref

    import brdf.merl_grid
    from brdf.merl_grid import is_shared_cell_weights, shared_cell_weights

    monkeypatch.setattr(brdf.merl_grid, "_HELD", weakref.WeakValueDictionary())
    wi, wo = grid_directions("edge")
    assert np.shares_memory(grid_directions("edge")[0], wi)
    weights = shared_cell_weights().reshape(-1)
    assert is_shared_cell_weights(weights) and not is_shared_cell_weights(weights.copy())
    owners = [weakref.ref(a.base) for a in (wi, wo, weights)]
    del wi, wo, weights
    gc.collect()
    assert [ref() for ref in owners] == [None, None, None]
    assert not brdf.merl_grid._HELD


def test_grid_directions_bin_positions_differ_by_the_sqrt_mapping():
    wi_c, wo_c = grid_directions("centre")
    h = (wi_c + wo_c) / np.linalg.norm(wi_c + wo_c, axis=-1, keepdims=True)
    theta_h = np.arccos(np.clip(h[:, 0, 0, 2], -1, 1))
    expected = ((np.arange(90) + 0.5) / 90) ** 2 * math.pi / 2
    assert np.allclose(theta_h, expected, atol=1e-7)
    wi_e, _ = grid_directions("edge")
    assert not np.allclose(wi_e, wi_c, atol=1e-3)


def test_merl_indices_match_reference_code():
    wi, wo = random_pairs(300, seed=11)
    got = np.stack(merl_indices(wi, wo), axis=1)
    expected = np.array([reference_index(a, b) for a, b in zip(wi, wo, strict=True)])
    # identical away from bin boundaries (the reference uses acos, we use atan2)
    assert np.mean(np.all(got == expected, axis=1)) > 0.99
    assert np.all(np.abs(got - expected) <= 1)


def test_lookup_reciprocal():
    rng = np.random.default_rng(5)
    table = MERLTable(rng.random((*MERL_SHAPE, 3)), {})
    wi, wo = random_pairs(5000, seed=2)
    assert np.array_equal(lookup(table, wi, wo), lookup(table, wo, wi))
    # and it depends on the pair (not a constant)
    assert np.std(lookup(table, wi, wo)) > 0.1


def test_lookup_missing_and_horizon():
    values = np.ones((*MERL_SHAPE, 3))
    values[0] = np.nan
    table = MERLTable(values, {})
    normal = np.array([[0.0, 0.0, 1.0]])
    assert np.all(np.isnan(lookup(table, normal, normal)))  # theta_h = 0: missing cell
    below = np.array([[0.6, 0.0, -0.8]])
    tilted = np.array([[0.6, 0.0, 0.8]])
    assert np.all(lookup(table, below, tilted) == 0.0)
    assert np.all(lookup(table, tilted, np.array([[0.0, 0.6, 0.8]])) == 1.0)


def test_cell_weights_measure():
    weights = cell_weights()
    assert weights.shape == MERL_SHAPE and np.all(weights > 0)
    assert weights.sum() == pytest.approx(8 * math.pi**2, rel=1e-12)
    wi, wo = grid_directions("centre")
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    # hemisphere x hemisphere has measure (2 pi)^2; cells cut by the horizon blur the edge
    assert weights[above].sum() == pytest.approx(4 * math.pi**2, rel=0.01)
    # theta_half bins widen with i (sqrt mapping), so do their weights at fixed (j, k)
    assert np.all(np.diff(weights[:, 10, 10]) > 0)


def test_to_samples_stride_keeps_measure():
    rng = np.random.default_rng(1)
    table = MERLTable(rng.random((*MERL_SHAPE, 3)), {"material": "x"})
    full = table.to_samples()
    assert len(full) == 90 * 90 * 180
    coarse = table.to_samples(bin_position="edge", stride=4)
    assert len(coarse) == 23 * 23 * 45
    assert coarse.weights.sum() == pytest.approx(full.weights.sum(), rel=1e-12)
    assert coarse.metadata["assumed_bin_position"] == "edge"
    assert np.array_equal(coarse.values, table.values[::4, ::4, ::4].reshape(-1, 3))
    with pytest.raises(InvalidParameterError, match="stride"):
        table.to_samples(stride=0)
    with pytest.raises(InvalidParameterError, match="bin position"):
        table.to_samples(bin_position="middle")


def _corrupt(source: Path, target: Path, kind: str) -> None:
    data = bytearray(source.read_bytes())
    if kind == "truncated":
        data = data[: len(data) - 8]
    elif kind == "oversized":
        data += b"\0" * 8
    elif kind == "header":
        data[0:12] = np.array([180, 90, 90], dtype=np.int32).tobytes()
    elif kind == "nan":
        data[12 + 8 * 1000 : 12 + 8 * 1001] = np.array([np.nan]).tobytes()
    elif kind == "inf":
        data[-8:] = np.array([np.inf]).tobytes()
    elif kind == "empty":
        data = bytearray(b"\1\0")
    target.write_bytes(bytes(data))


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("truncated", "truncated: 34992004 bytes"),
        ("oversized", "oversized: 34992020 bytes"),
        ("header", "wrong header: dimensions 180 90 90"),
        ("nan", "non-finite value"),
        ("inf", "non-finite value"),
        ("empty", "truncated: 2 bytes"),
    ],
)
def test_read_merl_rejects_corrupted_file(merl_file, tmp_path, kind, message):
    path = tmp_path / f"{kind}.binary"
    _corrupt(merl_file, path, kind)
    with pytest.raises(DataFormatError, match=message) as info:
        read_merl(path)
    assert str(path) in str(info.value)


def test_read_merl_rejects_missing_file_and_bad_sidecar(merl_file, tmp_path):
    with pytest.raises(DataFormatError, match="no such file"):
        read_merl(tmp_path / "nothing.binary")
    path = tmp_path / "withside.binary"
    path.write_bytes(merl_file.read_bytes())
    sidecar_path(path).write_text("{not json")
    with pytest.raises(DataFormatError, match="sidecar is not valid JSON"):
        read_merl(path)


def test_grid_position_of_recognises_only_the_shared_grid():
    from brdf.merl_grid import grid_position_of, is_shared_cell_weights

    table = MERLTable(np.zeros((*MERL_SHAPE, 3)), {"bin_position": "edge"})
    samples = table.to_samples()
    assert grid_position_of(samples.wi, samples.wo) == "edge"
    assert is_shared_cell_weights(samples.weights)
    assert grid_position_of(samples.wo, samples.wi) is None
    assert grid_position_of(samples.wi.copy(), samples.wo) is None
    assert not is_shared_cell_weights(samples.weights.copy())
    coarse = table.to_samples(stride=2)
    assert grid_position_of(coarse.wi, coarse.wo) is None
    assert not is_shared_cell_weights(coarse.weights)


def test_merl_table_keeps_an_unwritable_array_and_copies_any_other():
    values = np.full((*MERL_SHAPE, 3), 0.5)
    values.setflags(write=False)
    assert MERLTable(values).values is values  # nothing can write it: no copy
    writable = np.full((*MERL_SHAPE, 3), 0.5)
    view = writable.view()
    view.setflags(write=False)  # read-only, but `writable` still writes its data
    for given in (writable, view, values.astype(np.float32)):
        table = MERLTable(given)
        assert not np.shares_memory(table.values, given) and not table.values.flags.writeable
