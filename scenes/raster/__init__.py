"""The OpenGL room: a real OpenGL 3.3 pipeline (Mesa llvmpipe through headless EGL) that draws
the scenes with a fitted model's exported GLSL program or the Direct3D 9 fixed-function
equations, beside Mitsuba, and the Mach bands of flat, Gouraud and per-pixel shading.

The names are imported from their modules on first use (`brdf.lazy_names`).
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "gl": ("OpenGLUnavailableError", "gl_context"),
    "mach": ("MachProfile", "mach_bands", "measure_profile", "write_mach_figure"),
    "options": ("LIGHTINGS", "RasterOptions"),
    "outputs": ("RasterRun", "comparison_figure", "raster_records"),
    "pipeline": ("rasterize",),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
