"""The report: catalog materials -> synthesis -> fits -> plots -> renders -> index.md/index.html.

`build_report` is the library entry point (`brdf-fit report` calls it with the same
arguments). For each material it

1. synthesises (or reads) the MERL table (`scenes.sources.load_table`) and takes every
   `stride`-th cell per axis as the fitted samples;
2. fits every requested model (`fitting.engine.fit`) and evaluates each fit under every
   metric of `fitting.metrics` on the same samples (`metric_losses`);
3. draws lobe plots in the plane of incidence and theta_h x theta_d slices
   (`studies.report_figures`);
4. renders the reference and each fit side by side (`scenes.compare.render_comparison`);
5. draws the best fit through OpenGL beside its Mitsuba render.

Every figure and image file is drawn and written on one drawing thread (matplotlib, PNG and
EXR encoding) while the main thread goes on with the next stage or material (Mitsuba, JAX
and OpenGL release the GIL while they compute): the report takes about the time of its
longer half instead of their sum.

A material whose stage raises is reported with its error; the others go on. Outputs (all
written atomically, paths relative to `out_dir`): ``index.md``, ``index.html`` (self-contained:
inline CSS, relative image links, no scripts), ``params.json/.csv/.md`` (as ``brdf-fit fit``
writes them), ``metric_losses.json``, ``figures/*.png`` and ``renders/`` (as ``brdf-fit render``
writes it, with one ``errors.json`` for all materials). Everything except the measured stage
times is deterministic for a seed (the drawing thread takes its work in order).
`_report_material` is long on purpose: its stages are closures over one material's state.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from brdf.checks import check_stride
from brdf.errors import InvalidParameterError
from brdf.outputs import (
    json_number,
    prepare_output_dir,
    safe_file_name,
    write_figure_png,
    write_text_atomic,
)
from brdf.registry import DEFAULT_MODELS, get_model
from fitting import FitOptions, fit_many, write_tables
from fitting.tables import params_rows
from scenes import (
    RenderSettings,
    fit_data,
    image_errors,
    load_table,
    parse_scene_list,
    render_comparison,
    table_reference,
    write_errors,
)

from . import plots
from .page import Table, to_html, to_markdown
from .report_figures import lobe_figure, slice_figure
from .report_model import (
    DEFAULT_MATERIALS,
    DEFAULT_REPORT_SETTINGS,
    DEFAULT_SCENES,
    DEFAULT_STRIDE,
    LOBE_SCALES,
    REALTIME_SUPERSAMPLE,
    RENDER_STAGES,
    STAGES,
    MaterialReport,
    Report,
    best_model,
    loss_samples,
    metric_losses,
    package_versions,
)
from .report_page import document, summary_text


def _material_info(spec: str) -> tuple[str, str, str]:
    """(name, family, description) of a catalog name or a data file."""
    from scenes.catalog import CATALOG

    if spec in CATALOG:
        m = CATALOG[spec]
        return m.name, m.family, m.description
    path = Path(spec)
    return path.name.removesuffix(".binary"), "measured", f"MERL table {spec}"


def _check_materials(materials: Sequence[str]) -> tuple[str, ...]:
    from scenes.catalog import get_material

    checked = []
    for spec in materials:
        text = os.fspath(spec)
        if text.lower().endswith(".binary"):
            if not Path(text).is_file():
                raise InvalidParameterError(f"material file {text}: no such file")
        else:
            get_material(text)  # UnknownNameError listing the catalog
        checked.append(text)
    if not checked:
        raise InvalidParameterError("no material to report on")
    if len(set(checked)) != len(checked):
        raise InvalidParameterError(f"materials named twice in {', '.join(checked)}")
    return tuple(checked)


@dataclass(frozen=True)
class ReportPlan:
    """What the report does for every material: which models with which fit options, which
    scenes with which render settings, the data's stride and bin position, the plot scales."""

    models: tuple[str, ...]
    options: FitOptions
    scenes: tuple[str, ...]
    settings: RenderSettings
    stride: int
    bin_position: str
    lobe_scale: str
    slice_scale: str

    def __post_init__(self) -> None:
        if not self.models:
            raise InvalidParameterError("no model to fit")
        check_stride(self.stride)
        if self.lobe_scale not in LOBE_SCALES:
            raise InvalidParameterError(
                f"lobe scale {self.lobe_scale!r} (choose from {', '.join(LOBE_SCALES)})"
            )
        if self.slice_scale not in plots.SLICE_SCALES:
            raise InvalidParameterError(
                f"slice scale {self.slice_scale!r} (choose from {', '.join(plots.SLICE_SCALES)})"
            )

    def describe(self, specs: Sequence[str]) -> dict:
        """The settings recorded in the report."""
        return {
            "materials": list(specs),
            "models": list(self.models),
            "metric": self.options.metric,
            "fit_options": dataclasses.asdict(self.options),
            "scenes": list(self.scenes),
            "spp": self.settings.spp,
            "resolution": list(self.settings.resolution),
            "stride": self.stride,
            "seed": self.settings.seed,
            "bin_position": self.bin_position,
            "lobe_scale": self.lobe_scale,
            "slice_scale": self.slice_scale,
        }


def _report_material(spec: str, plan: ReportPlan, out: Path, bar, drawer) -> Callable:
    """Run the stages for one material; a stage that raises is recorded, and the stages that
    need its output are skipped. The figures (lobes, slices, the side-by-side renders, the
    real-time figure) are drawn and written by `drawer`, a one-thread executor, while this
    thread goes on; returns the function that waits for them and gives the `MaterialReport`."""
    name, family, description = _material_info(spec)
    stage_s: dict[str, float] = {}
    errors: list[str] = []
    figures: dict[str, str] = {}
    fits: list = []
    losses: dict[str, dict[str, float]] = {}
    data: dict[str, object] = {}
    render_errors: list[Mapping] = []
    realtime: dict[str, object] = {}
    drawing: list = []

    def timed(stage: str, work) -> bool:
        start = time.perf_counter()
        try:
            work()
            return True
        except Exception as exc:  # reported in the report; the other materials go on
            errors.append(f"{stage}: {type(exc).__name__}: {exc}")
            return False
        finally:
            stage_s[stage] = stage_s.get(stage, 0.0) + time.perf_counter() - start

    def run_stage(stage: str, work) -> bool:
        bar.set_postfix_str(f"{name}: {stage}")
        try:
            return timed(stage, work)
        finally:
            bar.update(1)

    def draw(work) -> None:
        """`work` (drawing and writing figures and images) on the drawing thread: the
        "plots" stage, whose time only that thread adds to."""
        drawing.append(drawer.submit(timed, "plots", work))

    def synthesis() -> None:
        table = load_table(spec, bin_position=plan.bin_position, seed=plan.settings.seed)
        data["table"] = table
        data["fitted"] = fit_data(table, plan.bin_position, plan.stride)
        data["reference"] = (
            table_reference(table, source=spec) if spec.lower().endswith(".binary") else spec
        )

    def fitting() -> None:
        cutoff_deg = plan.options.grazing_cutoff_deg
        samples = loss_samples(data["fitted"], grazing_cutoff_deg=cutoff_deg, material=name)
        for result in fit_many([(name, data["fitted"])], plan.models, plan.options):
            fits.append(result)
            losses[result.model] = metric_losses(result.model, result.params, samples)

    def plotting(table, fitted) -> None:
        figure_dir = out / "figures"
        figure_dir.mkdir(exist_ok=True)
        lobes = lobe_figure(
            table, fitted, scale=plan.lobe_scale,
            title=f"{name}: f_r cos(theta_i) in the plane of incidence",
        )  # fmt: skip
        slices = slice_figure(
            table, fitted, scale=plan.slice_scale,
            title=f"{name}: theta_h x theta_d slice at phi_d = 90 deg",
        )  # fmt: skip
        for kind, figure in (("lobes", lobes), ("slices", slices)):
            path = figure_dir / f"{safe_file_name(name)}.{kind}.png"
            write_figure_png(figure, path)
            figures[kind] = path.relative_to(out).as_posix()

    def rendering() -> None:
        rendered = render_comparison(
            data["reference"], [f.to_record() for f in fits], list(plan.scenes),
            models=[f.model for f in fits], settings=plan.settings, out_dir=out / "renders",
            progress=False,
        )  # fmt: skip
        data["comparison"] = rendered
        render_errors.extend(rendered.errors)

        def write() -> None:
            rendered.write()
            for scene in rendered.scenes:
                figures[f"render:{scene}"] = rendered.figure_path(scene).relative_to(out).as_posix()

        draw(write)

    def real_time() -> None:
        realtime.update(_real_time(name, fits, plan, data["comparison"], out, figures, draw))

    if run_stage("synthesis", synthesis) and run_stage("fit", fitting):
        table, fitted = data["table"], tuple(fits)
        draw(lambda: plotting(table, fitted))
        bar.update(1)
        if plan.scenes and run_stage("render", rendering):
            run_stage("realtime", real_time)

    def finish() -> MaterialReport:
        for done in drawing:  # one thread, in order: the figures come in the order above
            done.result()
        ordered = sorted(errors, key=lambda e: STAGES.index(e.split(":", 1)[0]))
        return MaterialReport(
            name, family, description, tuple(fits), losses, tuple(render_errors), figures,
            stage_s, tuple(ordered), realtime,
        )  # fmt: skip

    return finish


def _real_time(name: str, fits, plan: ReportPlan, comparison, out: Path, figures: dict,
               draw) -> dict:  # fmt: skip
    """The best model drawn through OpenGL in the first scene beside its Mitsuba render: the
    figure (raster | Mitsuba | error, drawn by `draw`) and its errors."""
    from scenes.raster import RasterOptions, rasterize
    from scenes.raster.outputs import comparison_figure

    model = best_model(fits)
    scene = plan.scenes[0]
    fit = next(f for f in fits if f.model == model)
    options = RasterOptions(plan.settings.resolution, supersample=REALTIME_SUPERSAMPLE)
    raster = rasterize(scene, model, dict(fit.params), options)
    errors = image_errors(comparison.images[scene, model], raster.image)
    path = out / "renders" / safe_file_name(name) / f"{scene}.{safe_file_name(model)}.realtime.png"
    mitsuba = comparison.images[scene, model]

    def write() -> None:
        figure = comparison_figure(raster.image, mitsuba,
                                   {**errors, "psnr": json_number(errors["psnr"])},
                                   f"{name} - {model} in {scene}: OpenGL | Mitsuba")  # fmt: skip
        write_figure_png(figure, path)
        figures[f"realtime:{scene}"] = path.relative_to(out).as_posix()

    draw(write)
    return {"model": model, "scene": scene, "psnr": errors["psnr"],
            "relative_l2": errors["relative_l2"], "raster_s": raster.setup_s + raster.draw_s}  # fmt: skip


def build_report(
    materials: Sequence[str] | None = None,
    *,
    out_dir: str | os.PathLike,
    models: Sequence[str] | None = None,
    options: FitOptions | None = None,
    scenes: Sequence[str] | str = DEFAULT_SCENES,
    settings: RenderSettings = DEFAULT_REPORT_SETTINGS,
    stride: int = DEFAULT_STRIDE,
    bin_position: str | None = None,
    lobe_scale: str = "both",
    slice_scale: str = "cbrt",
    progress: bool = True,
) -> Report:
    """Fit, plot and render `materials`; write `out_dir/index.md` and `out_dir/index.html`.

    materials: catalog names or MERL .binary paths (default `DEFAULT_MATERIALS`). models:
    registry names (default all, cheapest first). options: the fit options of every fit
    (`fitting.FitOptions`; its metric is the fitted one). scenes: scene names (empty: no
    renders). settings: spp, resolution (width, height) and seed of the renders (equal for
    reference and fits; the seed also seeds the synthesis). stride: every `stride`-th MERL
    cell per axis is fitted. lobe_scale: "linear", "log" or "both" (radial scale of the lobe
    plots). slice_scale: "cbrt" or "log". Arguments are checked before any work; a material
    failing later is reported in the report with its error. Existing files of the same name
    in `out_dir` are replaced.
    """
    from tqdm import tqdm

    t_start = time.perf_counter()
    specs, plan = plan_report(
        materials, models=models, options=options, scenes=scenes, settings=settings,
        stride=stride, bin_position=bin_position, lobe_scale=lobe_scale,
        slice_scale=slice_scale,
    )  # fmt: skip
    out = prepare_output_dir(out_dir)
    steps = len(STAGES) if plan.scenes else len(STAGES) - len(RENDER_STAGES)
    show = progress and sys.stderr.isatty()
    with (
        tqdm(total=len(specs) * steps + 1, desc="report", unit="stage", disable=not show,
             leave=False) as bar,
        ThreadPoolExecutor(max_workers=1, thread_name_prefix="report-figures") as drawer,
    ):  # fmt: skip
        finishing = []
        for k, spec in enumerate(specs):
            finishing.append(_report_material(spec, plan, out, bar, drawer))
            bar.update((k + 1) * steps - bar.n)  # stages skipped after a failure
        bar.set_postfix_str("figures")
        reports = [finish() for finish in finishing]
        bar.set_postfix_str("writing")
        report = write_report(out, reports, plan.describe(specs), t_start)
        bar.update(1)
    return report


def plan_report(
    materials: Sequence[str] | None = None,
    *,
    models: Sequence[str] | None = None,
    options: FitOptions | None = None,
    scenes: Sequence[str] | str = DEFAULT_SCENES,
    settings: RenderSettings = DEFAULT_REPORT_SETTINGS,
    stride: int = DEFAULT_STRIDE,
    bin_position: str | None = None,
    lobe_scale: str = "both",
    slice_scale: str = "cbrt",
) -> tuple[tuple[str, ...], ReportPlan]:
    """The checked materials and the `ReportPlan` of `build_report`'s arguments (the same
    names and defaults), before any work."""
    specs = _check_materials(DEFAULT_MATERIALS if materials is None else materials)
    plan = ReportPlan(
        tuple(get_model(m).name for m in (DEFAULT_MODELS if models is None else models)),
        options or FitOptions(), parse_scene_list(scenes) if scenes else (), settings,
        stride, bin_position, lobe_scale, slice_scale,
    )  # fmt: skip
    return specs, plan


def report_material(spec: str, plan: ReportPlan, out_dir: str | os.PathLike) -> MaterialReport:
    """One material's stages, alone: its figures and renders written under `out_dir` (on a
    drawing thread of its own), its `MaterialReport` returned once they are written. What a
    task of `studies.cluster.reports` runs on a worker."""
    from tqdm import tqdm

    with (
        tqdm(disable=True) as bar,
        ThreadPoolExecutor(max_workers=1, thread_name_prefix="report-figures") as drawer,
    ):
        return _report_material(spec, plan, Path(out_dir), bar, drawer)()


def _parameter_table(records: Sequence[Mapping]) -> Table:
    header, rows = params_rows(records)
    return Table(tuple(header), tuple(tuple(r) for r in rows))


def write_report(
    out: Path, reports: Sequence[MaterialReport], settings: Mapping[str, object], t_start: float
) -> Report:
    """The report's pages and tables of `reports` (in their order) under `out`, with
    `settings` (`ReportPlan.describe`) and the time since `t_start` (``perf_counter``)."""
    files: list[str] = []
    records = [f.to_record() for m in reports for f in m.fits]
    parameter_table = None
    if records:
        write_tables(records, out)
        parameter_table = _parameter_table(records)
        files += ["params.json", "params.csv", "params.md"]
    losses = [
        {"material": m.material, "model": model, "metric_fitted": settings["metric"], **values}
        for m in reports
        for model, values in m.metric_losses.items()
    ]
    write_text_atomic(
        out / "metric_losses.json", json.dumps(losses, indent=2, sort_keys=True) + "\n"
    )
    files.append("metric_losses.json")
    render_errors = [e for m in reports for e in m.render_errors]
    if render_errors:
        write_errors(out / "renders", render_errors)
        files += ["renders/errors.json", "renders/errors.md"]
    versions = package_versions()
    summary = summary_text(reports, metric=str(settings["metric"]), scenes=list(settings["scenes"]))
    total_s = time.perf_counter() - t_start
    blocks = document(
        reports, settings=settings, versions=versions, summary=summary,
        parameter_table=parameter_table, total_s=total_s, files=files,
    )  # fmt: skip
    index_md, index_html = out / "index.md", out / "index.html"
    write_text_atomic(index_md, to_markdown(blocks))
    write_text_atomic(index_html, to_html(blocks, title="BRDF fit report"))
    return Report(out, index_md, index_html, tuple(reports), settings, versions, summary, total_s)
