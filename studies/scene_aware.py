"""The scene study: over catalog materials, does the scene-aware fit render better in the
scene than the global fit? And which model does selection pick for a few materials?"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf.checks import check_stride
from brdf.registry import get_model
from fitting import FitOptions, fit
from scenes import CATALOG, SCENES, RenderSettings, load_reflectance, load_usage, resolve_reference

from .scene_fit import USAGE_FLOOR, fit_errors, fit_for_scene, render_bsdf, scene_data
from .selection import DEFAULT_TOLERANCE, parse_tolerance, select_model

STUDY_SCENES = ("three-lights", "grazing")
DEFAULT_STUDY_SETTINGS = RenderSettings(8, (64, 64), 0)


@dataclass(frozen=True)
class StudyRow:
    """Global vs scene-aware fit of one (material, scene, model), errors of in-scene renders."""

    material: str
    scene: str
    model: str
    global_errors: Mapping[str, float]
    scene_errors: Mapping[str, float]
    global_status: str
    scene_status: str

    @property
    def improvement_db(self) -> float:
        """PSNR gain of the scene-aware fit over the global one, dB (20 log10 rmse ratio)."""
        g, s = self.global_errors["rmse"], self.scene_errors["rmse"]
        if g == s:
            return 0.0
        if s == 0.0:
            return math.inf
        return 20.0 * math.log10(g / s) if g > 0 else -math.inf

    @property
    def better(self) -> bool:
        return self.scene_errors["rmse"] < self.global_errors["rmse"]


@dataclass(frozen=True)
class SceneStudy:
    """`scene_study` result: rows, per-scene summaries and selections."""

    rows: tuple[StudyRow, ...]
    summary: Mapping[str, Mapping[str, float]]
    selections: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    settings: Mapping[str, object] = field(default_factory=dict)

    def markdown(self) -> str:
        s = self.settings
        lines = [
            "# Scene-aware vs global fits: in-scene render error",
            "",
            f"model {s.get('model')}, metric ngan, stride {s.get('stride')}, renders "
            f"{s.get('resolution')} at {s.get('spp')} spp, seed {s.get('seed')}; the global fit "
            "uses the default 80 deg grazing cut-off, the scene-aware fit usage weights "
            f"(floor {USAGE_FLOOR:g}) and no cut-off.",
            "",
            "| scene | materials | scene-aware better | fraction | mean PSNR gain (dB) | median gain (dB) |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for scene, v in self.summary.items():
            lines.append(
                f"| {scene} | {v['n']} | {v['n_better']} | {v['fraction_better']:.2f} | "
                f"{v['mean_gain_db']:.2f} | {v['median_gain_db']:.2f} |"
            )
        lines += [
            "",
            "| material | scene | global PSNR | scene-aware PSNR | gain (dB) |",
            "|---|---|---:|---:|---:|",
        ]
        for r in self.rows:
            lines.append(
                f"| {r.material} | {r.scene} | {r.global_errors['psnr']:.2f} | "
                f"{r.scene_errors['psnr']:.2f} | {r.improvement_db:.2f} |"
            )
        if self.selections:
            lines += ["", f"Selections (tolerance {s.get('tolerance')}):", ""]
            lines += ["| material | " + " | ".join(next(iter(self.selections.values()))) + " |"]
            lines += ["|---|" + "---|" * len(next(iter(self.selections.values())))]
            for material, by_scene in self.selections.items():
                lines.append(f"| {material} | " + " | ".join(by_scene.values()) + " |")
        return "\n".join(lines) + "\n"


def scene_study(
    materials: Sequence[str] | None = None,
    scenes: Sequence[str] = STUDY_SCENES,
    options: FitOptions | None = None,
    *,
    model: str = "torrance-sparrow",
    stride: int = 3,
    settings: RenderSettings = DEFAULT_STUDY_SETTINGS,
    select_materials: Sequence[str] = ("white-diffuse", "chrome"),
    select_scenes: Sequence[str] | None = None,
    tolerance: str | float = DEFAULT_TOLERANCE,
    usage_options: Mapping | None = None,
    weighting: str = "error",
    floor: float = USAGE_FLOOR,
    progress: Callable[[str], None] | None = None,
) -> SceneStudy:
    """Over catalog `materials` (default: all) and `scenes`: in-scene render errors of the
    global fit and of the scene-aware fit of `model` (both with `options`, on the same
    strided MERL data, rendered with `settings` like the reference). Also runs
    `select_model` for `select_materials` in `select_scenes` (default: every scene).
    """
    materials = list(materials or CATALOG)
    stride = check_stride(stride)
    seed = settings.seed
    usages = {
        s: load_usage(s, **dict(usage_options or {}))
        for s in dict.fromkeys([*scenes, *(select_scenes or SCENES)])
    }
    rows: list[StudyRow] = []
    for material in materials:
        _, samples = load_reflectance(material, stride=stride, seed=seed)
        ref = resolve_reference(material)
        global_fit = fit(model, samples, options, material=material)
        for scene in scenes:
            if progress:
                progress(f"{material} / {scene}")
            ref_image = render_bsdf(scene, ref.bsdf, settings)
            data = scene_data(material, samples, usages[scene], floor=floor, weighting=weighting)
            scene_fit = fit_for_scene(model, data, options)
            rows.append(
                StudyRow(
                    material,
                    scene,
                    get_model(model).name,
                    fit_errors(ref_image, scene, global_fit, settings),
                    fit_errors(ref_image, scene, scene_fit, settings),
                    global_fit.status,
                    scene_fit.status,
                )  # fmt: skip
            )
    selections = _selections(select_materials, select_scenes or SCENES, usages, options,
                             stride, settings, tolerance, floor, weighting, progress)  # fmt: skip
    return SceneStudy(
        tuple(rows), _summary(rows, scenes), selections,
        {"model": get_model(model).name, "stride": stride, "weighting": weighting, "floor": floor,
         "spp": settings.spp, "resolution": f"{settings.resolution[0]}x{settings.resolution[1]}",
         "seed": seed, "tolerance": str(parse_tolerance(tolerance))},
    )  # fmt: skip


def _summary(rows: Sequence[StudyRow], scenes: Sequence[str]) -> dict:
    summary = {}
    for scene in scenes:
        scene_rows = [r for r in rows if r.scene == scene]
        gains = np.array([r.improvement_db for r in scene_rows], dtype=np.float64)
        finite = gains[np.isfinite(gains)]
        summary[scene] = {
            "n": len(scene_rows),
            "n_better": sum(r.better for r in scene_rows),
            "fraction_better": sum(r.better for r in scene_rows) / max(len(scene_rows), 1),
            "mean_gain_db": float(np.mean(finite)) if finite.size else math.nan,
            "median_gain_db": float(np.median(finite)) if finite.size else math.nan,
        }
    return summary


def _selections(materials, scenes, usages, options, stride, settings, tolerance, floor,
                weighting, progress) -> dict[str, dict[str, str]]:  # fmt: skip
    selections: dict[str, dict[str, str]] = {}
    for material in materials:
        _, samples = load_reflectance(material, stride=stride, seed=settings.seed)
        reference = resolve_reference(material)
        for scene in scenes:
            if progress:
                progress(f"select {material} / {scene}")
            data = scene_data(material, samples, usages[scene], floor=floor, weighting=weighting)
            sel = select_model(data, reference, tolerance, options, settings=settings)
            selections.setdefault(material, {})[scene] = sel.chosen + (
                "" if sel.met else " (not met)"
            )
    return selections
