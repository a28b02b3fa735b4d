"""The studies built on the engine and the Mitsuba side: the report, the scene-aware fits
and model selection, the scene study, the speed/accuracy tradeoff, the benchmark, plots.

Names are imported on first use (`fit_for_scene` from `studies.scene_fit`, ...), so that
importing this package loads neither JAX nor Mitsuba.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "build_report": "report",
    "ReportPlan": "report",
    "Report": "report_model",
    "MaterialReport": "report_model",
    "DEFAULT_MATERIALS": "report_model",
    "SceneData": "scene_fit",
    "scene_data": "scene_fit",
    "scene_weights": "scene_fit",
    "fit_for_scene": "scene_fit",
    "load_with_reference": "scene_fit",
    "USAGE_FLOOR": "scene_fit",
    "SCENE_GRAZING_CUTOFF_DEG": "scene_fit",
    "Selection": "selection",
    "Tolerance": "selection",
    "parse_tolerance": "selection",
    "select_model": "selection",
    "model_costs": "selection",
    "DEFAULT_TOLERANCE": "selection",
    "SceneStudy": "scene_study",
    "scene_study": "scene_study",
    "TradeoffPoint": "tradeoff",
    "run_tradeoff": "tradeoff",
    "write_tradeoff": "tradeoff_outputs",
    "pareto_front": "tradeoff",
    "fit_images": "image_fit",
    "calibrate_exposure": "image_fit",
    "ImageFit": "image_fit",
    "ImageFitSettings": "image_fit",
    "BenchRecord": "bench",
    "run_bench": "bench",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
