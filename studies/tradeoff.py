"""Speed against accuracy: sweep what users trade and measure fit time, fit error, render error.

For one material (default: gold-metallic-paint, a principled metal under a clear coat, two
lobes) and one model, `run_tradeoff` fits a base configuration and one-at-a-time variations:

- "density":   MERL grid strides (1 = full grid, 2, 4, 8 per axis) and N scattered samples
               (uniform pairs measured with `scenes.mitsuba.gonio.measure_samples`, 1e3 .. 1e6);
- "precision": float32 against the base float64;
- "solver":    the four solvers (the base uses Levenberg-Marquardt);
- "max_steps": iteration caps;
- "spp":       samples per pixel of the fitted render (the fit itself is the base one).

Each point records the fit wall time in steady state (`FitResult.time_s`; a call that had to
compile is repeated once so its time excludes the compile), the loss on its own fitted
samples, the loss of its parameters on the FULL table (same metric, same masking), and the
in-scene render error: RMSE and PSNR of the fitted model rendered in `scene` against the
material itself rendered there with `reference_spp`. The base point appears once
(sweep "base"); every other point differs from it in one setting.

`pareto_front` marks the points no other point beats on both time and error.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from brdf import get_model
from brdf.errors import InvalidParameterError
from fitting import FitOptions, fit
from fitting.metrics import DEFAULT_GRAZING_CUTOFF_DEG, check_metric, metric_residual
from fitting.solvers import DEFAULT_SOLVER, SOLVERS

DEFAULT_MATERIAL = "gold-metallic-paint"
DEFAULT_MODEL = "torrance-sparrow"
DEFAULT_SCENE = "three-lights"


@dataclass(frozen=True)
class Sweep:
    """What to vary. The base configuration is (base_stride, float64, base solver, base
    max_steps, base spp); every other value of each axis gives one point."""

    strides: tuple[int, ...] = (1, 2, 4, 8)
    scattered: tuple[int, ...] = (1_000, 10_000, 100_000, 1_000_000)
    precisions: tuple[str, ...] = ("float64", "float32")
    solvers: tuple[str, ...] = SOLVERS
    max_steps: tuple[int, ...] = (1, 2, 4, 8, 16, 256)
    spp: tuple[int, ...] = (4, 16, 64, 256)
    base_stride: int = 2
    base_solver: str = DEFAULT_SOLVER
    base_max_steps: int = 256
    base_spp: int = 64
    resolution: tuple[int, int] = (64, 64)
    reference_spp: int = 1024
    restarts: int = 2


DEFAULT_SWEEP = Sweep()
QUICK_SWEEP = Sweep(
    strides=(8,),
    scattered=(1_000,),
    precisions=("float64",),
    solvers=(DEFAULT_SOLVER,),
    max_steps=(4, 256),
    spp=(2, 4),
    base_stride=8,
    base_max_steps=256,
    base_spp=4,
    resolution=(16, 16),
    reference_spp=16,
    restarts=0,
)


@dataclass(frozen=True)
class TradeoffPoint:
    """One configuration's measurements (times in s; losses: the metric's loss)."""

    sweep: str
    label: str
    data: str
    n_samples: int
    precision: str
    solver: str
    max_steps: int
    spp: int
    fit_time_s: float
    compile_s: float
    iterations: int
    status: str
    fit_loss: float
    full_loss: float
    render_rmse: float
    render_psnr: float
    render_time_s: float
    pareto_loss: bool = False
    pareto_render: bool = False


# ----------------------------------------------------------------------------- Pareto


def pareto_front(x: Sequence[float], y: Sequence[float]) -> list[bool]:
    """For each point (x_i, y_i), True when no other point has x <= x_i and y <= y_i with
    one of them strictly smaller (both minimised). Non-finite points are never on the front;
    exact duplicates are all on it."""
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    if xs.shape != ys.shape or xs.ndim != 1:
        raise InvalidParameterError(
            f"pareto_front: x and y must be equal 1-D, got {xs.shape}, {ys.shape}"
        )
    finite = np.isfinite(xs) & np.isfinite(ys)
    front = []
    for i in range(len(xs)):
        if not finite[i]:
            front.append(False)
            continue
        dominated = finite & (xs <= xs[i]) & (ys <= ys[i]) & ((xs < xs[i]) | (ys < ys[i]))
        front.append(not bool(dominated.any()))
    return front


# ----------------------------------------------------------------------------- measuring


def full_table_loss(
    model,
    params: Mapping,
    samples,
    *,
    metric: str = "ngan",
    grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG,
) -> float:
    """The `metric` loss of `params` on `samples`, with the engine's masking and weights:
    sum r^2 over the fitted samples and channels (see `fitting.metrics`)."""  # fmt: skip
    import jax
    import jax.numpy as jnp

    from .baseline import fitted_samples

    model = get_model(model)
    data = fitted_samples(samples, grazing_cutoff_deg)
    checked = model.validate(params)
    root_w = np.sqrt(data.weights / (3.0 * data.weights.sum()))
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v) for k, v in checked.items()}
        fitted = model.eval(p, jnp.asarray(data.wi), jnp.asarray(data.wo))
        r = metric_residual(
            metric, jnp.asarray(data.values.T), fitted.T, jnp.asarray(data.wi[:, 2]),
            jnp.asarray(root_w),
        )  # fmt: skip
        return float(jnp.sum(r * r))


STEADY_REPEAT_BELOW_S = 5.0
"""A fit that compiled and took less than this is repeated once (steady-state time)."""


def _steady_fit(model, samples, options: FitOptions):
    """fit(), repeated once when the first call compiled and was short, so that time_s is
    steady state (time_s never includes the compile; the repeat also drops first-run
    warm-up, which only matters for short fits)."""
    result = fit(model, samples, options)
    if result.compile_s > 0 and result.time_s < STEADY_REPEAT_BELOW_S:
        compile_s = result.compile_s
        result = fit(model, samples, options)
        result = replace(result, compile_s=compile_s)
    return result


@dataclass(frozen=True)
class _Renderer:
    scene: str
    resolution: tuple[int, int]
    reference: np.ndarray
    seed: int

    def errors(self, model: str, params: Mapping, spp: int) -> tuple[float, float, float]:
        from scenes import psnr, render, rmse
        from scenes.mitsuba.plugins import model_bsdf_dict

        t0 = time.perf_counter()
        image = render(self.scene, model_bsdf_dict(model, params), spp=spp,
                       resolution=self.resolution, seed=self.seed + 1)  # fmt: skip
        elapsed = time.perf_counter() - t0
        return rmse(self.reference, image), psnr(self.reference, image), elapsed


def _make_renderer(material: str, scene: str, sweep: Sweep, seed: int) -> _Renderer:
    from scenes import render, resolve_reference

    reference = resolve_reference(material)
    image = render(scene, reference.bsdf, spp=sweep.reference_spp,
                   resolution=sweep.resolution, seed=seed)  # fmt: skip
    return _Renderer(scene, tuple(sweep.resolution), image, seed)


def _check_sweep(sweep: Sweep) -> None:
    for s in sweep.strides + (sweep.base_stride,):
        if int(s) != s or s < 1:
            raise InvalidParameterError(f"strides must be integers >= 1, got {s}")
    for n in sweep.scattered:
        if int(n) != n or n < 10:
            raise InvalidParameterError(f"scattered sample counts must be integers >= 10, got {n}")
    for p in sweep.precisions:
        if p not in ("float64", "float32"):
            raise InvalidParameterError(f"precision must be float64 or float32, got {p!r}")
    for s in sweep.solvers + (sweep.base_solver,):
        if s not in SOLVERS:
            raise InvalidParameterError(f"unknown solver {s!r} (choose from {', '.join(SOLVERS)})")
    for m in sweep.max_steps + (sweep.base_max_steps,):
        if int(m) != m or m < 1:
            raise InvalidParameterError(f"max_steps must be integers >= 1, got {m}")
    for s in sweep.spp + (sweep.base_spp, sweep.reference_spp):
        if int(s) != s or s < 1:
            raise InvalidParameterError(f"spp must be integers >= 1, got {s}")


def _configs(sweep: Sweep) -> list[tuple[str, str, dict]]:
    """(sweep name, label, settings) of every point: the base, then one setting varied at a
    time; the spp points last (they reuse the base fit)."""
    base = {
        "stride": sweep.base_stride, "n": None, "precision": "float64",
        "solver": sweep.base_solver, "max_steps": sweep.base_max_steps, "spp": sweep.base_spp,
    }  # fmt: skip
    configs: list[tuple[str, str, dict]] = [("base", "base", base)]
    configs += [("density", f"stride {s}", {**base, "stride": s})
                for s in sweep.strides if s != base["stride"]]  # fmt: skip
    configs += [("density", f"{n:.0e} scattered", {**base, "stride": None, "n": n})
                for n in sweep.scattered]  # fmt: skip
    configs += [("precision", p, {**base, "precision": p})
                for p in sweep.precisions if p != base["precision"]]  # fmt: skip
    configs += [("solver", s, {**base, "solver": s}) for s in sweep.solvers if s != base["solver"]]
    configs += [("max_steps", f"max_steps {m}", {**base, "max_steps": m})
                for m in sweep.max_steps if m != base["max_steps"]]  # fmt: skip
    return configs + [
        ("spp", f"spp {s}", {**base, "spp": s}) for s in sweep.spp if s != base["spp"]
    ]


def _point(sweep_name, label, data_name, cfg, result, model_name, full, metric, renderer):
    """One measured `TradeoffPoint` of a fit `result` under settings `cfg`."""
    finite = result.status != "failed"
    full_loss = (
        full_table_loss(model_name, result.params, full, metric=metric) if finite else math.nan
    )
    render_rmse = render_psnr = render_s = math.nan
    if finite:
        render_rmse, render_psnr, render_s = renderer.errors(
            model_name, result.params, int(cfg["spp"])
        )
    return TradeoffPoint(
        sweep=sweep_name, label=label, data=data_name,
        n_samples=int(result.extra["n_samples"]), precision=cfg["precision"],
        solver=cfg["solver"], max_steps=int(cfg["max_steps"]), spp=int(cfg["spp"]),
        fit_time_s=float(result.time_s), compile_s=float(result.compile_s),
        iterations=int(result.iterations), status=result.status,
        fit_loss=float(result.loss), full_loss=float(full_loss),
        render_rmse=float(render_rmse), render_psnr=float(render_psnr),
        render_time_s=float(render_s),
    )  # fmt: skip


def run_tradeoff(
    material: str = DEFAULT_MATERIAL,
    *,
    model: str = DEFAULT_MODEL,
    sweep: Sweep = DEFAULT_SWEEP,
    metric: str = "ngan",
    scene: str = DEFAULT_SCENE,
    seed: int = 0,
    progress: Callable[[TradeoffPoint], None] | None = None,
) -> list[TradeoffPoint]:
    """Measure the sweep (see the module docstring) and mark the two Pareto fronts:
    fit time against full-table loss (`pareto_loss`) and against render RMSE
    (`pareto_render`)."""
    from scenes.mitsuba.gonio import measure_samples
    from scenes.sources import load_table

    model_name = get_model(model).name
    check_metric(metric)
    _check_sweep(sweep)
    table = load_table(material, seed=seed)
    full = table.to_samples(stride=1)
    renderer = _make_renderer(material, scene, sweep, seed)
    configs = _configs(sweep)

    cache: dict[tuple, object] = {}

    def samples_for(cfg: dict):
        key = ("grid", cfg["stride"]) if cfg["n"] is None else ("scattered", cfg["n"])
        if key not in cache:
            if cfg["n"] is None:
                cache[key] = table.to_samples(stride=int(cfg["stride"]))
            else:
                cache[key] = measure_samples(material, int(cfg["n"]), seed=seed)
        name = f"grid stride {cfg['stride']}" if cfg["n"] is None else f"{cfg['n']} scattered"
        return cache[key], name

    points: list[TradeoffPoint] = []
    base_result = None
    for sweep_name, label, cfg in configs:
        if sweep_name == "spp":
            result = base_result
            data_name = points[0].data
        else:
            samples, data_name = samples_for(cfg)
            options = FitOptions(
                metric=metric, solver=cfg["solver"], precision=cfg["precision"],
                max_steps=int(cfg["max_steps"]), restarts=sweep.restarts, seed=seed,
            )  # fmt: skip
            result = _steady_fit(model_name, samples, options)
            if sweep_name == "base":
                base_result = result
        point = _point(
            sweep_name, label, data_name, cfg, result, model_name, full, metric, renderer
        )
        points.append(point)
        if progress is not None:
            progress(point)
    return mark_fronts(points)


def mark_fronts(points: Sequence[TradeoffPoint]) -> list[TradeoffPoint]:
    """The points with `pareto_loss` / `pareto_render` set from their measurements.

    The "spp" points share the base fit, so they join the render front only (their fit
    loss is the base point's)."""
    times = [p.fit_time_s for p in points]
    fit_points = [p.sweep != "spp" for p in points]
    loss_y = [p.full_loss if keep else math.nan for p, keep in zip(points, fit_points, strict=True)]
    on_loss = pareto_front(times, loss_y)
    on_render = pareto_front(times, [p.render_rmse for p in points])
    return [
        replace(p, pareto_loss=a, pareto_render=b)
        for p, a, b in zip(points, on_loss, on_render, strict=True)
    ]


# ----------------------------------------------------------------------------- outputs
