"""The Mitsuba room: the one variant loader, the models' plugins and their Dr.Jit twins, the
virtual gonioreflectometer, renders and side-by-side comparisons, the built-in substitution
and the scene usage.

Mitsuba is loaded only when a function here first needs it (`load_mitsuba`); the names are
imported from their modules on first use (`brdf.lazy_names`).
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "comparison": (
        "Comparison",
        "RenderedComparison",
        "compare",
        "errors_markdown",
        "render_comparison",
        "select_fits",
        "write_errors",
    ),
    "gonio": ("eval_bsdf", "measure_merl", "measure_samples"),
    "loader": ("VARIANT", "load_mitsuba"),
    "plugins": ("model_bsdf_dict", "register_plugins", "table_bsdf_dict"),
    "rendering": ("Reference", "render", "resolve_reference", "table_reference"),
    "substitution": ("Substitution", "measure_substitution"),
    "usage": ("SceneUsage", "compute_usage", "load_usage", "read_usage", "write_usage"),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
