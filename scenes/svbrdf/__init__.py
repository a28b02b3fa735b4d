"""The spatially varying room: built-in SVBRDF materials with their ground-truth maps,
textured plugins of the registry models, captures of a sample under known point lights and
the per-texel samples of photographs (`scenes.svbrdf.texel_samples`)."""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "light_stage": (
        "LAYOUTS",
        "SHAPES",
        "Capture",
        "CaptureSettings",
        "capture",
        "light_positions",
    ),
    "catalog": ("SV_MATERIALS", "SVMaterial", "get_sv_material"),
    "plugin": ("register_svbrdf_plugins", "sv_plugin_name", "textured_bsdf_dict"),
    "textures": ("SVMaps", "material_maps"),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
