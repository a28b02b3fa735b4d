"""Analytic BRDF models in JAX, and the tabulated (MERL) and scattered-sample formats.

Conventions: local shading frame with z the normal; `wi` towards the light, `wo` towards
the viewer, both unit and pointing away from the surface; `eval` returns f_r in 1/sr
without the cosine, linear RGB, exactly 0 when either direction is at or below the horizon.
Importing this package does not load Mitsuba.
"""

from ._geometry import COS_FLOOR
from ._model import BRDFModel, Parameter, Params
from .errors import (
    BRDFError,
    DataFormatError,
    FitError,
    InvalidParameterError,
    LLVMUnavailableError,
    OutputError,
    UnknownNameError,
)
from .inputs import (
    InputWarning,
    check_input_file,
    check_name,
    name_from_filename,
    open_input,
    parse_json_text,
    read_json_file,
    read_npz,
)
from .merl import (
    BIN_POSITIONS,
    MERL_SHAPE,
    MERLTable,
    cell_weights,
    grid_directions,
    lookup,
    merl_indices,
    read_merl,
    write_merl,
)
from .microfacet import ggx_d, smith_visibility
from .outputs import check_output_dir, check_output_file, prepare_output_dir, replace_together
from .registry import DEFAULT_MODELS, MODELS, get_model, parse_model_list
from .samples import Samples, read_samples, write_samples

__all__ = [
    "COS_FLOOR",
    "InputWarning",
    "check_input_file",
    "check_name",
    "check_output_file",
    "name_from_filename",
    "open_input",
    "parse_json_text",
    "prepare_output_dir",
    "check_output_dir",
    "read_json_file",
    "read_npz",
    "replace_together",
    "BIN_POSITIONS",
    "MERL_SHAPE",
    "MERLTable",
    "Samples",
    "cell_weights",
    "grid_directions",
    "lookup",
    "merl_indices",
    "read_merl",
    "read_samples",
    "write_merl",
    "write_samples",
    "MODELS",
    "DEFAULT_MODELS",
    "BRDFError",
    "BRDFModel",
    "DataFormatError",
    "FitError",
    "InvalidParameterError",
    "LLVMUnavailableError",
    "OutputError",
    "Parameter",
    "Params",
    "UnknownNameError",
    "get_model",
    "ggx_d",
    "smith_visibility",
    "parse_model_list",
]
