"""Fitted materials as USD stages: a ``UsdPreviewSurface`` material bound to a UV sphere, written
with ``usd-core`` (``pxr``), and the measured in-scene error of that approximation.

Mapping (specular workflow, ``useSpecularWorkflow`` 1, for constant records):

- ``ggx``, ``ggx-f82``, ``ggx-two-lobe``: diffuseColor = kd, specularColor = ks f0 (the
  reflectance at normal incidence, clamped to 1), roughness = sqrt(alpha);
  ``ggx-two-lobe`` also clearcoat = min(coat, 1), clearcoatRoughness = sqrt(coat_roughness).
- ``gltf``, ``gltf-clearcoat``: diffuseColor = (1 - metallic) base_color, specularColor =
  mix(0.04, base_color, metallic) (glTF's F0; its specular term is then exactly glTF's
  mix of fresnel_mix and conductor_fresnel), roughness = roughness; clearcoat, clearcoatRoughness.
- ``lambert``: diffuseColor = kd, specularColor 0, roughness 1.

What UsdPreviewSurface cannot represent (its BRDF as Hydra Storm's ``previewSurface.glslfx``
draws it, `preview_f_r`): the specular workflow's Fresnel is mix(specularColor, 1,
(1 - v.h)^5), so F90 is always 1 and there is no specular weight: a fit's ks below 1 reaches
1 at grazing instead of ks (chrome's ggx fit, ks 0.64 with f0 1), and the F82 tint of
``ggx-f82`` is lost (Schlick's curve of ks f0 instead); the diffuse is darkened by
1 - F(v.h), which the toolkit's kd / pi is not (glTF's is, for its dielectric); G is the
separable Smith-Schlick k = alpha / 2, not the height-correlated G2; the clear coat has no
Fresnel at all (its F is clearcoatColor, white, at every angle: no coat Fresnel tint, no
rise towards grazing), where the toolkit's coats have Schlick's F0 0.04; and Lambert keeps a
grazing specular (F = (1 - v.h)^5 with specularColor 0). The in-scene error of the
substitution (`measure_preview`) is that of the stage's material against the fitted model,
rendered on the unit sphere by `export.scene_eval` in the export's scene (linear relative L2
and PSNR, as the d3d9 export reports its own), written into the stage's documentation.

Spatially varying fits: a record carrying ``"maps"`` (parameter -> image path, row 0 of
every map at v = 0) gets ``UsdUVTexture`` readers (``sourceColorSpace`` raw, ``st`` from a
``UsdPrimvarReader_float2``; USD reads t = 0 at an image's bottom row, so the sphere's ``st``
is (u, 1 - v), v = theta / pi from the north pole) for the parameters that map one to one:
the glTF models in the metallic workflow (base_color -> diffuseColor, metallic, roughness,
clearcoat, clearcoat_roughness -> clearcoatRoughness) and kd -> diffuseColor for the ggx
models (their specularColor = ks f0 and roughness sqrt(alpha) are products and roots that a
texture reader cannot form: those stay the record's constants).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from brdf import InvalidParameterError, get_model

from .pbr_models import PBR_MODELS

SPHERE_RINGS = 32
SPHERE_SEGMENTS = 64
_ROUGHNESS_FLOOR = 0.001  # Storm's max(0.001, roughness)


def load_pxr():
    """``(Usd, UsdGeom, UsdShade, Sdf, Gf)`` (`InvalidParameterError` naming the package)."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade
    except ImportError:
        raise InvalidParameterError(
            "the usd-core package is not installed: .venv/bin/pip install 'usd-core>=26.11,<27'"
        ) from None
    return Usd, UsdGeom, UsdShade, Sdf, Gf


def _rgb(value) -> tuple[float, float, float]:
    v = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,))
    return (float(v[0]), float(v[1]), float(v[2]))


def preview_mapping(model_name: str, params: Mapping) -> tuple[dict, list[str]]:
    """(UsdPreviewSurface input -> value, what is not represented) of a record."""
    model = get_model(model_name)
    if model.name not in PBR_MODELS:
        raise InvalidParameterError(
            f"the usd export takes records of {', '.join(PBR_MODELS)} only; {model.name} is not one"
        )
    p = model.validate(params)
    inputs: dict = {"useSpecularWorkflow": 1, "clearcoat": 0.0, "clearcoatRoughness": 0.01}
    lost: list[str] = []
    if model.name == "lambert":
        inputs.update(diffuseColor=_rgb(p["kd"]), specularColor=(0.0, 0.0, 0.0), roughness=1.0)
        lost.append("a grazing specular remains (F = (1 - v.h)^5 at specularColor 0)")
    elif model.name.startswith("gltf"):
        m, base = float(p["metallic"]), np.asarray(p["base_color"])
        inputs.update(
            diffuseColor=_rgb((1.0 - m) * base), specularColor=_rgb((1 - m) * 0.04 + m * base),
            roughness=float(p["roughness"]),
        )  # fmt: skip
        if "clearcoat" in p:
            inputs.update(clearcoat=float(p["clearcoat"]),
                          clearcoatRoughness=float(p["clearcoat_roughness"]))  # fmt: skip
            lost.append("the coat's Fresnel (UsdPreviewSurface's coat reflects 1 at every angle)")
    else:
        ks, f0 = np.asarray(p["ks"]), np.asarray(p["f0"])
        inputs.update(
            diffuseColor=_rgb(p["kd"]), specularColor=_rgb(np.minimum(ks * f0, 1.0)),
            roughness=math.sqrt(float(p["roughness"])),
        )  # fmt: skip
        if np.any(np.abs(ks - 1.0) > 1e-6):
            lost.append(f"ks {_fmt(ks)} at grazing (F90 is 1; specularColor = ks f0)")
        if "f82" in p and np.any(p["f82"] < 1):
            lost.append(f"the F82 tint {_fmt(p['f82'])} (Schlick's curve instead)")
        if model.name == "ggx-two-lobe":
            inputs.update(clearcoat=min(float(p["coat"]), 1.0),
                          clearcoatRoughness=math.sqrt(float(p["coat_roughness"])))  # fmt: skip
            lost.append("the coat's Fresnel F0 0.04 (UsdPreviewSurface's coat reflects 1)")
    return inputs, lost


def _fmt(value) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in np.atleast_1d(value)) + ")"


def preview_f_r(inputs: Mapping, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """f_r (N, 3) of UsdPreviewSurface as Hydra Storm's ``previewSurface.glslfx`` evaluates
    it (with the exact pi and no epsilons): D GGX of alpha = roughness^2, G = G1(l) G1(v) with
    G1 = n.x / (n.x (1 - k) + k), k = alpha / 2; F = mix(F0, F90, (1 - v.h)^5) with F0 =
    specularColor, F90 = 1 (specular workflow) or F0 = 0.04 mix(1, diffuseColor, metallic),
    F90 = mix(1, diffuseColor, metallic) and the diffuse times 1 - metallic (metallic
    workflow, ior 1.5); diffuse diffuseColor / pi (1 - F); clearcoat lobe with F = 1."""
    cos_i, cos_o = wi[:, 2], wo[:, 2]
    h = wi + wo
    h = h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
    cos_h, v_h = h[:, 2], np.clip(np.sum(wo * h, axis=1), 0.0, 1.0)
    w = (1.0 - v_h) ** 5

    def lobe(roughness):
        alpha = max(float(roughness), _ROUGHNESS_FLOOR) ** 2
        a2 = alpha * alpha
        d = a2 / (np.pi * ((cos_h * cos_h) * (a2 - 1.0) + 1.0) ** 2)
        k = alpha / 2

        def g1(c):
            return c / (c * (1.0 - k) + k)

        return d * g1(cos_i) * g1(cos_o) / (4.0 * cos_i * cos_o)

    diffuse = np.asarray(inputs["diffuseColor"], dtype=np.float64)
    if inputs.get("useSpecularWorkflow", 0):
        f0, f90 = np.asarray(inputs["specularColor"], dtype=np.float64), np.ones(3)
    else:
        tint = 1.0 + (diffuse - 1.0) * float(inputs.get("metallic", 0.0))
        f0, f90 = 0.04 * tint, tint
        diffuse = diffuse * (1.0 - float(inputs.get("metallic", 0.0)))
    fresnel = f0 + (f90 - f0) * w[:, None]
    value = diffuse / np.pi * (1.0 - fresnel) + fresnel * lobe(inputs["roughness"])[:, None]
    coat = float(inputs.get("clearcoat", 0.0))
    if coat > 0:
        value = value + coat * lobe(inputs["clearcoatRoughness"])[:, None]
    up = (cos_i > 0) & (cos_o > 0)
    return np.where(up[:, None], value, 0.0)


def preview_albedo(inputs: Mapping, cos_o: np.ndarray, nodes: int = 96) -> np.ndarray:
    """Directional albedo (K, 3) of `preview_f_r` at cos_o (midpoint rule over wi)."""
    theta = (np.arange(nodes) + 0.5) * (np.pi / 2) / nodes
    phi = (np.arange(2 * nodes) + 0.5) * np.pi / nodes
    t, p = np.meshgrid(theta, phi, indexing="ij")
    wi = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    weight = (np.cos(t) * np.sin(t)).reshape(-1) * (np.pi / 2 / nodes) * (np.pi / nodes)
    out = []
    for c in np.asarray(cos_o, dtype=np.float64):
        s = math.sqrt(max(0.0, 1.0 - c * c))
        wo = np.broadcast_to([s, 0.0, max(c, 1e-6)], wi.shape)
        out.append(np.sum(preview_f_r(inputs, wi, wo) * weight[:, None], axis=0))
    return np.asarray(out)


def measure_preview(record: Mapping, options) -> dict:
    """In-scene error of the stage's UsdPreviewSurface against the fitted model: both rendered
    on the unit sphere in the scene of `options` (lights, camera, `fit_resolution`) by
    `export.scene_eval`; ``{"scene", "relative_l2", "psnr", "resolution"}``, linear radiance,
    PSNR peak the model image's maximum."""
    from .fixed_function import relative_l2_psnr
    from .scene_eval import physical_radiance, radiance_of, sphere_view

    if options.camera is None or not options.lights:
        raise InvalidParameterError(
            "the usd export's measurement needs the scene's lights and camera"
        )
    model = get_model(record["model"])
    params = model.validate(record["params"])
    inputs, _ = preview_mapping(model.name, params)
    resolution = tuple(options.fit_resolution)
    view = sphere_view(options.camera, resolution)
    target = physical_radiance(model.name, params, view, options.lights)
    grid = np.linspace(0.0, 1.0, 33)

    def albedo(cos):
        table = preview_albedo(inputs, grid)
        return np.stack([np.interp(cos, grid, table[:, c]) for c in range(3)], -1)

    approx = radiance_of(lambda wi, wo: preview_f_r(inputs, wi, wo), albedo, view, options.lights)
    rel, psnr = relative_l2_psnr(target, approx, float(np.max(target, initial=0.0)))
    return {
        "scene": options.scene,
        "relative_l2": rel,
        "psnr": psnr,
        "resolution": list(resolution),
    }


def uv_sphere_mesh(rings: int = SPHERE_RINGS, segments: int = SPHERE_SEGMENTS):
    """(points (n, 3), normals (n, 3), st (n, 2), face counts, face indices) of a unit UV
    sphere, y up, quads (triangles at the poles), outward, v = 0 at the north pole row."""
    theta = np.linspace(0.0, math.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    points = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1).reshape(-1, 3)
    st = np.stack([p / (2 * math.pi), 1.0 - t / math.pi], -1).reshape(-1, 2)
    row = segments + 1
    counts, indices = [], []
    for i in range(rings):
        for j in range(segments):
            a, b = i * row + j, (i + 1) * row + j
            counts.append(4)
            indices += [a, b, b + 1, a + 1]
    return points, points.copy(), st, counts, indices


def write_usd(record: Mapping, out_dir, stem: str, options) -> tuple[list[Path], dict]:
    """Write ``<out_dir>/<stem>.usda``: /Root/Sphere (a UV-sphere mesh) bound to
    /Root/Materials/<name> (a UsdPreviewSurface), the mapping, what it cannot represent and
    its measured in-scene error in the material's and the layer's documentation."""
    Usd, UsdGeom, UsdShade, Sdf, Gf = load_pxr()
    model = get_model(record["model"])
    params = model.validate(record["params"])
    inputs, lost = preview_mapping(model.name, params)
    measured = (
        measure_preview(record, options) if options.camera is not None and options.lights else None
    )
    maps = dict(record.get("maps") or {})
    if maps and model.name.startswith("gltf"):  # metallic workflow: inputs one to one
        inputs.update(useSpecularWorkflow=0, diffuseColor=_rgb(params["base_color"]),
                      metallic=float(params["metallic"]))  # fmt: skip
    path = Path(out_dir) / f"{stem}.usda"
    tmp = path.with_name(path.name + ".tmp.usda")
    stage = Usd.Stage.CreateNew(str(tmp))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    root = UsdGeom.Xform.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Root/Sphere")
    points, normals, st, counts, indices = uv_sphere_mesh()
    mesh.CreatePointsAttr([Gf.Vec3f(*map(float, q)) for q in points])
    mesh.CreateNormalsAttr([Gf.Vec3f(*map(float, q)) for q in normals])
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateFaceVertexCountsAttr(counts)
    mesh.CreateFaceVertexIndicesAttr(indices)
    mesh.CreateExtentAttr([Gf.Vec3f(-1, -1, -1), Gf.Vec3f(1, 1, 1)])
    primvar = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
        "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex
    )
    primvar.Set([Gf.Vec2f(float(a), float(b)) for a, b in st])
    name = "M_" + "".join(c if c.isalnum() or c == "_" else "_" for c in stem)
    material = UsdShade.Material.Define(stage, f"/Root/Materials/{name}")
    shader = UsdShade.Shader.Define(stage, f"/Root/Materials/{name}/PreviewSurface")
    shader.CreateIdAttr("UsdPreviewSurface")
    for key, value in inputs.items():
        if isinstance(value, tuple):
            shader.CreateInput(key, Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*value))
        elif key == "useSpecularWorkflow":
            shader.CreateInput(key, Sdf.ValueTypeNames.Int).Set(int(value))
        else:
            shader.CreateInput(key, Sdf.ValueTypeNames.Float).Set(float(value))
    _textures(stage, UsdShade, Sdf, material, shader, name, model.name, maps)
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    note = _note(record, model, lost, measured)
    material.GetPrim().SetDocumentation(note)
    stage.GetRootLayer().documentation = note
    stage.GetRootLayer().Save()
    del stage
    tmp.replace(path)
    return [path], ({"preview": measured} if measured else {})


_TEXTURED = {
    "gltf": {"base_color": "diffuseColor", "metallic": "metallic", "roughness": "roughness"},
    "gltf-clearcoat": {"base_color": "diffuseColor", "metallic": "metallic",
                       "roughness": "roughness", "clearcoat": "clearcoat",
                       "clearcoat_roughness": "clearcoatRoughness"},
}  # fmt: skip


def _textures(stage, UsdShade, Sdf, material, shader, name, model_name, maps) -> None:
    """UsdUVTexture readers for the maps whose parameter is a UsdPreviewSurface input."""
    if not maps:
        return
    targets = _TEXTURED.get(model_name, {"kd": "diffuseColor"})
    base = f"/Root/Materials/{name}"
    reader = UsdShade.Shader.Define(stage, f"{base}/st")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("st")
    for param, file in maps.items():
        if param not in targets:
            continue
        tex = UsdShade.Shader.Define(stage, f"{base}/map_{param}")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(str(file))
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("raw")
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
            reader.ConnectableAPI(), "result"
        )
        colour = targets[param] == "diffuseColor"
        output = tex.CreateOutput("rgb" if colour else "r",
                                  Sdf.ValueTypeNames.Float3 if colour else Sdf.ValueTypeNames.Float)  # fmt: skip
        shader.GetInput(targets[param]).ConnectToSource(output)


def _note(record, model, lost, measured) -> str:
    error = (
        f"measured in {measured['scene']} ({measured['resolution'][0]}x{measured['resolution'][1]}, "
        f"export.scene_eval): relative L2 {measured['relative_l2']:.4f}, PSNR "
        f"{measured['psnr']:.1f} dB against the fitted model"
        if measured
        else "in-scene error not measured"
    )
    return (
        f"{record.get('material')} fitted with brdf-fit's {model.name}, as a UsdPreviewSurface "
        f"(specular workflow, Hydra Storm's BRDF); not represented: "
        f"{'; '.join(lost) if lost else 'nothing beyond the BRDF differences'}; UsdPreviewSurface "
        "always has F90 = 1, diffuse times 1 - F, separable Smith-Schlick G and a coat without "
        f"Fresnel (export/usd_stage.py); {error}"
    )
