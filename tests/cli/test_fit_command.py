"""`brdf-fit fit`: tables written, table printed, bad input -> one line and exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cli import main
from fitting.tables import read_params


def test_cli_fit_catalog_materials_writes_tables(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["fit", "white-diffuse", "gold", "--models", "lambert,torrance-sparrow",
                 "--stride", "6", "--out-dir", str(out), "--restarts", "1"])  # fmt: skip
    assert code == 0
    records = read_params(out / "params.json")
    assert [(r["material"], r["model"]) for r in records] == [
        ("white-diffuse", "lambert"), ("white-diffuse", "torrance-sparrow"),
        ("gold", "lambert"), ("gold", "torrance-sparrow"),
    ]  # fmt: skip
    np.testing.assert_allclose(records[0]["params"]["kd"], 0.8, rtol=1e-3)
    for r in records:
        assert r["status"] in ("converged", "max_steps")
        assert np.isfinite(r["loss"]) and np.isfinite(r["rmse"])
    printed = capsys.readouterr().out
    assert printed == (out / "params.md").read_text()
    assert "| gold | lambert |" in printed
    assert (out / "params.csv").read_text().count("\n") == 5


def test_cli_fit_is_deterministic(tmp_path):
    args = ["fit", "red-plastic", "--models", "phong", "--stride", "6", "--quiet", "--seed", "3"]
    main([*args, "--out-dir", str(tmp_path / "a")])
    main([*args, "--out-dir", str(tmp_path / "b")])
    a = json.loads((tmp_path / "a" / "params.json").read_text())
    b = json.loads((tmp_path / "b" / "params.json").read_text())
    for ra, rb in zip(a, b, strict=True):
        for key in ("time_s", "compile_s", "prepare_s"):  # wall times
            ra.pop(key), rb.pop(key)
    assert a == b


@pytest.mark.parametrize(
    "extra,problem",
    [
        (["gold", "--models", "ward"], "unknown model"),
        (["gold", "--metric", "l1"], "unknown metric"),
        (["gold", "--solver", "adam"], "unknown solver"),
        (["no-such-material"], "unknown material"),
        ([], "no DATA"),
        (["gold", "--grazing-cutoff", "0"], "grazing cut-off"),
    ],
)
def test_cli_fit_bad_input_exit_2(tmp_path, capsys, extra, problem):
    code = main(["fit", *extra, "--stride", "9", "--quiet", "--out-dir", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and problem in err
    assert not (tmp_path / "o" / "params.json").exists()


def test_cli_fit_unreadable_file_exit_2(tmp_path, capsys):
    bad = tmp_path / "broken.binary"
    bad.write_bytes(b"\x00" * 10)
    assert main(["fit", str(bad), "--quiet", "--out-dir", str(tmp_path / "o")]) == 2
    assert str(bad) in capsys.readouterr().err


def test_cli_fit_empty_after_masking_exit_2(tmp_path, capsys):
    from brdf.samples import Samples, write_samples

    n = 10
    wi = np.tile([0.0, 0.0, 1.0], (n, 1))
    samples = Samples(wi, wi, np.full((n, 3), np.nan), np.ones(n), {"material": "holes"})
    path = tmp_path / "holes.npz"
    write_samples(samples, path)
    assert main(["fit", str(path), "--quiet", "--out-dir", str(tmp_path / "o")]) == 2
    assert "no samples left" in capsys.readouterr().err
