"""The scattered-samples value and its .npz format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brdf.errors import DataFormatError, InvalidParameterError, OutputError
from brdf.samples import Samples, read_samples, write_samples


def make_samples(n: int = 50, seed: int = 0) -> Samples:
    rng = np.random.default_rng(seed)
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    values = rng.random((n, 3))
    values[3, 1] = np.nan
    return Samples(wi, wo, values, rng.random(n), {"material": "test", "seed": seed})


def test_samples_valid_masks_missing_and_horizon():
    s = make_samples()
    expected = (s.wi[:, 2] > 0) & (s.wo[:, 2] > 0)
    expected[3] = False
    assert np.array_equal(s.valid, expected)
    assert len(s) == 50


def test_samples_subset_and_immutability():
    s = make_samples()
    sub = s.subset(s.valid)
    assert len(sub) == int(s.valid.sum()) and np.all(sub.valid)
    assert sub.metadata["material"] == "test"
    assert len(s.subset(np.array([0, 2]))) == 2
    with pytest.raises(ValueError):
        s.values[0, 0] = 1.0
    with pytest.raises(TypeError):
        s.metadata["material"] = "other"


def test_samples_rejects_bad_shapes():
    s = make_samples()
    with pytest.raises(InvalidParameterError, match="inconsistent lengths"):
        Samples(s.wi, s.wo, s.values, s.weights[:-1], {})
    with pytest.raises(InvalidParameterError, match=r"expected \(N, 3\)"):
        Samples(s.wi[:, :2], s.wo, s.values, s.weights, {})


def test_write_read_samples_round_trip_exact(tmp_path):
    s = make_samples()
    path = tmp_path / "s.npz"
    write_samples(s, path)
    back = read_samples(path)
    for name in ("wi", "wo", "weights"):
        assert np.array_equal(getattr(back, name), getattr(s, name))
    assert np.array_equal(back.values, s.values, equal_nan=True)
    assert back.metadata["material"] == "test" and back.metadata["seed"] == 0
    with pytest.raises(OutputError, match="already exists"):
        write_samples(s, path)
    write_samples(make_samples(seed=1), path, force=True)
    assert read_samples(path).metadata["seed"] == 1


def test_read_samples_default_weights_and_negative_missing(tmp_path):
    s = make_samples(n=10)
    values = np.array(s.values)
    values[0, 0] = -1.0
    path = tmp_path / "plain.npz"
    np.savez(path, wi=s.wi, wo=s.wo, values=values)
    back = read_samples(path)
    assert back.weights.sum() == pytest.approx(4 * math.pi**2)
    assert np.isnan(back.values[0, 0])
    assert back.metadata["material"] == "plain"


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("garbage", "not a readable .npz"),
        ("no-values", "missing array"),
        ("shape", "has shape"),
        ("not-unit", "not unit vectors"),
        ("inf", "holds inf"),
        ("negative-weight", "weights"),
        ("metadata", "metadata is not valid JSON"),
    ],
)
def test_read_samples_rejects_bad_file(tmp_path, case, message):
    s = make_samples(n=10)
    path = tmp_path / f"{case}.npz"
    arrays = {"wi": s.wi, "wo": s.wo, "values": s.values, "weights": s.weights}
    if case == "garbage":
        path.write_bytes(b"not a zip file at all")
    else:
        if case == "no-values":
            del arrays["values"]
        elif case == "shape":
            arrays["values"] = s.values[:, :2]
        elif case == "not-unit":
            arrays["wi"] = s.wi * 2
        elif case == "inf":
            arrays["values"] = np.where(np.arange(10)[:, None] == 2, np.inf, s.values)
        elif case == "negative-weight":
            arrays["weights"] = -s.weights
        elif case == "metadata":
            arrays["metadata"] = np.array("{broken")
        np.savez(path, **arrays)
    with pytest.raises(DataFormatError, match=message) as info:
        read_samples(path)
    assert str(path) in str(info.value)


def test_read_samples_missing_file(tmp_path):
    with pytest.raises(DataFormatError, match="no such file"):
        read_samples(tmp_path / "none.npz")
