"""Speed against accuracy: sweep what users trade and measure fit time, fit error, render error.

For one material (default: gold-metallic-paint, a principled metal under a clear coat, two
lobes) and one model, `run_tradeoff` fits a base configuration and one-at-a-time variations:

- "density":   MERL grid strides (1 = full grid, 2, 4, 8 per axis) and N scattered samples
               (uniform pairs measured with `scenes.gonio.measure_samples`, 1e3 .. 1e6);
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

import csv
import io
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from brdf import get_model
from brdf.errors import InvalidParameterError
from brdf.outputs import atomic_output, write_text_atomic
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
        from scenes.plugins import model_bsdf_dict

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
    from scenes.gonio import measure_samples
    from scenes.sources import load_table

    model_name = get_model(model).name
    check_metric(metric)
    _check_sweep(sweep)
    table = load_table(material, seed=seed)
    full = table.to_samples(stride=1)
    renderer = _make_renderer(material, scene, sweep, seed)
    base = {
        "stride": sweep.base_stride, "n": None, "precision": "float64",
        "solver": sweep.base_solver, "max_steps": sweep.base_max_steps, "spp": sweep.base_spp,
    }  # fmt: skip

    configs: list[tuple[str, str, dict]] = [("base", "base", base)]
    for s in sweep.strides:
        if s != base["stride"]:
            configs.append(("density", f"stride {s}", {**base, "stride": s}))
    for n in sweep.scattered:
        configs.append(("density", f"{n:.0e} scattered", {**base, "stride": None, "n": n}))
    for p in sweep.precisions:
        if p != base["precision"]:
            configs.append(("precision", p, {**base, "precision": p}))
    for s in sweep.solvers:
        if s != base["solver"]:
            configs.append(("solver", s, {**base, "solver": s}))
    for m in sweep.max_steps:
        if m != base["max_steps"]:
            configs.append(("max_steps", f"max_steps {m}", {**base, "max_steps": m}))
    spp_configs = [("spp", f"spp {s}", {**base, "spp": s}) for s in sweep.spp if s != base["spp"]]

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
    for sweep_name, label, cfg in configs + spp_configs:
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
        finite = result.status != "failed"
        full_loss = (
            full_table_loss(model_name, result.params, full, metric=metric) if finite else math.nan
        )
        if finite:
            render_rmse, render_psnr, render_s = renderer.errors(
                model_name, result.params, int(cfg["spp"])
            )
        else:
            render_rmse = render_psnr = render_s = math.nan
        point = TradeoffPoint(
            sweep=sweep_name, label=label, data=data_name,
            n_samples=int(result.extra["n_samples"]), precision=cfg["precision"],
            solver=cfg["solver"], max_steps=int(cfg["max_steps"]), spp=int(cfg["spp"]),
            fit_time_s=float(result.time_s), compile_s=float(result.compile_s),
            iterations=int(result.iterations), status=result.status,
            fit_loss=float(result.loss), full_loss=float(full_loss),
            render_rmse=float(render_rmse), render_psnr=float(render_psnr),
            render_time_s=float(render_s),
        )  # fmt: skip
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

COLUMNS = tuple(f.name for f in fields(TradeoffPoint))


def _fmt(value: object) -> str:
    if isinstance(value, bool):
        return "yes" if value else ""
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else "-"
    return str(value)


def tradeoff_csv(points: Sequence[TradeoffPoint]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for p in points:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in asdict(p).items()})
    return buffer.getvalue()


MD_COLUMNS = (
    ("sweep", "sweep"), ("setting", "label"), ("fitted samples", "n_samples"),
    ("fit time (s)", "fit_time_s"), ("compile (s)", "compile_s"), ("iterations", "iterations"),
    ("status", "status"), ("full-table loss", "full_loss"), ("render RMSE", "render_rmse"),
    ("PSNR (dB)", "render_psnr"), ("Pareto (loss)", "pareto_loss"),
    ("Pareto (render)", "pareto_render"),
)  # fmt: skip


def tradeoff_markdown(points: Sequence[TradeoffPoint]) -> str:
    lines = [
        "| " + " | ".join(h for h, _ in MD_COLUMNS) + " |",
        "|" + "|".join("---" for _ in MD_COLUMNS) + "|",
    ]
    for p in points:
        lines.append("| " + " | ".join(_fmt(getattr(p, k)) for _, k in MD_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


SWEEP_MARKERS = {"base": "*", "density": "o", "precision": "s", "solver": "D",
                 "max_steps": "^", "spp": "v"}  # fmt: skip


def plot_pareto(
    ax,
    points: Sequence[TradeoffPoint],
    *,
    y: str = "full_loss",
    front: str = "pareto_loss",
    annotate: bool = True,
):
    """Scatter fit time (x) against `y`, log axes, one marker per sweep; the Pareto front
    (`front` flags) drawn as a step line with ringed points. Returns `ax`."""  # fmt: skip
    ys = np.array([getattr(p, y) for p in points], dtype=np.float64)
    xs = np.array([p.fit_time_s for p in points], dtype=np.float64)
    ok = np.isfinite(xs) & np.isfinite(ys) & (xs > 0) & (ys > 0)
    for sweep_name, marker in SWEEP_MARKERS.items():
        sel = ok & np.array([p.sweep == sweep_name for p in points])
        if sel.any():
            ax.scatter(xs[sel], ys[sel], marker=marker, s=60 if marker == "*" else 30,
                       label=sweep_name, zorder=3)  # fmt: skip
    on = ok & np.array([bool(getattr(p, front)) for p in points])
    if on.any():
        order = np.argsort(xs[on])
        fx, fy = xs[on][order], ys[on][order]
        ax.step(fx, fy, where="post", color="black", linewidth=1.2, zorder=2,
                label="Pareto front")  # fmt: skip
        ax.scatter(fx, fy, s=140, facecolors="none", edgecolors="black", linewidths=1.4,
                   zorder=4)  # fmt: skip
    if annotate:
        for p, xv, yv, good in zip(points, xs, ys, ok, strict=True):
            if good and getattr(p, front):
                ax.annotate(p.label, (xv, yv), textcoords="offset points", xytext=(5, 4),
                            fontsize=7)  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("fit wall time, steady state (s)")
    ax.set_ylabel({"full_loss": "loss on the full table", "render_rmse": "render RMSE"}.get(y, y))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return ax


def write_tradeoff(points: Sequence[TradeoffPoint], out_dir, *, title: str = "") -> dict:
    """Write tradeoff.csv, tradeoff.md and tradeoff.png (two panels: full-table loss and
    render RMSE against fit time) into `out_dir` atomically; returns name -> path."""
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "tradeoff.csv", "md": out / "tradeoff.md", "png": out / "tradeoff.png"}
    write_text_atomic(paths["csv"], tradeoff_csv(points))
    heading = f"# Speed against accuracy{': ' + title if title else ''}\n\n"
    write_text_atomic(paths["md"], heading + tradeoff_markdown(points))
    fig = Figure(figsize=(11, 4.6), layout="constrained")
    ax_loss, ax_render = fig.subplots(1, 2)
    plot_pareto(ax_loss, points, y="full_loss", front="pareto_loss")
    plot_pareto(ax_render, points, y="render_rmse", front="pareto_render")
    ax_loss.set_title("fit time vs loss on the full table", fontsize=9)
    ax_render.set_title("fit time vs in-scene render error", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    with atomic_output(paths["png"]) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    return paths
