"""Fit a model's parameters to photographs by differentiable rendering (Mitsuba ``prb``).

`fit_by_rendering` puts the model's Dr.Jit plugin (`scenes.mitsuba.plugins`) on the object of every
view's scene, with Mitsuba's ``prb`` integrator (``max_depth`` bounces: interreflection, area
and environment lights are rendered as they are), takes the plugin's parameters from
``mi.traverse(scene)`` and minimises the squared error of the renders against the images
over each view's mask, ``sum_views s_v sum_mask (render - image)^2 / (3 n_mask)`` (s_v makes
the views count the same, `_balance`; 1 for a single view, where this is the mean squared
error; the reported loss is the plain mean squared error), with ``mi.ad.Adam`` on
unconstrained variables: kd = exp(u), ks = exp(u), exponent =
1 + exp(u) (capped at 1e6), roughness = sigmoid(u), f0 = sigmoid(u). The learning rate decays
geometrically to `RenderFitSettings.final_lr_fraction` of its start over the step budget
(Adam with a constant rate keeps jittering around the optimum). Each step renders with a new
seed, so the Monte-Carlo noise of a step does not bias the fit.

Status: every run spends its step budget (the decaying rate needs it). It is "converged" when,
at the end, the mean loss of the last `window` steps differs from that of the `window` steps
before by less than `tolerance` (relative) or by less than twice the standard error of that
difference (the loss has settled at the renders' Monte-Carlo noise); "max_steps" when the loss
was still falling; "failed" as soon as a loss or a parameter is not finite.

The scenes are loaded by `scenes.photo.views.load_with_bsdf`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf.checks import check_integer, check_seed
from brdf.errors import InvalidParameterError
from brdf.registry import get_model

from ..mitsuba.loader import load_mitsuba
from ..mitsuba.plugins import model_bsdf_dict
from .views import load_with_bsdf

DEFAULT_STEPS = 120
DEFAULT_SPP = 16
EXPONENT_MAX = 1e6


@dataclass(frozen=True)
class RenderFitSettings:
    """How the render method runs.

    steps: Adam steps (the budget). spp: samples per pixel of each render. learning_rate:
    Adam's rate on the unconstrained variables at the start. final_lr_fraction: the rate at
    the last step, relative. tolerance / window: the convergence test (module docstring).
    max_depth: prb path depth (2 = direct light only). seed: the first render's seed.
    progress: a progress bar on stderr; None: only when stderr is a terminal.
    """

    steps: int = DEFAULT_STEPS
    spp: int = DEFAULT_SPP
    learning_rate: float = 0.15
    final_lr_fraction: float = 0.02
    tolerance: float = 1e-3
    window: int = 15
    max_depth: int = 3
    seed: int = 0
    progress: bool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", check_integer("steps", self.steps, 1, 100000))
        object.__setattr__(self, "spp", check_integer("spp", self.spp, 1, 65536))
        object.__setattr__(self, "window", check_integer("window", self.window, 1, 1000))
        object.__setattr__(self, "max_depth", check_integer("max_depth", self.max_depth, 2, 64))
        object.__setattr__(self, "seed", check_seed(self.seed))
        for name in ("learning_rate", "final_lr_fraction", "tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"{name} must be a finite number > 0, got {value}")


@dataclass(frozen=True, eq=False)
class RenderView:
    """One image to fit: `scene` (built-in name or .xml), `image` (H, W, 3) linear radiance
    (already divided by the exposure), `mask` (H, W) bool of the pixels in the loss,
    `object_id` the object to fit when the scene has several shapes."""

    scene: str
    image: np.ndarray
    mask: np.ndarray
    object_id: str | None = None


@dataclass(frozen=True)
class RenderFit:
    """Outcome of `fit_by_rendering`: physical parameters (RGB as tuples), the final loss
    (mean squared radiance error over the masks), its relative L2 error, status and message,
    steps run, the loss per step, run time without the first step's JIT compilation, and
    that compilation time (first step minus the median step)."""

    model: str
    params: Mapping[str, float | tuple[float, float, float]]
    loss: float
    relative_error: float
    status: str
    message: str
    steps: int
    losses: tuple[float, ...]
    time_s: float
    compile_s: float
    extra: Mapping[str, object] = field(default_factory=dict)


# --- Unconstrained variables ------------------------------------------------------------------


def _to_unconstrained(name: str, value: np.ndarray) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if name in ("kd", "ks"):
        return np.log(np.maximum(v, 1e-4))
    if name == "exponent":
        return np.log(np.clip(v - 1.0, 1e-3, EXPONENT_MAX))
    p = np.clip(v, 1e-4, 1 - 1e-4)  # roughness, f0
    return np.log(p / (1 - p))


def _to_physical(dr, name: str, u):
    if name in ("kd", "ks"):
        return dr.exp(u)
    if name == "exponent":
        return dr.minimum(1.0 + dr.exp(u), EXPONENT_MAX)
    return 1.0 / (1.0 + dr.exp(-u))


def _parameter_keys(params, names: Sequence[str]) -> dict[str, str]:
    """name -> scene-parameter key of the one model plugin in a traversed scene."""
    prefixes = {k.rsplit(".", 1)[0] for k in params.keys() if k.rsplit(".", 1)[-1] == names[0]}
    found = [p for p in sorted(prefixes) if all(f"{p}.{n}" in params.keys() for n in names)]
    if len(found) != 1:
        raise InvalidParameterError(
            f"expected one fitted BSDF in the scene, found {len(found)} ({', '.join(found)})"
        )
    return {n: f"{found[0]}.{n}" for n in names}


def _assign(mi, dr, model, scene_params, keys, variables) -> None:
    for p in model.parameters:
        value = _to_physical(dr, p.name, variables[p.name])
        scene_params[keys[p.name]] = mi.Color3f(value) if p.colour else mi.Float(value)
    scene_params.update()


def _public(model, variables: Mapping[str, np.ndarray]) -> dict:
    out = {}
    for p in model.parameters:
        u = np.asarray(variables[p.name], dtype=np.float64).reshape(-1)
        if p.name in ("kd", "ks"):
            v = np.exp(u)
        elif p.name == "exponent":
            v = np.minimum(1.0 + np.exp(u), EXPONENT_MAX)
        else:
            v = 1.0 / (1.0 + np.exp(-u))
        out[p.name] = tuple(float(x) for x in np.broadcast_to(v, (3,))) if p.colour else float(v[0])
    return out


# --- The fit ----------------------------------------------------------------------------------


@dataclass
class _Prepared:
    scene: object
    params: object
    keys: dict
    target: object
    weight: object
    n_values: float
    mean_square: float
    scale: float = 1.0


def _prepare(mi, model, view: RenderView, start: Mapping, settings: RenderFitSettings):
    image = np.asarray(view.image, dtype=np.float32)
    height, width = image.shape[:2]
    bsdf = model_bsdf_dict(model.name, start)
    scene = load_with_bsdf(view.scene, bsdf, (width, height), object_id=view.object_id,
                           max_depth=settings.max_depth)  # fmt: skip
    params = mi.traverse(scene)
    keys = _parameter_keys(params, model.parameter_names)
    mask = np.repeat(np.asarray(view.mask, dtype=np.float32)[..., None], 3, axis=2)
    n_values = float(mask.sum())
    mean_square = float(np.sum((image * mask).astype(np.float64) ** 2)) / max(n_values, 1.0)
    return _Prepared(scene, params, keys, mi.TensorXf(image), mi.TensorXf(mask), n_values,
                     mean_square)  # fmt: skip


def _progress(settings: RenderFitSettings):
    show = sys.stderr.isatty() if settings.progress is None else settings.progress
    if not show or settings.steps <= 1:
        return None
    from tqdm import tqdm

    return tqdm(total=settings.steps, unit="step", file=sys.stderr, leave=False)


def fit_by_rendering(
    model_name: str,
    views: Sequence[RenderView],
    settings: RenderFitSettings | None = None,
    *,
    start: Mapping[str, object] | None = None,
) -> RenderFit:
    """Fit `model_name` to `views` by differentiable rendering (see the module docstring).

    start: the first parameters (validated); default: the model's defaults with kd and ks
    scaled per channel so that the first render's colour matches the images'.
    """
    settings = settings or RenderFitSettings()
    if not views:
        raise InvalidParameterError("no views to fit")
    mi = load_mitsuba()
    import drjit as dr

    model = get_model(model_name)
    first = model.validate(dict(start) if start is not None else model.default_params())
    prepared = [_prepare(mi, model, v, first, settings) for v in views]
    total = sum(p.n_values for p in prepared)
    if total <= 0 or not any(p.mean_square > 0 for p in prepared):
        raise InvalidParameterError("the views' masks select no pixels, or only black ones")
    _balance(prepared)
    if start is None:
        first = _colour_matched(mi, dr, model, prepared, first, settings)
    opt = mi.ad.Adam(lr=settings.learning_rate)
    for p in model.parameters:
        u = _to_unconstrained(p.name, first[p.name])
        opt[p.name] = mi.Color3f(*(float(x) for x in u)) if p.colour else mi.Float(float(u))
    decay = settings.final_lr_fraction ** (1.0 / max(settings.steps - 1, 1))
    losses, times, status, message = [], [], "", ""
    bar = _progress(settings)
    t_start = time.perf_counter()
    try:
        for step in range(settings.steps):
            t_step = time.perf_counter()
            loss = _step(mi, dr, model, prepared, opt, settings, step, total)
            opt.step()
            opt.set_learning_rate(settings.learning_rate * decay ** (step + 1))
            if not (math.isfinite(loss) and _finite(opt, model)):
                status, message = "failed", f"non-finite loss or parameters at step {step + 1}"
                break
            losses.append(loss)
            times.append(time.perf_counter() - t_step)
            if bar is not None:
                bar.set_postfix_str(f"loss {loss:.4g}", refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    variables = {n: np.array(opt[n], dtype=np.float64) for n in model.parameter_names}
    return _outcome(mi, dr, model, prepared, variables, losses, times, status, message,
                    settings, time.perf_counter() - t_start, total)  # fmt: skip


def _balance(prepared) -> None:
    """Weigh the views equally: each view's squared error is scaled by the mean over views of
    the images' mean square over the mask, divided by its own (1 for a single view), so a
    brightly lit image does not outweigh the others (as the samples method does)."""
    overall = float(np.mean([p.mean_square for p in prepared if p.mean_square > 0]))
    for p in prepared:
        p.scale = overall / p.mean_square if p.mean_square > 0 else 0.0


def _step(mi, dr, model, prepared, opt, settings, step: int, total: float) -> float:
    """Render every view with the optimiser's current variables, back-propagate each view's
    share of the loss into them; the loss."""
    loss = 0.0
    for index, view in enumerate(prepared):
        _assign(mi, dr, model, view.params, view.keys, opt)
        seed = settings.seed + step * len(prepared) + index
        image = mi.render(view.scene, view.params, spp=settings.spp, seed=seed)
        error = dr.sum(dr.square(image - view.target) * view.weight, axis=None)
        term = error * (view.scale / total)
        dr.backward(term)
        loss += float(np.asarray(term).reshape(-1)[0])
    return loss


def _colour_matched(mi, dr, model, prepared, start, settings) -> dict:
    """`start` with kd and ks scaled per channel so that the masked render's RGB sum matches
    the images' (one render per view): a data-driven start for the albedos."""
    rendered, observed = np.zeros(3), np.zeros(3)
    variables = {n: _to_unconstrained(n, v) for n, v in start.items()}
    with dr.suspend_grad():
        for view in prepared:
            values = {k: _dr_value(mi, model, k, v) for k, v in variables.items()}
            _assign(mi, dr, model, view.params, view.keys, values)
            image = np.array(mi.render(view.scene, view.params, spp=settings.spp, seed=10**6))
            weight = np.array(view.weight)
            rendered += np.sum(image * weight, axis=(0, 1))
            observed += np.sum(np.array(view.target) * weight, axis=(0, 1))
    ratio = np.where(rendered > 0, observed / np.where(rendered > 0, rendered, 1.0), 1.0)
    ratio = np.clip(ratio, 1e-3, 1e3)
    return {n: (v * ratio if n in ("kd", "ks") else v) for n, v in start.items()}


def _finite(opt, model) -> bool:
    return all(np.all(np.isfinite(np.array(opt[n]))) for n in model.parameter_names)


def _change(losses: Sequence[float], window: int) -> tuple[float, float]:
    """(relative change of the mean loss of the last `window` steps from the window before,
    twice the standard error of that change, relative); inf when there are too few steps."""
    if len(losses) < 2 * window:
        return math.inf, 0.0
    recent, before = np.asarray(losses[-window:]), np.asarray(losses[-2 * window : -window])
    scale = max(abs(float(before.mean())), 1e-30)
    noise = 2.0 * math.sqrt((recent.var(ddof=1) + before.var(ddof=1)) / window) if window > 1 else 0
    return abs(float(before.mean() - recent.mean())) / scale, noise / scale


def _settled(losses: Sequence[float], settings: RenderFitSettings) -> tuple[bool, float]:
    change, noise = _change(losses, settings.window)
    return change < max(settings.tolerance, noise), change


def _final_errors(mi, dr, model, prepared, variables, settings, total) -> tuple[float, float]:
    """(loss, relative L2 error) of the final parameters, from one more render per view."""
    squared = reference = 0.0
    with dr.suspend_grad():
        for index, view in enumerate(prepared):
            _assign(
                mi,
                dr,
                model,
                view.params,
                view.keys,
                {k: _dr_value(mi, model, k, v) for k, v in variables.items()},
            )
            image = mi.render(view.scene, view.params, spp=settings.spp,
                              seed=settings.seed + 7919 + index)  # fmt: skip
            diff = (np.array(image, dtype=np.float64) - np.array(view.target)) * np.array(
                view.weight
            )
            squared += float(np.sum(diff**2))
            reference += float(np.sum((np.array(view.target) * np.array(view.weight)) ** 2))
    loss = squared / total
    return loss, math.sqrt(squared / reference) if reference > 0 else math.inf


def _dr_value(mi, model, name: str, value: np.ndarray):
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if model.parameter(name).colour:
        return mi.Color3f(*(float(x) for x in np.broadcast_to(v, (3,))))
    return mi.Float(float(v[0]))


def _outcome(mi, dr, model, prepared, variables, losses, times, status, message, settings,
             elapsed, total) -> RenderFit:  # fmt: skip
    compile_s = max(times[0] - float(np.median(times[1:])), 0.0) if len(times) > 1 else 0.0
    params = _public(model, variables)
    loss, relative = math.nan, math.nan
    if status != "failed":
        loss, relative = _final_errors(mi, dr, model, prepared, variables, settings, total)
        settled, change = _settled(losses, settings)
        if not math.isfinite(loss) or not all(np.all(np.isfinite(v)) for v in variables.values()):
            status, message = "failed", "non-finite final loss or parameters"
        elif settled:
            status = "converged"
            message = (
                f"converged: the mean loss changed by {change:.2g} (relative) between the last "
                f"two windows of {settings.window} steps, within the tolerance "
                f"{settings.tolerance:g} or the renders' noise"
            )
        else:
            status = "max_steps"
            trend = (
                f"the mean loss still changed by {change:.2g} between the last two windows of "
                f"{settings.window} steps" if math.isfinite(change)
                else f"fewer than {2 * settings.window} steps, too few to judge"
            )  # fmt: skip
            message = f"stopped at the step budget of {settings.steps} steps ({trend})"
    return RenderFit(
        model.name, params, loss, relative, status, message, len(losses), tuple(losses),
        elapsed - compile_s, compile_s,
        {"spp": settings.spp, "learning_rate": settings.learning_rate,
         "max_depth": settings.max_depth, "integrator": "prb"},
    )  # fmt: skip


__all__ = [
    "RenderFit",
    "RenderFitSettings",
    "RenderView",
    "fit_by_rendering",
]
