"""The fitting engine: analytic BRDFs fitted to reflectance by weighted nonlinear least
squares (optimistix, variable projection), and the parameter tables a fit writes.

`fit(model, data, options)` is the entry point (see `fitting.engine`). Names are imported on
first use (`brdf.lazy_names`), so that importing this package (or `fitting.options`) does not
load JAX.
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "cache": ("enable_compilation_cache",),
    "engine": ("as_samples", "fit", "fit_many"),
    "metrics": ("DEFAULT_GRAZING_CUTOFF_DEG", "METRICS"),
    "options": ("DEFAULT_MAX_STEPS", "DEFAULT_RESTARTS", "FitOptions", "PRECISIONS"),
    "prepare": ("fit_rows", "fitted_mask"),
    "result": ("STATUSES", "FitResult"),
    "solvers": ("DEFAULT_SOLVER", "SOLVERS"),
    "tables": ("params_json", "params_markdown", "read_params", "write_tables"),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
