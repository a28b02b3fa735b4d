"""`brdf-fit materials` and `brdf-fit synth`, in-process (plus one subprocess smoke test)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from brdf.merl import read_merl
from brdf.samples import read_samples
from cli import main
from scenes.catalog import CATALOG

MERL_BYTES = 34_992_012
SCALES = np.array([1.0, 1.15, 1.66]) / 1500.0


def independent_read(path) -> np.ndarray:
    """Straight from BRDFRead.cpp: int32 dims, 3 x n float64 (R, G, B), times the scales."""
    dims = np.fromfile(path, dtype=np.int32, count=3)
    n = int(np.prod(dims))
    assert n == 90 * 90 * 180
    raw = np.fromfile(path, dtype=np.float64, offset=12)
    assert raw.size == 3 * n
    raw = raw.reshape(3, n)
    values = raw * SCALES[:, None]
    values[raw < 0] = np.nan
    return values.T.reshape(90, 90, 180, 3)


def test_cli_materials_lists_catalog(capsys):
    assert main(["materials"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(CATALOG)
    assert all(line.split()[1] == CATALOG[line.split()[0]].family for line in lines)


def test_cli_synth_chrome_binary_read_independently(tmp_path, capsys):
    out = tmp_path / "chrome.binary"
    assert main(["synth", "chrome", "--out", str(out)]) == 0
    assert out.stat().st_size == MERL_BYTES
    ours = read_merl(out)
    assert np.array_equal(independent_read(out), ours.values, equal_nan=True)
    assert np.isfinite(ours.values).sum() > 0.7 * ours.values.size
    assert ours.metadata["material"] == "chrome" and ours.metadata["bin_position"] == "centre"
    assert "wrote" in capsys.readouterr().out
    # an existing file is only replaced with --force
    before = out.read_bytes()
    assert main(["synth", "white-diffuse", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_bytes() == before
    assert main(["synth", "white-diffuse", "--out", str(out), "--force"]) == 0
    assert read_merl(out).metadata["material"] == "white-diffuse"


def test_cli_synth_samples_npz_options(tmp_path):
    out = tmp_path / "paint.npz"
    args = ["synth", "gold-metallic-paint", "--out", str(out), "--samples", "800",
            "--strategy", "stratified", "--noise", "0.02", "--seed", "4", "--missing", "0.1",
            "--clamp", "100"]  # fmt: skip
    assert main(args) == 0
    samples = read_samples(out)
    assert len(samples) == 800 and (~samples.valid).sum() == 80
    meta = samples.metadata
    assert (meta["strategy"], meta["noise"], meta["seed"], meta["clamp"]) == (
        "stratified", 0.02, 4, 100.0)  # fmt: skip
    assert samples.weights.sum() == pytest.approx(4 * math.pi**2)


def test_cli_synth_inline_json_and_grid_npz(tmp_path):
    spec = json.dumps({"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}})
    out = tmp_path / "grid.npz"
    assert main(["synth", spec, "--out", str(out), "--bin-position", "edge"]) == 0
    samples = read_samples(out)
    assert len(samples) == 90 * 90 * 180
    assert samples.metadata["bin_position"] == "edge"
    assert np.allclose(samples.values[samples.valid], 0.5 / math.pi, atol=1e-6)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["velvet"], "unknown material 'velvet'"),
        (['{"type": "diffuse"'], "malformed JSON"),
        (['{"type": "sphere"}'], "not a BSDF"),
        (["chrome", "--missing", "1.5"], "missing fraction"),
        (["chrome", "--noise", "-1"], "noise"),
        (["chrome", "--clamp", "0"], "clamp"),
        (["chrome", "--samples", "0"], "--samples must be in"),
        (["chrome", "--samples", "10", "--out-as-binary"], "scattered samples need an .npz"),
        (["chrome", "--out-as-txt"], "expected a .binary or .npz"),
        (["chrome", "--out-in-missing-dir"], "does not exist"),
    ],
)
def test_cli_synth_bad_input_exit_2_no_file(tmp_path, capsys, args, message):
    out = tmp_path / "out.npz"
    if "--out-as-binary" in args:
        args, out = [a for a in args if a != "--out-as-binary"], tmp_path / "out.binary"
    elif "--out-as-txt" in args:
        args, out = [a for a in args if a != "--out-as-txt"], tmp_path / "out.txt"
    elif "--out-in-missing-dir" in args:
        args, out = [a for a in args if a != "--out-in-missing-dir"], tmp_path / "no" / "o.npz"
    code = main(["synth", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert list(tmp_path.rglob("*")) == []


def test_cli_subprocess_smoke():
    result = subprocess.run(
        [sys.executable, "-m", "cli", "materials"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert result.returncode == 0
    assert result.stdout.splitlines()[0].startswith("chrome")
