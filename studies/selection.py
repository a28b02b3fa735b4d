"""Model selection
---------------
Models are tried cheapest first by what they cost where the material is drawn: the
instructions of the exported shader's ``brdf()`` (`studies.shader_cost.SHADER_INSTRUCTIONS`,
measured once and stated there: lambert 37 < blinn-phong 72 < phong 82 < torrance-sparrow 83
< ggx 92 < gltf 101 < ggx-f82 103 < ggx-two-lobe 133 < gltf-clearcoat 154), ties in registry
order, so a choice never depends on timing noise. Each model is fitted for the scene, the reference
material and the fit are rendered in the scene with the same seed, spp and resolution, and
the first model whose image error meets the tolerance (PSNR >= T dB, or relative L2 <= T) is
chosen; the reason every cheaper model was rejected is recorded. If none meets it, the model with the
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

import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from brdf.errors import InvalidParameterError
from brdf.outputs import json_number
from brdf.registry import DEFAULT_MODELS, MODELS, get_model
from fitting import FitOptions, FitResult
from scenes import Reference, RenderSettings

from .scene_fit import (
    SceneData,
    fit_errors,
    fit_for_scene,
    render_bsdf,
    render_scene_name,
    with_grey_values,
)
from .shader_cost import SHADER_INSTRUCTIONS

DEFAULT_TOLERANCE = "0.1"
"""Default in-scene tolerance: relative L2 <= 0.1 (see the module docstring for why not PSNR)."""
DEFAULT_CHANNEL_TOLERANCE = 0.03
DEFAULT_SELECT_SETTINGS = RenderSettings(16, (64, 64), 0)
CHANNEL_MODES = ("rgb", "auto")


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
    """Measured evaluation cost of each model in the fitting engine: seconds per (wi, wo)
    sample of its jitted `eval` at its default parameters, best of `repeats` runs on `n`
    random pairs (float32). Not what selection orders by (`studies.shader_cost` is)."""
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(seed)
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi = jnp.asarray(wi / np.linalg.norm(wi, axis=1, keepdims=True), dtype=jnp.float32)
    wo = jnp.asarray(wo / np.linalg.norm(wo, axis=1, keepdims=True), dtype=jnp.float32)
    costs = {}
    for m in models or DEFAULT_MODELS:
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


@dataclass(frozen=True)
class Candidate:
    """One model tried by `select_model`: its cost, scene-aware fit, in-scene errors, verdict."""

    model: str
    cost: float
    """The stated cost (`studies.shader_cost`: SPIR-V instructions of the exported brdf())."""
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
            out.append(f"  {c.model:<17} cost {c.cost:4g} instructions  {verdict}: {c.reason}")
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
                    "cost_instructions": c.cost,
                    "accepted": c.accepted,
                    "reason": c.reason,
                    "psnr": None if c.errors is None else json_number(c.errors["psnr"]),
                    "relative_l2": None
                    if c.errors is None
                    else json_number(c.errors["relative_l2"]),
                }
                for c in self.candidates
            ],
            "channels": None if self.channels is None else self.channels.message,
            "per_channel_colour": None if self.channels is None else self.channels.needed,
        }
        return record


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


def select_model(
    data: SceneData,
    reference: Reference,
    tolerance,
    options: FitOptions | None = None,
    *,
    models: Sequence | None = None,
    channels: str = "rgb",
    channel_tolerance: float = DEFAULT_CHANNEL_TOLERANCE,
    settings: RenderSettings = DEFAULT_SELECT_SETTINGS,
    costs: Mapping[str, float] | None = None,
    reference_image: np.ndarray | None = None,
    scene: str | None = None,
) -> Selection:
    """The cheapest model whose scene-aware fit, rendered in the scene, meets `tolerance`.

    data: the material's samples with the scene's usage and weights (`scene_data`).
    reference: what the fits are rendered against. tolerance: ``"35dB"``, ``0.05`` or a
    `Tolerance`. options: the fit options of every candidate. models: the candidates
    (default: the registry's defaults), tried cheapest first by `costs` (default: the stated
    `SHADER_INSTRUCTIONS`), ties in registry order. channels: "rgb" or "auto" (see the
    module docstring). scene: the built-in scene to render (default: the usage's scene).
    """
    tol = parse_tolerance(tolerance)
    if channels not in CHANNEL_MODES:
        raise InvalidParameterError(
            f"channels must be one of {', '.join(CHANNEL_MODES)}, got {channels!r}"
        )
    costs = dict(costs) if costs is not None else dict(SHADER_INSTRUCTIONS)
    order = candidate_order(models or DEFAULT_MODELS, costs)
    scene_name = render_scene_name(data.usage, scene)
    if reference_image is None:
        reference_image = render_bsdf(scene_name, reference.bsdf, settings)

    def scene_fit(model_name: str, fit_data: SceneData) -> FitResult:
        return fit_for_scene(model_name, fit_data, options)

    def rate(result: FitResult) -> dict:
        return fit_errors(reference_image, scene_name, result, settings)

    candidates = _try_models(order, data, costs, tol, scene_fit, rate)
    untried = tuple(order[len(candidates) :])
    met = candidates[-1].accepted
    chosen = candidates[-1] if met else _least_bad(candidates)
    final_fit = chosen.fit
    decision = None
    if channels == "auto":
        decision = _decide_channels(chosen, data, tol, channel_tolerance, scene_fit, rate)
        if decision.grey_fit is not None and decision.grey_errors is not None:
            if tol.met(decision.grey_errors) or not met:
                final_fit = decision.grey_fit
    return Selection(
        reference.material, data.usage.scene, tol, chosen.model, met, tuple(candidates),
        decision, settings, final_fit, untried,
    )  # fmt: skip


def candidate_order(models: Sequence, costs: Mapping[str, float] = SHADER_INSTRUCTIONS) -> list:
    """Registry names of `models`, cheapest first by `costs`, ties in registry order."""
    wanted = {get_model(m).name for m in models}
    registry = list(MODELS)
    return sorted(wanted, key=lambda name: (costs.get(name, math.inf), registry.index(name)))


def _try_models(order, data, costs, tol, scene_fit, rate) -> list[Candidate]:
    """Fit and rate the models in `order` until one meets the tolerance."""
    candidates: list[Candidate] = []
    for model_name in order:
        result = scene_fit(model_name, data)
        cost = float(costs.get(model_name, math.nan))
        if result.status == "failed":
            reason = f"fit failed ({result.message})"
            candidates.append(Candidate(model_name, cost, result, None, False, reason))
            continue
        errors = rate(result)
        reason = tol.describe(errors)
        if result.status != "converged":
            reason += f" (fit status {result.status})"
        candidates.append(Candidate(model_name, cost, result, errors, tol.met(errors), reason))
        if candidates[-1].accepted:
            break
    return candidates


def _least_bad(candidates: Sequence[Candidate]) -> Candidate:
    rated = [c for c in candidates if c.errors is not None]
    return min(rated, key=lambda c: c.errors["relative_l2"]) if rated else candidates[-1]


def _decide_channels(
    chosen: Candidate,
    data: SceneData,
    tol: Tolerance,
    channel_tolerance: float,
    scene_fit: Callable[[str, SceneData], FitResult],
    rate: Callable[[FitResult], dict],
) -> ChannelDecision:
    usage = data.usage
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
    grey = scene_fit(chosen.model, with_grey_values(data))
    grey_errors = None
    if grey.status != "failed":
        grey_errors = rate(grey)
    verdict = "not rated (grey fit failed)" if grey_errors is None else tol.describe(grey_errors)
    return ChannelDecision(
        False, True, True, spreads, grey, grey_errors,
        f"per-channel colour not needed (lights grey, {spread_text} <= {channel_tolerance:g}); "
        f"grey {chosen.model} fit: {verdict}",
    )  # fmt: skip
