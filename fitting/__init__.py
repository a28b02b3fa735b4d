"""Fitting analytic BRDFs to reflectance data: solvers, metrics, tables and the CLI."""

from .bench import BenchRecord, run_bench
from .engine import FitResult, enable_compilation_cache, fit, fit_many
from .metrics import METRICS
from .report import DEFAULT_MATERIALS, MaterialReport, Report, build_report
from .selection import Selection, fit_for_scene, scene_study, scene_weights, select_model
from .solvers import SOLVERS
from .tables import read_params, write_tables
from .tradeoff import TradeoffPoint, pareto_front, plot_pareto, run_tradeoff, write_tradeoff

__all__: list[str] = [
    "DEFAULT_MATERIALS",
    "METRICS",
    "SOLVERS",
    "FitResult",
    "MaterialReport",
    "Report",
    "build_report",
    "enable_compilation_cache",
    "fit",
    "fit_many",
    "read_params",
    "Selection",
    "fit_for_scene",
    "scene_study",
    "scene_weights",
    "select_model",
    "write_tables",
    "BenchRecord",
    "run_bench",
    "TradeoffPoint",
    "pareto_front",
    "plot_pareto",
    "run_tradeoff",
    "write_tradeoff",
]
