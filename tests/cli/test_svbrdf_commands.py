"""`brdf-fit capture` -> `fit-svbrdf` -> exports, each output checked by its consumer (the
Khronos glTF validator, Mitsuba loading the XML); bad input -> one line, exit 2, nothing
written."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cli import main
from scenes.images import read_exr, write_exr
from scenes.mitsuba.loader import load_mitsuba
from scenes.svbrdf import material_maps, register_svbrdf_plugins

ROOT = Path(__file__).resolve().parents[2]
SIZE = 16


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stage")
    code = main(["capture", "bumpy-plaster", "--lights", "8", "--resolution", str(SIZE), "--spp", "4",
                 "--held-out", "1", "--out-dir", str(folder)])  # fmt: skip
    assert code == 0
    return folder


@pytest.fixture(scope="module")
def fitted(stage, tmp_path_factory):
    out = tmp_path_factory.mktemp("fit") / "svbrdf"
    images = sorted(str(p) for p in stage.glob("light_*.exr"))
    code = main(["fit-svbrdf", *images, "--models", "gltf", "--texture-size", str(SIZE), "--normals",
                 "--out-dir", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    return out


def test_fit_svbrdf_writes_maps_and_a_sorted_record(fitted):
    record = json.loads((fitted / "svbrdf.json").read_text())
    assert list(record) == sorted(record)
    gltf = record["models"]["gltf"]
    assert gltf["texels"] == SIZE * SIZE and sum(gltf["status_counts"].values()) == SIZE * SIZE
    assert gltf["status_counts"]["converged"] >= 0.9 * SIZE * SIZE
    assert set(gltf["maps"]) == {"base_color", "metallic", "roughness", "normal"}
    assert record["exports"]["gltf"]["gltf"] == "export/gltf.gltf"
    for name in ("base_color", "metallic", "roughness", "normal", "error", "status"):
        image = read_exr(fitted / "maps" / f"gltf.{name}.exr")
        assert image.shape == (SIZE, SIZE, 3) and np.all(np.isfinite(image))
        assert (fitted / "maps" / f"gltf.{name}.png").is_file()
    truth = material_maps("bumpy-plaster", SIZE)
    fitted_normal = 2.0 * read_exr(fitted / "maps" / "gltf.normal.exr") - 1.0
    angle = np.degrees(np.arccos(np.clip(np.sum(fitted_normal * truth.normal, axis=-1), -1, 1)))
    assert np.median(angle) < 1.0  # 8 lights at 4 spp: a smoke test of the chain, not the bench
    assert (fitted / "mask.png").is_file()


def test_gltf_asset_passes_the_khronos_validator(fitted):
    node = shutil.which("node")
    if node is None or not (ROOT / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("node or the gltf-validator npm package is missing (npm ci --prefix .)")
    run = subprocess.run([node, str(ROOT / "scripts" / "validate_gltf.js"), str(fitted / "export" / "gltf.gltf")],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    report = json.loads(run.stdout.splitlines()[0])
    assert (report["numErrors"], report["numWarnings"]) == (0, 0), report["messages"]
    document = json.loads((fitted / "export" / "gltf.gltf").read_text())
    material = document["materials"][0]
    assert {"baseColorTexture", "metallicRoughnessTexture"} <= set(material["pbrMetallicRoughness"])
    assert "normalTexture" in material


@pytest.mark.parametrize("which", ["plugin", "built-in"])
def test_mitsuba_loads_the_textured_xml(fitted, which):
    mi = load_mitsuba()
    register_svbrdf_plugins()
    text = (fitted / "export" / "gltf.xml").read_text()
    if which == "built-in":  # uncomment it, delete the plugin element: as the file says
        head, _, tail = text.partition("<!-- built-in principled:\n")
        text = tail.replace("-->\n", "").replace("-&#45;", "--")
    else:
        text = text.split("<!-- built-in")[0]
    element = text[text.index("<bsdf") :]
    scene = (
        '<scene version="3.0.0"><integrator type="direct"/>'
        '<sensor type="perspective"><transform name="to_world"><lookat origin="0, 0, 4" '
        'target="0, 0, 0" up="0, 1, 0"/></transform><film type="hdrfilm"><integer name="width" '
        'value="8"/><integer name="height" value="8"/></film></sensor>'
        '<emitter type="point"><point name="position" value="1, 1, 3"/></emitter>'
        f'<shape type="rectangle">{element}</shape></scene>'
    )
    path = fitted / "export" / f"scene-{which}.xml"
    path.write_text(scene)
    image = np.array(mi.render(mi.load_file(str(path)), spp=4))
    assert np.all(np.isfinite(image)) and image.max() > 0


def test_bad_input_is_one_line_exit_2_and_nothing_written(stage, tmp_path, capsys):
    image, other = stage / "light_00.exr", stage / "light_01.exr"
    small = tmp_path / "small.exr"
    write_exr(small, read_exr(other)[:8, :8])
    broken = tmp_path / "nan.exr"
    pixels = read_exr(other).copy()
    pixels[2, 3, 0] = math.nan
    write_exr(broken, pixels)
    for bad, message in ((f"{small}@{stage / 'light_01.xml'}", "differ in size"),
                         (f"{broken}@{stage / 'light_01.xml'}", "NaN")):  # fmt: skip
        out = tmp_path / f"out-{message.split()[0]}"
        code = main(["fit-svbrdf", str(image), bad, "--texture-size", "8", "--out-dir", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1
        assert not out.exists()
    assert main(["capture", "marble", "--out-dir", str(tmp_path / "c")]) == 2
    assert "brdf-fit materials --spatial" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["render", "raster"])
def test_render_and_raster_draw_the_fit_under_held_out_lights(fitted, stage, tmp_path, command):
    out = tmp_path / command
    where = "--reference" if command == "render" else "--scene"
    args = [command, "--fit", str(fitted / "svbrdf.json"), where, str(stage), "--out-dir", str(out)]
    assert main(args) == 0
    record = json.loads((out / "relight.json").read_text())
    assert list(record) == sorted(record) and record["method"] == command
    assert [r["light"] for r in record["images"]] == ["held_out_00"]
    # 8 lights at 4 spp leave a few texels' roughness loose: a smoke test, docs/svbrdf.md measures
    assert record["models"]["gltf"]["min_psnr"] > 20.0, record["models"]
    assert (out / f"held_out_00.{command}.png").is_file()
    truth = record["truth"]["gltf"]  # the capture's truth/ maps beside the fit's
    assert set(truth) == {"base_color", "metallic", "roughness", "normal_deg"}
    assert truth["normal_deg"]["median"] < 1.0 and truth["base_color"]["rmse"] < 0.1
    image = read_exr(out / f"held_out_00.gltf.{command}.exr")
    assert image.shape == (SIZE, SIZE, 3) and np.all(np.isfinite(image))


def test_a_sample_without_uvs_is_one_line_exit_2(stage, tmp_path, capsys):
    mesh = tmp_path / "plane.ply"
    mesh.write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "-1 -1 0\n1 -1 0\n1 1 0\n-1 1 0\n3 0 1 2\n3 0 2 3\n"
    )
    text = (stage / "light_00.xml").read_text()
    scene = tmp_path / "no_uv.xml"
    scene.write_text(text.replace('<shape type="rectangle" id="sample">',
                                  f'<shape type="ply" id="sample"><string name="filename" '
                                  f'value="{mesh}"/>'))  # fmt: skip
    out = tmp_path / "out"
    code = main(["fit-svbrdf", f"{stage / 'light_00.exr'}@{scene}", "--texture-size", "8",
                 "--out-dir", str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "no texture coordinates" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_select_keeps_the_cheapest_model_that_meets_the_tolerance_and_basis_fits(stage, tmp_path):
    images = sorted(str(p) for p in stage.glob("light_*.exr"))
    out = tmp_path / "select"
    assert main(["fit-svbrdf", *images, "--models", "gltf,lambert", "--select", "--tolerance", "10",
                 "--texture-size", "8", "--no-export", "--out-dir", str(out), "--quiet"]) == 0  # fmt: skip
    record = json.loads((out / "svbrdf.json").read_text())
    assert record["selected"] == "lambert" and list(record["models"]) == ["lambert"]
    out = tmp_path / "basis"
    assert main(["fit-svbrdf", *images, "--models", "lambert", "--basis", "2", "--texture-size", "8",
                 "--no-export", "--out-dir", str(out), "--quiet"]) == 0  # fmt: skip
    record = json.loads((out / "svbrdf.json").read_text())
    assert record["basis"]["lambert"]["k"] == 2
    assert record["models"]["lambert"]["status_counts"]["converged"] == 64
