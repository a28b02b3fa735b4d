"""The report: catalog materials -> synthesis -> fits -> plots -> renders -> index.md/index.html.

`build_report` is the library entry point (`brdf-fit report` calls it with the same
arguments). For each material it

1. synthesises (or reads) the MERL table (`scenes.sources.load_table`) and takes every
   `stride`-th cell per axis as the fitted samples;
2. fits every requested model (`fitting.engine.fit`) and evaluates each fit under every
   metric of `fitting.metrics` on the same samples (`metric_losses`);
3. draws lobe plots in the plane of incidence and theta_h x theta_d slices (`fitting.plots`);
4. renders the reference and each fit side by side (`scenes.render.compare`).

A material whose stage raises is reported with its error; the others go on. Outputs (all
written atomically, paths relative to `out_dir`): ``index.md``, ``index.html`` (self-contained:
inline CSS, relative image links, no scripts), ``params.json/.csv/.md`` (as ``brdf-fit fit``
writes them), ``metric_losses.json``, ``figures/*.png`` and ``renders/`` (as ``brdf-fit render``
writes it, with one ``errors.json`` for all materials). Everything except the measured stage
times is deterministic for a seed.
"""

from __future__ import annotations

import html
import json
import math
import os
import platform
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from brdf.outputs import atomic_output, write_text_atomic
from brdf.errors import InvalidParameterError, OutputError
from brdf.registry import MODELS, get_model

from . import plots
from .engine import fitted_mask
from .metrics import DEFAULT_GRAZING_CUTOFF_DEG, METRICS, check_metric, metric_residual

DEFAULT_MATERIALS: tuple[str, ...] = (
    "gold",
    "chrome",
    "red-plastic",
    "gold-metallic-paint",
    "red-fabric",
    "white-diffuse",
)
"""One catalog material per family: metal, near-mirror, plastic, clear-coated paint, fabric,
diffuse."""
DEFAULT_SCENES: tuple[str, ...] = ("three-lights", "grazing")
DEFAULT_STRIDE = 1
DEFAULT_SPP = 64
DEFAULT_RESOLUTION = (192, 192)
LOBE_SCALES = ("linear", "log", "both")
STAGES = ("synthesis", "fit", "plots", "render")
TIE_RTOL = 0.01
"""A cheaper model within this relative distance of the lowest loss is marked best instead."""
VERSIONED_PACKAGES = ("brdf-fit", "mitsuba", "drjit", "jax", "jaxlib", "optimistix", "numpy")
SLICE_PHI_D_INDEX = 90
"""phi_d bin of the slices: bin 90 of 180 covers [90, 91) degrees."""


# --- Values -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MaterialReport:
    """Everything the report shows for one material.

    `fits` are the engine's results; `metric_losses` maps model -> metric -> loss of that fit
    on the fitted samples; `render_errors` are `scenes.render.compare` records; `figures`
    maps a figure kind ("lobes", "slices", "render:<scene>") to its path relative to the
    report directory; `stage_s` the wall time of each stage (s); `errors` the stages that
    raised, as "stage: Type: message".
    """

    material: str
    family: str
    description: str
    fits: tuple = ()
    metric_losses: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    render_errors: tuple[Mapping, ...] = ()
    figures: Mapping[str, str] = field(default_factory=dict)
    stage_s: Mapping[str, float] = field(default_factory=dict)
    errors: tuple[str, ...] = ()

    @property
    def best_model(self) -> str | None:
        """The model marked best: lowest fitted loss, ties (within TIE_RTOL) to the cheapest."""
        return best_model(self.fits)


@dataclass(frozen=True)
class Report:
    """The written report: its files, per-material results, settings, versions and summary."""

    out_dir: Path
    index_md: Path
    index_html: Path
    materials: tuple[MaterialReport, ...]
    settings: Mapping[str, object]
    versions: Mapping[str, str]
    summary: str
    total_s: float


# --- Numbers ----------------------------------------------------------------------------------


def evaluate_model(
    model, params: Mapping[str, object], wi: np.ndarray, wo: np.ndarray
) -> np.ndarray:
    """f_r (..., 3) of `model` at `params` in float64, as numpy."""
    import jax
    import jax.numpy as jnp

    model = get_model(model)
    with jax.enable_x64(True):
        p = {k: jnp.asarray(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
        value = model.eval(
            p, jnp.asarray(wi, dtype=jnp.float64), jnp.asarray(wo, dtype=jnp.float64)
        )
        return np.asarray(value, dtype=np.float64)


def metric_losses(
    model,
    params: Mapping[str, object],
    samples,
    *,
    metrics: Sequence[str] = METRICS,
    grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG,
) -> dict[str, float]:
    """Loss of `model` at `params` on `samples` under each metric (see `fitting.metrics`).

    loss = sum over fitted samples and channels of r^2, r the metric's residual with root
    weights sqrt(w) / sqrt(3 sum w): the value `fit` minimises and reports for its metric.
    """
    import jax
    import jax.numpy as jnp

    mask = fitted_mask(samples, cutoff_deg=grazing_cutoff_deg)
    wi, wo = np.asarray(samples.wi)[mask], np.asarray(samples.wo)[mask]
    measured = np.asarray(samples.values)[mask]
    weight = np.asarray(samples.weights)[mask]
    fitted = evaluate_model(model, params, wi, wo)
    root_w = np.sqrt(weight) / math.sqrt(3.0 * weight.sum()) if weight.size else weight
    losses = {}
    with jax.enable_x64(True):
        for metric in metrics:
            r = metric_residual(
                check_metric(metric),
                jnp.asarray(measured.T),  # channel-major (3, N)
                jnp.asarray(fitted.T),
                jnp.asarray(wi[:, 2]),
                jnp.asarray(root_w),
            )
            losses[metric] = float(jnp.sum(r * r))
    return losses


def best_model(fits: Sequence) -> str | None:
    """Name of the best non-failed fit: the lowest loss, or the cheapest model (registry order)
    whose loss is within `TIE_RTOL` of it. None when every fit failed."""
    usable = [f for f in fits if f.status != "failed" and math.isfinite(f.loss)]
    if not usable:
        return None
    lowest = min(f.loss for f in usable)
    order = list(MODELS)
    close = [f for f in usable if f.loss <= lowest * (1.0 + TIE_RTOL) + 1e-300]
    close.sort(key=lambda f: (order.index(f.model) if f.model in order else len(order), f.loss))
    return close[0].model


def package_versions(names: Sequence[str] = VERSIONED_PACKAGES) -> dict[str, str]:
    """Installed version of each distribution (importlib.metadata), "not installed" if absent."""
    found = {"python": platform.python_version()}
    for name in names:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


# --- Figures ----------------------------------------------------------------------------------


def _save_figure(fig, path: Path) -> None:
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata={"Software": None})


def lobe_figure(table, fits: Sequence, *, scale: str = "both", title: str = ""):
    """Figure of measured vs fitted f_r cos(theta_i) in the plane of incidence.

    One column per incidence angle of `plots.LOBE_INCIDENCE_DEG`; one row per radial scale
    ("linear", "log", or both). Measured values are the table's nearest-bin values.
    """
    from matplotlib.figure import Figure

    from brdf.merl import lookup

    if scale not in LOBE_SCALES:
        raise InvalidParameterError(f"lobe scale {scale!r} (choose from {', '.join(LOBE_SCALES)})")
    rows = ("linear", "log") if scale == "both" else (scale,)
    angles = plots.LOBE_INCIDENCE_DEG
    fig = Figure(figsize=(3.1 * len(angles), 2.7 * len(rows) + 0.6), layout="constrained")
    axes = fig.subplots(len(rows), len(angles), subplot_kw={"projection": "polar"}, squeeze=False)
    for col, theta_i in enumerate(angles):
        theta_o, wi, wo = plots.incidence_plane_directions(theta_i)
        cos_i = wi[:, 2]
        measured = plots.channel_mean(lookup(table, wi, wo)) * cos_i
        fitted = {
            f.model: plots.channel_mean(evaluate_model(f.model, f.params, wi, wo)) * cos_i
            for f in fits
        }
        for row, row_scale in enumerate(rows):
            plots.plot_lobe(
                axes[row, col],
                theta_o,
                measured,
                fitted,
                theta_i_deg=theta_i,
                log=row_scale == "log",
                title=f"theta_i = {theta_i:g} deg ({row_scale})",
            )
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def slice_images(
    table,
    fits: Sequence,
    *,
    phi_d_index: int = SLICE_PHI_D_INDEX,
    grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Channel-mean f_r (90 theta_h, 90 theta_d) at one phi_d bin, measured and each fit,
    and the (90, 90) mask of the cells inside the grazing cut-off (the fitted ones)."""
    from brdf.merl import directions_from_half_diff, grid_angles

    theta_h, theta_d, phi_d = grid_angles(table.bin_position)
    wi, wo = directions_from_half_diff(theta_h[:, None], theta_d[None, :], phi_d[phi_d_index])
    cos_cut = math.cos(math.radians(grazing_cutoff_deg))
    region = (wi[..., 2] >= cos_cut) & (wo[..., 2] >= cos_cut)
    images = {"measured": plots.channel_mean(table.values[:, :, phi_d_index])}
    for f in fits:
        images[f.model] = plots.channel_mean(evaluate_model(f.model, f.params, wi, wo))
    return images, region


def slice_figure(table, fits: Sequence, *, scale: str = "cbrt", title: str = ""):
    """theta_h x theta_d slices at phi_d = 90 deg: measured and each fit (top row), each fit's
    |fit - measured| (bottom row), all on one colour scale with one colour bar. The scale
    tops out at the largest value inside the grazing cut-off (outlined); beyond it saturates."""
    from matplotlib.figure import Figure

    images, region = slice_images(table, fits)
    measured = images["measured"]
    differences = {m: np.abs(images[m] - measured) for m in images if m != "measured"}
    norm = plots.slice_norm([*images.values(), *differences.values()], scale=scale, region=region)
    columns = len(images)
    fig = Figure(figsize=(2.5 * columns + 1.0, 5.2), layout="constrained")
    axes = fig.subplots(2, columns, squeeze=False)
    for col, (label, image) in enumerate(images.items()):
        plots.plot_slice(axes[0, col], image, norm=norm, title=label, region=region)
    for col, (label, diff) in enumerate(differences.items(), start=1):
        plots.plot_slice(
            axes[1, col], diff, norm=norm, title=f"|{label} - measured|", region=region
        )
    axes[1, 0].axis("off")
    axes[1, 0].text(
        0.0,
        0.5,
        "f_r (1/sr), mean of RGB\nphi_d = 90 deg\n"
        f"{'cube-root' if scale == 'cbrt' else 'log'} colour scale\nshared by all panels\n"
        f"cyan: theta_i, theta_o <= {DEFAULT_GRAZING_CUTOFF_DEG:g} deg\n(the fitted cells)\n"
        "grey: missing cells",
        fontsize=8,
        va="center",
        transform=axes[1, 0].transAxes,
    )
    fig.colorbar(
        axes[0, 0].images[0], ax=list(axes[:, -1]), shrink=0.9, label="f_r (1/sr)", extend="max"
    )
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


# --- Document: one list of blocks, written as Markdown and as HTML -----------------------------


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Table:
    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Image:
    path: str  # relative to the report directory, "/" separated
    alt: str


@dataclass(frozen=True)
class Preformatted:
    text: str


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: Sequence) -> str:
    """The report document as Markdown (GitHub tables, relative image links)."""
    out: list[str] = []
    for block in blocks:
        if isinstance(block, Heading):
            out += ["#" * block.level + " " + block.text, ""]
        elif isinstance(block, Paragraph):
            out += [block.text, ""]
        elif isinstance(block, Table):
            if block.caption:
                out += [block.caption, ""]
            out.append("| " + " | ".join(_md_cell(h) for h in block.headers) + " |")
            out.append("|" + "|".join("---" for _ in block.headers) + "|")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in block.rows]
            out.append("")
        elif isinstance(block, Image):
            out += [f"![{block.alt}]({block.path})", ""]
        elif isinstance(block, Preformatted):
            out += ["```", block.text, "```", ""]
        else:
            raise TypeError(f"unknown block {block!r}")
    return "\n".join(out)


_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1300px; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { border-bottom: 2px solid #444; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #bbb; padding-bottom: .15em; margin-top: 2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th { background: #f0f0f0; }
td:first-child, td:nth-child(2), th:first-child, th:nth-child(2) { text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
caption { caption-side: top; text-align: left; font-style: italic; padding-bottom: .3em; }
img { max-width: 100%; border: 1px solid #ddd; margin: .3em 0 1em; }
pre { background: #fff3f3; border: 1px solid #e0b0b0; padding: .6em; white-space: pre-wrap; }
p.summary { background: #f4f8ff; border-left: 4px solid #4a7bd0; padding: .6em 1em; }
"""


def to_html(blocks: Sequence, *, title: str) -> str:
    """The report document as one self-contained HTML page (inline CSS, no scripts)."""
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{e(title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
    ]
    for block in blocks:
        if isinstance(block, Heading):
            out.append(f"<h{block.level}>{e(block.text)}</h{block.level}>")
        elif isinstance(block, Paragraph):
            css = ' class="summary"' if block.text.startswith("Summary:") else ""
            out.append(f"<p{css}>{e(block.text)}</p>")
        elif isinstance(block, Table):
            out.append("<table>")
            if block.caption:
                out.append(f"<caption>{e(block.caption)}</caption>")
            out.append("<tr>" + "".join(f"<th>{e(h)}</th>" for h in block.headers) + "</tr>")
            for row in block.rows:
                out.append("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>")
            out.append("</table>")
        elif isinstance(block, Image):
            out.append(f'<img src="{e(block.path)}" alt="{e(block.alt)}" loading="lazy">')
        elif isinstance(block, Preformatted):
            out.append(f"<pre>{e(block.text)}</pre>")
        else:
            raise TypeError(f"unknown block {block!r}")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


def linked_paths(document_text: str) -> list[str]:
    """Relative paths an index.md or index.html links to (image and anchor targets)."""
    import re

    md = re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", document_text)
    tags = re.findall(r'(?:src|href)="([^"]+)"', document_text)
    return [html.unescape(p) for p in md + tags if "://" not in p and not p.startswith("#")]


# --- Assembly ---------------------------------------------------------------------------------


def _fmt(x: object, spec: str = ".4g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float | int | np.floating):
        return format(float(x), spec) if math.isfinite(float(x)) else str(float(x))
    return str(x)


def _safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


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
        text = f"{m.family} ({m.material}): {best.model}, relative error {best.relative_error:.1%}"
        if scenes and (p := _psnr_of(m, best.model, scenes[0])) is not None:
            text += f", {p:.1f} dB in {scenes[0]}"
        families.append(text)
    sentences.append("By family: " + "; ".join(families) + ".")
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


def _markdown_table(text: str) -> Table | None:
    """The first pipe table in Markdown `text` (as `fitting.tables` writes it), parsed."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip().startswith("|")]
    if len(lines) < 2:
        return None

    def cells(line: str) -> tuple[str, ...]:
        return tuple(c.strip() for c in line.strip().strip("|").split("|"))

    rows = [cells(ln) for ln in lines[2:]]
    return Table(cells(lines[0]), tuple(rows))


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


def _check_settings(spp: int, resolution: Sequence[int], stride: int, seed: int) -> None:
    if int(spp) != spp or spp < 1:
        raise InvalidParameterError(f"spp must be an integer >= 1, got {spp}")
    if len(resolution) != 2 or any(int(r) != r or r < 1 for r in resolution):
        raise InvalidParameterError(f"resolution must be two integers >= 1, got {resolution}")
    if int(stride) != stride or not 1 <= stride <= 45:
        raise InvalidParameterError(f"stride must be an integer in [1, 45], got {stride}")
    if int(seed) != seed or seed < 0:
        raise InvalidParameterError(f"seed must be an integer >= 0, got {seed}")


def _report_material(
    spec: str,
    *,
    models: Sequence[str],
    metric: str,
    scenes: Sequence[str],
    spp: int,
    resolution: tuple[int, int],
    stride: int,
    seed: int,
    bin_position: str,
    lobe_scale: str,
    slice_scale: str,
    out: Path,
    bar,
) -> MaterialReport:
    """Run the four stages for one material; a stage that raises is recorded, and the
    stages that need its output are skipped."""
    from scenes.render import compare
    from scenes.sources import load_table

    from .engine import fit

    name, family, description = _material_info(spec)
    stage_s: dict[str, float] = {}
    errors: list[str] = []
    figures: dict[str, str] = {}
    fits: list = []
    losses: dict[str, dict[str, float]] = {}
    data: dict[str, object] = {}
    render_errors: list[Mapping] = []

    def run_stage(stage: str, work) -> bool:
        bar.set_postfix_str(f"{name}: {stage}")
        start = time.perf_counter()
        try:
            work()
            return True
        except Exception as exc:  # reported in the report; the other materials go on
            errors.append(f"{stage}: {type(exc).__name__}: {exc}")
            return False
        finally:
            stage_s[stage] = time.perf_counter() - start
            bar.update(1)

    def synthesis() -> None:
        data["table"] = load_table(spec, bin_position=bin_position, seed=seed)
        data["samples"] = data["table"].to_samples(bin_position=bin_position, stride=stride)

    def fitting() -> None:
        for model in models:
            result = fit(model, data["samples"], metric=metric, seed=seed, material=name)
            fits.append(result)
            losses[result.model] = metric_losses(result.model, result.params, data["samples"])

    def plotting() -> None:
        figure_dir = out / "figures"
        figure_dir.mkdir(exist_ok=True)
        lobes = lobe_figure(
            data["table"], fits, scale=lobe_scale,
            title=f"{name}: f_r cos(theta_i) in the plane of incidence",
        )  # fmt: skip
        slices = slice_figure(
            data["table"], fits, scale=slice_scale,
            title=f"{name}: theta_h x theta_d slice at phi_d = 90 deg",
        )  # fmt: skip
        for kind, figure in (("lobes", lobes), ("slices", slices)):
            path = figure_dir / f"{_safe_name(name)}.{kind}.png"
            _save_figure(figure, path)
            figures[kind] = path.relative_to(out).as_posix()

    def rendering() -> None:
        comparison = compare(
            spec,
            [f.to_record() for f in fits],
            list(scenes),
            models=[f.model for f in fits],
            spp=spp,
            resolution=resolution,
            seed=seed,
            out_dir=out / "renders",
            progress=False,
        )
        render_errors.extend(comparison.errors)
        for path in comparison.paths:
            if path.name.endswith(".compare.png"):
                scene = path.name.removesuffix(".compare.png")
                figures[f"render:{scene}"] = path.relative_to(out).as_posix()

    if run_stage("synthesis", synthesis) and run_stage("fit", fitting):
        run_stage("plots", plotting)
        if scenes:
            run_stage("render", rendering)
    return MaterialReport(
        name, family, description, tuple(fits), losses, tuple(render_errors), figures, stage_s,
        tuple(errors),
    )  # fmt: skip


def _document(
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
    blocks.append(Heading(2, "Stage times"))
    rows = []
    for m in materials:
        row = [m.material, m.family] + [_fmt(m.stage_s.get(s), ".1f") for s in STAGES]
        rows.append((*row, _fmt(sum(m.stage_s.values()), ".1f")))
    blocks.append(
        Table(
            ("material", "family", *(f"{s} (s)" for s in STAGES), "total (s)"),
            tuple(rows),
            f"Wall time of each stage in seconds (fit includes compilation). Whole report: "
            f"{total_s:.1f} s.",
        )
    )
    blocks.append(Heading(2, "Versions"))
    blocks.append(Table(("package", "version"), tuple(versions.items())))
    blocks.append(Heading(2, "Files"))
    blocks.append(Table(("file",), tuple((f,) for f in files)))
    return blocks


def build_report(
    materials: Sequence[str] | None = None,
    *,
    out_dir: str | os.PathLike,
    models: Sequence[str] | None = None,
    metric: str = "ngan",
    scenes: Sequence[str] | str = DEFAULT_SCENES,
    spp: int = DEFAULT_SPP,
    resolution: tuple[int, int] = DEFAULT_RESOLUTION,
    stride: int = DEFAULT_STRIDE,
    seed: int = 0,
    bin_position: str = "centre",
    lobe_scale: str = "both",
    slice_scale: str = "cbrt",
    progress: bool = True,
) -> Report:
    """Fit, plot and render `materials`; write `out_dir/index.md` and `out_dir/index.html`.

    materials: catalog names or MERL .binary paths (default `DEFAULT_MATERIALS`). models:
    registry names (default all, cheapest first). metric: the fitted metric. scenes: scene
    names (empty: no renders). spp, resolution (width, height), seed: renders (equal for
    reference and fits). stride: every `stride`-th MERL cell per axis is fitted. lobe_scale:
    "linear", "log" or "both" (radial scale of the lobe plots). slice_scale: "cbrt" or "log".
    Arguments are checked before any work; a material failing later is reported in the
    report with its error. Existing files of the same name in `out_dir` are replaced.
    """
    from tqdm import tqdm

    from scenes.scene_defs import parse_scene_list

    t_start = time.perf_counter()
    specs = _check_materials(DEFAULT_MATERIALS if materials is None else materials)
    model_names = tuple(get_model(m).name for m in (MODELS if models is None else models))
    if not model_names:
        raise InvalidParameterError("no model to fit")
    check_metric(metric)
    scene_names = parse_scene_list(scenes) if scenes else ()
    resolution = (int(resolution[0]), int(resolution[1]))
    _check_settings(spp, resolution, stride, seed)
    if lobe_scale not in LOBE_SCALES:
        raise InvalidParameterError(
            f"lobe scale {lobe_scale!r} (choose from {', '.join(LOBE_SCALES)})"
        )
    if slice_scale not in plots.SLICE_SCALES:
        raise InvalidParameterError(
            f"slice scale {slice_scale!r} (choose from {', '.join(plots.SLICE_SCALES)})"
        )
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the report directory ({exc.strerror})") from exc

    settings = {
        "materials": list(specs),
        "models": list(model_names),
        "metric": metric,
        "scenes": list(scene_names),
        "spp": int(spp),
        "resolution": list(resolution),
        "stride": int(stride),
        "seed": int(seed),
        "bin_position": bin_position,
        "lobe_scale": lobe_scale,
        "slice_scale": slice_scale,
    }
    steps = len(STAGES) if scene_names else len(STAGES) - 1
    reports: list[MaterialReport] = []
    with tqdm(
        total=len(specs) * steps + 1, desc="report", unit="stage", disable=not progress
    ) as bar:
        for k, spec in enumerate(specs):
            reports.append(
                _report_material(
                    spec, models=model_names, metric=metric, scenes=scene_names, spp=int(spp),
                    resolution=resolution, stride=int(stride), seed=int(seed),
                    bin_position=bin_position, lobe_scale=lobe_scale, slice_scale=slice_scale,
                    out=out, bar=bar,
                )
            )  # fmt: skip
            bar.update((k + 1) * steps - bar.n)  # stages skipped after a failure
        bar.set_postfix_str("writing")
        report = _write_report(out, reports, settings, t_start)
        bar.update(1)
    return report


def _write_parameter_tables(out: Path, records: Sequence[Mapping]) -> Table | None:
    """Write params.json/.csv/.md as `brdf-fit fit` does; the Markdown table, parsed."""
    from .tables import params_markdown, write_tables

    write_tables(records, out)
    return _markdown_table(params_markdown(records))


def _write_report(
    out: Path, reports: Sequence[MaterialReport], settings: Mapping[str, object], t_start: float
) -> Report:
    from scenes.render import write_errors

    files: list[str] = []
    records = [f.to_record() for m in reports for f in m.fits]
    parameter_table = None
    if records:
        parameter_table = _write_parameter_tables(out, records)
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
    blocks = _document(
        reports, settings=settings, versions=versions, summary=summary,
        parameter_table=parameter_table, total_s=total_s, files=files,
    )  # fmt: skip
    index_md, index_html = out / "index.md", out / "index.html"
    write_text_atomic(index_md, to_markdown(blocks))
    write_text_atomic(index_html, to_html(blocks, title="BRDF fit report"))
    return Report(out, index_md, index_html, tuple(reports), settings, versions, summary, total_s)
