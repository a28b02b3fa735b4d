"""Renders, image files, error metrics, the side-by-side comparison."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from brdf import DataFormatError, InvalidParameterError, UnknownNameError
from scenes import (
    Reference,
    RenderSettings,
    compare,
    load_mitsuba,
    psnr,
    read_exr,
    relative_l2,
    render,
    rmse,
    select_fits,
    tone_map,
    write_exr,
)
from scenes.mitsuba.plugins import model_bsdf_dict, register_plugins, table_bsdf_dict
from scenes.scene_defs import SCENES, parse_scene_list

TINY = {"spp": 4, "resolution": (32, 32), "seed": 7}
TINY_SETTINGS = RenderSettings(**TINY)
BLINN = {"kd": [0.4, 0.25, 0.1], "ks": [0.3, 0.3, 0.3], "exponent": 40.0}


def diffuse(kd):
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(kd)}}


@pytest.mark.parametrize("scene", list(SCENES))
def test_render_shape_deterministic_and_lit(scene):
    a = render(scene, diffuse([0.5, 0.5, 0.5]), **TINY)
    b = render(scene, diffuse([0.5, 0.5, 0.5]), **TINY)
    assert a.shape == (32, 32, 3) and a.dtype == np.float32
    assert np.array_equal(a, b)
    assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() > 0.05
    assert a[0, 0].max() == 0  # black background in the corner


def test_render_seed_changes_noise():
    a = render("ambient", diffuse([0.5, 0.5, 0.5]), **TINY)
    b = render("ambient", diffuse([0.5, 0.5, 0.5]), **{**TINY, "seed": 8})
    assert not np.array_equal(a, b)


def test_lowpoly_flat_differs_from_smooth():
    flat = render("lowpoly-flat", diffuse([0.5, 0.5, 0.5]), **TINY)
    smooth = render("lowpoly-smooth", diffuse([0.5, 0.5, 0.5]), **TINY)
    assert rmse(smooth, flat) > 0.01


def test_render_rejects_bad_arguments():
    with pytest.raises(UnknownNameError, match="three-lights"):
        render("nope", diffuse([0.5] * 3), **TINY)
    with pytest.raises(InvalidParameterError, match="spp"):
        render("ambient", diffuse([0.5] * 3), spp=0, resolution=(8, 8), seed=0)
    with pytest.raises(UnknownNameError):
        parse_scene_list("ambient,nope")


def test_exr_round_trip_exact(tmp_path):
    register_plugins()
    image = render("three-lights", model_bsdf_dict("blinn-phong", BLINN), **TINY)
    path = tmp_path / "image.exr"
    write_exr(path, image)
    back = read_exr(path)
    assert back.dtype == np.float32 and np.array_equal(back, image)
    assert [p.name for p in tmp_path.iterdir()] == ["image.exr"]  # no temp file left


def test_read_exr_rejects_garbage(tmp_path):
    path = tmp_path / "bad.exr"
    path.write_bytes(b"not an exr")
    with pytest.raises(DataFormatError, match="bad.exr"):
        read_exr(path)


def test_metrics_on_known_images():
    ref = np.zeros((4, 4, 3), np.float32)
    ref[0, 0] = 2.0
    test = ref + 0.1
    assert rmse(ref, test) == pytest.approx(0.1, rel=1e-6)
    assert psnr(ref, test) == pytest.approx(20 * math.log10(2.0 / 0.1), rel=1e-6)
    assert relative_l2(ref, test) == pytest.approx(0.1 * math.sqrt(48) / math.sqrt(12), rel=1e-6)
    assert psnr(ref, ref) == math.inf and rmse(ref, ref) == 0.0


def test_tone_map_endpoints_and_monotone():
    ramp = np.linspace(0, 2, 30, dtype=np.float32).reshape(1, 30, 1).repeat(3, axis=2)
    out = tone_map(ramp)
    assert out.dtype == np.uint8 and out[0, 0, 0] == 0 and out[0, -1, 0] == 255
    assert np.all(np.diff(out[0, :, 0].astype(int)) >= 0)
    assert tone_map(np.full((1, 1, 3), 0.5, np.float32))[0, 0, 0] == 188  # sRGB(0.5)


@pytest.mark.parametrize("scene", ["three-lights", "ambient"])
def test_table_diffuse_renders_like_mitsuba_diffuse(scene):
    kd = np.array([0.6, 0.4, 0.2])
    values = np.broadcast_to(kd / np.pi, (90, 90, 180, 3)).copy()
    reference = render(scene, diffuse(kd), **TINY)
    tabulated = render(scene, table_bsdf_dict(values), **TINY)
    assert psnr(reference, tabulated) > 60.0


def plugin_samples(params, n, seed):
    """Blinn-Phong reflectance synthesised by the Mitsuba plugin at uniform direction pairs."""
    import drjit as dr

    from brdf.samples import Samples

    mi = load_mitsuba()
    register_plugins()
    rng = np.random.default_rng(seed)

    def hemisphere(k):
        v = rng.normal(size=(k, 3))
        v[:, 2] = np.abs(v[:, 2])
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    wi, wo = hemisphere(n), hemisphere(n)
    bsdf = mi.load_dict(model_bsdf_dict("blinn-phong", params))
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(wi.T.astype(np.float32))
    value = np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(wo.T.astype(np.float32)))).T
    values = value.astype(np.float64) / wo[:, 2:3]
    weights = np.full(n, (2 * np.pi) ** 2 / n)
    return Samples(wi, wo, values, weights, {"material": "plugin-blinn-phong", "seed": seed})


def test_self_fit_renders_at_40db():
    """Blinn-Phong data made by the plugin, fitted by blinn-phong, renders >= 40 dB."""
    from fitting import fit

    result = fit("blinn-phong", plugin_samples(BLINN, 4000, seed=11), restarts=0)
    assert result.status == "converged", result.message
    reference = Reference("plugin-blinn-phong", model_bsdf_dict("blinn-phong", BLINN))
    (fitted,) = select_fits([result.to_record()], reference.names)
    for scene in ("three-lights", "grazing"):
        ref_image = render(scene, reference.bsdf, **TINY)
        fit_image = render(scene, fitted.bsdf, **TINY)
        assert psnr(ref_image, fit_image) >= 40.0, scene


def records_for(material):
    return [
        {"material": material, "model": "lambert", "params": {"kd": [0.5, 0.3, 0.2]}},
        {"material": material, "model": "blinn-phong", "params": BLINN, "status": "converged"},
        {"material": "other", "model": "phong", "params": {"kd": [0.1] * 3}},
    ]


def test_select_fits_picks_material_and_models():
    fits = select_fits(records_for("m"), ["m"], ["blinn-phong"])
    assert [f.label for f in fits] == ["blinn-phong"]
    assert [f.model for f in select_fits(records_for("m"), ["x", "m"])] == [
        "lambert",
        "blinn-phong",
    ]
    with pytest.raises(InvalidParameterError, match="materials present: m, other"):
        select_fits(records_for("m"), ["nope"])
    with pytest.raises(InvalidParameterError, match="no 'phong' record"):
        select_fits(records_for("m"), ["m"], ["phong"])


def test_compare_writes_images_figures_and_errors(tmp_path):
    reference = Reference("m", model_bsdf_dict("blinn-phong", BLINN))
    result = compare(
        reference,
        records_for("m"),
        ["three-lights", "ambient"],
        out_dir=tmp_path,
        progress=False,
        settings=TINY_SETTINGS,
    )
    names = sorted(p.name for p in (tmp_path / "m").iterdir())
    for scene in ("three-lights", "ambient"):
        for label in ("reference", "lambert", "blinn-phong"):
            assert f"{scene}.{label}.exr" in names and f"{scene}.{label}.png" in names
        assert f"{scene}.compare.png" in names
    assert not [n for n in names if n.startswith(".")]  # no temp files
    errors = json.loads((tmp_path / "errors.json").read_text())
    assert errors == json.loads(json.dumps(list(result.errors)))
    assert {(e["model"], e["scene"]) for e in errors} == {
        (m, s) for m in ("lambert", "blinn-phong") for s in ("three-lights", "ambient")
    }
    by_key = {(e["model"], e["scene"]): e for e in errors}
    assert by_key[("blinn-phong", "three-lights")]["psnr"] is None  # identical BSDF: inf dB
    assert by_key[("lambert", "three-lights")]["psnr"] < 40
    exr = read_exr(tmp_path / "m" / "three-lights.lambert.exr")
    ref = read_exr(tmp_path / "m" / "three-lights.reference.exr")
    assert by_key[("lambert", "three-lights")]["rmse"] == pytest.approx(rmse(ref, exr))
    assert "| 1 | blinn-phong |" in (tmp_path / "errors.md").read_text()


def test_compare_bad_input_writes_nothing(tmp_path):
    reference = Reference("m", model_bsdf_dict("blinn-phong", BLINN))
    out = tmp_path / "out"
    with pytest.raises(UnknownNameError):
        compare(
            reference,
            records_for("m"),
            ["nope"],
            out_dir=out,
            progress=False,
            settings=TINY_SETTINGS,
        )
    with pytest.raises(InvalidParameterError):
        compare(
            reference,
            records_for("m"),
            models=["phong"],
            out_dir=out,
            progress=False,
            settings=TINY_SETTINGS,
        )
    bad = [{"material": "m", "model": "phong", "params": {"kd": [0.1] * 3}}]
    with pytest.raises(InvalidParameterError):
        compare(reference, bad, out_dir=out, progress=False, settings=TINY_SETTINGS)
    assert not out.exists()
