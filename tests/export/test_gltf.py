"""The glTF 2.0 export: the fitted material on a UV sphere, accepted by the Khronos validator."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from brdf import InvalidParameterError
from export import export_records, records_for_format, select_records
from export.gltf_asset import uv_sphere

ROOT = Path(__file__).resolve().parents[2]
VALIDATOR = ROOT / "node_modules" / "gltf-validator"
RECORD = {
    "material": "gold",
    "model": "gltf",
    "params": {"base_color": [0.96, 0.8, 0.34], "metallic": 1.0, "roughness": 0.22},
}

CLEARCOAT_RECORD = {
    "material": "red-car-paint",
    "model": "gltf-clearcoat",
    "params": {"base_color": [0.62, 0.04, 0.03], "metallic": 0.35, "roughness": 0.41,
               "clearcoat": 0.83, "clearcoat_roughness": 0.07},
}  # fmt: skip


def validate(path):
    """The Khronos validator's report of `path` (needs node and `npm ci --prefix .`; it
    fails, it does not skip, when they are missing)."""
    node = shutil.which("node")
    assert node and VALIDATOR.is_dir(), (
        "the Khronos glTF-Validator is missing: run `npm ci --prefix .` (Debian: apt-get install "
        "nodejs npm) in the repository"
    )
    run = subprocess.run(
        [node, str(ROOT / "scripts" / "validate_gltf.js"), str(path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    report = json.loads(run.stdout.splitlines()[0])
    assert run.returncode == 0 and report["numErrors"] == 0, run.stdout + run.stderr
    return report


def test_gltf_export_writes_the_material_factors(tmp_path):
    (result,) = export_records([RECORD], "gltf", tmp_path)
    assert [p.name for p in result.paths] == ["gold.gltf.gltf"]
    document = json.loads(result.paths[0].read_text())
    assert document["asset"]["version"] == "2.0"
    pbr = document["materials"][0]["pbrMetallicRoughness"]
    assert pbr == {"baseColorFactor": [0.96, 0.8, 0.34, 1.0], "metallicFactor": 1.0,
                   "roughnessFactor": 0.22}  # fmt: skip


def test_gltf_export_refuses_other_models_naming_models_gltf(tmp_path):
    record = {"material": "gold", "model": "ggx", "params": {"kd": 0.1, "ks": 0.5,
              "roughness": 0.05, "f0": [1.0, 0.8, 0.3]}}  # fmt: skip
    with pytest.raises(InvalidParameterError, match="--models gltf") as caught:
        export_records([RECORD, record], "gltf", tmp_path)
    assert "\n" not in str(caught.value)
    assert not list(tmp_path.iterdir())  # refused before the first file


def test_cli_gltf_export_of_a_mixed_params_file_writes_the_gltf_records(tmp_path):
    """Defect 9: the gltf records are exported, the others named as skipped; --model takes
    a comma list; a selection with no gltf record is one line, exit 2, nothing written."""
    fit_keys = {"metric": "ngan", "loss": 0.0, "rmse": 0.0, "iterations": 1, "time_s": 0.1,
                "status": "converged"}  # fmt: skip
    phong = {"material": "gold", "model": "phong",
             "params": {"kd": [0.1] * 3, "ks": [0.5] * 3, "exponent": 80.0}}  # fmt: skip
    records = [RECORD, phong, CLEARCOAT_RECORD]
    params = tmp_path / "params.json"
    params.write_text(json.dumps([{**r, **fit_keys} for r in records]))
    cli = Path(sys.executable).with_name("brdf-fit")

    def export(out, *extra):
        return subprocess.run(
            [str(cli), "export", str(params), "--format", "gltf", "--out-dir", str(out), *extra],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip

    done = export(tmp_path / "all")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "all").iterdir()) == [
        "gold.gltf.gltf", "red-car-paint.gltf-clearcoat.gltf"]  # fmt: skip
    assert "skipped 1 record(s) the gltf export does not take" in done.stdout
    assert "gold/phong" in done.stdout
    chosen = export(tmp_path / "two", "--model", "gltf, phong")
    assert chosen.returncode == 0 and "gold/phong" in chosen.stdout
    assert [p.name for p in (tmp_path / "two").iterdir()] == ["gold.gltf.gltf"]
    refused = export(tmp_path / "none", "--model", "phong")
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "--models gltf,gltf-clearcoat" in refused.stderr
    assert not (tmp_path / "none").exists() or not list((tmp_path / "none").iterdir())
    assert len(select_records(records, model="gltf,gltf-clearcoat")) == 2
    assert records_for_format(records, "glsl") == (records, [])


def test_uv_sphere_is_closed_and_outward():
    positions, normals, indices = uv_sphere(8, 16)
    np.testing.assert_allclose(np.linalg.norm(positions, axis=1), 1.0, rtol=1e-6)
    tri = positions[indices.reshape(-1, 3).astype(int)]
    outward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                        tri.mean(axis=1))  # fmt: skip
    assert np.all(outward > 0)


def test_gltf_export_passes_the_khronos_validator(tmp_path):
    """Needs node and `npm ci --prefix <repository>` (package.json pins gltf-validator); it
    fails, it does not skip, when they are missing."""
    (result,) = export_records([RECORD], "gltf", tmp_path)
    report = validate(result.paths[0])
    assert report["numWarnings"] == 0, report["messages"]


def test_gltf_clearcoat_export_writes_the_extension_and_passes_the_validator(tmp_path):
    (result,) = export_records([CLEARCOAT_RECORD], "gltf", tmp_path)
    document = json.loads(result.paths[0].read_text())
    material = document["materials"][0]
    params = CLEARCOAT_RECORD["params"]
    assert material["pbrMetallicRoughness"] == {
        "baseColorFactor": [*params["base_color"], 1.0], "metallicFactor": params["metallic"],
        "roughnessFactor": params["roughness"]}  # fmt: skip
    assert material["extensions"] == {"KHR_materials_clearcoat": {
        "clearcoatFactor": params["clearcoat"],
        "clearcoatRoughnessFactor": params["clearcoat_roughness"]}}  # fmt: skip
    assert document["extensionsUsed"] == ["KHR_materials_clearcoat"]
    assert "extensionsRequired" not in document
    report = validate(result.paths[0])
    assert report["numWarnings"] == 0, report["messages"]
    # the validator knows the extension's schema: a factor out of [0, 1] is an error
    material["extensions"]["KHR_materials_clearcoat"]["clearcoatFactor"] = 1.5
    path = tmp_path / "broken.gltf"
    path.write_text(json.dumps(document))
    run = subprocess.run([shutil.which("node"), str(ROOT / "scripts" / "validate_gltf.js"),
                          str(path)], capture_output=True, text=True, timeout=120)  # fmt: skip
    broken = json.loads(run.stdout.splitlines()[0])
    assert broken["numErrors"] == 1, broken
    assert "clearcoatFactor" in broken["messages"][0]["pointer"], broken


def test_plain_gltf_record_has_no_extensions(tmp_path):
    (result,) = export_records([RECORD], "gltf", tmp_path)
    document = json.loads(result.paths[0].read_text())
    assert "extensions" not in document["materials"][0] and "extensionsUsed" not in document
