"""Fitted materials as MaterialX documents: an OpenPBR Surface (``open_pbr_surface``, MaterialX
1.39's OpenPBR 1.1) per record, plus glTF's own ``gltf_pbr`` for the glTF models, built with
the ``materialx`` package; and MaterialX's GLSL generator run on them.

Mapping (stated again in each file's doc strings; alpha is the toolkit's GGX alpha, OpenPBR's
``specular_roughness`` r has alpha = r^2, as glTF's roughness):

- ``lambert``: base_color = kd, specular_weight 0: exact (OpenPBR's diffuse is EON at
  ``base_diffuse_roughness`` 0, which is Lambert).
- ``ggx``, ``ggx-f82`` **metal lobe** (chosen when mean(f0) >= `METAL_F0`): base_metalness 1,
  base_color = f0, specular_color = f82 (ggx: white, F82 = 1 is Schlick), specular_weight =
  mean(ks), specular_roughness = sqrt(alpha). OpenPBR's metal is ``generalized_schlick_bsdf``
  with F0 = base_color, F82 = specular_color, F90 = 1, exponent 5: the model's Fresnel exactly
  (MaterialX's expression, unclamped). Not represented: kd (a metal has no diffuse) and the
  colour of ks (specular_weight is a scalar).
- ``ggx``, ``ggx-f82`` **dielectric lobe** (mean(f0) < `METAL_F0`): base_metalness 0,
  base_color = kd, specular_ior from mean(f0) (f0 = ((n - 1) / (n + 1))^2), specular_color = ks
  (OpenPBR's tint of the dielectric reflection), specular_weight 1. Not represented: the
  colour of f0 and f82 (OpenPBR's dielectric Fresnel is the exact one of the IOR).
- ``ggx-two-lobe``: as ``ggx``, plus coat_weight = min(coat, 1), coat_roughness =
  sqrt(coat_roughness), coat_ior 1.5 (F0 0.04), coat_darkening 0.
- ``gltf``: base_color, base_metalness = metallic, specular_roughness = roughness,
  specular_ior 1.5, specular_weight 1, specular_color white; and a second material with
  ``gltf_pbr`` (base_color, metallic, roughness): glTF's BRDF as MaterialX codes it.
- ``gltf-clearcoat``: the same, plus coat_weight = clearcoat, coat_roughness =
  clearcoat_roughness, coat_ior 1.5, coat_darkening 0 (``gltf_pbr``: clearcoat,
  clearcoat_roughness).

Where OpenPBR's lobes are not the toolkit's models (all of MaterialX's GLSL, measured in
`studies.materialx_check`): every GGX lobe carries Turquin's multiple-scattering energy
compensation 1 + F (1 - E(mu_o)) / E(mu_o) (E the lobe's directional albedo, MaterialX's
analytic fit); the dielectric reflection uses the exact Fresnel of the IOR, not Schlick's,
and is layered over the diffuse, which it darkens by 1 - E_spec(mu_o) (albedo scaling); the
coat layers the same way (the toolkit's two-lobe coat adds) and roughens the base under it
(r_base = min(1, 2 r_coat^4 + r^4)^(1/4) at full coat).

Spatially varying fits: a record carrying ``"maps"`` (parameter -> image path, e.g.
``maps/gltf.base_color.exr``, written by ``brdf-fit fit-svbrdf``) gets an ``image`` node
per mapped parameter (``texcoord`` UVs, row 0 at v = 0 as the maps are written: MaterialX
reads v = 0 at the bottom row, so the image nodes' texcoords flip v) connected to the input,
with the same conversion as the constant (sqrt for the roughness of ggx models).

Only `brdf` and `materialx` are imported; MaterialX is loaded on first use.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from brdf import InvalidParameterError, get_model

from .pbr_models import PBR_MODELS

MATERIALX_MODELS = PBR_MODELS
"""The models whose records the MaterialX export takes (the Phong family and Beckmann's
Torrance-Sparrow have no OpenPBR lobe)."""
METAL_F0 = 0.2
"""mean(f0) at and above which a ggx / ggx-f82 record maps to OpenPBR's metal lobe."""
COAT_IOR = 1.5


def load_materialx():
    """The ``MaterialX`` module (`InvalidParameterError` naming the package when missing)."""
    try:
        import MaterialX as mx
    except ImportError:
        raise InvalidParameterError(
            "the materialx package is not installed: .venv/bin/pip install 'materialx>=1.39,<1.40'"
        ) from None
    return mx


@functools.cache
def standard_libraries():
    """MaterialX's standard data libraries (stdlib, pbrlib, bxdf, lights), loaded once."""
    mx = load_materialx()
    stdlib = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), stdlib)
    return stdlib


def _mean(value) -> float:
    return float(np.mean(np.asarray(value, dtype=np.float64)))


def _rgb(value) -> tuple[float, float, float]:
    v = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,))
    return (float(v[0]), float(v[1]), float(v[2]))


def ior_from_f0(f0: float) -> float:
    """n with ((n - 1) / (n + 1))^2 = f0 (f0 in [0, 1)); 1 for f0 = 0."""
    root = math.sqrt(min(max(f0, 0.0), 0.999999))
    return (1.0 + root) / (1.0 - root)


def lobe_of(model_name: str, params: Mapping) -> str:
    """``"metal"``, ``"dielectric"`` or ``"diffuse"``: the OpenPBR lobe a record maps to."""
    name = get_model(model_name).name
    if name == "lambert":
        return "diffuse"
    if name in ("gltf", "gltf-clearcoat"):
        return "metal" if float(params["metallic"]) >= 0.5 else "dielectric"
    return "metal" if _mean(params["f0"]) >= METAL_F0 else "dielectric"


def openpbr_mapping(model_name: str, params: Mapping) -> tuple[dict, list[str], str]:
    """(input name -> value, what is not represented, the lobe) of a validated record.

    Values are floats or RGB tuples; ``roughness`` inputs are OpenPBR's r (alpha = r^2).
    """
    model = get_model(model_name)
    p = model.validate(params)
    lobe = lobe_of(model.name, p)
    lost: list[str] = []
    inputs: dict = {"base_weight": 1.0, "base_diffuse_roughness": 0.0}
    if model.name == "lambert":
        inputs.update(base_color=_rgb(p["kd"]), base_metalness=0.0, specular_weight=0.0)
    elif model.name in ("gltf", "gltf-clearcoat"):
        inputs.update(
            base_color=_rgb(p["base_color"]), base_metalness=float(p["metallic"]),
            specular_roughness=float(p["roughness"]), specular_ior=1.5, specular_weight=1.0,
            specular_color=(1.0, 1.0, 1.0),
        )  # fmt: skip
        if model.name == "gltf-clearcoat":
            inputs.update(
                coat_weight=float(p["clearcoat"]), coat_roughness=float(p["clearcoat_roughness"]),
                coat_ior=COAT_IOR, coat_darkening=0.0,
            )  # fmt: skip
    else:
        inputs["specular_roughness"] = math.sqrt(float(p["roughness"]))
        f82 = p.get("f82", np.ones(3))
        if lobe == "metal":
            inputs.update(
                base_metalness=1.0, base_color=_rgb(p["f0"]), specular_color=_rgb(f82),
                specular_weight=_mean(p["ks"]),
            )  # fmt: skip
            if np.any(p["kd"] > 0):
                lost.append(f"kd {_fmt(p['kd'])} (a metal has no diffuse)")
            if np.ptp(p["ks"]) > 0:
                lost.append(f"the colour of ks {_fmt(p['ks'])} (specular_weight is its mean)")
        else:
            inputs.update(
                base_metalness=0.0, base_color=_rgb(p["kd"]), specular_color=_rgb(p["ks"]),
                specular_weight=1.0, specular_ior=ior_from_f0(_mean(p["f0"])),
            )  # fmt: skip
            if np.ptp(p["f0"]) > 0:
                lost.append(f"the colour of f0 {_fmt(p['f0'])} (the IOR is of its mean)")
            if np.any(f82 < 1):
                lost.append(f"f82 {_fmt(f82)} (the dielectric Fresnel is the IOR's)")
        if model.name == "ggx-two-lobe":
            inputs.update(
                coat_weight=min(float(p["coat"]), 1.0),
                coat_roughness=math.sqrt(float(p["coat_roughness"])), coat_ior=COAT_IOR,
                coat_darkening=0.0,
            )  # fmt: skip
            if float(p["coat"]) > 1:
                lost.append(f"coat {float(p['coat']):.4g} above 1 (coat_weight is at most 1)")
    return inputs, lost, lobe


def gltf_pbr_mapping(model_name: str, params: Mapping) -> dict:
    """``gltf_pbr`` inputs of a validated glTF record."""
    p = get_model(model_name).validate(params)
    inputs = {
        "base_color": _rgb(p["base_color"]),
        "metallic": float(p["metallic"]),
        "roughness": float(p["roughness"]),
    }
    if "clearcoat" in p:
        inputs.update(
            clearcoat=float(p["clearcoat"]), clearcoat_roughness=float(p["clearcoat_roughness"])
        )
    return inputs


def _fmt(value) -> str:
    values = np.atleast_1d(np.asarray(value, dtype=np.float64))
    return (
        "(" + ", ".join(f"{v:.4g}" for v in values) + ")" if values.size > 1 else f"{values[0]:.4g}"
    )


def _set(node, name: str, value) -> None:
    mx = load_materialx()
    if isinstance(value, tuple):
        node.setInputValue(name, mx.Color3(*value))
    else:
        node.setInputValue(name, float(value))


_MAPPED = {
    # parameter -> (OpenPBR input, conversion) for the models whose inputs take maps directly
    "gltf": {"base_color": ("base_color", None), "metallic": ("base_metalness", None),
             "roughness": ("specular_roughness", None)},
    "gltf-clearcoat": {"base_color": ("base_color", None), "metallic": ("base_metalness", None),
                       "roughness": ("specular_roughness", None),
                       "clearcoat": ("coat_weight", None),
                       "clearcoat_roughness": ("coat_roughness", None)},
    "lambert": {"kd": ("base_color", None)},
}  # fmt: skip
"""Per model: the maps an OpenPBR input reads (ggx models: see `_ggx_mapped`)."""


def _ggx_mapped(lobe: str) -> dict:
    if lobe == "metal":
        return {"f0": ("base_color", None), "f82": ("specular_color", None),
                "roughness": ("specular_roughness", "sqrt")}  # fmt: skip
    return {"kd": ("base_color", None), "ks": ("specular_color", None),
            "roughness": ("specular_roughness", "sqrt")}  # fmt: skip


def _connect_map(doc, node, stem: str, param: str, target: str, file: str, colour: bool, op):
    """An ``image`` node reading `file` into input `target` of `node` (through ``sqrt``)."""
    kind = "color3" if colour else "float"
    uv = doc.addNode("texcoord", f"uv_{stem}_{param}", "vector2")
    flip = doc.addNode("multiply", f"flip_{stem}_{param}", "vector2")
    flip.setConnectedNode("in1", uv)
    flip.setInputValue("in2", load_materialx().Vector2(1.0, -1.0))
    image = doc.addNode("image", f"map_{stem}_{param}", kind)
    image.setInputValue("file", file, "filename")
    image.setConnectedNode("texcoord", flip)
    image.setInputValue("uaddressmode", "periodic")
    image.setInputValue("vaddressmode", "periodic")
    image.setDocString(f"the fitted {param} map (row 0 at v = 0, linear)")
    source = image
    if op == "sqrt":
        source = doc.addNode("sqrt", f"sqrt_{stem}_{param}", kind)
        source.setConnectedNode("in", image)
        source.setDocString("OpenPBR's specular_roughness r has alpha = r^2: r = sqrt(alpha)")
    node.addInputFromNodeDef(target)
    node.setConnectedNode(target, source)


def material_names(stem: str, model_name: str) -> tuple[str, ...]:
    """The material names of a record's document: ``M_<stem>`` (OpenPBR) and, for glTF,
    ``M_<stem>_gltf_pbr``."""
    name = "M_" + _element_name(stem)
    if get_model(model_name).name in ("gltf", "gltf-clearcoat"):
        return (name, name + "_gltf_pbr")
    return (name,)


def _element_name(stem: str) -> str:
    return "".join(c if c.isalnum() or c == "_" else "_" for c in stem)


def materialx_document(record: Mapping, stem: str):
    """The MaterialX document of one params.json record (see the module docstring).

    **Arguments:**

    - `record`: a params.json record (``material``, ``model``, ``params``; optionally
      ``maps``: parameter -> image path, for spatially varying fits).
    - `stem`: the base of the element names (``gold.ggx-f82`` -> ``SR_gold_ggx_f82``).

    **Returns:**

    A ``MaterialX.Document`` whose data library is MaterialX's standard one, with the
    materials `material_names` lists.
    """
    mx = load_materialx()
    model = get_model(record["model"])
    if model.name not in MATERIALX_MODELS:
        raise InvalidParameterError(
            f"the materialx export takes records of {', '.join(MATERIALX_MODELS)} only; "
            f"{record.get('material')}/{model.name} is not one"
        )
    params = model.validate(record["params"])
    inputs, lost, lobe = openpbr_mapping(model.name, params)
    name = _element_name(stem)
    doc = mx.createDocument()
    doc.setDataLibrary(standard_libraries())
    maps = dict(record.get("maps") or {})
    note = (
        f"{record.get('material')} fitted with brdf-fit's {model.name} ({model.formula}); "
        f"mapped to OpenPBR's {lobe} lobe"
        + (f"; not represented: {'; '.join(lost)}" if lost else "; nothing dropped")
        + ". OpenPBR differs by its GGX energy compensation, its exact dielectric Fresnel and "
        "its albedo-scaled layering (export/materialx_doc.py)."
    )
    doc.setDocString(note)
    shader = doc.addNode("open_pbr_surface", f"SR_{name}", "surfaceshader")
    shader.setDocString(_mapping_text(model.name, lobe))
    for key, value in inputs.items():
        _set(shader, key, value)
    mapped = _ggx_mapped(lobe) if model.name.startswith("ggx") else _MAPPED.get(model.name, {})
    for param, file in maps.items():
        if param in mapped:
            target, op = mapped[param]
            colour = model.parameter(param).colour
            _connect_map(doc, shader, name, param, target, str(file), colour, op)
    names = material_names(stem, model.name)
    doc.addMaterialNode(names[0], shader)
    if len(names) > 1:
        gltf = doc.addNode("gltf_pbr", f"SR_{name}_gltf_pbr", "surfaceshader")
        gltf.setDocString(
            "glTF 2.0 metallic-roughness as MaterialX's gltf_pbr: base_color, metallic, "
            "roughness (alpha = roughness^2) as fitted"
            + (
                ", clearcoat and clearcoat_roughness (KHR_materials_clearcoat)"
                if "clearcoat" in params
                else ""
            )
        )
        for key, value in gltf_pbr_mapping(model.name, params).items():
            _set(gltf, key, value)
        for param, file in maps.items():
            if param in gltf_pbr_mapping(model.name, params):
                _connect_map(doc, gltf, name + "_gltf", param, param, str(file),
                             model.parameter(param).colour, None)  # fmt: skip
        doc.addMaterialNode(names[1], gltf)
    return doc


def _mapping_text(model_name: str, lobe: str) -> str:
    if model_name == "lambert":
        return "lambert kd -> base_color, specular_weight 0 (EON at roughness 0 is Lambert)"
    if model_name in ("gltf", "gltf-clearcoat"):
        text = ("gltf base_color -> base_color, metallic -> base_metalness, roughness -> "
                "specular_roughness (both alpha = r^2), specular_ior 1.5 (F0 0.04)")  # fmt: skip
        if model_name == "gltf-clearcoat":
            text += (", clearcoat -> coat_weight, clearcoat_roughness -> coat_roughness, coat_ior "
                     "1.5, coat_darkening 0")  # fmt: skip
        return text
    if lobe == "metal":
        text = (f"{model_name} metal lobe: f0 -> base_color (F0), f82 -> specular_color (F82 "
                "tint; 1 for ggx), mean(ks) -> specular_weight, sqrt(alpha) -> "
                "specular_roughness; kd dropped")  # fmt: skip
    else:
        text = (f"{model_name} dielectric lobe: kd -> base_color, ks -> specular_color (tint), "
                "mean(f0) -> specular_ior = (1 + sqrt f0) / (1 - sqrt f0), sqrt(alpha) -> "
                "specular_roughness; f82 dropped")  # fmt: skip
    if model_name == "ggx-two-lobe":
        text += "; coat -> coat_weight, sqrt(coat_roughness) -> coat_roughness, coat_ior 1.5"
    return text


def validate_document(doc) -> None:
    """`InvalidParameterError` with MaterialX's message when ``doc.validate()`` fails."""
    ok, message = doc.validate()
    if not ok:
        raise InvalidParameterError(f"MaterialX document does not validate: {message.strip()}")


def write_materialx(record: Mapping, out_dir, stem: str) -> list[Path]:
    """Write ``<out_dir>/<stem>.mtlx`` (validated before writing) and return its path."""
    mx = load_materialx()
    doc = materialx_document(record, stem)
    validate_document(doc)
    path = Path(out_dir) / f"{stem}.mtlx"
    options = mx.XmlWriteOptions()
    options.writeXIncludeEnable = False
    text = mx.writeToXmlString(doc, options)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return [path]


def generate_glsl(doc, material: str, *, lights: int = 1) -> tuple[str, str]:
    """(vertex, pixel) GLSL 400 sources of `material` from MaterialX's own GLSL generator
    (``GlslShaderGenerator``), with `lights` directional light slots, no environment
    lighting (``SPECULAR_ENVIRONMENT_NONE``), no shadows and no sRGB encoding of the output:
    the pixel shader writes the reflected radiance sum over the lights, linear."""
    mx = load_materialx()
    from MaterialX import PyMaterialXGenGlsl as mx_glsl
    from MaterialX import PyMaterialXGenShader as mx_gen

    generator = mx_glsl.GlslShaderGenerator.create()
    context = mx_gen.GenContext(generator)
    context.registerSourceCodeSearchPath(mx.getDefaultDataSearchPath())
    options = context.getOptions()
    options.hwSpecularEnvironmentMethod = (
        mx_gen.HwSpecularEnvironmentMethod.SPECULAR_ENVIRONMENT_NONE
    )
    options.hwMaxActiveLightSources = lights
    options.hwShadowMap = False
    options.hwAmbientOcclusion = False
    options.hwSrgbEncodeOutput = False
    options.fileTextureVerticalFlip = False
    light = standard_libraries().getNodeDef("ND_directional_light")
    mx_gen.HwShaderGenerator.bindLightShader(light, 1, context)
    element = doc.getChild(material)
    if element is None:
        raise InvalidParameterError(f"the document has no material {material!r}")
    shader = generator.generate(_element_name(material), element, context)
    pixel = shader.getSourceCode(mx_gen.PIXEL_STAGE)
    if "u_refractionTwoSided" in pixel and "uniform bool u_refractionTwoSided" not in pixel:
        # MaterialX 1.39.5 without an environment reads this uniform in its transmission
        # code without declaring it; declared here with its default
        pixel = pixel.replace(
            "uniform vec3 u_viewPosition", "uniform bool u_refractionTwoSided = false;\n"
            "uniform vec3 u_viewPosition", 1,
        )  # fmt: skip
    return shader.getSourceCode(mx_gen.VERTEX_STAGE), pixel
