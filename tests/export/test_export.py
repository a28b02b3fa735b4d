"""The export formats: files per record, Mitsuba XML, BRDF Explorer text, the D3D9 mapping."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fitted_examples import FITTED, fitted

from brdf import MODELS, InvalidParameterError, OutputError, UnknownNameError
from export import FORMATS, ExportOptions, export_records, select_records
from export.albedo import directional_albedo
from export.brdf_explorer import brdf_explorer_source
from export.d3d9 import fit_fixed_function
from export.d3d9_equations import (
    best_spot_falloff,
    d3d9_lighting,
    d3d_light,
    d3d_spot_curve,
    mitsuba_spot_curve,
)
from export.mitsuba_xml import bsdf_xml
from export.shader_source import SNIPPETS
from scenes.raster.pipeline import fixed_function_mesh
from scenes.scene_defs import AMBIENT_LIGHTS, CAMERA, SCENES, THREE_LIGHTS, PointLight, get_scene

ROOT = Path(__file__).resolve().parents[2]

RECORDS = [{"material": "paint", "model": m, "params": fitted(m)} for m in MODELS]
SPHERE = fixed_function_mesh(get_scene("three-lights"))
SCENE = ExportOptions("three-lights", THREE_LIGHTS, CAMERA, SPHERE, (16, 16))


def test_every_registry_model_has_one_snippet():
    assert set(SNIPPETS) == set(MODELS)


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_export_writes_each_suffix_per_record(tmp_path, fmt):
    models = [m for m in MODELS if FORMATS[fmt].models is None or m in FORMATS[fmt].models]
    records = [r for r in RECORDS if r["model"] in models]
    results = export_records(records, fmt, tmp_path, options=SCENE)
    assert [(r.material, r.model) for r in results] == [("paint", m) for m in models]
    expected = {f"paint.{m}{s}" for m in models for s in FORMATS[fmt].suffixes}
    assert {p.name for p in tmp_path.iterdir()} == expected
    assert all(p.stat().st_size > 100 for p in tmp_path.iterdir())


def test_export_refuses_to_replace_without_force_and_writes_nothing_on_bad_params(tmp_path):
    export_records(RECORDS[:1], "mitsuba", tmp_path)
    with pytest.raises(OutputError, match="already exists"):
        export_records(RECORDS[:1], "mitsuba", tmp_path, force=False)
    bad = [{"material": "x", "model": "phong", "params": {"kd": [0.1] * 3, "ks": [0.1] * 3}}]
    with pytest.raises(InvalidParameterError, match="exponent"):
        export_records(bad, "glsl", tmp_path / "new")
    assert not (tmp_path / "new").exists()
    with pytest.raises(UnknownNameError, match="glsl"):
        export_records(RECORDS, "png", tmp_path)


def test_select_records_filters_and_names_what_exists():
    assert [r["model"] for r in select_records(RECORDS, model="phong")] == ["phong"]
    assert len(select_records(RECORDS, material="paint")) == len(MODELS)
    with pytest.raises(InvalidParameterError, match="paint/lambert"):
        select_records(RECORDS, material="chrome")


def test_brdf_explorer_file_has_header_parameters_and_shader():
    text = brdf_explorer_source("torrance-sparrow", FITTED["torrance-sparrow"])
    lines = text.splitlines()
    assert lines[0] == "analytic"
    block = text[text.index("::begin parameters") : text.index("::end parameters")].splitlines()[1:]
    assert block == [
        "color kd 0.25 0.16 0.03",
        "color ks 0.62 0.43 0.19",
        "float roughness 0.0 1.0 0.143",
        "float f0 0.0 1.0 1.0",
    ]
    assert "vec3 BRDF(vec3 L, vec3 V, vec3 N, vec3 X, vec3 Y)" in text
    assert text.rstrip().endswith("::end shader")
    exponent = brdf_explorer_source("phong", FITTED["phong"])
    assert "float exponent 1.0 1200.0 120.0" in exponent  # unbounded slider: 10x the fit


@pytest.mark.parametrize("name", list(MODELS))
def test_mitsuba_xml_loads_and_matches_the_plugin(name):
    from scenes import eval_bsdf, load_mitsuba, model_bsdf_dict, register_plugins

    mi = load_mitsuba()
    register_plugins()
    xml = bsdf_xml(name, fitted(name))
    expected_type = "diffuse" if name == "lambert" else "brdf_" + name.replace("-", "_")
    assert f'<bsdf type="{expected_type}"' in xml
    loaded = mi.load_string(xml.replace("<bsdf ", '<bsdf version="3.0.0" ', 1))
    rng = np.random.default_rng(4)
    wi = rng.normal(size=(64, 3)) * [1, 1, 0.3] + [0, 0, 1]
    wo = rng.normal(size=(64, 3)) * [1, 1, 0.3] + [0, 0, 1]
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    np.testing.assert_allclose(
        eval_bsdf(loaded, wi, wo), eval_bsdf(model_bsdf_dict(name, fitted(name)), wi, wo), rtol=1e-5
    )


def test_mitsuba_xml_lambert_above_one_keeps_the_plugin():
    assert 'type="brdf_lambert"' in bsdf_xml("lambert", {"kd": [1.2, 0.5, 0.5]})


def test_spot_falloff_is_the_best_cosine_power_for_mitsubas_linear_curve():
    beam, cutoff = math.radians(9.0), math.radians(14.0)
    best = best_spot_falloff(beam, cutoff)
    theta = np.linspace(beam, cutoff, 200)
    target = mitsuba_spot_curve(theta, beam, cutoff)

    def error(f):
        return float(
            np.sum(np.sin(theta) * (d3d_spot_curve(theta, 2 * beam, 2 * cutoff, f) - target) ** 2)
        )

    assert 1.0 < best < 1.5  # cos is concave: linear in cos rises faster than linear in angle
    assert error(best) < error(1.0) and error(best) <= error(best * 1.05)
    assert error(best) <= error(best / 1.05)


def test_d3d_light_records_are_radiometric():
    key, fill, rim = (d3d_light(light) for light in THREE_LIGHTS)
    assert key["Type"] == "D3DLIGHT_POINT" and key["Attenuation2"] == 1.0
    assert key["Diffuse"]["r"] == pytest.approx(20.0 / math.pi)
    assert fill["Type"] == "D3DLIGHT_DIRECTIONAL" and fill["Diffuse"]["g"] == pytest.approx(
        0.5 / math.pi
    )
    assert fill["Direction"] == {"x": 1.0, "y": 0.3, "z": -0.6}
    assert rim["Type"] == "D3DLIGHT_SPOT"
    assert rim["Theta"] == pytest.approx(math.radians(18.0))
    assert rim["Phi"] == pytest.approx(math.radians(28.0))


def test_d3d9_equations_by_hand():
    light = {
        "Type": "D3DLIGHT_POINT", "Diffuse": {"r": 2.0, "g": 2.0, "b": 2.0, "a": 1.0},
        "Specular": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
        "Ambient": {"r": 0.5, "g": 0.0, "b": 0.0, "a": 1.0},
        "Position": {"x": 0.0, "y": 0.0, "z": 2.0}, "Direction": {"x": 0.0, "y": 0.0, "z": 0.0},
        "Range": 2.5, "Falloff": 0.0, "Attenuation0": 1.0, "Attenuation1": 0.5,
        "Attenuation2": 0.25, "Theta": 0.0, "Phi": 0.0,
    }  # fmt: skip
    material = {
        "Diffuse": {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0},
        "Ambient": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
        "Specular": {"r": 0.25, "g": 0.25, "b": 0.25, "a": 1.0},
        "Emissive": {"r": 0.0, "g": 0.0, "b": 0.1, "a": 1.0},
        "Power": 10.0,
    }
    points = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    colour = d3d9_lighting(
        points, normals, (0.0, 0.0, 5.0), material, [light], (0.1, 0.1, 0.1), clamp=False
    )
    att = 1.0 / (1.0 + 0.5 + 0.25)  # d = 1; the second point (d = 3) is beyond Range
    expected = np.array([0.1 + 0.5 * att, 0.1, 0.1]) + 0.5 * 2.0 * att + 0.25 * att + [0, 0, 0.1]
    np.testing.assert_allclose(colour[0], expected)
    np.testing.assert_allclose(colour[1], [0.1, 0.1, 0.2])


def test_d3d9_lambert_mapping_is_exact_up_to_the_spot_shape():
    def fit(lights):
        return fit_fixed_function(
            "lambert", FITTED["lambert"], lights, CAMERA, SPHERE, resolution=(48, 48)
        )

    three = fit(THREE_LIGHTS)
    assert three.exact and three.exposure == 1.0
    assert [three.material["Diffuse"][c] for c in "rgb"] == pytest.approx(FITTED["lambert"]["kd"])
    assert three.relative_l2 < 0.015  # the spot's transition, Gouraud, the 8-bit buffer
    no_spot = fit(THREE_LIGHTS[:2])
    assert no_spot.relative_l2 < 0.01 and no_spot.relative_l2 < three.relative_l2
    ambient = fit(AMBIENT_LIGHTS)
    assert ambient.ambient == (1.0, 1.0, 1.0) and ambient.relative_l2 < 0.005


@pytest.mark.parametrize("name", ["phong", "blinn-phong", "torrance-sparrow"])
def test_d3d9_specular_models_get_an_approximation_with_its_error(name):
    fit = fit_fixed_function(name, fitted(name), THREE_LIGHTS, CAMERA, SPHERE, resolution=(48, 48))
    assert not fit.exact
    assert 0.0 < fit.relative_l2 < 0.5 and fit.psnr > 25.0
    assert fit.material["Power"] > 1.0 and fit.material["Specular"]["r"] > 0.0
    single = PointLight("key", (2.5, 2.5, 3.0), (20.0, 20.0, 20.0))
    alone = fit_fixed_function(name, fitted(name), (single,), CAMERA, SPHERE, resolution=(48, 48))
    assert alone.relative_l2 < fit.relative_l2 * 3


def test_d3d9_json_document(tmp_path):
    options = ExportOptions("three-lights", THREE_LIGHTS, CAMERA, SPHERE, (32, 32))
    export_records(RECORDS[2:3], "d3d9", tmp_path, options=options)
    doc = json.loads((tmp_path / "paint.blinn-phong.d3d9.json").read_text())
    assert set(doc["D3DMATERIAL9"]) == {"Diffuse", "Ambient", "Specular", "Emissive", "Power"}
    assert [light["Name"] for light in doc["D3DLIGHT9"]] == ["key", "fill", "rim"]
    fields = {"Type", "Diffuse", "Specular", "Ambient", "Position", "Direction", "Range",
              "Falloff", "Attenuation0", "Attenuation1", "Attenuation2", "Theta",
              "Phi"}  # fmt: skip
    assert all(fields <= set(light) for light in doc["D3DLIGHT9"])
    states = doc["render_states"]
    assert states["D3DRS_SPECULARENABLE"] and states["D3DRS_LOCALVIEWER"]
    assert states["D3DRS_NORMALIZENORMALS"]
    assert doc["exact"] is False and doc["in_scene_error"]["linear"]["psnr"] > 30
    assert doc["in_scene_error"]["display_referred"]["relative_l2"] < 0.2
    assert doc["opengl"]["glMaterial"]["GL_SHININESS"] <= 128


def test_d3d9_export_needs_scene_lights(tmp_path):
    with pytest.raises(InvalidParameterError, match="lights"):
        export_records(RECORDS[:1], "d3d9", tmp_path)


def test_directional_albedo_closed_forms():
    kd = [0.4, 0.3, 0.2]
    np.testing.assert_allclose(directional_albedo("lambert", {"kd": kd}, [0.2, 1.0]), [kd, kd])
    # energy-normalised Phong at normal view: exactly ks, plus kd
    phong = directional_albedo("phong", {"kd": kd, "ks": [1.0] * 3, "exponent": 50.0}, [1.0])
    np.testing.assert_allclose(phong[0], np.asarray(kd) + 1.0, rtol=1e-4)
    # a very sharp Blinn-Phong lobe reflects ks cos_o^2 (its (n+8)/(8 pi) is for normal view)
    sharp = directional_albedo(
        "blinn-phong", {"kd": [0.0] * 3, "ks": [1.0] * 3, "exponent": 1e6}, [1.0, 0.5]
    )
    np.testing.assert_allclose(sharp[:, 0], [1.0, 0.25], rtol=1e-3)


def test_export_package_imports_only_brdf():
    code = (
        "import sys, export, export.glsl, export.hlsl, export.d3d9, export.mitsuba_xml, "
        "export.brdf_explorer, export.compile, export.scene_eval; "
        "bad = [m for m in ('scenes', 'fitting', 'mitsuba', 'moderngl', 'jax') "
        "if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == ""


def test_cli_export_in_a_subprocess(tmp_path):
    params = tmp_path / "params.json"
    fit_keys = {"metric": "ngan", "loss": 0.0, "rmse": 0.0, "iterations": 1, "time_s": 0.1}
    params.write_text(json.dumps([{**r, **fit_keys, "status": "converged"} for r in RECORDS]))
    code = (
        "import argparse, sys; from cli import cmd_export; p = argparse.ArgumentParser(); "
        "s = p.add_subparsers(); cmd_export.register(s); a = p.parse_args(sys.argv[1:]); "
        "sys.exit(a.func(a))"
    )
    out_dir = tmp_path / "e"
    for fmt in ("glsl", "d3d9"):
        result = subprocess.run(
            [sys.executable, "-c", code, "export", str(params), "--format", fmt, "--out-dir",
             str(out_dir), "--model", "blinn-phong"],
            capture_output=True, text=True, cwd=ROOT, check=False,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
    assert "d3d9   in three-lights: close: rel. L2" in result.stdout
    assert "display-referred" in result.stdout
    assert (out_dir / "paint.blinn-phong.d3d9.json").exists()
    assert (out_dir / "paint.blinn-phong.gouraud.vert").exists()
    assert not (out_dir / "paint.phong.vert").exists()
    assert len(SCENES) == 5
