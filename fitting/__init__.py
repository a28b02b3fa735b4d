"""Fitting analytic BRDFs to reflectance data: solvers, metrics, tables and the CLI."""

from .engine import FitResult, enable_compilation_cache, fit, fit_many
from .metrics import METRICS
from .solvers import SOLVERS
from .tables import read_params, write_tables

__all__: list[str] = [
    "METRICS",
    "SOLVERS",
    "FitResult",
    "enable_compilation_cache",
    "fit",
    "fit_many",
    "read_params",
    "write_tables",
]
