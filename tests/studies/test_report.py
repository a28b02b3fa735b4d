"""`brdf-fit report` / `build_report`: a small report whose links resolve and whose tables hold
the fitted numbers; failures are reported, not fatal; outputs are deterministic for a seed."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from cli import main
from fitting.tables import params_markdown, read_params
from scenes import RenderSettings
from studies.page import linked_paths
from studies.report import build_report
from studies.report_model import best_model

MATERIAL = "red-plastic"
MODELS = ("lambert", "blinn-phong")
SMALL = ["--stride", "9", "--spp", "2", "--resolution", "16x16", "--seed", "3", "--quiet"]


@pytest.fixture(scope="module")
def small_report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "small"
    args = ["report", "--materials", MATERIAL, "--models", ",".join(MODELS), *SMALL]
    assert main([*args, "--out-dir", str(out)]) == 0
    return out


def test_report_every_linked_file_exists(small_report):
    for index in ("index.md", "index.html"):
        text = (small_report / index).read_text()
        links = linked_paths(text)
        assert links, index
        for link in links:
            assert not Path(link).is_absolute()
            assert (small_report / link).is_file(), f"{index} links to missing {link}"
    md_images = set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (small_report / "index.md").read_text()))
    html_images = set(re.findall(r'<img src="([^"]+)"', (small_report / "index.html").read_text()))
    assert md_images == html_images
    assert {f"figures/{MATERIAL}.lobes.png", f"figures/{MATERIAL}.slices.png"} <= md_images
    assert f"renders/{MATERIAL}/three-lights.compare.png" in md_images


def test_report_html_is_self_contained(small_report):
    text = (small_report / "index.html").read_text()
    assert "<style>" in text and "<script" not in text
    assert not re.search(r'(?:src|href)="(?:https?:)?//', text)


def test_report_tables_hold_the_fitted_numbers(small_report):
    records = read_params(small_report / "params.json")
    assert [(r["material"], r["model"]) for r in records] == [(MATERIAL, m) for m in MODELS]
    md = (small_report / "index.md").read_text()
    html = (small_report / "index.html").read_text()
    losses = json.loads((small_report / "metric_losses.json").read_text())
    for line in params_markdown(records).splitlines()[2:]:  # the rows as `brdf-fit fit` writes
        assert line in md
    for record in records:
        kd = record["params"]["kd"]
        kd_text = "(" + ", ".join(f"{v:.3g}" for v in kd) + ")"
        assert kd_text in md and kd_text in html
        # the fitted metric evaluated at the fitted parameters reproduces the engine's loss
        mine = next(x for x in losses if x["model"] == record["model"])
        assert mine["ngan"] == pytest.approx(record["loss"], rel=1e-9)
        assert f"{record['loss']:.4g}*" in md
    errors = json.loads((small_report / "renders" / "errors.json").read_text())
    assert {e["model"] for e in errors} == set(MODELS)
    for e in errors:
        assert f"{e['psnr']:.2f}" in md
    best = min(records, key=lambda r: r["loss"])["model"]
    row = next(line for line in md.splitlines() if line.startswith(f"| {MATERIAL} | {best} |"))
    assert "★ fit (ngan)" in row
    assert "Summary:" in md and "Versions" in md and "mitsuba" in md and "optimistix" in md


def test_report_deterministic_for_a_seed(small_report, tmp_path):
    again = tmp_path / "again"
    args = ["report", "--materials", MATERIAL, "--models", ",".join(MODELS), *SMALL]
    assert main([*args, "--scene", "none", "--out-dir", str(again)]) == 0
    for name in ("params.json", "metric_losses.json", f"figures/{MATERIAL}.slices.png"):
        first, second = (small_report / name).read_bytes(), (again / name).read_bytes()
        if name == "params.json":  # wall times differ between runs; everything else must not
            strip = {"time_s", "compile_s", "prepare_s"}
            first, second = (
                [{k: v for k, v in r.items() if k not in strip} for r in json.loads(x)]
                for x in (first, second)
            )
        assert first == second, name


def test_report_failed_material_is_reported_and_the_others_go_on(tmp_path):
    broken = tmp_path / "broken.binary"
    broken.write_bytes(b"\x00" * 100)
    report = build_report(
        [str(broken), "white-diffuse"],
        out_dir=tmp_path / "out",
        models=["lambert"],
        scenes=(),
        stride=15,
        progress=False,
    )
    failed, good = report.materials
    assert failed.errors and failed.errors[0].startswith("synthesis: DataFormatError")
    assert not failed.fits
    assert not good.errors and good.best_model == "lambert"
    md = report.index_md.read_text()
    assert "synthesis: DataFormatError" in md and "Failed (see below): broken" in md
    assert "synthesis: DataFormatError" in report.index_html.read_text()


def test_report_figure_failing_on_the_drawing_thread_is_recorded(tmp_path, monkeypatch):
    import studies.report as report_module

    def broken_figure(*args, **kwargs):
        raise RuntimeError("no lobes today")

    monkeypatch.setattr(report_module, "lobe_figure", broken_figure)
    report = build_report(
        [MATERIAL], out_dir=tmp_path / "out", models=["lambert"], scenes=("three-lights",),
        settings=RenderSettings(2, (16, 16), 3), stride=15, progress=False,
    )  # fmt: skip
    (material,) = report.materials
    assert material.errors == ("plots: RuntimeError: no lobes today",)
    # the stages after it ran, and their figures (drawn on the same thread) were written
    assert "lobes" not in material.figures
    assert set(material.figures) == {"render:three-lights", "realtime:three-lights"}
    for path in material.figures.values():
        assert (tmp_path / "out" / path).is_file()
    assert material.stage_s["plots"] > 0 and material.realtime["model"] == "lambert"


def test_report_bad_arguments_exit_2_before_any_output(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["report", "--materials", "unobtainium", "--out-dir", str(out)]) == 2
    assert main(["report", "--metric", "l1", "--out-dir", str(out)]) == 2
    assert main(["report", "--stride", "0", "--out-dir", str(out)]) == 2
    assert "unknown material 'unobtainium'" in capsys.readouterr().err
    assert not out.exists()


def test_best_model_prefers_the_cheaper_model_within_the_tie_tolerance():
    def fit(model, loss, status="converged"):
        return SimpleNamespace(model=model, loss=loss, status=status)

    assert best_model([fit("lambert", 1.004), fit("torrance-sparrow", 1.0)]) == "lambert"
    assert best_model([fit("lambert", 1.5), fit("torrance-sparrow", 1.0)]) == "torrance-sparrow"
    assert best_model([fit("phong", 0.1, "failed"), fit("blinn-phong", 1.0)]) == "blinn-phong"
    assert best_model([fit("phong", 0.1, "failed")]) is None


def _material(name, family, losses, psnr=None):
    """A MaterialReport with fits of the given model -> loss (relative error = loss)."""
    from studies.report_model import MaterialReport

    fits = tuple(
        SimpleNamespace(model=m, loss=v, relative_error=v, status="converged")
        for m, v in losses.items()
    )
    errors = tuple(
        {"model": m, "scene": "three-lights", "psnr": p} for m, p in (psnr or {}).items()
    )
    return MaterialReport(name, family, "", fits, render_errors=errors)


def test_summary_takes_a_model_per_family_and_names_the_best_engine_model():
    from studies.report_page import summary_text

    metal = _material("gold", "metal", {"torrance-sparrow": 0.14, "ggx": 0.007, "gltf": 0.05},
                      psnr={"ggx": 61.0})  # fmt: skip
    plastic = _material(
        "red-plastic", "plastic", {"blinn-phong": 0.02, "ggx": 0.0201, "gltf": 0.03}
    )
    text = summary_text([metal, plastic], metric="ngan", scenes=["three-lights"])
    assert "metal (gold): take ggx (relative error 0.7%, 61.0 dB in three-lights)" in text
    assert "for an engine" not in text.split("metal (gold)")[1].split(";")[0]
    # blinn-phong is cheaper than ggx and within the tie tolerance: taken, ggx named for engines
    assert (
        "plastic (red-plastic): take blinn-phong (relative error 2.0%); for an engine, ggx" in text
    )
    assert "No engine model was fitted" not in text

    classic = _material("chrome", "near-mirror", {"phong": 0.3, "torrance-sparrow": 0.2})
    text = summary_text([classic], metric="ngan", scenes=[])
    assert "near-mirror (chrome): take torrance-sparrow (relative error 20.0%)" in text
    assert "No engine model was fitted: add --models ggx,gltf" in text


def test_loss_samples_of_a_whole_table_are_its_samples_rows():
    """A whole table is scored on the grid's rows (no array of every cell's directions), the
    same rows, in the same order, as its samples give; the losses agree with the fit's."""
    import numpy as np

    from fitting import FitOptions, fit
    from scenes import load_table
    from studies.report_model import loss_samples, metric_losses

    table = load_table("white-diffuse")
    of_table, of_samples = loss_samples(table), loss_samples(table.to_samples())
    for name in ("wi", "wo", "cos_i", "root_w"):
        assert np.array_equal(getattr(of_table, name), getattr(of_samples, name)), name
    assert of_table.targets.keys() == of_samples.targets.keys() == {"ngan", "log", "cbrt"}
    for metric, target in of_table.targets.items():
        assert np.array_equal(target, of_samples.targets[metric]), metric
    result = fit("lambert", table, FitOptions(restarts=0))
    losses = metric_losses("lambert", result.params, of_table)
    assert losses == metric_losses("lambert", result.params, of_samples)
    assert losses["ngan"] == pytest.approx(result.loss, rel=1e-9)
    assert 0 < losses["log"] and 0 < losses["cbrt"]
