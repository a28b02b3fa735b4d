"""The Mitsuba side: data synthesis, plugins, scenes, renders, comparisons and scene usage.

Mitsuba is loaded only when a function here first needs it (`load_mitsuba`).
"""

from ._mitsuba import VARIANT, load_mitsuba
from .catalog import CATALOG, Material, get_material
from .compare import (
    Comparison,
    RenderedComparison,
    compare,
    errors_markdown,
    render_comparison,
    select_fits,
    write_errors,
)
from .gonio import eval_bsdf, measure_merl, measure_samples
from .images import (
    error_map,
    image_errors,
    psnr,
    read_exr,
    relative_l2,
    rmse,
    side_by_side_figure,
    tone_map,
    write_exr,
    write_png,
    write_side_by_side,
)
from .plugins import model_bsdf_dict, register_plugins, table_bsdf_dict
from .render import Reference, render, resolve_reference, table_reference
from .scene_defs import DEFAULT_SCENE, SCENES, SceneSpec, get_scene, parse_scene_list
from .settings import RenderSettings, check_resolution, check_spp
from .sources import load_reflectance, load_table, synthesize
from .substitution import Substitution, measure_substitution
from .usage import SceneUsage, compute_usage, load_usage, read_usage, write_usage

__all__ = [
    "CATALOG",
    "DEFAULT_SCENE",
    "SCENES",
    "VARIANT",
    "Comparison",
    "Material",
    "Reference",
    "RenderSettings",
    "RenderedComparison",
    "SceneSpec",
    "SceneUsage",
    "Substitution",
    "check_resolution",
    "check_spp",
    "compare",
    "compute_usage",
    "error_map",
    "errors_markdown",
    "eval_bsdf",
    "get_material",
    "get_scene",
    "image_errors",
    "load_mitsuba",
    "load_reflectance",
    "load_table",
    "load_usage",
    "measure_merl",
    "measure_samples",
    "measure_substitution",
    "model_bsdf_dict",
    "parse_scene_list",
    "psnr",
    "read_exr",
    "read_usage",
    "register_plugins",
    "relative_l2",
    "render",
    "render_comparison",
    "resolve_reference",
    "rmse",
    "select_fits",
    "side_by_side_figure",
    "synthesize",
    "table_bsdf_dict",
    "table_reference",
    "tone_map",
    "write_errors",
    "write_exr",
    "write_png",
    "write_side_by_side",
    "write_usage",
]
