"""The report's values (per material, whole report) and the numbers it computes: each
fit under every metric, the best model, package versions."""

from __future__ import annotations

import functools
import math
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from brdf.registry import MODELS, get_model
from fitting import fit_rows
from fitting.metrics import (
    DEFAULT_GRAZING_CUTOFF_DEG,
    METRICS,
    check_metric,
    metric_target,
    residual_from_target,
)
from scenes.settings import RenderSettings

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
DEFAULT_REPORT_SETTINGS = RenderSettings(DEFAULT_SPP, DEFAULT_RESOLUTION, 0)
LOBE_SCALES = ("linear", "log", "both")
STAGES = ("synthesis", "fit", "plots", "render", "realtime")
RENDER_STAGES = ("render", "realtime")
REALTIME_SUPERSAMPLE = 2
"""The real-time image is drawn at 2 x 2 samples per pixel (box filtered, like Mitsuba's box
pixel filter)."""
ENGINE_MODELS: tuple[str, ...] = ("ggx", "gltf", "gltf-clearcoat", "ggx-two-lobe")
"""The GGX models engines and interchange formats draw with (glTF 2.0, Unreal, Unity, Mitsuba's
roughconductor/principled); the summary names the best of them for each family."""
TIE_RTOL = 0.01
"""A cheaper model within this relative distance of the lowest loss is marked best instead."""
VERSIONED_PACKAGES = ("brdf-fit", "mitsuba", "drjit", "jax", "jaxlib", "optimistix", "numpy")
SLICE_PHI_D_INDEX = 90
"""phi_d bin of the slices: bin 90 of 180 covers [90, 91) degrees."""


@dataclass(frozen=True)
class MaterialReport:
    """Everything the report shows for one material.

    `fits` are the engine's results; `metric_losses` maps model -> metric -> loss of that fit
    on the fitted samples; `render_errors` are `scenes.render.compare` records; `figures`
    maps a figure kind ("lobes", "slices", "render:<scene>", "realtime:<scene>") to its path
    relative to the report directory; `realtime` the best model's OpenGL image against its
    Mitsuba render in the first scene (model, scene, psnr, relative_l2, raster_s);
    `stage_s` the wall time of each stage (s); `errors` the stages that raised, as
    "stage: Type: message".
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
    realtime: Mapping[str, object] = field(default_factory=dict)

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


def evaluate_model(
    model, params: Mapping[str, object], wi: np.ndarray, wo: np.ndarray
) -> np.ndarray:
    """f_r (..., 3) of `model` (a name or `BRDFModel`) at `params` in float64, as numpy (one
    compiled call: `BRDFModel.evaluate`)."""
    return get_model(model).evaluate(params, wi, wo)


@dataclass(frozen=True)
class LossSamples:
    """The fitted samples of one data set as every metric reads them (`fitting.fit_rows`):
    directions (n, 3), cos(theta_i), root weights sqrt(w) / sqrt(3 sum w) (n,) and each
    metric's measured side (`fitting.metrics.metric_target`, (3, n); ngan's is the measured
    f_r). Built once per data set by `loss_samples`, for all the fits scored on it."""

    wi: np.ndarray
    wo: np.ndarray
    cos_i: np.ndarray
    root_w: np.ndarray
    targets: Mapping[str, np.ndarray]


def loss_samples(
    data, *, grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG, material: str = "data"
) -> LossSamples:
    """The `LossSamples` of `data` (`Samples`, or a `MERLTable` as a fit takes it): the rows
    `fitting.fit_rows` selects, in its order (`material` names the data in its errors)."""
    import jax

    rows = fit_rows(data, None, grazing_cutoff_deg, material)
    wi, wo = rows.directions()
    root_w = np.sqrt(rows.weight) / math.sqrt(3.0 * rows.weight.sum())
    measured = np.ascontiguousarray(rows.values.T)
    cos_i = np.ascontiguousarray(wi[:, 2])
    with jax.enable_x64(True):
        computed = _jitted_targets()(measured, cos_i)
        targets = {m: np.asarray(t) for m, t in zip(METRICS, computed, strict=True)}
    return LossSamples(wi, wo, cos_i, root_w, targets)


def metric_losses(
    model, params: Mapping[str, object], data: LossSamples, *, metrics: Sequence[str] = METRICS
) -> dict[str, float]:
    """Loss of `model` at `params` on `data` (`loss_samples`) under each metric (see
    `fitting.metrics`), in one compiled call.

    loss = sum over fitted samples and channels of r^2, r the metric's residual with root
    weights sqrt(w) / sqrt(3 sum w): the value `fit` minimises and reports for its metric.
    """
    import jax
    import jax.numpy as jnp

    metrics = tuple(check_metric(m) for m in metrics)
    model = get_model(model)
    with jax.enable_x64(True):
        p = {k: jnp.asarray(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
        targets = [data.targets[m] for m in metrics]
        values = _jitted_losses(model, metrics)(
            p, data.wi, data.wo, targets, data.cos_i, data.root_w
        )
        return {m: float(v) for m, v in zip(metrics, np.asarray(values), strict=True)}


@functools.cache
def _jitted_targets():
    import jax

    return jax.jit(lambda measured, cos_i: [metric_target(m, measured, cos_i) for m in METRICS])


@functools.cache
def _jitted_losses(model, metrics: tuple[str, ...]):
    """params, wi, wo (N, 3), each metric's target (3, N), cos_i, root_w (N,) -> the loss of
    `model` under each metric."""
    import jax
    import jax.numpy as jnp

    def losses(params, wi, wo, targets, cos_i, root_w):
        fitted = model.eval(params, wi, wo).T
        values = []
        for m, t in zip(metrics, targets, strict=True):
            if values:  # one sum at a time: XLA's CPU loop over several sums is not vectorised
                fitted, _ = jax.lax.optimization_barrier((fitted, values[-1]))
            values.append(jnp.sum(residual_from_target(m, t, fitted, cos_i, root_w) ** 2))
        return jnp.stack(values)

    return jax.jit(losses)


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
