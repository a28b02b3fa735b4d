"""The fitting engine: one entry point, `fit`, returning an immutable `FitResult`.

How a fit runs (each step in its own module):
1. `options`: every setting is checked once into a frozen `FitOptions`.
2. `prepare`: the samples a metric uses are selected once (`fit_rows`) and turned into the
   padded arrays a compiled solver reads; on the MERL grid, `merge` merges the rows that
   share the lobe's features exactly.
3. `solve`: variable projection (kd, ks in closed form, only the lobe shape searched) or a
   joint search through `transforms`, compiled once per problem and shapes; `active_set`
   holds bounded parameters, or channels of one, whose optimum is on a bound.
4. `starts`: the deterministic data-driven start plus `restarts` seeded ones; the best loss
   is kept and `restarts_agreed` counts the starts that reached it. A joint search still
   unconverged after its probe, far behind an earlier start, ends there (`active_set`).
   Large problems that could not be merged search a regular subsample first, then the best
   start is polished on all rows.
5. `result`: the status says what happened (converged, max_steps, failed, with notes).

The engine takes data already resolved (`Samples` or a `MERLTable`); catalog names and
paths are turned into data by the caller (`scenes.load_reflectance`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from brdf import BRDFModel, MERLTable, Samples, get_model
from brdf.errors import InvalidParameterError
from brdf.heap import release_free_memory

from . import column_search
from .active_set import search
from .compiled import LEGACY_EMITTERS, QUICK, run_compiled
from .determined import SPLIT_MODELS, resolve_split, split_sums
from .metrics import is_linear
from .newton import is_power_search, newton_solve
from .options import FitOptions
from .prepare import FitRows, fit_rows, solver_arrays, solver_rows
from .problem import Problem
from .result import FitResult, SolveOutcome, fit_status, public_value
from .separable import SEPARABLE_FORMS
from .solve import solve_kernel, solve_outcome, standard_errors_kernel
from .starts import init_step, initial_params, random_start, thin_coat_start, two_lobe_starts
from .transforms import model_transforms

AGREEMENT_RTOL = 1e-4
"""Starts whose final loss is within this relative distance of the best one 'agree'."""
SEARCH_ROWS = 32768
"""Problems with more solver rows than this search on a regular subsample first."""
POWER_SEARCH_ROWS = 8192
"""The same for a power lobe's exponent (Phong on the full grid), whose passes are cheap and
whose starts cost mostly their search: from this subsample's answer the polish still takes
one pass over all rows (two or three for the fabrics), and a full-grid Phong fit of the
bench table takes 53 to 61 ms instead of 59 to 68 (the same loss to 1e-14)."""


def as_samples(data: Samples | MERLTable) -> Samples:
    """Samples of `data`; a MERL table gives one sample per cell at its recorded bin position."""
    if isinstance(data, Samples):
        return data
    if isinstance(data, MERLTable):
        return data.to_samples(bin_position=None)
    raise _not_data(data)


def _metadata(data: Samples | MERLTable) -> dict:
    """The metadata of `data` (a MERL table: that of its samples, `as_samples`)."""
    if isinstance(data, Samples):
        return dict(data.metadata or {})
    if isinstance(data, MERLTable):
        return data.samples_metadata(data.bin_position)
    raise _not_data(data)


def _not_data(data: object) -> InvalidParameterError:
    return InvalidParameterError(
        f"data must be Samples or a MERLTable, got {type(data).__name__} (turn names and "
        "paths into data with scenes.load_reflectance)"
    )


KERNELS: Mapping[str, tuple[Callable, tuple]] = {
    "solve": (solve_kernel, ()),
    "newton": (newton_solve, ()),
    "se": (standard_errors_kernel, ()),
    "column-pass": (column_search.pass_kernel, LEGACY_EMITTERS),
    "column-sums": (column_search.sums_kernel, LEGACY_EMITTERS),
    "column-loss": (column_search.loss_kernel, QUICK),
    "column-residual": (column_search.residual_kernel, LEGACY_EMITTERS),
}
"""The compiled kernels a fit runs, by kind: ((a, b, problem) -> outputs, XLA options)."""


@dataclass
class _Runner:
    """Runs compiled kernels (`KERNELS`) for one fit and adds up the compile time they paid."""

    x64: bool
    compile_s: float = 0.0

    def __call__(self, kind: str, problem: Problem, a, b) -> dict:
        kernel, compiler_options = KERNELS[kind]
        out, paid = run_compiled(kind, kernel, problem, a, b, self.x64, compiler_options)
        self.compile_s += paid
        return out


@dataclass(frozen=True)
class _StartRun:
    loss: float
    iterations: int
    params: dict
    out: Mapping


def _stages(model: BRDFModel, options: FitOptions) -> list[Problem]:
    """The problems solved in turn: variable projection under "ngan" where the model allows
    it, then (for a nonlinear metric) a joint search started from that solution."""
    separable = model.name in SEPARABLE_FORMS and model == get_model(model.name)
    projection = options.projection and separable
    solver = options.solver_config()
    metric = "ngan" if projection else options.metric
    first = Problem(model, metric, solver, options.max_steps, projection)
    if projection and not is_linear(options.metric):
        return [first, Problem(model, options.metric, solver, options.max_steps, False)]
    return [first]


def _starts(model: BRDFModel, rows: FitRows, first: Problem, options: FitOptions) -> list:
    step = init_step(len(rows))  # initial_params' own subsample, gathered here
    sub = rows.every(step) if step > 1 else rows
    base = initial_params(model, *sub.directions(), sub.values, sub.weight)
    if not first.search_names:  # closed form (Lambert under projection): one start suffices
        return [base]
    rng = np.random.default_rng(options.seed)
    names = model.parameter_names
    seeded = [random_start(model, names, base, rng) for _ in range(options.restarts)]
    if model.name == "ggx-two-lobe":  # a sharp coat over the measured lobe, or it as the coat
        return [*two_lobe_starts(base), base, *seeded]
    if model.name == "gltf-clearcoat":  # also: a thin, sharper coat over the measured lobe
        return [base, thin_coat_start(base), *seeded]
    return [base, *seeded]


def _run_start(
    start: Mapping,
    stages,
    arrays_per_stage,
    dtype,
    runner: _Runner,
    floor: float,
    best_loss: float = math.inf,
) -> _StartRun:
    """One start through every stage (stopping at the first stage that does not converge);
    `floor`: the loss at rounding level (see `_best`); `best_loss`: the lowest loss of an
    earlier start (see `active_set.search`), in the last stage's metric."""
    transforms = model_transforms(stages[0].model)
    iterations = 0
    params = {k: np.asarray(v, dtype=np.float64) for k, v in start.items()}
    out: Mapping = {}
    for problem, arrays in zip(stages, arrays_per_stage, strict=True):
        ahead = best_loss if problem is stages[-1] else math.inf
        u0 = {
            k: transforms[k].to_unconstrained(params[k]).astype(dtype) for k in problem.search_names
        }
        if _search_method(problem) == "newton" and problem.form.is_columns:
            out = column_search.column_newton(problem, u0, arrays, runner)
        elif _search_method(problem) == "newton":
            out = runner("newton", problem, u0, arrays)
        else:
            out = search(
                problem, u0, arrays, transforms, dtype,
                lambda p, u, a: runner("solve", p, u, a), floor, ahead,
            )  # fmt: skip
        iterations += int(out["steps"])
        params = {k: np.asarray(v, dtype=np.float64) for k, v in out["params"].items()}
        if solve_outcome(out["result"])[0] != "successful":
            break
    return _StartRun(float(out["loss"]), iterations, params, out)


def _search_method(problem: Problem) -> str:
    return problem.solver.search_method(len(problem.search_names), problem.projection)


def _best(runs: Sequence[_StartRun], floor: float) -> tuple[_StartRun, int]:
    """The best start and how many starts agree with it (within AGREEMENT_RTOL, or within
    `floor`, the loss at rounding level)."""
    finite = [r for r in runs if math.isfinite(r.loss)]
    if not finite:
        return runs[0], 0
    best = min(finite, key=lambda r: r.loss)
    agreed = sum(1 for r in finite if abs(r.loss - best.loss) <= AGREEMENT_RTOL * best.loss + floor)
    return best, agreed


def fit(
    model: str | BRDFModel,
    data: Samples | MERLTable,
    options: FitOptions | None = None,
    *,
    weights: np.ndarray | None = None,
    material: str | None = None,
    **settings,
) -> FitResult:
    """Fit `model` to reflectance `data` by weighted nonlinear least squares.

    model: a registry name or a `BRDFModel`. data: `Samples`, or a `MERLTable` (one sample
    per cell at the table's recorded bin position). options: a `FitOptions`; keyword
    `settings` (metric="log", restarts=0, ...) replace single fields of it. weights:
    optional extra per-sample weights (N,) >= 0, multiplied into the metric's weights (e.g.
    how often a scene uses each direction pair). material: the name recorded in the result
    (default: the data's metadata).
    """
    t_start = time.perf_counter()
    options = FitOptions.of(options, **settings)
    model = get_model(model)
    metadata = _metadata(data)
    material = material or str(metadata.get("material", "unnamed"))
    rows = fit_rows(data, weights, options.grazing_cutoff_deg, material)
    rows_s = time.perf_counter() - t_start
    return _fit_rows(model, rows, options, material, metadata, t_start, rows_s)


def _fit_rows(
    model: BRDFModel,
    rows: FitRows,
    options: FitOptions,
    material: str,
    metadata: Mapping,
    t_start: float,
    rows_s: float = 0.0,
) -> FitResult:
    """The fit of `model` to the fitted rows (see `fit`); `t_start` starts its clock,
    `rows_s` is what selecting the rows took (0 when shared by several fits)."""
    stages = _stages(model, options)
    dtype = np.float64 if options.x64 else np.float32
    runner = _Runner(options.x64)

    def arrays_for(subset: FitRows, compress: bool) -> list[dict]:
        return [solver_arrays(p, subset, dtype, compress=compress) for p in stages]

    t_arrays = time.perf_counter()
    arrays = arrays_for(rows, options.compress)
    thinning = 1
    search_rows = POWER_SEARCH_ROWS if is_power_search(stages[0]) else SEARCH_ROWS
    if solver_rows(arrays[0]) > search_rows:
        thinning = math.ceil(len(rows) / search_rows)
    # Rows that do not merge (more rows than search_rows left) have no subsample that does.
    search_arrays = arrays if thinning == 1 else arrays_for(rows.every(thinning), False)
    prepare_s = rows_s + time.perf_counter() - t_arrays
    floor = (1e-12 if options.x64 else 1e-6) * rows.energy
    runs: list[_StartRun] = []
    starts = _starts(model, rows, stages[0], options)
    if stages[0].projection and stages[0].form.is_columns and len(starts) > 1:
        starts += column_search.grid_starts(stages[0], starts[0], search_arrays[0], runner)
    for start in starts:
        best_loss = min((r.loss for r in runs if math.isfinite(r.loss)), default=math.inf)
        runs.append(_run_start(start, stages, search_arrays, dtype, runner, floor, best_loss))
    best, agreed = _best(runs, floor)
    if thinning > 1 and agreed:
        polished = _run_start(best.params, stages, arrays, dtype, runner, floor)
        best = _StartRun(
            polished.loss, polished.iterations + best.iterations, polished.params, polished.out
        )

    status, message = _status(best, model, rows, stages, options, floor)
    if status == "converged" and len(stages) == 1 and model.name in SPLIT_MODELS:
        best, message = _determined_split(model, best, stages[0], arrays[0], rows, runner, message)
    errors = None
    if options.standard_errors and status != "failed":
        errors = _standard_errors(model, best.params, rows, options, dtype, runner)
    return FitResult(
        material=material,
        model=model.name,
        params={k: public_value(model, k, best.params[k]) for k in model.parameter_names},
        metric=options.metric,
        loss=best.loss,
        rmse=float(best.out["rmse"]),
        relative_error=float(best.out["relative_error"]),
        iterations=best.iterations,
        time_s=time.perf_counter() - t_start - runner.compile_s,
        compile_s=runner.compile_s,
        status=status,
        message=message,
        restarts=len(runs),
        restarts_agreed=agreed,
        standard_errors=errors,
        extra={
            **_record_extras(options, metadata, rows, stages, arrays, thinning),
            "prepare_s": prepare_s,
        },
    )


def _determined_split(model, best: _StartRun, problem: Problem, arrays, rows: FitRows, runner,
                      message: str) -> tuple[_StartRun, str]:  # fmt: skip
    """`best` at the plausible ks / f0 split where the data do not determine it, with a note
    (`fitting.determined`); as it is elsewhere."""
    if not problem.projection:
        return best, message
    gram, h = split_sums(problem, best.params, best.out["u"], arrays, runner)
    energy = rows.energy
    resolved = resolve_split(model.name, best.params, gram, h, energy, best.loss, len(rows))
    if resolved is None:
        return best, message
    params, loss, note = resolved
    params = {k: np.asarray(v, dtype=np.float64) for k, v in params.items()}
    relative = math.sqrt(loss / energy) if energy > 0 else 0.0
    out = {**best.out, "loss": loss, "rmse": math.sqrt(max(loss, 0.0)), "relative_error": relative}
    return _StartRun(loss, best.iterations, params, out), f"{message}; {note}"


def _status(best: _StartRun, model, rows: FitRows, stages, options: FitOptions, floor: float):
    outcome, reason = solve_outcome(best.out["result"])
    solved = SolveOutcome(outcome, reason, exact=best.loss <= floor)
    value_scale = math.pi * rows.largest
    held = dict(best.out.get("held", {}))
    status, message = fit_status(
        solved, best.params, best.loss, model, options.max_steps, held, value_scale
    )
    if len(stages) > 1 and status == "converged":
        message += f" (started from the variable-projection ngan fit, then {options.metric})"
    return status, message


def _record_extras(options: FitOptions, metadata, rows, stages, arrays, thinning) -> dict:
    """What params.json records beside the result: the options used and the data's shape."""
    return {
        "bin_position": metadata.get("assumed_bin_position", metadata.get("bin_position")),
        "solver": options.solver,
        "search": _search_method(stages[-1]) if stages[-1].search_names else "closed form",
        "max_steps": options.max_steps,
        "n_samples": len(rows),
        "grazing_cutoff_deg": float(options.grazing_cutoff_deg),
        "precision": options.precision,
        "projection": stages[0].projection,
        "solver_rows": solver_rows(arrays[0]),
        "search_thinning": thinning,
        "seed": options.seed,
        "scene": metadata.get("scene"),
    }


def _standard_errors(model, params, rows: FitRows, options: FitOptions, dtype, runner) -> dict:
    problem = Problem(model, options.metric, options.solver_config(), options.max_steps, False)
    arrays = solver_arrays(problem, rows, dtype)
    p_in = {k: np.asarray(params[k], dtype=dtype) for k in model.parameter_names}
    se = runner("se", problem, p_in, arrays)
    return {k: public_value(model, k, se[k]) for k in model.parameter_names}


def fit_many(
    datasets: Iterable[tuple[str, Samples | MERLTable]],
    models: Sequence[str | BRDFModel],
    options: FitOptions | None = None,
    *,
    progress: Callable[[FitResult], None] | None = None,
) -> list[FitResult]:
    """Fit every model to every (material name, data) pair; one `FitResult` per (data,
    model), in that order. `progress`, if given, is called with each finished result. The
    fitted rows of a data set are selected once for all models (so `time_s` of each fit
    leaves that shared selection out)."""
    models = [get_model(m) for m in models]
    options = options or FitOptions()
    results: list[FitResult] = []
    for item in datasets:
        name, rows, metadata = _dataset_rows(*item, options)
        del item  # the data set is not held while its rows are fitted, nor the next one loaded
        release_free_memory()  # its pages (and what loading it freed) go back first
        _prepare_grid(rows, models, options)
        for model in models:
            result = _fit_rows(model, rows, options, name, metadata, time.perf_counter())
            results.append(result)
            if progress is not None:
                progress(result)
        del rows
        release_free_memory()
    return results


def _prepare_grid(rows: FitRows, models: Sequence[BRDFModel], options: FitOptions) -> None:
    """What the models' solvers take from the grid of grid rows (their merge bases, or
    their rows' features), computed on first use before any of the solvers is loaded: the
    largest temporaries of a catalog fit then do not add to the solvers' memory."""
    if rows.grid is None or not options.compress:
        return
    for model in models:
        problem = _stages(model, options)[0]
        if problem.projection and (problem.form.lobe is not None or problem.form.is_columns):
            rows.grid.merge_basis(problem.form)


def _dataset_rows(name, data, options: FitOptions) -> tuple[str, FitRows, dict]:
    """(name, fitted rows, metadata) of one data set of `fit_many` (rows shared by the models)."""
    metadata = _metadata(data)
    return name, fit_rows(data, None, options.grazing_cutoff_deg, name), metadata
