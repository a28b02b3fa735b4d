"""Exports of fitted materials: shaders (GLSL, HLSL, BRDF Explorer), Direct3D 9 fixed-function
materials, Mitsuba 3 BSDF elements and glTF assets, generated from a model name and its
parameters.

`FORMATS` (`export.formats`) is the one registry of formats; `export_records` writes them.
This package imports only `brdf`; its names are imported on first use (`brdf.lazy_names`).
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "compile": ("ShaderCompileError", "ShaderToolMissingError"),
    "formats": (
        "FORMATS",
        "ExportFormat",
        "ExportOptions",
        "ExportResult",
        "export_records",
        "get_format",
        "safe_name",
        "records_for_format",
        "select_records",
    ),
    "shadings": ("SHADINGS", "check_shading"),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
