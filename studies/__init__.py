"""The studies built on the engine and the Mitsuba side: the report, the scene-aware fits
and model selection, the scene study, the speed/accuracy tradeoff, the benchmark, plots;
and, in `studies.cluster`, fits and measurements as tasks on Dask.distributed.

Names are imported on first use (`brdf.lazy_names`: `fit_for_scene` from `studies.scene_fit`,
...), so that importing this package loads neither JAX nor Mitsuba.
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "bench": ("BenchRecord", "run_bench"),
    "image_fit": ("ImageFit", "ImageFitSettings", "calibrate_exposure", "fit_images"),
    "report": ("ReportPlan", "build_report"),
    "report_model": ("DEFAULT_MATERIALS", "MaterialReport", "Report"),
    "scene_fit": (
        "SCENE_GRAZING_CUTOFF_DEG",
        "USAGE_FLOOR",
        "SceneData",
        "fit_for_scene",
        "load_with_reference",
        "scene_data",
        "scene_weights",
    ),
    "scene_aware": ("SceneStudy", "scene_study"),
    "selection": (
        "DEFAULT_TOLERANCE",
        "Selection",
        "Tolerance",
        "model_costs",
        "parse_tolerance",
        "select_model",
    ),
    "tradeoff": ("TradeoffPoint", "pareto_front", "run_tradeoff"),
    "tradeoff_outputs": ("write_tradeoff",),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES, subpackages=("cluster",))
