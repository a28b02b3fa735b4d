"""The fitting engine: analytic BRDFs fitted to reflectance by weighted nonlinear least
squares (optimistix, variable projection), and the parameter tables a fit writes.

`fit(model, data, options)` is the entry point (see `fitting.engine`). Names are imported on
first use, so that importing this package (or `fitting.options`) does not load JAX.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "FitOptions": "options",
    "DEFAULT_MAX_STEPS": "options",
    "DEFAULT_RESTARTS": "options",
    "PRECISIONS": "options",
    "METRICS": "metrics",
    "DEFAULT_GRAZING_CUTOFF_DEG": "metrics",
    "SOLVERS": "solvers",
    "DEFAULT_SOLVER": "solvers",
    "FitResult": "result",
    "STATUSES": "result",
    "fit": "engine",
    "fit_many": "engine",
    "as_samples": "engine",
    "fitted_mask": "prepare",
    "fit_rows": "prepare",
    "enable_compilation_cache": "cache",
    "read_params": "tables",
    "write_tables": "tables",
    "params_markdown": "tables",
    "params_json": "tables",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
