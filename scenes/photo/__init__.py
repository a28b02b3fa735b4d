"""The photographs room: photographs of a sample in a known scene read and checked, the pixels
that can be fitted and the reflectance samples they give, and fits by differentiable
rendering of the views.

The names are imported from their modules on first use (`brdf.lazy_names`).
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "diff_render": ("RenderFit", "RenderFitSettings", "RenderView", "fit_by_rendering"),
    "photographs": ("Photograph", "read_photograph"),
    "pixels": ("REASONS", "ViewGeometry", "classify", "photo_samples", "trace_view"),
    "views": ("load_with_bsdf", "render_view"),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
