"""`brdf-fit render` and `brdf-fit scenes` as a user runs them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cli import main
from scenes.scene_defs import SCENES

TINY = ["--spp", "2", "--resolution", "24x20", "--seed", "3", "--quiet"]


def write_params(path, material):
    """A params.json as `brdf-fit fit` writes it (the contract's required keys)."""
    fit_keys = {"metric": "ngan", "loss": 0.0, "rmse": 0.0, "iterations": 1, "time_s": 0.1}
    records = [
        {"material": material, "model": "lambert", "params": {"kd": [0.5, 0.5, 0.5]}},
        {
            "material": material,
            "model": "blinn-phong",
            "params": {"kd": [0.5, 0.1, 0.1], "ks": [0.2] * 3, "exponent": 30.0},
        },
    ]
    records = [{**r, **fit_keys, "status": "converged"} for r in records]
    path.write_text(json.dumps(records, sort_keys=True))
    return path


def test_scenes_lists_every_scene(capsys):
    assert main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(SCENES)
    assert all(len(line.split()) > 3 for line in lines)


def test_render_catalog_reference(tmp_path):
    params = write_params(tmp_path / "params.json", "red-plastic")
    out = tmp_path / "renders"
    argv = ["render", "--reference", "red-plastic", "--fit", str(params), "--out-dir", str(out)]
    assert main([*argv, "--scene", "three-lights,grazing", "--models", "blinn-phong", *TINY]) == 0
    files = sorted(p.name for p in (out / "red-plastic").iterdir())
    assert "grazing.compare.png" in files and "three-lights.blinn-phong.exr" in files
    assert not any("lambert" in f for f in files)
    errors = json.loads((out / "errors.json").read_text())
    assert [(e["model"], e["scene"]) for e in errors] == [
        ("blinn-phong", "three-lights"),
        ("blinn-phong", "grazing"),
    ]
    assert all(e["resolution"] == [24, 20] and e["spp"] == 2 for e in errors)


def test_render_table_reference_matches_lambert_fit(tmp_path):
    """A diffuse MERL file as reference, its exact Lambert fit: near-identical renders."""
    from brdf.merl import MERLTable, write_merl

    kd = np.array([0.5, 0.5, 0.5])
    table_path = tmp_path / "grey-diffuse.binary"
    write_merl(MERLTable(np.broadcast_to(kd / np.pi, (90, 90, 180, 3)).copy()), table_path)
    params = write_params(tmp_path / "params.json", "grey-diffuse")
    out = tmp_path / "renders"
    argv = ["render", "--reference", str(table_path), "--fit", str(params), "--out-dir", str(out)]
    assert main([*argv, "--models", "lambert", *TINY]) == 0
    (error,) = json.loads((out / "errors.json").read_text())
    assert error["material"] == "grey-diffuse" and error["model"] == "lambert"
    # the stored table is rounded to MERL's per-channel scales; nothing else differs
    assert error["psnr"] is None or error["psnr"] > 60


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--scene", "nope"], "unknown scene 'nope'"),
        (["--models", "phong"], "no 'phong' record"),
        (["--resolution", "big"], "--resolution"),
    ],
)
def test_render_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, extra, message):
    params = write_params(tmp_path / "params.json", "red-plastic")
    out = tmp_path / "renders"
    argv = ["render", "--reference", "red-plastic", "--fit", str(params), "--out-dir", str(out)]
    assert main([*argv, *TINY, *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_render_unreadable_table_or_material_exits_2(tmp_path, capsys):
    params = write_params(tmp_path / "params.json", "broken")
    bad = tmp_path / "broken.binary"
    bad.write_bytes(b"\x00" * 100)
    out = tmp_path / "renders"
    for reference in (str(bad), "no-such-material"):
        argv = ["render", "--reference", reference, "--fit", str(params), "--out-dir", str(out)]
        assert main([*argv, *TINY]) == 2
        assert capsys.readouterr().err.strip()
    assert not out.exists()
