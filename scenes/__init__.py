"""The Mitsuba side: data synthesis, plugins, scenes and renders.

Mitsuba is loaded only when a function here first needs it (`load_mitsuba`).
"""

from ._mitsuba import VARIANT, load_mitsuba
from .catalog import CATALOG, Material, get_material
from .gonio import eval_bsdf, measure_merl, measure_samples
from .sources import load_reflectance, load_table, synthesize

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
]
