"""The exports of a spatially varying fit, under ``OUT/export/`` (`export_svbrdf`):

- ``<model>.gltf``: a glTF 2.0 asset with textures (`export.gltf_textures`), for the
  ``gltf`` and ``gltf-clearcoat`` fits;
- ``<model>.xml``: Mitsuba 3 BSDF elements with bitmap maps (`export.mitsuba_textures`):
  the toolkit's textured plugin and, commented out, the closest built-in BSDF; the maps are
  ``../maps/<model>.<param>.exr`` (and the normal map), relative to the file;
- ``<model>.svbrdf.glsl`` / ``.vert`` / ``.frag`` / ``.hlsl``: shaders that sample the maps
  (`export.texture_shaders`).

Textures carry the filled maps (`studies.svbrdf_outputs.texture_maps`): never NaN.
"""

from __future__ import annotations

from pathlib import Path

from brdf.outputs import prepare_output_dir
from brdf.registry import get_model
from export.gltf_asset import GLTF_MODELS
from export.gltf_textures import write_textured_gltf
from export.mitsuba_textures import write_textured_mitsuba
from export.texture_shaders import write_texture_shaders

from .svbrdf_outputs import texture_maps


def export_svbrdf(fit, out_dir, *, material: str = "svbrdf") -> dict:
    """Write every model's exports; returns model -> {kind: path relative to `out_dir`}."""
    out = Path(out_dir)
    folder = prepare_output_dir(out / "export")
    normals = fit.settings.texel.normals
    written = {}
    for maps in fit.maps:
        model = maps.model
        files = {p.name: f"../maps/{model}.{p.name}.exr" for p in get_model(model).parameters}
        normal = f"../maps/{model}.normal.exr" if normals else None
        paths = {"mitsuba": write_textured_mitsuba(folder, model, model, files, normal)[0]}
        shaders = write_texture_shaders(folder, model, model, normals)
        paths.update(zip(("glsl", "vert", "frag", "hlsl"), shaders, strict=True))
        if model in GLTF_MODELS:
            textures = texture_maps(maps)
            paths["gltf"] = write_textured_gltf(
                folder / f"{model}.gltf", f"{material}.{model}", model,
                {p.name: textures[p.name] for p in get_model(model).parameters},
                textures["normal"] if normals else None,
            )  # fmt: skip
        written[model] = {k: str(Path(v).relative_to(out)) for k, v in paths.items()}
    return written
