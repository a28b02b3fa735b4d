"""Scenes and what is done in them, in three rooms around the shared scene definitions.

- `scenes.mitsuba`: Mitsuba 3 (the one variant loader, plugins, gonioreflectometer, renders,
  comparisons, built-in substitution, scene usage);
- `scenes.raster`: the OpenGL pipeline beside Mitsuba;
- `scenes.photo`: photographs of a sample, their pixels, fits by differentiable rendering;
- `scenes.svbrdf`: spatially varying materials, their textured plugins, captures under known
  lights and the per-texel samples of photographs.

At the top: the scenes (`scene_defs`), the catalog materials, the data specs and the data
they load (`specs`, `sources`), render settings, and image files, errors and figures
(`images`, `image_grid`). This package publishes its own names and every room's
(`brdf.lazy_names`); each is imported from its module on first use, so that a command that
needs one small module (`brdf-fit materials`: `scenes.catalog`) does not import the others,
and Mitsuba is loaded only when a function first needs it (`load_mitsuba`).
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "catalog": ("CATALOG", "Material", "get_material"),
    "images": (
        "error_map",
        "image_errors",
        "psnr",
        "read_exr",
        "relative_l2",
        "rmse",
        "side_by_side_figure",
        "tone_map",
        "write_exr",
        "write_png",
        "write_side_by_side",
    ),
    "scene_defs": ("DEFAULT_SCENE", "SCENES", "SceneSpec", "get_scene", "parse_scene_list"),
    "settings": ("RenderSettings", "check_resolution", "check_spp"),
    "sources": ("fit_data", "load_data", "load_reflectance", "load_table", "synthesize"),
}

__getattr__, __dir__, __all__ = package_names(
    __name__, _SOURCES, subpackages=("mitsuba", "photo", "raster", "svbrdf")
)
