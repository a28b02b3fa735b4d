"""The Mitsuba side: data synthesis, plugins, scenes, renders, comparisons and scene usage.

Mitsuba is loaded only when a function here first needs it (`load_mitsuba`). The names
below are imported from their modules on first use (PEP 562), so that a command that needs
one small module (`brdf-fit materials`: `scenes.catalog`) does not import the others.
"""

from __future__ import annotations

import sys
import types

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "_mitsuba": ("VARIANT", "load_mitsuba"),
    "catalog": ("CATALOG", "Material", "get_material"),
    "compare": (
        "Comparison",
        "RenderedComparison",
        "compare",
        "errors_markdown",
        "render_comparison",
        "select_fits",
        "write_errors",
    ),
    "gonio": ("eval_bsdf", "measure_merl", "measure_samples"),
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
    "plugins": ("model_bsdf_dict", "register_plugins", "table_bsdf_dict"),
    "render": ("Reference", "render", "resolve_reference", "table_reference"),
    "scene_defs": ("DEFAULT_SCENE", "SCENES", "SceneSpec", "get_scene", "parse_scene_list"),
    "settings": ("RenderSettings", "check_resolution", "check_spp"),
    "sources": ("fit_data", "load_data", "load_reflectance", "load_table", "synthesize"),
    "substitution": ("Substitution", "measure_substitution"),
    "usage": ("SceneUsage", "compute_usage", "load_usage", "read_usage", "write_usage"),
}
_NAMED_LIKE_A_MODULE = frozenset(n for names in _SOURCES.values() for n in names if n in _SOURCES)


class _Package(types.ModuleType):
    """The import system sets each imported submodule as an attribute of its package; the
    functions named like their modules (`compare`, `render`) keep those names instead (the
    modules stay importable: `from scenes.render import ...`)."""

    def __setattr__(self, name: str, value) -> None:
        if name in _NAMED_LIKE_A_MODULE and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
