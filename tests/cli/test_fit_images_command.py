"""`brdf-fit fit-images`: tables with the images' provenance, the mask, bad input -> exit 2."""

from __future__ import annotations

import re

import numpy as np
import pytest
from image_files import declared_png
from scene_files import point_light_xml

from cli import main
from fitting import read_params
from scenes import model_bsdf_dict, write_exr, write_png
from scenes.photo.views import render_view

TRUTH = {"kd": [0.3, 0.2, 0.1], "ks": 0.4, "exponent": 60.0}
SIZE = (32, 32)

SCENE_XML = point_light_xml()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("photos")
    scene = folder / "lamp.xml"
    scene.write_text(SCENE_XML)
    bsdf = model_bsdf_dict("blinn-phong", TRUTH)
    lamp = render_view(str(scene), bsdf, SIZE, spp=32)
    write_exr(folder / "lamp.exr", lamp)
    write_exr(folder / "grazing.exr", render_view("grazing", bsdf, SIZE, spp=32))
    write_exr(folder / "white.exr", render_view(str(scene), {"type": "diffuse",
              "reflectance": 0.99}, SIZE, spp=8) * 2.0)  # fmt: skip
    write_exr(folder / "lamp2.exr", lamp * 2.0)
    write_png(folder / "lamp.png", lamp * 1.5)  # sRGB-encoded, the highlight clipped at 1
    bad = {
        "wrong-size": np.ones((40, 40, 3), dtype=np.float32),
        "nan": np.where(lamp > 0.05, np.nan, lamp).astype(np.float32),
        "zero": np.zeros_like(lamp),
        "saturated": np.minimum(lamp, 0.005),
    }
    for name, image in bad.items():
        write_exr(folder / f"{name}.exr", image)
    return folder


def test_cli_fit_images_writes_tables_and_mask(files, tmp_path, capsys):
    out = tmp_path / "out"
    code = main([
        "fit-images", str(files / "lamp.exr"), f"{files / 'grazing.exr'}@grazing",
        "--scene", str(files / "lamp.xml"), "--models", "lambert,blinn-phong",
        "--out-dir", str(out), "--quiet",
    ])  # fmt: skip
    assert code == 0
    records = read_params(out / "params.json")
    assert [r["model"] for r in records] == ["lambert", "blinn-phong"]
    for r in records:
        assert r["method"] == "samples" and r["exposure"] == 1.0
        assert r["images"] == [str(files / "lamp.exr"), str(files / "grazing.exr")]
        assert r["scenes"] == [str(files / "lamp.xml"), "grazing"]
        assert r["image_encodings"] == ["linear RGB", "linear RGB"]
    np.testing.assert_allclose(records[1]["params"]["exponent"], 60.0, rtol=0.03)
    assert (out / "mask.png").is_file() and (out / "params.md").is_file()
    printed = capsys.readouterr().out
    assert "lamp.exr @" in printed and "used" in printed and "silhouette" in printed


def test_cli_fit_images_png_decoded_as_srgb_with_clipped_pixels_dropped(files, tmp_path, capsys):
    out = tmp_path / "out"
    code = main([
        "fit-images", str(files / "lamp.png"), "--scene", str(files / "lamp.xml"),
        "--models", "blinn-phong", "--exposure", "1.5", "--out-dir", str(out), "--quiet",
    ])  # fmt: skip
    assert code == 0
    (record,) = read_params(out / "params.json")
    assert record["image_encodings"] == ["sRGB (decoded with the standard sRGB transfer function)"]
    np.testing.assert_allclose(record["params"]["kd"], TRUTH["kd"], rtol=0.05)
    saturated = re.search(r"saturated (\d+)", capsys.readouterr().out)
    assert saturated and int(saturated.group(1)) > 0


def test_cli_fit_images_white_reference_exposure(files, tmp_path):
    out = tmp_path / "out"
    code = main([
        "fit-images", str(files / "lamp2.exr"), "--scene", str(files / "lamp.xml"),
        "--models", "lambert", "--white-reference", str(files / "white.exr"),
        "--out-dir", str(out), "--quiet",
    ])  # fmt: skip
    assert code == 0
    (record,) = read_params(out / "params.json")
    assert record["exposure"] == pytest.approx(2.0, rel=0.01)
    assert "white reference" in record["exposure_source"]


@pytest.mark.parametrize(
    "image,extra,problem",
    [
        ("wrong-size.exr", [], "film"),
        ("nan.exr", [], "NaN"),
        ("zero.exr", [], "all zero"),
        ("saturated.exr", [], "saturated"),
        ("lamp.exr", ["--object", "teapot"], "no shape with id 'teapot'"),
        ("lamp.exr", ["--exposure", "2", "--white-reference", "w.exr"], "not allowed with"),
        ("missing.exr", [], "no such image file"),
    ],
)
def test_cli_fit_images_bad_input_exit_2(files, tmp_path, capsys, image, extra, problem):
    out = tmp_path / "out"
    code = main([
        "fit-images", str(files / image), "--scene", str(files / "lamp.xml"),
        "--models", "lambert", "--out-dir", str(out), "--quiet", *extra,
    ])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and problem in err, err
    assert not out.exists()


@pytest.mark.parametrize("width,problem", [(12000, "8192 on a side"), (20000, "too many pixels")])
def test_cli_fit_images_refuses_a_huge_declared_image_at_once(tmp_path, width, problem):
    """Defects 10 and 11: a PNG declaring 12000 x 12000 (or a 20000 x 20000 decompression
    bomb) is one line and exit 2 in a fraction of a second, without decoding it (it took 66 s
    and 18 GB)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    image = tmp_path / "big.png"
    image.write_bytes(declared_png(width, width))
    cli = Path(sys.executable).with_name("brdf-fit")
    argv = [str(cli), "fit-images", str(image), "--scene", "grazing", "--models", "lambert",
            "--out-dir", str(tmp_path / "out")]  # fmt: skip
    probe = (  # a fresh parent, so that its children's peak memory is this command's only
        "import json, resource, subprocess, sys, time\n"
        "start = time.perf_counter()\n"
        "done = subprocess.run(json.loads(sys.argv[1]), capture_output=True, text=True)\n"
        "print(json.dumps([done.returncode, done.stderr, time.perf_counter() - start,\n"
        "                  resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss]))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe, json.dumps(argv)], capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    code, stderr, seconds, peak_kb = json.loads(out.stdout)
    assert code == 2 and len(stderr.strip().splitlines()) == 1, stderr
    assert problem in stderr and not (tmp_path / "out").exists()
    assert seconds < 10  # about 0.3 s on the 2-core machine
    assert peak_kb < 300_000  # about 20 MB


def test_cli_fit_images_needs_a_scene(files, tmp_path, capsys):
    code = main(["fit-images", str(files / "lamp.exr"), "--out-dir", str(tmp_path)])
    assert code == 2
    assert "no scene" in capsys.readouterr().err


def test_cli_fit_images_help_and_argument_errors_import_nothing_heavy():
    import subprocess
    import sys

    probe = (
        "import sys\n"
        "from cli import main\n"
        "codes = []\n"
        "for argv in (['fit-images', '--help'], ['fit-images', 'a.exr', '--out-dir', 'x', '--steps', '0']):\n"
        "    try:\n"
        "        codes.append(main(argv))\n"
        "    except SystemExit as exc:\n"
        "        codes.append(exc.code)\n"
        "heavy = [x for x in ('jax', 'mitsuba', 'drjit', 'matplotlib') if x in sys.modules]\n"
        "print(codes, heavy)\n"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            timeout=120)  # fmt: skip
    assert result.stdout.strip().splitlines()[-1] == "[0, 2] []", result.stderr


def test_cli_fit_images_fit_flags_reach_the_samples_fit(files, tmp_path):
    out = tmp_path / "out"
    flags = ["--metric", "log", "--solver", "bfgs", "--restarts", "0", "--max-steps", "40",
             "--precision", "float32", "--grazing-cutoff", "70", "--seed", "3"]  # fmt: skip
    code = main([
        "fit-images", str(files / "lamp.exr"), "--scene", str(files / "lamp.xml"),
        "--models", "blinn-phong", "--out-dir", str(out), "--quiet", *flags,
    ])  # fmt: skip
    assert code == 0
    (record,) = read_params(out / "params.json")
    assert (record["metric"], record["solver"], record["restarts"]) == ("log", "bfgs", 1)
    assert (record["max_steps"], record["precision"]) == (40, "float32")
    assert (record["grazing_cutoff_deg"], record["seed"]) == (70.0, 3)
