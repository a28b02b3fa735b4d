"""The MaterialX export: documents that validate, MaterialX's own GLSL of them compiled and run
on Mesa, agreeing with the JAX model where OpenPBR's lobes are the model's."""

from __future__ import annotations

import pytest
from fitted_examples import fitted

from brdf import InvalidParameterError
from export import export_records
from export.formats import PBR_MODELS
from export.materialx_doc import generate_glsl, materialx_document, standard_libraries
from studies.materialx_check import CASES, check_case, check_pairs

CHROME = {"kd": [0.01, 0.01, 0.01], "ks": [0.9, 0.9, 0.9], "roughness": 0.01,
          "f0": [0.55, 0.55, 0.57], "f82": [0.6, 0.6, 0.65]}  # fmt: skip


def read_document(path):
    import MaterialX as mx

    doc = mx.createDocument()
    mx.readFromXmlFile(doc, str(path))
    doc.setDataLibrary(standard_libraries())
    return doc


@pytest.mark.parametrize("name", PBR_MODELS)
def test_materialx_document_of_every_model_validates_and_states_its_mapping(name, tmp_path):
    params = CHROME if name == "ggx-f82" else fitted(name)
    (result,) = export_records([{"material": "m", "model": name, "params": params}],
                               "materialx", tmp_path)  # fmt: skip
    (path,) = result.paths
    assert path.name == f"m.{name}.mtlx"
    doc = read_document(path)
    ok, message = doc.validate()
    assert ok, message
    assert (
        name in doc.getDocString()
        and "not represented" in doc.getDocString()
        or ("nothing dropped" in doc.getDocString())
    )
    shader = doc.getNode(f"SR_m_{name.replace('-', '_')}")
    assert shader.getCategory() == "open_pbr_surface" and "->" in shader.getDocString()
    if name.startswith("gltf"):
        assert doc.getNode(f"SR_m_{name.replace('-', '_')}_gltf_pbr").getCategory() == "gltf_pbr"


def test_materialx_ggx_f82_maps_f0_and_f82_to_the_metal_lobe():
    doc = materialx_document({"material": "chrome", "model": "ggx-f82", "params": CHROME}, "c")
    shader = doc.getNode("SR_c")
    assert shader.getInputValue("base_metalness") == 1.0
    assert list(shader.getInputValue("base_color").asTuple()) == pytest.approx(CHROME["f0"])
    assert list(shader.getInputValue("specular_color").asTuple()) == pytest.approx(CHROME["f82"])
    assert shader.getInputValue("specular_roughness") == pytest.approx(0.1)
    assert shader.getInputValue("specular_weight") == pytest.approx(0.9)
    assert "kd (0.01, 0.01, 0.01)" in doc.getDocString()


def test_materialx_glsl_compiles_and_runs_on_mesa_agreeing_where_the_lobes_coincide():
    """Metals: MaterialX's GLSL is the model times its GGX energy compensation, to float32
    rounding; the diffuse and the dielectrics differ by OpenPBR's layering (bounded here)."""
    wi, wo = check_pairs()
    wi, wo = wi[::3], wo[::3]
    rows = {}
    for material, model, params in CASES:
        if (material, model) in {("chrome", "ggx-f82"), ("gold", "gltf"), ("diffuse", "lambert")}:
            for row in check_case(material, model, params, wi, wo):
                rows[row.shader] = row
    assert rows["M_chrome_ggx_f82"].compensated < 1e-4
    assert 1.0 < rows["M_chrome_ggx_f82"].compensation_max < 1.2
    assert (
        rows["M_gold_gltf"].compensated < 1e-4 and rows["M_gold_gltf_gltf_pbr"].compensated < 1e-4
    )
    assert rows["M_diffuse_lambert"].raw_median < 0.05


def test_materialx_maps_become_image_nodes_that_generate():
    record = {"material": "tile", "model": "gltf", "params": fitted("gltf"),
              "maps": {"base_color": "maps/gltf.base_color.exr", "roughness": "maps/gltf.roughness.exr"}}  # fmt: skip
    doc = materialx_document(record, "tile.gltf")
    ok, message = doc.validate()
    assert ok, message
    files = {n.getInputValue("file") for n in doc.getNodes() if n.getCategory() == "image"}
    assert files == {"maps/gltf.base_color.exr", "maps/gltf.roughness.exr"}
    assert doc.getNode("SR_tile_gltf").getConnectedNode("base_color").getCategory() == "image"
    vertex, pixel = generate_glsl(doc, "M_tile_gltf")
    assert "texcoord" in vertex and "sampler2D" in pixel


def test_materialx_export_takes_pbr_models_only():
    record = {"material": "m", "model": "phong", "params": fitted("phong")}
    with pytest.raises(InvalidParameterError, match="materialx export takes records of lambert"):
        export_records([record], "materialx", "/nonexistent-not-written")
