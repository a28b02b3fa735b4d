"""The Mitsuba export's closest built-in BSDF: the file, the mapping, and the in-scene error of
the substitution (`scenes.mitsuba.substitution`)."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from fitted_examples import fitted

from brdf import InvalidParameterError
from cli import main
from export import export_records
from export.mitsuba_builtin import (
    IOR_RULES,
    builtin_candidates,
    conductor_fresnel,
    fresnel_mismatch,
    principled_dict,
)
from export.mitsuba_xml import dict_xml, write_mitsuba

SMALL = {"spp": 4, "resolution": (32, 32), "seed": 0}
GOLD_GGX = {  # the catalog gold's ggx fit (stride 4): blue ks above 1
    "kd": [0.00241, 0.000715, 0.0],
    "ks": [0.962, 0.984, 1.048],
    "roughness": 0.05,
    "f0": [1.0, 0.813, 0.324],
}
PLASTIC_GGX = {  # red-plastic's ggx fit (stride 4): a Beckmann material, dielectric f0
    "kd": [0.5, 0.0213, 0.0126],
    "ks": [0.4, 0.4, 0.4],
    "roughness": 0.169,
    "f0": [0.0451, 0.0421, 0.0421],
}
NORMAL = np.array([[0.0, 0.0, 1.0]])


def builtin_block(text: str) -> str:
    """The commented-out built-in element of a written file."""
    match = re.search(r"<!-- built-in [^\n]*\n(<bsdf .*</bsdf>\n)-->\n$", text, re.S)
    assert match, text
    return match.group(1)


def versioned(element: str) -> str:
    return element.replace("<bsdf ", '<bsdf version="3.0.0" ', 1)


@pytest.mark.parametrize(
    "model, params",
    [
        ("ggx", fitted("ggx")),
        ("ggx", GOLD_GGX),
        ("ggx-f82", fitted("ggx-f82")),
        ("gltf", fitted("gltf")),
        ("ggx-two-lobe", fitted("ggx-two-lobe")),
    ],  # fmt: skip
)
def test_builtin_file_parses_and_both_elements_load(tmp_path, model, params):
    from scenes import load_mitsuba, register_plugins

    mi = load_mitsuba()
    register_plugins()
    (path,) = write_mitsuba({"model": model, "params": params}, tmp_path, f"m.{model}")
    text = path.read_text()
    root = ET.parse(path).getroot()  # the whole file is well-formed XML
    assert root.get("type") == "brdf_" + model.replace("-", "_")
    assert root.get("id") == f"m.{model}"
    block = builtin_block(text)
    builtin = ET.fromstring(block)
    assert builtin.get("id") == f"m.{model}"  # same id: swap without touching references
    assert builtin.get("type") != root.get("type")
    assert "not measured" in text
    mi.load_string(versioned(ET.tostring(root, encoding="unicode")))
    mi.load_string(versioned(block))
    candidates, reason = builtin_candidates(model, params)
    assert len(candidates) == 2 and not reason
    for c in candidates:
        mi.load_dict(dict(c.bsdf))
        assert ET.fromstring(dict_xml(c.bsdf)).get("type") == c.bsdf["type"]


@pytest.mark.parametrize("f0", [0.02, 0.04, 0.3, 0.8, 0.97])
def test_ior_rules_reflect_f0_at_normal_incidence(f0):
    for rule in IOR_RULES.values():
        eta, k = rule(np.array([f0]))
        assert conductor_fresnel(1.0, eta, k)[0] == pytest.approx(f0, abs=1e-9)
    fit = fresnel_mismatch(f0, *IOR_RULES["schlick-fit"](np.array([f0])))[0]
    k_only = fresnel_mismatch(f0, *IOR_RULES["k-only"](np.array([f0])))[0]
    assert fit < k_only  # the fitted edge tint follows Schlick more closely over angle


def test_f82_fit_ior_follows_the_f82_tint_closer_than_schlicks():
    """ggx-f82's conductor: the edge tint fitted to the F82-tint curve of chromium-like f0,
    f82 is closer to that curve than the Schlick-fitted one, and reflects f0 at normal
    incidence; for f82 = 1 it is the Schlick fit."""
    from export.mitsuba_builtin import f82_curve, schlick_fit_ior

    f0, f82 = np.array([0.55, 0.55, 0.57]), np.array([0.6, 0.6, 0.65])
    target = f82_curve(f0, f82)
    fitted_ior = schlick_fit_ior(f0, f82)
    np.testing.assert_allclose(conductor_fresnel(1.0, *fitted_ior), f0, atol=1e-9)
    to_f82 = fresnel_mismatch(f0, *fitted_ior, target)
    assert np.all(to_f82 < 0.02)
    assert np.all(to_f82 < 0.25 * fresnel_mismatch(f0, *schlick_fit_ior(f0), target))
    np.testing.assert_allclose(schlick_fit_ior(f0, np.ones(3)), schlick_fit_ior(f0), rtol=1e-6)


def test_builtin_conductor_fresnel_in_mitsuba_equals_f0():
    from scenes import eval_bsdf

    f0 = [0.95, 0.6, 0.04]
    params = {"kd": [0.0] * 3, "ks": [1.0] * 3, "roughness": 0.3, "f0": f0}
    for c in builtin_candidates("ggx", params)[0]:
        assert c.bsdf["type"] == "roughconductor"
        mirror = {**c.bsdf, "eta": {"type": "rgb", "value": [0.0] * 3},
                  "k": {"type": "rgb", "value": [1.0] * 3}}  # fmt: skip  # F = 1 at every angle
        ratio = eval_bsdf(dict(c.bsdf), NORMAL, NORMAL) / eval_bsdf(mirror, NORMAL, NORMAL)
        np.testing.assert_allclose(ratio[0], f0, rtol=2e-5)


def test_blend_is_the_sum_of_diffuse_and_conductor():
    from scenes import eval_bsdf

    params = {"kd": [0.3, 0.2, 0.1], "ks": [0.5, 0.4, 0.2], "roughness": 0.3, "f0": [0.9] * 3}
    candidate = builtin_candidates("ggx", params)[0][0]
    blend = dict(candidate.bsdf)
    assert blend["type"] == "blendbsdf"
    conductor = {**blend["b"], "specular_reflectance": {"type": "rgb", "value": params["ks"]}}
    diffuse = {"type": "diffuse", "reflectance": {"type": "rgb", "value": params["kd"]}}
    rng = np.random.default_rng(2)
    wi, wo = (rng.normal(size=(32, 3)) * [1, 1, 0.4] + [0, 0, 1] for _ in range(2))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    expected = eval_bsdf(diffuse, wi, wo) + eval_bsdf(conductor, wi, wo)
    np.testing.assert_allclose(eval_bsdf(blend, wi, wo), expected, rtol=1e-5, atol=1e-7)


def test_a_blend_that_cannot_be_expressed_keeps_the_plugin_with_the_reason(tmp_path):
    params = {"kd": [1.0] * 3, "ks": [1.0] * 3, "roughness": 0.3, "f0": [0.5] * 3}
    candidates, reason = builtin_candidates("ggx", params)
    assert candidates == [] and "no blendbsdf expresses" in reason
    (path,) = write_mitsuba({"model": "ggx", "params": params}, tmp_path, "x")
    text = path.read_text()
    assert "No built-in Mitsuba BSDF" in text and "<!-- built-in" not in text
    assert ET.parse(path).getroot().get("type") == "brdf_ggx"


def test_principled_takes_an_optional_clear_coat():
    from scenes import load_mitsuba

    plain = {"base_color": [0.8, 0.2, 0.1], "metallic": 0.0, "roughness": 0.4}
    assert "clearcoat" not in principled_dict(plain)
    coated = principled_dict({**plain, "clearcoat": 0.1, "clearcoat_roughness": 0.2})
    assert coated["clearcoat"] == pytest.approx(0.4)  # principled scales its coat by 1/4
    assert coated["clearcoat_gloss"] == pytest.approx((0.1 - 0.04) / 0.099)
    assert principled_dict({**plain, "clearcoat": 1.0, "clearcoat_roughness": 0.0})[
        "clearcoat_gloss"
    ] == pytest.approx(1.0)  # alpha clamped to GTR1's 0.001
    load_mitsuba().load_dict(coated)
    with pytest.raises(InvalidParameterError, match="clearcoat_roughness"):
        principled_dict({**plain, "clearcoat": 0.5, "clearcoat_roughness": 2.0})


def test_substitution_error_is_small_for_a_conductor_and_large_for_a_mismatch():
    from scenes import RenderSettings
    from scenes.mitsuba.substitution import measure_substitution

    settings = RenderSettings(**SMALL)
    near = measure_substitution({"material": "gold", "model": "ggx", "params": GOLD_GGX},
                                ("three-lights", "grazing"), settings=settings)  # fmt: skip
    far = measure_substitution({"material": "plastic", "model": "ggx", "params": PLASTIC_GGX},
                               ("three-lights", "grazing"), settings=settings)  # fmt: skip
    assert near.chosen.label == far.chosen.label == "schlick-fit"
    near_l2 = {e["scene"]: e["relative_l2"] for e in near.errors}
    far_l2 = {e["scene"]: e["relative_l2"] for e in far.errors}
    assert near_l2["three-lights"] < 0.01 and near_l2["grazing"] < 0.03
    assert far_l2["grazing"] > 0.1 > 5 * near_l2["grazing"]
    k_only = {e["scene"]: e["relative_l2"] for e in near.candidates["k-only"]}
    assert k_only["grazing"] > near_l2["grazing"]  # the measurement, not a guess, picks
    assert near.measured.errors[0][0] == "three-lights"


def test_a_glTF_clear_coat_is_closer_as_a_ggx_coat_than_as_principled_s_own():
    from scenes import RenderSettings
    from scenes.mitsuba.substitution import measure_substitution

    params = {"base_color": [0.6, 0.35, 0.08], "metallic": 0.9, "roughness": 0.45,
              "clearcoat": 0.8, "clearcoat_roughness": 0.12}  # fmt: skip
    record = {"material": "paint", "model": "gltf-clearcoat", "params": params}
    found = measure_substitution(record, ("three-lights",), settings=RenderSettings(**SMALL))
    l2 = {label: errors[0]["relative_l2"] for label, errors in found.candidates.items()}
    assert found.chosen.label == "principled+ggx-coat"
    assert l2["principled+ggx-coat"] < 0.1 < l2["principled"]  # GTR1's tail is not GGX's


def write_params(tmp_path, records) -> str:
    """A params.json of `records` with the fields `fitting.read_params` requires."""
    fit = {"metric": "ngan", "loss": 0.0, "rmse": 0.0, "iterations": 1, "time_s": 0.0,
           "status": "converged"}  # fmt: skip
    path = tmp_path / "params.json"
    path.write_text(json.dumps([{**fit, **r} for r in records]))
    return str(path)


def test_cli_prints_the_substitution_and_records_it_in_the_file(tmp_path, capsys):
    params = write_params(tmp_path, [
        {"material": "gold", "model": "ggx", "params": GOLD_GGX},
        {"material": "paint", "model": "phong", "params": fitted("phong")},
    ])  # fmt: skip
    out = tmp_path / "out"
    code = main(["export", params, "--format", "mitsuba", "--out-dir", str(out),
                 "--spp", "4", "--resolution", "32x32"])  # fmt: skip
    printed = capsys.readouterr().out
    assert code == 0
    line = re.search(r"^gold\.ggx: roughconductor\+diffuse \[schlick-fit\] in three-lights: "
                     r"rel L2 (\S+), PSNR (\S+) dB \(32x32, 4 spp\)$", printed, re.M)  # fmt: skip
    assert line and float(line.group(1)) < 0.01, printed
    assert "paint.phong" not in printed  # no built-in for phong: nothing measured
    text = (out / "gold.ggx.xml").read_text()
    assert f"three-lights: rel. L2 {float(line.group(1)):.4f}" in text
    assert "(32x32, 4 spp, seed 0, built-in vs plugin)" in text
    phong = (out / "paint.phong.xml").read_text()
    assert "built-in" not in phong and 'type="brdf_phong"' in phong
    assert ET.fromstring(phong.split("-->\n", 1)[1]).get("type") == "brdf_phong"


def test_cli_refuses_a_bad_scene_before_writing(tmp_path, capsys):
    params = write_params(tmp_path, [{"material": "gold", "model": "ggx", "params": GOLD_GGX}])
    out = tmp_path / "out"
    code = main(["export", params, "--format", "mitsuba", "--out-dir", str(out),
                 "--scene", "three-lights,nowhere"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "unknown scene 'nowhere'" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_export_records_without_measurement_says_so(tmp_path):
    (result,) = export_records(
        [{"material": "m", "model": "gltf", "params": fitted("gltf"), "substitution": "forged"}],
        "mitsuba",
        tmp_path,
    )
    text = result.paths[0].read_text()
    assert "Substitution error: not measured" in text and "principled" in builtin_block(text)
    assert result.info == {}


def test_a_name_with_double_hyphens_stays_a_valid_comment(tmp_path):
    (path,) = write_mitsuba({"model": "ggx", "params": fitted("ggx")}, tmp_path, "a--b.ggx")
    text = path.read_text()
    ET.parse(path)
    assert ET.fromstring(builtin_block(text)).get("id") == "a--b.ggx"  # once uncommented


def test_principled_has_f0_004_and_alpha_roughness_squared():
    from scenes import eval_bsdf

    # a black dielectric: only the specular lobe, F0 of eta 1.5; a white mirror conductor of
    # alpha = roughness^2 has the same lobe with F = 1
    black = principled_dict({"base_color": [0.0] * 3, "metallic": 0.0, "roughness": 0.3})
    mirror = {"type": "roughconductor", "distribution": "ggx", "alpha": 0.09,
              "eta": {"type": "rgb", "value": [0.0] * 3},
              "k": {"type": "rgb", "value": [1.0] * 3}}  # fmt: skip
    ratio = eval_bsdf(black, NORMAL, NORMAL) / eval_bsdf(mirror, NORMAL, NORMAL)
    np.testing.assert_allclose(ratio[0], 0.04, rtol=1e-4)


def test_a_black_ggx_is_a_black_diffuse_and_the_coat_keeps_only_principled():
    black = {"kd": [0.0] * 3, "ks": [0.0] * 3, "roughness": 0.3, "f0": [0.5] * 3}
    (candidate, _), reason = builtin_candidates("ggx", black)
    assert candidate.bsdf == {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0] * 3}}
    coated = {"base_color": [0.8] * 3, "metallic": 0.0, "roughness": 0.4, "clearcoat": 0.5,
              "clearcoat_roughness": 0.1}  # fmt: skip
    labels = [c.label for c in builtin_candidates("gltf-clearcoat", coated)[0]]
    assert labels == ["principled", "principled+ggx-coat"]
