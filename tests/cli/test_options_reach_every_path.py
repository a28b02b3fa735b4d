"""Every fit option reaches every path a user takes: plain fits, --scene, --select and the
report; and each data file is read once."""

from __future__ import annotations

import json

import pytest

import brdf.merl
import scenes.sources
from cli import main

FLAGS = ["--metric", "log", "--solver", "bfgs", "--restarts", "0", "--max-steps", "40",
         "--precision", "float32", "--standard-errors", "--grazing-cutoff", "70", "--seed", "3"]  # fmt: skip
SMALL = ["--stride", "9"]


def records(path) -> list[dict]:
    return json.loads(path.read_text())


def assert_flags_honoured(record: dict) -> None:
    assert record["metric"] == "log"
    assert record["solver"] == "bfgs"
    assert record["restarts"] == 1  # the data-driven start only
    assert record["max_steps"] == 40
    assert record["precision"] == "float32"
    assert record["standard_errors"] is not None
    assert record["grazing_cutoff_deg"] == 70.0
    assert record["seed"] == 3


@pytest.mark.parametrize("extra", [[], ["--scene", "three-lights"]])
def test_fit_flags_reach_global_and_scene_fits(tmp_path, extra):
    out = tmp_path / "out"
    code = main(["fit", "red-plastic", "--models", "blinn-phong", "--out-dir", str(out),
                 "--quiet", *SMALL, *FLAGS, *extra])  # fmt: skip
    assert code == 0
    (record,) = records(out / "params.json")
    assert_flags_honoured(record)
    assert record["scene"] == (extra[1] if extra else None)


def test_fit_flags_reach_select(tmp_path):
    out = tmp_path / "out"
    code = main(["fit", "white-diffuse", "--models", "lambert", "--scene", "three-lights",
                 "--select", "--tolerance", "0.5", "--out-dir", str(out), "--quiet", *SMALL,
                 *FLAGS])  # fmt: skip
    assert code == 0
    (record,) = records(out / "params.json")
    assert_flags_honoured(record)


def test_fit_flags_reach_the_report(tmp_path):
    out = tmp_path / "report"
    code = main(["report", "--materials", "white-diffuse", "--models", "lambert", "--scene",
                 "none", "--out-dir", str(out), "--quiet", "--stride", "15", *FLAGS])  # fmt: skip
    assert code == 0
    (record,) = records(out / "params.json")
    assert_flags_honoured(record)


def test_select_reads_a_binary_table_once(tmp_path, monkeypatch):
    table = tmp_path / "white.binary"
    assert main(["synth", "white-diffuse", "--out", str(table)]) == 0
    reads = []
    original = brdf.merl.read_merl

    def counting_read(path, *args, **kwargs):
        reads.append(str(path))
        return original(path, *args, **kwargs)

    for module in (brdf.merl, scenes.sources):
        if hasattr(module, "read_merl"):
            monkeypatch.setattr(module, "read_merl", counting_read)
    out = tmp_path / "out"
    code = main(["fit", str(table), "--models", "lambert,phong", "--scene", "three-lights",
                 "--select", "--tolerance", "0.5", "--out-dir", str(out), "--quiet", "--restarts",
                 "0", *SMALL])  # fmt: skip
    assert code == 0
    assert reads == [str(table)]
    (record,) = records(out / "params.json")
    assert record["model"] == "lambert" and record["scene"] == "three-lights"
