"""The Mitsuba side: data synthesis, plugins, scenes and renders.

Mitsuba is loaded only when a function here first needs it (`load_mitsuba`).
"""

from ._mitsuba import VARIANT, load_mitsuba
from .catalog import CATALOG, Material, get_material
from .gonio import eval_bsdf, measure_merl, measure_samples
from .plugins import model_bsdf_dict, register_plugins, table_bsdf_dict
from .render import (
    Reference,
    compare,
    error_map,
    errors_markdown,
    image_errors,
    psnr,
    read_exr,
    relative_l2,
    render,
    rmse,
    tone_map,
    write_errors,
    write_exr,
    write_png,
    write_side_by_side,
)
from .scene_defs import SCENES, SceneSpec
from .sources import load_reflectance, load_table, synthesize
from .usage import SceneUsage, compute_usage, read_usage, write_usage

__all__ = [
    "CATALOG",
    "Material",
    "eval_bsdf",
    "get_material",
    "load_reflectance",
    "load_table",
    "measure_merl",
    "measure_samples",
    "synthesize",
    "VARIANT",
    "load_mitsuba",
    "Reference",
    "SCENES",
    "SceneSpec",
    "compare",
    "error_map",
    "errors_markdown",
    "image_errors",
    "psnr",
    "relative_l2",
    "rmse",
    "tone_map",
    "write_errors",
    "write_png",
    "write_side_by_side",
    "model_bsdf_dict",
    "read_exr",
    "register_plugins",
    "render",
    "table_bsdf_dict",
    "write_exr",
    "SceneUsage",
    "compute_usage",
    "read_usage",
    "write_usage",
]
