"""Analytic BRDF models in JAX, and the tabulated (MERL) and scattered-sample formats.

Conventions: local shading frame with z the normal; `wi` towards the light, `wo` towards
the viewer, both unit and pointing away from the surface; `eval` returns f_r in 1/sr
without the cosine, linear RGB, exactly 0 when either direction is at or below the horizon.
Importing this package does not load Mitsuba, JAX or numpy: its names are imported from
their modules on first use (PEP 562), so that commands that do no numerics answer at once.
"""

from __future__ import annotations

from .lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "_geometry": ("COS_FLOOR",),
    "_model": ("BRDFModel", "Parameter", "Params"),
    "errors": (
        "BRDFError",
        "DataFormatError",
        "FitError",
        "InvalidParameterError",
        "LLVMUnavailableError",
        "OutputError",
        "UnknownNameError",
    ),
    "inputs": (
        "InputWarning",
        "check_input_file",
        "check_name",
        "name_from_filename",
        "open_input",
        "parse_json_text",
        "read_json_file",
        "read_npz",
    ),
    "merl": (
        "BIN_POSITIONS",
        "MERLTable",
        "MERL_SHAPE",
        "cell_weights",
        "grid_directions",
        "lookup",
        "merl_indices",
        "read_merl",
        "write_merl",
    ),
    "ggx_f82": ("f82_fresnel",),
    "microfacet": ("ggx_d", "smith_visibility"),
    "outputs": ("check_output_dir", "check_output_file", "prepare_output_dir", "replace_together"),
    "registry": ("DEFAULT_MODELS", "MODELS", "get_model", "parse_model_list"),
    "samples": ("Samples", "read_samples", "write_samples"),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
