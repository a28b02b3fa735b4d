"""The report's text and layout: the summary of which model fits which family, the error
table and the order of the blocks on the page. Layout code: long functions that read top
to bottom as the page does."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from brdf.registry import MODELS
from fitting.metrics import METRICS

from .page import Heading, Image, Paragraph, Preformatted, Table
from .report_model import ENGINE_MODELS, STAGES, TIE_RTOL, MaterialReport, best_model


def _fmt(x: object, spec: str = ".4g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float | int | np.floating):
        return format(float(x), spec) if math.isfinite(float(x)) else str(float(x))
    return str(x)


def _psnr_of(material: MaterialReport, model: str, scene: str) -> float | None:
    for e in material.render_errors:
        if e.get("model") == model and e.get("scene") == scene:
            return math.inf if e.get("psnr") is None else float(e["psnr"])
    return None


def _best_render_model(material: MaterialReport, scene: str) -> str | None:
    """Highest PSNR in `scene`; equal PSNRs go to the cheaper model (registry order)."""
    order = list(MODELS)
    scored = [
        (-p, order.index(f.model) if f.model in order else len(order), f.model)
        for f in material.fits
        if (p := _psnr_of(material, f.model, scene)) is not None
    ]
    return min(scored)[2] if scored else None


def _fit_text(material: MaterialReport, fit, scenes: Sequence[str]) -> str:
    text = f"{fit.model} (relative error {fit.relative_error:.1%}"
    if scenes and (p := _psnr_of(material, fit.model, scenes[0])) is not None:
        text += f", {p:.1f} dB in {scenes[0]}"
    return text + ")"


def _engine_fit(material: MaterialReport):
    """The best usable fit among the engine models (`ENGINE_MODELS`), ties to the cheaper."""
    engine = [f for f in material.fits if f.model in ENGINE_MODELS]
    name = best_model(engine)
    return next((f for f in engine if f.model == name), None)


def summary_text(materials: Sequence[MaterialReport], *, metric: str, scenes: Sequence[str]) -> str:
    """One paragraph, written from the numbers: which model fits which family best."""
    fitted = [m for m in materials if m.best_model is not None]
    failed = [m.material for m in materials if m.errors and not m.fits]
    if not fitted:
        text = "Summary: no material was fitted."
        return text + (f" Failed: {', '.join(failed)}." if failed else "")
    wins: dict[str, list[str]] = {}
    for m in fitted:
        wins.setdefault(m.best_model, []).append(m.material)
    ranking = sorted(wins.items(), key=lambda kv: (-len(kv[1]), list(MODELS).index(kv[0])))
    parts = [f"{model} for {len(names)} ({', '.join(names)})" for model, names in ranking]
    sentences = [
        f"Summary: with the {metric} metric, the lowest fit loss (ties within "
        f"{TIE_RTOL:.0%} going to the cheaper model) is reached by " + "; ".join(parts) + "."
    ]
    families = []
    for m in fitted:
        best = next(f for f in m.fits if f.model == m.best_model)
        text = f"{m.family} ({m.material}): take {_fit_text(m, best, scenes)}"
        engine = _engine_fit(m)
        if engine is not None and engine is not best:
            text += f"; for an engine, {_fit_text(m, engine, scenes)}"
        families.append(text)
    sentences.append("By family: " + "; ".join(families) + ".")
    if not any(f.model in ENGINE_MODELS for m in fitted for f in m.fits):
        sentences.append(
            "No engine model was fitted: add --models "
            + ",".join(ENGINE_MODELS[:2])
            + " for the GGX parameters engines and glTF use."
        )
    if scenes:
        scene = scenes[0]
        rendered = [m for m in fitted if _best_render_model(m, scene) is not None]
        if rendered:
            agree = [m for m in rendered if _best_render_model(m, scene) == m.best_model]
            differ = [
                f"{m.material} (renders closest with {_best_render_model(m, scene)})"
                for m in rendered
                if m not in agree
            ]
            sentence = (
                f"The in-scene ranking ({scene}, highest PSNR) picks the same model for "
                f"{len(agree)} of {len(rendered)} materials"
            )
            sentences.append(
                sentence + (f"; it differs for {', '.join(differ)}." if differ else ".")
            )
    hardest = max(
        fitted, key=lambda m: next(f for f in m.fits if f.model == m.best_model).relative_error
    )
    worst = next(f for f in hardest.fits if f.model == hardest.best_model)
    sentences.append(
        f"Hardest to fit: {hardest.material}, where even the best model leaves a relative "
        f"error of {worst.relative_error:.1%} in f_r cos(theta_i)."
    )
    if failed:
        sentences.append(f"Failed (see below): {', '.join(failed)}.")
    return " ".join(sentences)


def _error_table(materials: Sequence[MaterialReport], metric: str, scenes: Sequence[str]) -> Table:
    headers = ["material", "model", "status", *(f"loss {m}" for m in METRICS)]
    headers += ["rel. error", "rmse", "fit s", *(f"PSNR {s} (dB)" for s in scenes), "best"]
    rows = []
    for m in materials:
        best = m.best_model
        render_best = {s: _best_render_model(m, s) for s in scenes}
        for f in m.fits:
            losses = m.metric_losses.get(f.model, {})
            marks = []
            if f.model == best:
                marks.append(f"★ fit ({metric})")
            marks += [f"★ render {s}" for s in scenes if render_best[s] == f.model]
            row = [m.material, f.model, f.status]
            row += [_fmt(losses.get(name)) + ("*" if name == metric else "") for name in METRICS]
            row += [f"{f.relative_error:.2%}", _fmt(f.rmse), _fmt(f.time_s + f.compile_s, ".1f")]
            row += [_fmt(_psnr_of(m, f.model, s), ".2f") for s in scenes]
            row.append(", ".join(marks))
            rows.append(tuple(row))
    caption = (
        f"Fit loss of each fit under every metric on the same samples (* the metric fitted); "
        "relative error and rmse of f_r cos(theta_i) over the fitted samples; in-scene PSNR of "
        "the render against the reference's (same seed and spp). ★ marks the best model per "
        f"material: lowest {metric} loss (a cheaper model within {TIE_RTOL:.0%} wins the tie), "
        "and highest PSNR per scene."
    )
    return Table(tuple(headers), tuple(rows), caption)


def document(
    materials: Sequence[MaterialReport],
    *,
    settings: Mapping[str, object],
    versions: Mapping[str, str],
    summary: str,
    parameter_table: Table | None,
    total_s: float,
    files: Sequence[str],
) -> list:
    metric = str(settings["metric"])
    scenes = list(settings["scenes"])
    blocks: list = [
        Heading(1, "BRDF fit report"),
        Paragraph(
            f"Materials: {', '.join(m.material for m in materials)}. Models: "
            f"{', '.join(settings['models'])}. Metric: {metric}. Data: the MERL grid "
            f"(90 x 90 x 180 cells, bin position {settings['bin_position']}), "
            + (
                "every cell fitted (full grid). "
                if settings["stride"] == 1
                else f"one cell in {settings['stride']} per axis fitted "
                f"(stride {settings['stride']}). "
            )
            + f"Renders: "
            f"{', '.join(scenes) or 'none'} at {settings['resolution'][0]}x"
            f"{settings['resolution'][1]} pixels, {settings['spp']} spp. Seed {settings['seed']}."
        ),
        Paragraph(summary),
        Heading(2, "Parameters"),
    ]
    if parameter_table is not None:
        blocks.append(parameter_table)
    blocks.append(
        Paragraph("The same table as `brdf-fit fit` writes: params.json, params.csv, params.md.")
    )
    blocks += [Heading(2, "Errors"), _error_table(materials, metric, scenes)]
    for m in materials:
        blocks.append(Heading(2, f"{m.material} ({m.family})"))
        blocks.append(Paragraph(m.description + "."))
        if m.errors:
            blocks.append(Paragraph("This material did not complete every stage:"))
            blocks.append(Preformatted("\n".join(m.errors)))
        if m.fits:
            best = m.best_model
            blocks.append(
                Paragraph(
                    f"Best fit ({metric} loss): {best or 'none'}. "
                    + " ".join(
                        f"{f.model}: {f.status}, relative error {f.relative_error:.2%}, "
                        f"{f.iterations} iterations, {f.time_s:.2f} s (+{f.compile_s:.2f} s "
                        "compile)."
                        for f in m.fits
                    )
                )
            )
        if "lobes" in m.figures:
            blocks.append(
                Paragraph(
                    "Lobes: measured (black, the table's nearest-bin values) and fitted f_r "
                    "cos(theta_i) in the plane of incidence; the light comes from the left "
                    "(grey line), the mirror direction is at +theta_i."
                )
            )
            blocks.append(Image(m.figures["lobes"], f"{m.material} lobes"))
        if "slices" in m.figures:
            blocks.append(Image(m.figures["slices"], f"{m.material} theta_h x theta_d slices"))
        for scene in scenes:
            key = f"render:{scene}"
            if key in m.figures:
                blocks.append(Heading(3, f"{m.material} in {scene}"))
                blocks.append(Image(m.figures[key], f"{m.material} rendered in {scene}"))
            if f"realtime:{scene}" in m.figures:
                rt = m.realtime
                blocks.append(Heading(3, f"{m.material}: real time (OpenGL) against path traced"))
                blocks.append(Paragraph(
                    f"The best model ({rt['model']}) drawn by the exported GLSL program through "
                    f"OpenGL (Mesa llvmpipe, per-pixel shading) beside its Mitsuba render in "
                    f"{scene}: PSNR {_fmt(rt['psnr'], '.1f')} dB, relative L2 "
                    f"{_fmt(rt['relative_l2'], '.4f')}, drawn in {_fmt(rt['raster_s'], '.2f')} s."
                ))  # fmt: skip
                blocks.append(Image(m.figures[f"realtime:{scene}"], f"{m.material} real time"))
    blocks.append(Heading(2, "Stage times"))
    rows = []
    for m in materials:
        row = [m.material, m.family] + [_fmt(m.stage_s.get(s), ".1f") for s in STAGES]
        rows.append((*row, _fmt(sum(m.stage_s.values()), ".1f")))
    blocks.append(
        Table(
            ("material", "family", *(f"{s} (s)" for s in STAGES), "total (s)"),
            tuple(rows),
            "Seconds of each stage (fit includes compilation). The plots stage (every "
            "figure and image file) runs on a drawing thread beside the next stages, so the "
            f"stages add up to more than the whole report's wall time: {total_s:.1f} s.",
        )
    )
    blocks.append(Heading(2, "Versions"))
    blocks.append(Table(("package", "version"), tuple(versions.items())))
    blocks.append(Heading(2, "Files"))
    blocks.append(Table(("file",), tuple((f,) for f in files)))
    return blocks
