"""The USD export: a UsdPreviewSurface bound to a sphere, the stage opens, and the measured
in-scene error of the approximation is in the stage."""

from __future__ import annotations

import numpy as np
import pytest
from fitted_examples import fitted

from export import ExportOptions, export_records
from export.usd_stage import preview_f_r, preview_mapping
from scenes.scene_defs import get_scene

CHROME = {"kd": [0.0, 0.0, 0.0], "ks": [0.64, 0.64, 0.64], "roughness": 0.01,
          "f0": [1.0, 1.0, 1.0], "f82": [0.6, 0.6, 0.65]}  # fmt: skip
GOLD = {"base_color": [1.0, 0.71, 0.29], "metallic": 1.0, "roughness": 0.3}


def options():
    spec = get_scene("three-lights")
    return ExportOptions(scene=spec.name, lights=spec.lights, camera=spec.camera,
                         fit_resolution=(40, 40))  # fmt: skip


def test_usd_stage_opens_and_binds_its_preview_surface_to_the_sphere(tmp_path):
    from pxr import Usd, UsdShade

    record = {"material": "chrome", "model": "ggx-f82", "params": CHROME}
    (result,) = export_records([record], "usd", tmp_path, options=options())
    (path,) = result.paths
    stage = Usd.Stage.Open(str(path))
    sphere = stage.GetPrimAtPath("/Root/Sphere")
    assert sphere.IsValid() and sphere.GetTypeName() == "Mesh"
    material, _ = UsdShade.MaterialBindingAPI(sphere).ComputeBoundMaterial()
    assert material.GetPath() == "/Root/Materials/M_chrome_ggx_f82"
    shader = UsdShade.Shader(stage.GetPrimAtPath("/Root/Materials/M_chrome_ggx_f82/PreviewSurface"))
    assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
    assert shader.GetInput("useSpecularWorkflow").Get() == 1
    assert tuple(shader.GetInput("specularColor").Get()) == pytest.approx((0.64, 0.64, 0.64))
    assert shader.GetInput("roughness").Get() == pytest.approx(0.1)
    note = material.GetPrim().GetDocumentation()
    assert "F82 tint" in note and "relative L2" in note and "three-lights" in note
    preview = result.info["preview"]
    assert 0.0 < preview["relative_l2"] < 0.05  # the F82 dip and ks at grazing, measured


def test_usd_preview_specular_is_gltfs_for_a_metal_and_its_error_is_measured(tmp_path):
    """glTF's metal F = c + (1 - c)(1 - v.h)^5 is the specular workflow's F with F0 = c: the
    difference left is Storm's separable Smith-Schlick G (small for a rough gold)."""
    inputs, lost = preview_mapping("gltf", GOLD)
    assert not lost and inputs["specularColor"] == pytest.approx(GOLD["base_color"])
    rng = np.random.default_rng(0)
    wi = rng.normal(size=(400, 3))
    wi[:, 2] = np.abs(wi[:, 2]) + 0.3
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = wi * np.array([-1.0, -1.0, 1.0])  # mirror pairs: h = n
    from brdf import get_model, smith_visibility

    model = get_model("gltf")
    ratio = preview_f_r(inputs, wi, wo) / model.evaluate(model.validate(GOLD), wi, wo)
    alpha, c = GOLD["roughness"] ** 2, wi[:, 2]
    schlick_g = (c / (c * (1 - alpha / 2) + alpha / 2)) ** 2
    correlated_g = 4 * c * c * np.asarray(smith_visibility(c, c, alpha))
    np.testing.assert_allclose(
        ratio, np.repeat((schlick_g / correlated_g)[:, None], 3, 1), rtol=1e-6
    )
    (result,) = export_records([{"material": "gold", "model": "gltf", "params": GOLD}],
                               "usd", tmp_path, options=options())  # fmt: skip
    assert result.info["preview"]["relative_l2"] < 0.05


def test_usd_textures_for_a_spatially_varying_fit(tmp_path):
    from pxr import Usd, UsdShade

    record = {"material": "tiles", "model": "gltf", "params": fitted("gltf"),
              "maps": {"base_color": "maps/gltf.base_color.exr", "roughness": "maps/gltf.roughness.exr"}}  # fmt: skip
    (result,) = export_records([record], "usd", tmp_path, options=ExportOptions())
    stage = Usd.Stage.Open(str(result.paths[0]))
    shader = UsdShade.Shader(stage.GetPrimAtPath("/Root/Materials/M_tiles_gltf/PreviewSurface"))
    assert shader.GetInput("useSpecularWorkflow").Get() == 0  # metallic workflow with maps
    source = shader.GetInput("diffuseColor").GetConnectedSources()[0][0].source
    texture = UsdShade.Shader(source.GetPrim())
    assert texture.GetIdAttr().Get() == "UsdUVTexture"
    assert texture.GetInput("file").Get().path == "maps/gltf.base_color.exr"
    assert "not measured" in shader.GetPrim().GetParent().GetDocumentation()
