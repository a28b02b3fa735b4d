"""Parameter tables: params.json / csv / md writers and the params.json reader."""

from __future__ import annotations

import csv
import json

import pytest

from brdf.errors import DataFormatError
from fitting import FitResult
from fitting.tables import params_json, params_markdown, read_params, write_tables


def result(material="gold", model="phong", loss=0.25, status="converged"):
    return FitResult(
        material=material, model=model,
        params={"kd": (0.1, 0.2, 0.3), "ks": (0.4, 0.5, 0.6), "exponent": 120.0},
        metric="ngan", loss=loss, rmse=0.5, relative_error=0.1, iterations=7, time_s=0.01,
        compile_s=1.0, status=status, message="converged", restarts=3, restarts_agreed=3,
        extra={"bin_position": "centre", "solver": "levenberg-marquardt"},
    )  # fmt: skip


def test_params_json_is_sorted_and_deterministic():
    text = params_json([result(), result(model="blinn-phong")])
    assert text == params_json([result(), result(model="blinn-phong")])
    records = json.loads(text)
    assert [r["model"] for r in records] == ["phong", "blinn-phong"]
    assert list(records[0]) == sorted(records[0])
    assert records[0]["params"]["kd"] == [0.1, 0.2, 0.3]


def test_params_json_writes_non_finite_as_null():
    records = json.loads(params_json([result(loss=float("nan"), status="failed")]))
    assert records[0]["loss"] is None and records[0]["status"] == "failed"


def test_write_tables_round_trip(tmp_path):
    paths = write_tables([result(), result(material="chrome")], tmp_path / "out")
    assert [p.name for p in paths] == ["params.json", "params.csv", "params.md"]
    records = read_params(tmp_path / "out" / "params.json")
    assert [r["material"] for r in records] == ["gold", "chrome"]
    rows = list(csv.DictReader((tmp_path / "out" / "params.csv").read_text().splitlines()))
    assert rows[1]["material"] == "chrome" and float(rows[0]["kd_g"]) == 0.2
    assert float(rows[0]["exponent"]) == 120.0
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


def test_params_markdown_has_one_row_per_fit():
    text = params_markdown([result(), result(model="blinn-phong"), result(material="chrome")])
    lines = text.strip().splitlines()
    assert lines[0].startswith("| material | model | kd | ks | exponent |")
    assert len(lines) == 2 + 3
    assert lines[3].startswith("|  | blinn-phong")  # material shown once per group
    assert "(0.1, 0.2, 0.3)" in lines[2]


@pytest.mark.parametrize(
    "text,problem",
    [
        ("not json", "malformed JSON"),
        ('{"a": 1}', "JSON list"),
        ("[1]", "expected an object"),
        ('[{"material": "x"}]', "missing key"),
    ],
)
def test_read_params_rejects_bad_files(tmp_path, text, problem):
    path = tmp_path / "params.json"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=problem):
        read_params(path)


def test_read_params_rejects_bad_values(tmp_path):
    record = result().to_record()
    path = tmp_path / "params.json"
    for key, value, problem in [
        ("status", "fine", "status"),
        ("params", {"kd": [1, 2]}, "parameter 'kd'"),
        ("iterations", "7", "wrong type"),
    ]:
        path.write_text(json.dumps([{**record, key: value}]))
        with pytest.raises(DataFormatError, match=problem):
            read_params(path)
    with pytest.raises(DataFormatError, match="no such file"):
        read_params(tmp_path / "missing.json")
