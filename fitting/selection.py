"""Scene-aware fitting and model selection: model only what a scene requires.

Scene weights
-------------
A scene's usage (`scenes.usage.SceneUsage`) is turned into a density per unit direction-pair
measure, ``grid / cell_weights`` (for a sample standing for a block of cells, as
`MERLTable.to_samples(stride=k)` makes them: the block's sum over the block's measure; for
scattered samples: the density of the nearest cell). The extra weight of a sample is
``density * (2 pi)^2 + floor`` with ``floor = USAGE_FLOOR = 1e-3``: the density is relative to
a uniform use of the whole hemisphere pair, so cells the scene never uses keep a thousandth of
a uniform weight and the fit there stays sane. (Normalising by the maximum instead lets a few
tiny highlight cells set the scale, and the floor then swamps the rest.) By default the grid
is `SceneUsage.error_weights` (pixel coverage x (radiance / pdf)^2, the squared image error
per unit f_r error); ``weighting="usage"`` uses the contribution grid. The engine multiplies
these extra weights into the metric's own weights (solid angle, cos(theta_i)). Because the
weights already say which directions matter, scene-aware fits keep grazing samples
(``grazing_cutoff_deg`` 90 by default instead of the global fit's 80).

Model selection
---------------
Models are tried cheapest first, in the registry order lambert < phong < blinn-phong <
torrance-sparrow; each one's cost is measured (`model_costs`: seconds per `eval` sample,
jitted, best of a few runs) and shown, but the order is the fixed one, so a choice does not
depend on timing noise. Each model is fitted for the scene, the reference material and the
fit are rendered in the scene with the same seed, spp and resolution, and the first model
whose image error meets the tolerance (PSNR >= T dB, or relative L2 <= T) is chosen; the
reason every cheaper model was rejected is recorded. If none meets it, the model with the
lowest error is returned with ``met = False``.

The default tolerance is a relative L2 of 0.1 (`DEFAULT_TOLERANCE`). A PSNR tolerance is
accepted, but PSNR (peak = the reference's brightest pixel) forgives a missed small, very
bright highlight: chrome rendered as Lambert in the three-lights scene scores 36 dB at
64x64 while its relative L2 is 1.0 (measured), so "35dB" would pick Lambert for chrome.

Channels (``channels="auto"``)
------------------------------
Per-channel colour is reported as not needed when both hold: the light that reaches the
viewed surface is grey (`SceneUsage.lights_grey`: RGB totals equal within 1e-3 relative)
and the chosen fit's colour parameters (kd, ks) are grey (for each, (max - min) / max over
RGB <= ``channel_tolerance``, 0.03 by default; a parameter whose max is below 1e-6 counts as
grey). Then the chosen model is refitted to grey data (the RGB mean of f_r in every
channel), rendered, and used as the final fit if it still meets the tolerance.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf.errors import InvalidParameterError
from brdf.merl import MERL_SHAPE, MERLTable, cell_weights, merl_indices
from brdf.registry import MODELS, get_model
from brdf.samples import HEMISPHERE_PAIR_MEASURE, Samples

from .engine import FitResult, fit

USAGE_FLOOR = 1e-3
"""Extra weight of unused cells, relative to a uniform use (see the module docstring)."""
DEFAULT_TOLERANCE = "0.1"
"""Default in-scene tolerance: relative L2 <= 0.1 (see the module docstring for why not PSNR)."""
SCENE_GRAZING_CUTOFF_DEG = 90.0
DEFAULT_CHANNEL_TOLERANCE = 0.03
DEFAULT_SELECT_SPP = 16
DEFAULT_SELECT_RESOLUTION = (64, 64)
STUDY_SCENES = ("three-lights", "grazing")
CHANNEL_MODES = ("rgb", "auto")


# --- Scene weights and scene-aware fits -------------------------------------------------------


def _usage(scene, usage_options: Mapping | None):
    from scenes.usage import load_usage

    return load_usage(scene, **dict(usage_options or {}))


def _block_sums(grid: np.ndarray, stride: int) -> np.ndarray:
    out = grid
    for axis, n in enumerate(MERL_SHAPE):
        out = np.add.reduceat(out, np.arange(0, n, stride), axis=axis)
    return out


def scene_weights(
    samples: Samples, usage, *, floor: float = USAGE_FLOOR, kind: str = "error"
) -> np.ndarray:
    """Extra per-sample weights (N,) for a scene: ``density * (2 pi)^2 + floor``.

    `usage` is a `scenes.usage.SceneUsage`; `kind` "error" uses its `error_weights` grid,
    "usage" its contribution grid. Samples made by `MERLTable.to_samples` (metadata
    ``grid == "merl"``) get their block's density; other samples their nearest cell's.
    """
    if not (math.isfinite(floor) and floor >= 0.0):
        raise InvalidParameterError(f"usage floor must be a finite number >= 0, got {floor}")
    metadata = samples.metadata or {}
    stride = int(metadata.get("stride", 1) or 1)
    n_grid = math.prod(len(range(0, n, stride)) for n in MERL_SHAPE)
    if metadata.get("grid") == "merl" and len(samples) == n_grid:
        grid = usage.grid(kind)
        density = _block_sums(grid, stride) / _block_sums(cell_weights(), stride)
        density = density.reshape(-1)
    else:
        i_th, i_td, i_pd = merl_indices(samples.wi, samples.wo)
        density = usage.density(kind=kind)[i_th, i_td, i_pd]
    if not (density.size and float(np.max(density)) > 0.0):
        raise InvalidParameterError(
            f"scene {usage.scene!r} uses none of the direction pairs of these samples"
        )
    return density * HEMISPHERE_PAIR_MEASURE + floor


def _as_samples(data, *, stride: int, bin_position: str, seed: int) -> tuple[str, Samples]:
    if isinstance(data, Samples):
        return str(data.metadata.get("material", "unnamed")), data
    if isinstance(data, MERLTable):
        samples = data.to_samples(bin_position=bin_position, stride=stride)
        return str(data.metadata.get("material", "unnamed")), samples
    if isinstance(data, str | os.PathLike):
        from scenes.sources import load_reflectance

        return load_reflectance(data, bin_position=bin_position, stride=stride, seed=seed)
    raise InvalidParameterError(
        f"data must be Samples, a MERLTable, a catalog name or a path, got {type(data).__name__}"
    )


def fit_for_scene(
    model,
    data,
    scene,
    *,
    floor: float = USAGE_FLOOR,
    grazing_cutoff_deg: float = SCENE_GRAZING_CUTOFF_DEG,
    stride: int = 1,
    bin_position: str = "centre",
    seed: int = 0,
    material: str | None = None,
    usage_options: Mapping | None = None,
    weighting: str = "error",
    **fit_options,
) -> FitResult:
    """Fit `model` to `data` with the metric's weights times the scene's usage weights.

    scene: a `SCENES` name, a Mitsuba .xml file, a usage .npz or a `SceneUsage`
    (`usage_options` go to `scenes.usage.compute_usage` when it has to be computed). data:
    Samples, MERLTable, catalog name or path (loaded with `stride`, `bin_position`). Other
    options go to `fitting.engine.fit`. The result's ``extra`` records ``scene`` and
    ``usage_floor``.
    """
    usage = _usage(scene, usage_options)
    name, samples = _as_samples(data, stride=stride, bin_position=bin_position, seed=seed)
    weights = scene_weights(samples, usage, floor=floor, kind=weighting)
    result = fit(
        model, samples, weights=weights, material=material or name,
        grazing_cutoff_deg=grazing_cutoff_deg, bin_position=bin_position, seed=seed,
        **fit_options,
    )  # fmt: skip
    return dataclasses.replace(
        result, extra={**result.extra, "scene": usage.scene, "usage_floor": float(floor)}
    )


# --- Tolerance and cost -----------------------------------------------------------------------


@dataclass(frozen=True)
class Tolerance:
    """An in-scene image error target: ``psnr`` (dB, at least) or ``relative_l2`` (at most)."""

    kind: str
    value: float

    def met(self, errors: Mapping[str, float]) -> bool:
        if self.kind == "psnr":
            return errors["psnr"] >= self.value
        return errors["relative_l2"] <= self.value

    def describe(self, errors: Mapping[str, float]) -> str:
        if self.kind == "psnr":
            sign = ">=" if self.met(errors) else "<"
            return f"in-scene PSNR {errors['psnr']:.2f} dB {sign} {self.value:g} dB"
        sign = "<=" if self.met(errors) else ">"
        return f"in-scene relative L2 {errors['relative_l2']:.4f} {sign} {self.value:g}"

    def __str__(self) -> str:
        return f"{self.value:g}dB" if self.kind == "psnr" else f"{self.value:g}"


def parse_tolerance(text: str | float | Tolerance) -> Tolerance:
    """``"35dB"`` -> PSNR of at least 35 dB; ``"0.05"`` (or 0.05) -> relative L2 of at most 0.05.

    A bare number must be in (0, 1) (a relative L2); PSNR needs the ``dB`` suffix.
    """
    if isinstance(text, Tolerance):
        return text
    raw = str(text).strip()
    match = re.fullmatch(r"([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(dB|db|DB)?", raw)
    if not match:
        raise InvalidParameterError(
            f"--tolerance: {raw!r} is neither a PSNR like 35dB nor a relative L2 like 0.05"
        )
    value = float(match.group(1))
    if match.group(2):
        if not 0.0 < value < 200.0:
            raise InvalidParameterError(f"--tolerance: PSNR {value:g} dB must be in (0, 200) dB")
        return Tolerance("psnr", value)
    if not 0.0 < value < 1.0:
        raise InvalidParameterError(
            f"--tolerance: relative L2 {value:g} must be in (0, 1) (for a PSNR write e.g. 35dB)"
        )
    return Tolerance("relative_l2", value)


def model_costs(
    models: Sequence | None = None, *, n: int = 1 << 16, repeats: int = 5, seed: int = 0
) -> dict[str, float]:
    """Measured evaluation cost of each model: seconds per (wi, wo) sample of its jitted
    `eval` at its default parameters, best of `repeats` runs on `n` random pairs (float32)."""
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(seed)
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi = jnp.asarray(wi / np.linalg.norm(wi, axis=1, keepdims=True), dtype=jnp.float32)
    wo = jnp.asarray(wo / np.linalg.norm(wo, axis=1, keepdims=True), dtype=jnp.float32)
    costs = {}
    for m in models or list(MODELS):
        model = get_model(m)
        params = {k: jnp.asarray(v, dtype=jnp.float32) for k, v in model.default_params().items()}
        fn = jax.jit(model.eval)
        fn(params, wi, wo).block_until_ready()
        best = math.inf
        for _ in range(int(repeats)):
            t0 = time.perf_counter()
            fn(params, wi, wo).block_until_ready()
            best = min(best, time.perf_counter() - t0)
        costs[model.name] = best / n
    return costs


# --- In-scene errors --------------------------------------------------------------------------


@dataclass(frozen=True)
class RenderSettings:
    """Resolution (width, height), samples per pixel and seed shared by reference and fits."""

    spp: int = DEFAULT_SELECT_SPP
    resolution: tuple[int, int] = DEFAULT_SELECT_RESOLUTION
    seed: int = 0


def _render_scene_name(usage, scene) -> str:
    from scenes.scene_defs import SCENES

    for candidate in (scene if isinstance(scene, str) else None, usage.scene):
        if candidate in SCENES:
            return candidate
    raise InvalidParameterError(
        f"scene {usage.scene!r}: in-scene renders (model selection, the study) need one of the "
        f"built-in scenes ({', '.join(SCENES)}); usage and scene-aware fits work for any scene"
    )


def _render(scene_name: str, bsdf: Mapping, settings: RenderSettings) -> np.ndarray:
    from scenes.render import render

    return render(
        scene_name,
        bsdf,
        spp=settings.spp,
        resolution=tuple(settings.resolution),
        seed=settings.seed,
    )


def _errors(reference: np.ndarray, image: np.ndarray) -> dict[str, float]:
    from scenes.render import image_errors

    return image_errors(reference, image)


def _fit_image(scene_name: str, result: FitResult, settings: RenderSettings) -> np.ndarray:
    from scenes.plugins import model_bsdf_dict

    return _render(scene_name, model_bsdf_dict(result.model, dict(result.params)), settings)


def _reference(data, reference):
    """A `scenes.render.Reference` for the data (catalog name, .binary file, MERLTable)."""
    from scenes.render import Reference, resolve_reference

    if reference is not None:
        return resolve_reference(reference)
    if isinstance(data, MERLTable):
        from scenes.plugins import table_bsdf_dict

        name = str(data.metadata.get("material", "table"))
        return Reference(name, table_bsdf_dict(data), source="table")
    if isinstance(data, str | os.PathLike) and not os.fspath(data).lower().endswith(".npz"):
        return resolve_reference(data)
    raise InvalidParameterError(
        "in-scene renders need a reference material: give a catalog name or a MERL .binary "
        "file as data, or pass reference= (scattered samples cannot be rendered)"
    )


# --- Model selection --------------------------------------------------------------------------


@dataclass(frozen=True)
class Candidate:
    """One model tried by `select_model`: its cost, scene-aware fit, in-scene errors, verdict."""

    model: str
    cost_s_per_sample: float
    fit: FitResult
    errors: Mapping[str, float] | None
    accepted: bool
    reason: str


@dataclass(frozen=True)
class ChannelDecision:
    """Whether the scene needs per-channel colour (see the module docstring)."""

    needed: bool
    lights_grey: bool
    material_grey: bool
    spreads: Mapping[str, float]
    grey_fit: FitResult | None
    grey_errors: Mapping[str, float] | None
    message: str


@dataclass(frozen=True)
class Selection:
    """Result of `select_model`. `chosen` is the model picked; `met` whether it meets the
    tolerance; `candidates` every model tried, cheapest first; `final_fit` the fit to use
    (the grey refit when `channels` decided per-channel colour is not needed)."""

    material: str
    scene: str
    tolerance: Tolerance
    chosen: str
    met: bool
    candidates: tuple[Candidate, ...]
    channels: ChannelDecision | None
    settings: RenderSettings
    final_fit: FitResult
    untried: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        """Human-readable report: one line per model tried, then the decision."""
        out = [
            f"{self.material} in {self.scene}: tolerance {self.tolerance} "
            f"({self.settings.resolution[0]}x{self.settings.resolution[1]}, "
            f"{self.settings.spp} spp, seed {self.settings.seed})"
        ]
        for c in self.candidates:
            verdict = "accepted" if c.accepted else "rejected"
            out.append(
                f"  {c.model:<17} cost {c.cost_s_per_sample * 1e9:7.2f} ns/sample  {verdict}: {c.reason}"
            )
        for m in self.untried:
            out.append(f"  {m:<17} not tried (a cheaper model met the tolerance)")
        if self.met:
            out.append(f"  -> chosen: {self.chosen}")
        else:
            out.append(f"  -> no model meets the tolerance; best: {self.chosen}")
        if self.channels is not None:
            out.append(f"  channels: {self.channels.message}")
        return out

    def to_record(self) -> dict:
        """JSON-ready summary (the final fit's params.json record plus the selection)."""
        record = self.final_fit.to_record()
        record["selection"] = {
            "chosen": self.chosen,
            "met": self.met,
            "tolerance": str(self.tolerance),
            "candidates": [
                {
                    "model": c.model,
                    "cost_ns_per_sample": c.cost_s_per_sample * 1e9,
                    "accepted": c.accepted,
                    "reason": c.reason,
                    "psnr": None if c.errors is None else _finite(c.errors["psnr"]),
                    "relative_l2": None if c.errors is None else _finite(c.errors["relative_l2"]),
                }
                for c in self.candidates
            ],
            "channels": None if self.channels is None else self.channels.message,
            "per_channel_colour": None if self.channels is None else self.channels.needed,
        }
        return record


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _colour_spreads(result: FitResult) -> dict[str, float]:
    model = get_model(result.model)
    spreads = {}
    for p in model.parameters:
        if not p.colour:
            continue
        v = np.asarray(result.params[p.name], dtype=np.float64)
        top = float(np.max(np.abs(v)))
        spreads[p.name] = 0.0 if top < 1e-6 else float(np.ptp(v)) / top
    return spreads


def grey_samples(samples: Samples) -> Samples:
    """`samples` with every channel replaced by the RGB mean of f_r (NaN stays NaN)."""
    mean = np.mean(np.asarray(samples.values, dtype=np.float64), axis=1, keepdims=True)
    values = np.repeat(mean, 3, axis=1)
    return Samples(
        samples.wi, samples.wo, values, samples.weights, {**samples.metadata, "channels": "grey"}
    )


def select_model(
    data,
    scene,
    tolerance,
    *,
    models: Sequence | None = None,
    reference=None,
    channels: str = "rgb",
    channel_tolerance: float = DEFAULT_CHANNEL_TOLERANCE,
    spp: int = DEFAULT_SELECT_SPP,
    resolution: tuple[int, int] = DEFAULT_SELECT_RESOLUTION,
    seed: int = 0,
    stride: int = 1,
    bin_position: str = "centre",
    floor: float = USAGE_FLOOR,
    costs: Mapping[str, float] | None = None,
    usage_options: Mapping | None = None,
    reference_image: np.ndarray | None = None,
    weighting: str = "error",
    **fit_options,
) -> Selection:
    """The cheapest model whose scene-aware fit, rendered in `scene`, meets `tolerance`.

    data: a catalog name, a MERL .binary file or a MERLTable (the reference is rendered from
    it), or Samples / .npz with `reference` given. scene: a built-in scene name (or a usage
    .npz / `SceneUsage` of one). tolerance: ``"35dB"``, ``0.05`` or a `Tolerance`. models:
    the candidates (default: the registry), tried in registry order. channels: "rgb" or
    "auto" (see the module docstring). Fit options go to `fitting.engine.fit`.
    """
    tol = parse_tolerance(tolerance)
    if channels not in CHANNEL_MODES:
        raise InvalidParameterError(
            f"channels must be one of {', '.join(CHANNEL_MODES)}, got {channels!r}"
        )
    wanted = {get_model(m).name for m in (models or MODELS)}
    order = [name for name in MODELS if name in wanted]
    usage = _usage(scene, usage_options)
    scene_name = _render_scene_name(usage, scene)
    ref = _reference(data, reference)
    settings = RenderSettings(int(spp), (int(resolution[0]), int(resolution[1])), int(seed))
    name, samples = _as_samples(data, stride=stride, bin_position=bin_position, seed=seed)
    costs = dict(costs) if costs is not None else model_costs(order)
    ref_image = (
        _render(scene_name, ref.bsdf, settings) if reference_image is None else reference_image
    )

    def scene_fit(model_name: str, fit_data: Samples) -> FitResult:
        return fit_for_scene(
            model_name, fit_data, usage, floor=floor, seed=seed, material=name,
            bin_position=bin_position, weighting=weighting, **fit_options,
        )  # fmt: skip

    candidates: list[Candidate] = []
    chosen = None
    for model_name in order:
        result = scene_fit(model_name, samples)
        cost = float(costs.get(model_name, math.nan))
        if result.status == "failed":
            candidates.append(
                Candidate(model_name, cost, result, None, False, f"fit failed ({result.message})")
            )
            continue
        errors = _errors(ref_image, _fit_image(scene_name, result, settings))
        accepted = tol.met(errors)
        reason = tol.describe(errors)
        if result.status != "converged":
            reason += f" (fit status {result.status})"
        candidates.append(Candidate(model_name, cost, result, errors, accepted, reason))
        if accepted:
            chosen = candidates[-1]
            break
    untried = tuple(order[len(candidates) :])
    met = chosen is not None
    if chosen is None:
        rated = [c for c in candidates if c.errors is not None]
        if not rated:
            chosen = candidates[-1]
        else:
            chosen = min(rated, key=lambda c: c.errors["relative_l2"])
    final_fit = chosen.fit
    decision = None
    if channels == "auto":
        decision = _decide_channels(
            chosen, usage, samples, tol, channel_tolerance, scene_name, settings, ref_image,
            scene_fit,
        )  # fmt: skip
        if decision.grey_fit is not None and decision.grey_errors is not None:
            if tol.met(decision.grey_errors) or not met:
                final_fit = decision.grey_fit
    return Selection(
        ref.material if reference is not None else name, usage.scene, tol, chosen.model, met,
        tuple(candidates), decision, settings, final_fit, untried,
    )  # fmt: skip


def _decide_channels(
    chosen: Candidate,
    usage,
    samples: Samples,
    tol: Tolerance,
    channel_tolerance: float,
    scene_name: str,
    settings: RenderSettings,
    ref_image: np.ndarray,
    scene_fit: Callable[[str, Samples], FitResult],
) -> ChannelDecision:
    spreads = _colour_spreads(chosen.fit)
    material_grey = all(s <= channel_tolerance for s in spreads.values())
    lights_grey = bool(usage.lights_grey)
    spread_text = ", ".join(f"{k} spread {v:.3f}" for k, v in spreads.items())
    if not (lights_grey and material_grey):
        why = []
        if not lights_grey:
            why.append(
                f"the light reaching the surface is coloured (RGB {np.round(usage.light_rgb / max(usage.light_rgb), 4).tolist()})"
            )
        if not material_grey:
            why.append(
                f"the fitted colours differ per channel ({spread_text} > {channel_tolerance:g})"
            )
        return ChannelDecision(
            True, lights_grey, material_grey, spreads, None, None,
            "per-channel colour needed: " + "; ".join(why),
        )  # fmt: skip
    grey = scene_fit(chosen.model, grey_samples(samples))
    grey_errors = None
    if grey.status != "failed":
        grey_errors = _errors(ref_image, _fit_image(scene_name, grey, settings))
    verdict = "not rated (grey fit failed)" if grey_errors is None else tol.describe(grey_errors)
    return ChannelDecision(
        False, True, True, spreads, grey, grey_errors,
        f"per-channel colour not needed (lights grey, {spread_text} <= {channel_tolerance:g}); "
        f"grey {chosen.model} fit: {verdict}",
    )  # fmt: skip


# --- The catalog study ------------------------------------------------------------------------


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
    *,
    model: str = "torrance-sparrow",
    stride: int = 3,
    spp: int = 8,
    resolution: tuple[int, int] = (64, 64),
    seed: int = 0,
    select_materials: Sequence[str] = ("white-diffuse", "chrome"),
    select_scenes: Sequence[str] | None = None,
    tolerance: str | float = DEFAULT_TOLERANCE,
    usage_options: Mapping | None = None,
    weighting: str = "error",
    floor: float = USAGE_FLOOR,
    progress: Callable[[str], None] | None = None,
    **fit_options,
) -> SceneStudy:
    """Over catalog `materials` (default: all) and `scenes`: in-scene render errors of the
    global fit (default `fit`) and of the scene-aware fit (`fit_for_scene`) of `model`, both
    on the same strided MERL data, rendered with the same settings as the reference. Also
    runs `select_model` for `select_materials` in `select_scenes` (default: every scene).
    """
    from scenes.catalog import CATALOG
    from scenes.render import resolve_reference
    from scenes.scene_defs import SCENES
    from scenes.sources import load_reflectance

    materials = list(materials or CATALOG)
    settings = RenderSettings(int(spp), (int(resolution[0]), int(resolution[1])), int(seed))
    usages = {
        s: _usage(s, usage_options) for s in dict.fromkeys([*scenes, *(select_scenes or SCENES)])
    }
    rows: list[StudyRow] = []
    for material in materials:
        _, samples = load_reflectance(material, stride=stride, seed=seed)
        ref = resolve_reference(material)
        global_fit = fit(model, samples, material=material, seed=seed, **fit_options)
        for scene in scenes:
            if progress:
                progress(f"{material} / {scene}")
            ref_image = _render(scene, ref.bsdf, settings)
            scene_fit = fit_for_scene(
                model, samples, usages[scene], material=material, seed=seed, floor=floor,
                weighting=weighting, **fit_options,
            )  # fmt: skip
            rows.append(
                StudyRow(
                    material,
                    scene,
                    get_model(model).name,
                    _errors(ref_image, _fit_image(scene, global_fit, settings)),
                    _errors(ref_image, _fit_image(scene, scene_fit, settings)),
                    global_fit.status,
                    scene_fit.status,
                )  # fmt: skip
            )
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
    selections: dict[str, dict[str, str]] = {}
    costs = model_costs() if select_materials else {}
    for material in select_materials:
        _, samples = load_reflectance(material, stride=stride, seed=seed)
        for scene in select_scenes or SCENES:
            if progress:
                progress(f"select {material} / {scene}")
            sel = select_model(
                samples, usages[scene], tolerance, reference=material, spp=spp,
                resolution=resolution, seed=seed, costs=costs, floor=floor, weighting=weighting,
                **fit_options,
            )  # fmt: skip
            selections.setdefault(material, {})[scene] = sel.chosen + (
                "" if sel.met else " (not met)"
            )
    return SceneStudy(
        tuple(rows), summary, selections,
        {"model": get_model(model).name, "stride": stride, "weighting": weighting, "floor": floor, "spp": spp,
         "resolution": f"{resolution[0]}x{resolution[1]}", "seed": seed,
         "tolerance": str(parse_tolerance(tolerance))},
    )  # fmt: skip


__all__ = [
    "CHANNEL_MODES",
    "Candidate",
    "ChannelDecision",
    "RenderSettings",
    "SCENE_GRAZING_CUTOFF_DEG",
    "SceneStudy",
    "Selection",
    "StudyRow",
    "Tolerance",
    "USAGE_FLOOR",
    "fit_for_scene",
    "grey_samples",
    "model_costs",
    "parse_tolerance",
    "scene_study",
    "scene_weights",
    "select_model",
]
