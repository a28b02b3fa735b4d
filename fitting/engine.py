"""The fitting engine: one entry point, `fit`, returning an immutable `FitResult`.

How a fit runs
--------------
1. Samples are masked once: missing values, directions at or below the horizon, samples
   with theta_i or theta_o beyond the grazing cut-off and samples of zero weight never
   enter. The geometric terms of the model's lobe are computed once (`_separable`), and
   the arrays are padded with zero-weight rows to a bucketed length so that tables of
   similar size share one compiled solver.
2. Variable projection (default for the linear "ngan" metric): kd and ks enter linearly,
   so for given shape parameters (exponent, or roughness and f0) they are the exact
   non-negative least-squares solution of a 2-column problem per channel, computed in
   closed form. The optimistix solver only searches the shape (1 or 2 unknowns); the
   result is the joint optimum of all parameters. Lambert needs no search at all.
   With ``projection=False``, or for the nonlinear "log" / "cbrt" metrics, every parameter
   is searched jointly through smooth transforms (`transforms`); for those metrics the
   search starts from the variable-projection "ngan" solution.
3. The whole solve is one jitted function, compiled ahead of time per (model, metric,
   solver, shapes, precision); the compile time is reported apart from the run time and
   cached in-process (and on disk with `enable_compilation_cache`).
4. Starts: the deterministic data-driven start (`init`), plus `restarts` seeded random
   starts; the best loss is kept and `restarts_agreed` counts the starts that reached it.
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from brdf import BRDFModel, get_model
from brdf.errors import FitError, InvalidParameterError

from ._separable import SEPARABLE_FORMS, SeparableForm
from .init import initial_params
from .metrics import (
    DEFAULT_GRAZING_CUTOFF_DEG,
    check_metric,
    error_measures,
    is_linear,
    metric_residual,
)
from .solvers import DEFAULT_SOLVER, SolverConfig, check_solver
from .transforms import Transform, model_transforms

PRECISIONS = ("float64", "float32")
STATUSES = ("converged", "max_steps", "failed")
DEFAULT_MAX_STEPS = 256
DEFAULT_RESTARTS = 2
AGREEMENT_RTOL = 1e-4
"""Starts whose final loss is within this relative distance of the best one 'agree'."""

_DEFAULT_TOLERANCES = {"float64": (1e-8, 1e-12), "float32": (1e-5, 1e-9)}
_PAD_BUCKETS = 16
SEARCH_ROWS = 32768
"""Problems with more solver rows than this search on a regular subsample first."""
PROBE_STEPS = 32
"""Each search first runs at most this many steps; if it has not converged by then and a
bounded parameter sits at its bound, the active-set step below takes over."""
BOUND_WINDOW = 0.25
"""A bounded parameter is a candidate for the active set when its position s in [0, 1]
along the transform's range (see `transforms`) is within this distance of 0 or 1."""


@dataclass(frozen=True)
class FitResult:
    """One fitted (material, model) pair. Parameters are physical; RGB ones as (r, g, b).

    `loss` is the metric's value at the optimum (see `fitting.metrics`); `rmse` and
    `relative_error` measure f_r cos(theta_i) over the fitted samples. `time_s` is the
    wall time of the fit without compilation, `compile_s` the compile time this call paid
    (0 when the solver was already compiled). `status` is "converged", "max_steps" or
    "failed", with the reason in `message`. `restarts` is the number of starts run (the
    data-driven one plus the seeded ones), `restarts_agreed` how many reached the best loss
    within a relative 1e-4.
    """

    material: str
    model: str
    params: Mapping[str, float | tuple[float, float, float]]
    metric: str
    loss: float
    rmse: float
    relative_error: float
    iterations: int
    time_s: float
    compile_s: float
    status: str
    message: str
    restarts: int
    restarts_agreed: int
    standard_errors: Mapping[str, float | tuple[float, float, float]] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "converged"

    def to_record(self) -> dict:
        """The params.json record: plain JSON types, non-finite numbers as None."""
        record = {
            "material": self.material,
            "model": self.model,
            "params": {k: _json_value(v) for k, v in self.params.items()},
            "metric": self.metric,
            "loss": _json_number(self.loss),
            "rmse": _json_number(self.rmse),
            "relative_error": _json_number(self.relative_error),
            "iterations": int(self.iterations),
            "time_s": _json_number(self.time_s),
            "compile_s": _json_number(self.compile_s),
            "status": self.status,
            "message": self.message,
            "restarts": int(self.restarts),
            "restarts_agreed": int(self.restarts_agreed),
            "standard_errors": None
            if self.standard_errors is None
            else {k: _json_value(v) for k, v in self.standard_errors.items()},
        }
        for key, value in self.extra.items():
            record.setdefault(key, value)
        return record


def _json_number(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _json_value(v: float | tuple) -> float | list | None:
    if isinstance(v, tuple | list | np.ndarray):
        return [_json_number(x) for x in v]
    return _json_number(v)


# ----------------------------------------------------------------------------- caching


def default_cache_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "brdf-fit" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path:
    """Turn on JAX's persistent compilation cache (process-wide), so that later processes
    fitting the same shapes skip XLA compilation. Returns the cache directory.

    Called by the CLI; library users opt in by calling it once.
    """
    directory = Path(path) if path is not None else default_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return directory


# ----------------------------------------------------------------------------- data


@dataclass(frozen=True)
class _Problem:
    """Static description of one solve; hashable (it keys the compiled-solver cache)."""

    model: BRDFModel
    metric: str
    solver: SolverConfig
    max_steps: int
    projection: bool
    fixed: tuple[str, ...] = ()
    """Parameters held at the values in the data's "fixed" mapping (active bounds)."""

    @property
    def form(self) -> SeparableForm | None:
        return SEPARABLE_FORMS.get(self.model.name)

    @property
    def search_names(self) -> tuple[str, ...]:
        """Names of the parameters the nonlinear solver searches."""
        names = self.form.shape_names if self.projection else self.model.parameter_names
        return tuple(k for k in names if k not in self.fixed)


def _load(data, *, bin_position: str, stride: int, seed: int) -> tuple[str | None, Any]:
    """(name or None, samples) from Samples, a MERLTable, a catalog name or a path."""
    if all(hasattr(data, a) for a in ("wi", "wo", "values", "weights")):
        return None, data
    if hasattr(data, "to_samples"):
        return None, data.to_samples(bin_position=bin_position, stride=stride)
    if isinstance(data, str | os.PathLike):
        from scenes.sources import load_reflectance

        return load_reflectance(data, bin_position=bin_position, stride=stride, seed=seed)
    raise InvalidParameterError(
        f"data must be Samples, a MERLTable, a catalog name or a path, got {type(data).__name__}"
    )


def fitted_mask(
    samples, extra_weights=None, cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG
) -> np.ndarray:
    """The samples every metric uses: finite values, both cosines >= cos(cut-off), weight > 0
    (and extra weight > 0 when given)."""
    wi = np.asarray(samples.wi, dtype=np.float64)
    wo = np.asarray(samples.wo, dtype=np.float64)
    values = np.asarray(samples.values, dtype=np.float64)
    weights = np.asarray(samples.weights, dtype=np.float64)
    cos_cut = math.cos(math.radians(cutoff_deg))
    mask = np.all(np.isfinite(values), axis=1) & (wi[:, 2] > 0) & (wo[:, 2] > 0)
    mask &= (wi[:, 2] >= cos_cut) & (wo[:, 2] >= cos_cut)
    mask &= np.isfinite(weights) & (weights > 0)
    if extra_weights is not None:
        mask &= extra_weights > 0
    return mask


def _rows(arrays: Mapping) -> int:
    return len(arrays["b1"] if "b1" in arrays else arrays["cos_i"])


def _padded_length(n: int) -> int:
    step = max(1, 2 ** max(0, int(math.floor(math.log2(max(n, 1)))) - int(math.log2(_PAD_BUCKETS))))
    return int(math.ceil(n / step) * step)


def _pad_rows(arrays: Mapping, n: int, fills: Mapping) -> dict:
    """Pad every array's last axis from n to the bucketed length (fill per key, default 0)."""
    extra = _padded_length(n) - n
    out = {}
    for key, a in arrays.items():
        if isinstance(a, Mapping):
            out[key] = _pad_rows(a, n, fills)
        elif extra == 0 or np.ndim(a) == 0:
            out[key] = a
        else:
            fill = fills.get(key, False if a.dtype == bool else 0.0)
            widths = [(0, 0)] * (a.ndim - 1) + [(0, extra)]
            out[key] = np.pad(a, widths, constant_values=fill)
    return out


def _prepare(problem: _Problem, wi, wo, values, weight, dtype, *, compress=True) -> dict:
    """Padded arrays the compiled solver reads; padding rows carry zero weight.

    Under variable projection the data enter through the weighted vectors b1 = a / pi
    (kd's basis), s2 = a (ks's basis, times the lobe) and ya = a * y (3, rows) with
    a = sqrt(w / (3 sum w)) cos(theta_i); when many samples share the lobe's features (the
    MERL grid) they are merged exactly (`_compress`), and `constant` holds the part of the
    loss no parameter can change.
    """
    n = len(values)
    total = float(weight.sum())
    cos_i = wi[:, 2]
    root_w = np.sqrt(weight / (3.0 * total))
    form = problem.form
    features = form.features(wi, wo) if form is not None else {}
    if problem.projection:
        a = root_w * cos_i
        ya = a * values.T
        energy = float(np.sum(ya * ya))
        if compress and form.lobe is not None and form.core is not None:
            merged = _compress(form, features, a, ya, energy)
            if merged is not None:
                rows = len(merged["b1"])
                return _cast(_pad_rows(merged, rows, {}), dtype)
        arrays = {"b1": a / np.pi, "s2": a, "ya": ya, "features": features,
                  "energy": np.asarray(energy)}  # fmt: skip
        return _cast(_pad_rows(arrays, n, {"log_geometry": -np.inf}), dtype)
    arrays: dict[str, Any] = {
        "values": values.T,
        "cos_i": cos_i,
        "weight": weight / total,
        "root_w": root_w,
    }
    if form is not None:
        arrays["features"] = features
    else:
        arrays["wi"], arrays["wo"] = wi.T, wo.T
    out = _pad_rows(arrays, n, {"cos_i": 1.0, "log_geometry": -np.inf})
    if form is None:  # padding directions: straight up, so that any model stays finite
        out["wi"][2, n:] = 1.0
        out["wo"][2, n:] = 1.0
        out["wi"], out["wo"] = out["wi"].T.copy(), out["wo"].T.copy()
    return _cast(out, dtype)


def _cast(arrays: dict, dtype) -> dict:
    def cast(a):
        a = np.asarray(a)
        return np.require(a, dtype=dtype, requirements="C") if a.dtype.kind == "f" else a

    return jax.tree_util.tree_map(cast, arrays)


_HASH_BITS = 20
_HASH_MULTIPLIERS = (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9)


def _hash_groups(bits: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(slot per row, slot owner row, row equals its owner, groups among those rows)."""
    mixed = np.zeros(len(bits), dtype=np.uint64)
    for column, multiplier in zip(bits.T, _HASH_MULTIPLIERS, strict=False):
        mixed ^= column * np.uint64(multiplier)
        mixed ^= mixed >> np.uint64(31)
    slot = (mixed * np.uint64(_HASH_MULTIPLIERS[0]) >> np.uint64(64 - _HASH_BITS)).astype(np.intp)
    owner = np.empty(2**_HASH_BITS, dtype=np.intp)
    owner[slot] = np.arange(len(bits))
    same = np.all(bits[owner[slot]] == bits, axis=1)
    return slot, owner, same, int(np.count_nonzero(owner[slot[same]] == np.flatnonzero(same)))


def _group_ids(keys: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Group index per row of float64 `keys` (N, k <= 3), rows equal up to a relative
    2**-40 (the keys' 40 leading mantissa bits) sharing a group, and one row of each group;
    None as soon as there are more than `limit` groups.

    Exact, in O(N): rows are hashed into a table; a row whose key equals its slot owner's
    joins that slot's group, and the few rows whose key lost a collision are grouped by
    sorting.
    """
    bits = np.ascontiguousarray(keys, dtype=np.float64).view(np.uint64) >> np.uint64(12)
    n = len(bits)
    if n >= 64 and _hash_groups(bits[::4])[3] > limit:  # a subset has no more groups
        return None
    slot, owner, same, hashed = _hash_groups(bits)
    if hashed > limit:
        return None
    used = np.zeros(2**_HASH_BITS, dtype=bool)
    used[slot[same]] = True
    remap = np.cumsum(used) - 1
    group = remap[slot]
    first = owner[np.flatnonzero(used)]
    if not same.all():
        rest = np.flatnonzero(~same)
        _, index, inverse = np.unique(bits[rest], axis=0, return_index=True, return_inverse=True)
        if hashed + len(index) > limit:
            return None
        group[rest] = hashed + inverse.reshape(-1)
        first = np.concatenate([first, rest[index]])
    return group, first


def _compress(form: SeparableForm, features: Mapping, a, ya, energy: float) -> dict | None:
    """Merge samples that share the lobe's group features, exactly.

    Within a group the residual is t - kd/pi u1 - ks core u2 with u1 = a, u2 = a * scale
    (t = a y per channel). Projecting onto an orthonormal basis of span(u1, u2), from the
    2 x 2 Gram matrix G = V diag(lam) V^T (rows R = sqrt(lam) V^T, targets
    z = lam^-1/2 V^T U^T t), keeps the loss up to a constant and its gradient and
    Gauss-Newton matrix exactly. Returns None unless merging shrinks the data 4 times.
    """
    keys = np.stack([np.asarray(features[k], dtype=np.float64) for k in form.group_features], 1)
    grouped = _group_ids(keys, limit=len(a) // 8)
    if grouped is None:
        return None
    group, first = grouped
    m = len(first)

    def total(x):
        return np.bincount(group, weights=x, minlength=m)

    gram = np.empty((m, 2, 2))
    if form.log_scale is None:  # u2 = u1: every sum over u2 repeats one over u1
        gram[:] = total(a * a)[:, None, None]
        h = np.stack([total(a * t) for t in ya])[:, :, None].repeat(2, axis=2)  # (3, m, 2)
    else:
        log_scale = features[form.log_scale]
        finite = np.isfinite(log_scale)
        u2 = a * np.where(finite, np.exp(np.where(finite, log_scale, 0.0)), 0.0)
        gram[:, 0, 0] = total(a * a)
        gram[:, 0, 1] = gram[:, 1, 0] = total(a * u2)
        gram[:, 1, 1] = total(u2 * u2)
        h = np.stack([np.stack([total(a * t), total(u2 * t)], -1) for t in ya])  # (3, m, 2)
    lam, vec = np.linalg.eigh(gram)  # vec[:, :, i] is the eigenvector of lam[:, i]
    keep = lam > 1e-13 * np.maximum(lam.max(axis=1, keepdims=True), 1e-300)
    root = np.sqrt(np.where(keep, lam, 0.0))
    r_rows = root[:, :, None] * np.swapaxes(vec, 1, 2)  # row i = sqrt(lam_i) v_i^T
    proj = np.einsum("mji,cmj->cmi", vec, h)  # V^T h
    z = np.where(keep, proj / np.where(keep, root, 1.0), 0.0)  # (3, m, 2)
    rows = keep.reshape(-1)
    merged = {k: np.asarray(features[k])[first] for k in form.group_features}
    if "positive" in merged:
        merged["log_x"] = np.where(merged["positive"], merged["log_x"], 0.0)
    constant = max(energy - float(np.sum(z * z)), 0.0)
    return {
        "b1": r_rows[:, :, 0].reshape(-1)[rows] / np.pi,
        "s2": r_rows[:, :, 1].reshape(-1)[rows],
        "ya": z.reshape(3, -1)[:, rows],
        "features": {k: np.repeat(v, 2)[rows] for k, v in merged.items()},
        "energy": np.asarray(energy),
        "constant": np.asarray(constant),
    }


# ----------------------------------------------------------------------------- the solve


def _safe_div(a, b):
    ok = b > 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def _nnls2(g11, g12, g22, h1, h2):
    """argmin over c1, c2 >= 0 of c^T G c - 2 c^T h, per channel (h1, h2 of shape (3,))."""
    det = g11 * g22 - g12 * g12
    well = det > 1e-12 * g11 * g22
    c1u = _safe_div(g22 * h1 - g12 * h2, jnp.where(well, det, 0.0))
    c2u = _safe_div(g11 * h2 - g12 * h1, jnp.where(well, det, 0.0))
    only1 = _safe_div(jnp.maximum(h1, 0.0), g11)
    only2 = _safe_div(jnp.maximum(h2, 0.0), g22)
    # Objective (up to a constant) of the two one-column candidates; the unconstrained
    # solution is the optimum of the convex problem whenever it is feasible.
    obj1 = only1 * only1 * g11 - 2.0 * only1 * h1
    obj2 = only2 * only2 * g22 - 2.0 * only2 * h2
    inside = well & (c1u >= 0) & (c2u >= 0)
    use1 = obj1 <= obj2
    c1 = jnp.where(inside, c1u, jnp.where(use1, only1, 0.0))
    c2 = jnp.where(inside, c2u, jnp.where(use1, 0.0, only2))
    return c1, c2


def _albedos(problem: _Problem, shape: Mapping, data: Mapping):
    """Closed-form kd, ks (3,) for given shape parameters, and the lobe basis s2 * lobe."""
    b1, ya = data["b1"], data["ya"]
    g11 = jnp.sum(b1 * b1)
    h1 = jnp.sum(b1 * ya, axis=-1)
    if problem.form.lobe is None:
        return _safe_div(jnp.maximum(h1, 0.0), g11), jnp.zeros(3, b1.dtype), jnp.zeros_like(b1)
    lobe_fn = problem.form.core if "constant" in data else problem.form.lobe
    b2 = data["s2"] * lobe_fn(shape, data["features"])
    kd, ks = _nnls2(g11, jnp.sum(b1 * b2), jnp.sum(b2 * b2), h1, jnp.sum(b2 * ya, axis=-1))
    return kd, ks, b2


def _projected_residual(kd, ks, b2, data):
    return data["ya"] - kd[:, None] * data["b1"] - ks[:, None] * b2


def _model_values(problem: _Problem, params: Mapping, data: Mapping) -> jnp.ndarray:
    """Fitted f_r, channel-major (3, N)."""
    form = problem.form
    if form is None:
        return problem.model.eval(params, data["wi"], data["wo"]).T
    value = jnp.broadcast_to((params["kd"] / jnp.pi)[:, None], data["values"].shape)
    if form.lobe is not None:
        value = value + params["ks"][:, None] * form.lobe(params, data["features"])
    return value


def _physical(transforms: Mapping[str, Transform], u: Mapping, data: Mapping) -> dict:
    """Physical parameters of the searched `u`, plus those held fixed in `data`."""
    return {**{k: transforms[k].to_physical(v) for k, v in u.items()}, **data.get("fixed", {})}


def _residual_fn(problem: _Problem):
    transforms = model_transforms(problem.model)

    if problem.projection:

        def residual(u, data):
            kd, ks, b2 = _albedos(problem, _physical(transforms, u, data), data)
            return _projected_residual(kd, ks, b2, data)

    else:

        def residual(u, data):
            params = _physical(transforms, u, data)
            fitted = _model_values(problem, params, data)
            return metric_residual(
                problem.metric, data["values"], fitted, data["cos_i"], data["root_w"]
            )

    return residual, transforms


def _data_energy(problem: _Problem, data: Mapping) -> jnp.ndarray:
    """The metric's loss of a zero fit: sum of the squared residual at f = 0."""
    if problem.projection:
        return data["energy"]
    zero = jnp.zeros_like(data["values"])
    r = metric_residual(problem.metric, data["values"], zero, data["cos_i"], data["root_w"])
    return jnp.sum(r * r)


def _solve(u0: dict, data: dict, problem: _Problem) -> dict:
    residual, transforms = _residual_fn(problem)
    if u0:
        solver = problem.solver.build(normal_equations=problem.projection)
        # The solvers see the residual relative to the data's own root mean square, so that
        # J^T J is of order one against Levenberg-Marquardt's initial damping (1) whatever
        # the data's brightness; the minimiser is unchanged.
        energy = _data_energy(problem, data)
        scale = jnp.where(energy > 0, 1.0 / jnp.sqrt(jnp.where(energy > 0, energy, 1.0)), 1.0)

        def scaled(u, d):
            return residual(u, d) * scale

        if problem.solver.least_squares:
            sol = optx.least_squares(
                scaled, solver, u0, args=data, max_steps=problem.max_steps, throw=False
            )
        else:
            sol = optx.minimise(
                lambda u, d: 0.5 * jnp.sum(scaled(u, d) ** 2),
                solver,
                u0,
                args=data,
                max_steps=problem.max_steps,
                throw=False,
            )
        u = sol.value
        steps = sol.stats["num_steps"]
        code = sol.result._value
    else:
        u, steps, code = u0, jnp.asarray(0), jnp.asarray(0)
    bound_gradient = {}
    if problem.fixed:  # d loss / d (each held parameter), for the KKT check

        def loss_of_fixed(values):
            r = residual(u, {**data, "fixed": values})
            return jnp.sum(r * r)

        bound_gradient = jax.grad(loss_of_fixed)(data["fixed"])
    params = _physical(transforms, u, data)
    if problem.projection:
        kd, ks, b2 = _albedos(problem, params, data)
        params = {**params, "kd": kd}
        if "ks" in problem.model.parameter_names:
            params["ks"] = ks
        r = _projected_residual(kd, ks, b2, data)
        loss = jnp.sum(r * r) + data.get("constant", 0.0)
        rmse = jnp.sqrt(loss)  # the ngan loss is the mean square of d (see metrics)
        energy = data["energy"]
        rel = jnp.where(loss > 0, jnp.sqrt(loss / jnp.where(energy > 0, energy, 1.0)), 0.0)
        rel = jnp.where((energy > 0) | (loss == 0), rel, jnp.inf)
    else:
        fitted = _model_values(problem, params, data)
        r = metric_residual(problem.metric, data["values"], fitted, data["cos_i"], data["root_w"])
        loss = jnp.sum(r * r)
        rmse, rel = error_measures(data["values"], fitted, data["cos_i"], data["weight"])
    return {
        "u": u,
        "params": params,
        "loss": loss,
        "rmse": rmse,
        "relative_error": rel,
        "steps": steps,
        "code": code,
        "bound_gradient": bound_gradient,
    }


def _standard_errors(params: dict, data: dict, problem: _Problem) -> dict:
    """Gauss-Newton standard errors: cov = s^2 (J^T J)^+ with J the Jacobian of the metric
    residual with respect to the physical parameters (equal to the delta method through
    the transforms), s^2 = sum r^2 / (m - p), m counting the fitted residual entries."""
    names = problem.model.parameter_names
    flat, unravel = jax.flatten_util.ravel_pytree({k: params[k] for k in names})

    def residual(p):
        fitted = _model_values(problem, unravel(p), data)
        r = metric_residual(problem.metric, data["values"], fitted, data["cos_i"], data["root_w"])
        return r.reshape(-1)

    r = residual(flat)
    jac = jax.jacfwd(residual)(flat)
    m = 3 * jnp.sum(data["weight"] > 0)
    dof = jnp.maximum(m - flat.size, 1)
    s2 = jnp.sum(r * r) / dof
    cov = jnp.linalg.pinv(jac.T @ jac) * s2
    return unravel(jnp.sqrt(jnp.maximum(jnp.diag(cov), 0.0)))


_solve_jit = jax.jit(_solve, static_argnames=("problem",))
_se_jit = jax.jit(_standard_errors, static_argnames=("problem",))


def _signature(tree) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((leaf.shape, str(leaf.dtype)) for leaf in leaves)


@functools.lru_cache(maxsize=64)
def _compiled(kind: str, problem: _Problem, sig_a: tuple, sig_b: tuple, x64: bool):
    """Ahead-of-time compiled solver for these shapes (memoised); returns (fn, compile_s)."""

    def structs(sig):
        treedef, leaves = sig
        return jax.tree_util.tree_unflatten(
            treedef, [jax.ShapeDtypeStruct(s, jnp.dtype(d)) for s, d in leaves]
        )

    fn = _solve_jit if kind == "solve" else _se_jit
    t0 = time.perf_counter()
    with jax.enable_x64(x64):
        compiled = fn.lower(structs(sig_a), structs(sig_b), problem=problem).compile()
    return compiled, time.perf_counter() - t0


def _run(kind: str, problem: _Problem, a, b, x64: bool):
    key = (_signature(a), _signature(b))
    before = _compiled.cache_info().hits
    compiled, compile_s = _compiled(kind, problem, *key, x64)
    paid = compile_s if _compiled.cache_info().hits == before else 0.0
    with jax.enable_x64(x64):
        out = compiled(a, b)
    return jax.device_get(out), paid


_SUCCESS = int(optx.RESULTS.successful._value)


def _near_bounds(problem: _Problem, out: Mapping, transforms: Mapping) -> dict[str, tuple]:
    """Searched bounded parameters near (within BOUND_WINDOW of) an end of their range:
    name -> (bound value, +1 for the upper end or -1 for the lower end, distance in s)."""
    found = {}
    for name in problem.search_names:
        t = transforms[name]
        u = np.asarray(out["u"][name], dtype=np.float64)
        if t.kind == "softplus" or u.ndim:
            continue
        s = 0.5 * (1.0 + math.sin(float(u)))
        if s >= 1.0 - BOUND_WINDOW:
            found[name] = (t.upper, 1, 1.0 - s)
        elif s <= BOUND_WINDOW:
            found[name] = (t.lower, -1, s)
    return found


def _search(problem: _Problem, u0: dict, arrays: dict, transforms: Mapping, dtype, run) -> dict:
    """One start's search for `problem`, with an active-set step for bound optima.

    The search runs at most PROBE_STEPS steps, then (unless converged) the rest of
    max_steps. (Through the sine transforms a bound optimum has a vanishing Jacobian
    column, so Gauss-Newton-type searches creep towards it.) Whenever a phase ends
    unconverged with bounded parameters near their bounds, those are held at the bounds and
    the others re-solved; the held solution is accepted when that solve converges, the loss
    gradient at each held bound points out of the range (the KKT condition of the bounded
    problem) and the loss is no higher than the free search's. It is then a converged
    optimum of the bounded problem, reported with the held names; otherwise the free
    search goes on.
    """
    probe_steps = min(PROBE_STEPS, problem.max_steps)
    phases = [replace(problem, max_steps=probe_steps)]
    if problem.max_steps > probe_steps:
        phases.append(replace(problem, max_steps=problem.max_steps - probe_steps))
    steps, u, out = 0, u0, None
    for phase in phases:
        out = run(phase, u, arrays)
        steps += int(out["steps"])
        u = out["u"]
        if int(out["code"]) == _SUCCESS:
            break
        near = _near_bounds(problem, out, transforms)
        order = sorted(near, key=lambda k: near[k][2])  # closest to its bound first
        for count in range(1, len(order) + 1):
            bounds = {k: near[k][:2] for k in order[:count]}
            held = _held_search(problem, bounds, u, arrays, dtype, run)
            if held is None:
                continue
            gradient = {k: float(g) for k, g in held["bound_gradient"].items()}
            outward = all(side * -gradient[k] >= 0 for k, (_, side) in bounds.items())
            no_worse = float(held["loss"]) <= float(out["loss"]) * (1 + 1e-6) + 1e-300
            if int(held["code"]) == _SUCCESS and outward and no_worse:
                notes = {
                    k: f"{k} held at its {'upper' if side > 0 else 'lower'} bound {v:g} "
                    f"(active bound: d loss / d {k} = {gradient[k]:.3g} points out of the range)"
                    for k, (v, side) in sorted(bounds.items())
                }
                return {**held, "steps": steps + int(held["steps"]), "held": notes}
    return {**out, "steps": steps}


def _held_search(problem, bounds, u, arrays, dtype, run) -> dict | None:
    """Search the parameters of `problem` other than `bounds` (name -> (value, side)),
    which are held at their bound values; None if nothing would be left to search."""
    held_problem = replace(problem, fixed=tuple(sorted(bounds)))
    if not held_problem.search_names:
        return None
    held_arrays = {
        **arrays,
        "fixed": {k: np.asarray(v, dtype=dtype) for k, (v, _) in sorted(bounds.items())},
    }
    return run(held_problem, {k: u[k] for k in held_problem.search_names}, held_arrays)


# ----------------------------------------------------------------------------- starts


def _random_start(
    model: BRDFModel, names: tuple[str, ...], base: Mapping, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """A seeded start: shape parameters drawn over their plausible ranges, albedos scaled."""
    start = {}
    for name in names:
        p = model.parameter(name)
        if name == "exponent":
            start[name] = np.asarray(10 ** rng.uniform(0.0, 5.0))
        elif name == "roughness":
            start[name] = np.asarray(10 ** rng.uniform(-2.3, 0.0))
        elif name == "f0":
            start[name] = np.asarray(rng.uniform(0.02, 0.98))
        elif p.colour:
            start[name] = np.asarray(base[name]) * np.exp(rng.normal(0.0, 0.5, size=3))
        else:
            start[name] = np.asarray(base[name]) * np.exp(rng.normal(0.0, 0.5))
    return start


def _status(
    code: int,
    params: Mapping,
    loss: float,
    model: BRDFModel,
    max_steps: int,
    held: Mapping[str, str] | None = None,
):
    held = held or {}
    finite = math.isfinite(loss) and all(np.all(np.isfinite(v)) for v in params.values())
    if not finite:
        return "failed", "non-finite parameters or loss"
    if code == int(optx.RESULTS.successful._value):
        status, message = "converged", "converged"
    elif code in (
        int(optx.RESULTS.max_steps_reached._value),
        int(optx.RESULTS.nonlinear_max_steps_reached._value),
    ):
        status, message = "max_steps", f"stopped at max_steps={max_steps} before converging"
    else:
        text = optx.RESULTS._index_to_message[code] or "solver failure"
        return "failed", text.strip().splitlines()[0]
    notes = list(held.values())
    for p in model.parameters:
        v = np.asarray(params[p.name])
        if p.name in held:
            continue
        if not p.colour and not math.isinf(p.upper) and v >= p.upper * (1 - 1e-3):
            notes.append(f"{p.name} at its upper limit {p.upper:g} (the optimum is on the bound)")
        if p.name in ("roughness",) and v <= 1e-3:
            notes.append(f"{p.name}={float(v):.3g} at the narrow end (the data do not resolve it)")
    if "ks" in params and np.all(np.asarray(params["ks"]) == 0):
        notes.append("ks = 0: the data show no lobe, so its shape is not determined")
    if notes:
        message += "; " + "; ".join(notes)
    return status, message


# ----------------------------------------------------------------------------- public


def fit(
    model: str | BRDFModel,
    data,
    *,
    metric: str = "ngan",
    solver: str = DEFAULT_SOLVER,
    weights: np.ndarray | None = None,
    grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG,
    max_steps: int = DEFAULT_MAX_STEPS,
    restarts: int = DEFAULT_RESTARTS,
    seed: int = 0,
    precision: str = "float64",
    standard_errors: bool = False,
    projection: bool = True,
    compress: bool = True,
    rtol: float | None = None,
    atol: float | None = None,
    material: str | None = None,
    bin_position: str = "centre",
    stride: int = 1,
) -> FitResult:
    """Fit `model` to reflectance `data` by weighted nonlinear least squares.

    model: a registry name or a `BRDFModel`. data: `Samples`, a `MERLTable` (converted with
    `bin_position` and `stride`), a catalog material name or a .binary / .npz path.
    metric: "ngan" | "log" | "cbrt" (see `fitting.metrics`). solver: "levenberg-marquardt" |
    "gauss-newton" | "dogleg" | "bfgs". weights: optional extra per-sample weights (N,) >= 0,
    multiplied into the metric's weights (e.g. how often a scene uses each direction pair).
    grazing_cutoff_deg: samples with theta_i or theta_o above it are excluded (90 keeps all).
    restarts: seeded random starts in addition to the data-driven one (best kept).
    precision: "float64" or "float32" for the solve. projection: solve kd, ks in closed form
    (variable projection) where the model and metric allow it. compress: under projection,
    merge samples that share the lobe's features exactly (e.g. MERL cells of equal theta_h
    for Blinn-Phong). rtol / atol: solver
    tolerances (defaults depend on the precision).
    """
    t_start = time.perf_counter()
    model = get_model(model)
    check_metric(metric)
    check_solver(solver)
    if precision not in PRECISIONS:
        raise InvalidParameterError(
            f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}"
        )
    if not 0.0 < grazing_cutoff_deg <= 90.0:
        raise InvalidParameterError(
            f"grazing_cutoff_deg must be in (0, 90], got {grazing_cutoff_deg}"
        )
    if int(max_steps) < 1 or int(restarts) < 0:
        raise InvalidParameterError(
            f"max_steps must be >= 1 and restarts >= 0, got {max_steps} and {restarts}"
        )
    default_rtol, default_atol = _DEFAULT_TOLERANCES[precision]
    solver_config = SolverConfig(
        solver, default_rtol if rtol is None else rtol, default_atol if atol is None else atol
    )

    name, samples = _load(data, bin_position=bin_position, stride=stride, seed=seed)
    metadata = dict(getattr(samples, "metadata", {}) or {})
    material = material or name or str(metadata.get("material", "unnamed"))
    n_total = len(samples.values)
    extra_weights = None
    if weights is not None:
        extra_weights = np.asarray(weights, dtype=np.float64)
        if extra_weights.shape != (n_total,) or not np.all(np.isfinite(extra_weights)):
            raise InvalidParameterError(
                f"weights must be {n_total} finite numbers (one per sample), got shape "
                f"{extra_weights.shape}"
            )
        if np.any(extra_weights < 0):
            raise InvalidParameterError("weights must be >= 0")
    mask = fitted_mask(samples, extra_weights, grazing_cutoff_deg)
    n_fit = int(mask.sum())
    if n_fit == 0:
        raise FitError(
            f"{material}: no samples left to fit after masking ({n_total} samples; missing "
            f"values, below-horizon directions and theta beyond {grazing_cutoff_deg:g} deg removed)"
        )
    rows = None if n_fit == n_total else np.flatnonzero(mask)

    def fitted(a) -> np.ndarray:
        a = np.asarray(a, dtype=np.float64)
        return a if rows is None else np.take(a, rows, axis=0)

    wi, wo, values, weight = (fitted(a) for a in (samples.wi, samples.wo, samples.values,
                                                  samples.weights))  # fmt: skip
    if extra_weights is not None:
        weight = weight * fitted(extra_weights)

    separable = model.name in SEPARABLE_FORMS and model == get_model(model.name)
    use_projection = bool(projection and separable)
    x64 = precision == "float64"
    dtype = np.float64 if x64 else np.float32
    first = _Problem(
        model, "ngan" if use_projection else metric, solver_config, int(max_steps), use_projection
    )
    stages = [first]
    if use_projection and not is_linear(metric):
        stages.append(_Problem(model, metric, solver_config, int(max_steps), False))

    stage_arrays = [
        _prepare(problem, wi, wo, values, weight, dtype, compress=compress) for problem in stages
    ]
    base = initial_params(model, wi, wo, values, weight)
    transforms = model_transforms(model)
    rng = np.random.default_rng(seed)
    starts = [base] + [
        _random_start(model, model.parameter_names, base, rng) for _ in range(int(restarts))
    ]
    if not first.search_names:  # closed form (Lambert under projection): one start suffices
        starts = starts[:1]

    compile_s = 0.0

    def run(problem: _Problem, u0: dict, arrays: dict) -> dict:
        nonlocal compile_s
        out, paid = _run("solve", problem, u0, arrays, x64)
        compile_s += paid
        return out

    def run_start(start: Mapping, arrays_per_stage: list) -> tuple:
        iterations = 0
        params = {k: np.asarray(v, dtype=np.float64) for k, v in start.items()}
        out = None
        for problem, arrays in zip(stages, arrays_per_stage, strict=True):
            u0 = {
                k: transforms[k].to_unconstrained(params[k]).astype(dtype)
                for k in problem.search_names
            }
            out = _search(problem, u0, arrays, transforms, dtype, run)
            iterations += int(out["steps"])
            params = {k: np.asarray(v, dtype=np.float64) for k, v in out["params"].items()}
            if int(out["code"]) != _SUCCESS:
                break
        return float(out["loss"]), iterations, params, out

    # Large problems that could not be merged: every start searches a regular subsample,
    # then the best one is polished on all samples.
    search_arrays, thinning = stage_arrays, 1
    if _rows(stage_arrays[0]) > SEARCH_ROWS:
        thinning = math.ceil(n_fit / SEARCH_ROWS)
        sub = slice(None, None, thinning)
        search_arrays = [
            _prepare(problem, wi[sub], wo[sub], values[sub], weight[sub], dtype, compress=compress)
            for problem in stages
        ]
    runs = [run_start(start, search_arrays) for start in starts]
    finite_runs = [r for r in runs if math.isfinite(r[0])]
    best = min(finite_runs, key=lambda r: r[0]) if finite_runs else runs[0]
    # Agreement floor: losses this small relative to the data's own energy are rounding.
    energy = float(np.einsum("i,ij,ij->", weight * wi[:, 2] ** 2, values, values))
    energy /= 3.0 * weight.sum()
    floor = (1e-12 if x64 else 1e-6) * energy
    agreed = sum(
        1 for r in finite_runs if abs(r[0] - best[0]) <= AGREEMENT_RTOL * abs(best[0]) + floor
    )
    if thinning > 1 and finite_runs:
        search_iterations = best[1]
        best = run_start(best[2], stage_arrays)
        best = (best[0], best[1] + search_iterations, best[2], best[3])
    loss, iterations, params, out = best
    held = dict(out.get("held", {}))
    status, message = _status(int(out["code"]), params, loss, model, int(max_steps), held)
    if len(stages) > 1 and status == "converged":
        message += f" (started from the variable-projection ngan fit, then {metric})"

    errors = None
    if standard_errors and status != "failed":
        se_problem = _Problem(model, metric, solver_config, int(max_steps), False)
        se_arrays = _prepare(se_problem, wi, wo, values, weight, dtype)
        p_in = {k: np.asarray(params[k], dtype=dtype) for k in model.parameter_names}
        se, paid = _run("se", se_problem, p_in, se_arrays, x64)
        compile_s += paid
        errors = {k: _public_value(model, k, se[k]) for k in model.parameter_names}

    elapsed = time.perf_counter() - t_start
    return FitResult(
        material=material,
        model=model.name,
        params={k: _public_value(model, k, params[k]) for k in model.parameter_names},
        metric=metric,
        loss=loss,
        rmse=float(out["rmse"]),
        relative_error=float(out["relative_error"]),
        iterations=iterations,
        time_s=elapsed - compile_s,
        compile_s=compile_s,
        status=status,
        message=message,
        restarts=len(runs),
        restarts_agreed=agreed,
        standard_errors=errors,
        extra={
            "bin_position": metadata.get("bin_position", bin_position),
            "solver": solver,
            "n_samples": n_fit,
            "grazing_cutoff_deg": float(grazing_cutoff_deg),
            "precision": precision,
            "projection": use_projection,
            "solver_rows": _rows(stage_arrays[0]),
            "search_thinning": thinning,
            "seed": int(seed),
            "scene": metadata.get("scene"),
        },
    )


def _public_value(model: BRDFModel, name: str, value) -> float | tuple[float, float, float]:
    v = np.asarray(value, dtype=np.float64)
    if model.parameter(name).colour:
        return tuple(float(x) for x in np.broadcast_to(v, (3,)))
    return float(v)


def fit_many(
    data_specs,
    models,
    *,
    bin_position: str = "centre",
    stride: int = 1,
    seed: int = 0,
    progress=None,
    **options,
) -> list[FitResult]:
    """Fit every model to every data set; one `FitResult` per (data, model), in that order.

    data_specs: Samples, MERLTables, catalog names or paths (each loaded once). models:
    names or `BRDFModel`s. `progress`, if given, is called with each finished result.
    Other keyword options are passed to `fit`.
    """
    models = [get_model(m) for m in models]
    for key in ("metric", "solver"):
        if key in options:
            (check_metric if key == "metric" else check_solver)(options[key])
    results = []
    for spec in data_specs:
        name, samples = _load(spec, bin_position=bin_position, stride=stride, seed=seed)
        for model in models:
            result = fit(
                model, samples, material=name, bin_position=bin_position, seed=seed, **options
            )
            results.append(result)
            if progress is not None:
                progress(result)
    return results
