"""The compiled solve: residuals, closed-form albedos, the optimistix call, standard errors.

Variable projection (the linear "ngan" metric): kd and ks enter linearly, so for given shape
parameters (exponent, or roughness and f0) they are the exact non-negative least-squares
solution of a 2-column problem per channel (3 columns for GGX: kd, ks f0, ks (1 - f0); see
`nnls`), computed in closed form; the optimistix solver
searches only the shape. Otherwise every parameter is searched jointly through the smooth
transforms of `fitting.transforms`.

The whole solve is one jitted function, compiled ahead of time per (problem, shapes,
precision) and memoised in-process (`run_compiled`); the compile time is reported apart.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .metrics import error_measures, metric_residual
from .nnls import nnls, nnls2, safe_div
from .problem import Problem
from .transforms import Transform, model_transforms


@functools.cache
def _outcome_codes() -> dict[int, str]:
    """The outcomes `solve_outcome` names, by optimistix's integer result code (an item's
    `_value`: comparing items builds JAX arrays, 0.4 ms a fit call)."""
    results = optx.RESULTS
    return {
        int(results.successful._value): "successful",
        int(results.max_steps_reached._value): "max_steps",
        int(results.nonlinear_max_steps_reached._value): "max_steps",
    }


def solve_outcome(result) -> tuple[str, str]:
    """("successful" | "max_steps" | "failed", the solver's reason) of an optimistix result
    (fetched to the host)."""
    outcome = _outcome_codes().get(int(np.asarray(result._value)))
    if outcome is not None:
        return outcome, ""
    text = optx.RESULTS[result] or "solver failure"
    return "failed", text.strip().splitlines()[0]


def lobe_columns(problem: Problem, shape: Mapping, data: Mapping) -> tuple:
    """The linear columns beyond b1 = a/pi for given shape parameters: (s2 * lobe,), or
    (s2 * lobe, s2 * lobe * w) for a form with a Fresnel split (see `SeparableForm`)."""
    form = problem.form
    lobe_fn = form.core if "constant" in data else form.lobe
    b2 = data["s2"] * lobe_fn(shape, data["features"])
    if form.fresnel is None:
        return (b2,)
    return (b2, b2 * data["features"][form.fresnel])


def weighted_values(data: Mapping, channel: int | None = None) -> jnp.ndarray:
    """ya = a y (3, N), the targets of variable projection, or its row `channel` (N,): held
    as "ya", or formed from s2 = a and the values "y" where a power lobe's rows keep only
    those (see `fitting.prepare`)."""
    if "ya" in data:
        return data["ya"] if channel is None else data["ya"][channel]
    return data["s2"] * (data["y"] if channel is None else data["y"][channel])


def albedos(problem: Problem, shape: Mapping, data: Mapping):
    """Closed-form non-negative linear coefficients (k arrays of shape (3,): kd, ks, or kd,
    ks f0, ks (1 - f0)) for given shape parameters, and their columns (b1, ...)."""
    b1, ya = data["b1"], weighted_values(data)
    g11 = jnp.sum(b1 * b1)
    h1 = jnp.sum(b1 * ya, axis=-1)
    if problem.form.lobe is None:
        return (safe_div(jnp.maximum(h1, 0.0), g11),), (b1,)
    columns = (b1, *lobe_columns(problem, shape, data))
    if len(columns) == 2:
        b2 = columns[1]
        kd, ks = nnls2(g11, jnp.sum(b1 * b2), jnp.sum(b2 * b2), h1, jnp.sum(b2 * ya, axis=-1))
        return (kd, ks), columns
    basis = jnp.stack(columns)  # (k, N)
    coefficients = nnls(basis @ basis.T, ya @ basis.T)  # (3, k)
    return tuple(coefficients[:, j] for j in range(len(columns))), columns


def linear_params(problem: Problem, coefficients: tuple) -> dict:
    """The public parameters of closed-form coefficients: kd (and ks); with a Fresnel split
    ks = p + q and f0 = p / (p + q), f0 = 0.5 where ks = 0 (undetermined)."""
    params = {"kd": coefficients[0]}
    if len(coefficients) == 2 and "ks" in problem.model.parameter_names:
        params["ks"] = coefficients[1]
    elif len(coefficients) == 3:
        p, q = coefficients[1], coefficients[2]
        ks = p + q
        params["ks"] = ks
        params["f0"] = jnp.where(ks > 0, safe_div(p, ks), 0.5)
    return params


def projected_residual(coefficients: tuple, columns: tuple, data) -> jnp.ndarray:
    r = weighted_values(data)
    for c, b in zip(coefficients, columns, strict=True):
        r = r - c[:, None] * b[None, :]
    return r


def projected_square_sum(coefficients: tuple, columns: tuple, data) -> jnp.ndarray:
    """The sum of the squared `projected_residual`, one channel at a time (XLA would hold
    (3, N) broadcasts of the columns otherwise)."""
    total = jnp.zeros((), columns[0].dtype)
    for channel in range(3):  # one channel's targets at a time (no (3, N) array of a y)
        r = weighted_values(data, channel)
        for c, b in zip(coefficients, columns, strict=True):
            r = r - c[channel] * b
        total = total + jnp.sum(r * r)
    return total


def model_values(problem: Problem, params: Mapping, data: Mapping) -> jnp.ndarray:
    """Fitted f_r, channel-major (3, N)."""
    form = problem.form
    if form is None:
        return problem.model.eval(params, data["wi"], data["wo"]).T
    value = jnp.broadcast_to((params["kd"] / jnp.pi)[:, None], data["values"].shape)
    if form.lobe is not None:
        lobe = form.lobe(params, data["features"])[None, :]
        if form.fresnel is not None:
            f0 = params["f0"][:, None]
            lobe = lobe * (f0 + (1.0 - f0) * data["features"][form.fresnel][None, :])
        value = value + params["ks"][:, None] * lobe
    return value


def physical(transforms: Mapping[str, Transform], u: Mapping, data: Mapping) -> dict:
    """Physical parameters of the searched `u`, plus those held fixed in `data` ("fixed":
    whole parameters; "held_channels" where "held_mask" is set: channels of one)."""
    params = {k: transforms[k].to_physical(v) for k, v in u.items()}
    for k, mask in data.get("held_mask", {}).items():
        params[k] = jnp.where(mask, data["held_channels"][k], params[k])
    return {**params, **data.get("fixed", {})}


def residual_fn(problem: Problem):
    transforms = model_transforms(problem.model)

    if problem.projection:

        def residual(u, data):
            coefficients, columns = albedos(problem, physical(transforms, u, data), data)
            return projected_residual(coefficients, columns, data)

    else:

        def residual(u, data):
            params = physical(transforms, u, data)
            fitted = model_values(problem, params, data)
            return metric_residual(
                problem.metric, data["values"], fitted, data["cos_i"], data["root_w"]
            )

    return residual, transforms


def data_energy(problem: Problem, data: Mapping) -> jnp.ndarray:
    """The metric's loss of a zero fit: sum of the squared residual at f = 0."""
    if problem.projection:
        return data["energy"]
    zero = jnp.zeros_like(data["values"])
    r = metric_residual(problem.metric, data["values"], zero, data["cos_i"], data["root_w"])
    return jnp.sum(r * r)


def _optimise(residual, u0: dict, data: dict, problem: Problem):
    """(u, steps, optimistix result) of the search from `u0`."""
    solver = problem.solver.build(normal_equations=problem.projection)
    # The solvers see the residual relative to the data's own root mean square, so that
    # J^T J is of order one against Levenberg-Marquardt's initial damping (1) whatever the
    # data's brightness; the minimiser is unchanged.
    energy = data_energy(problem, data)
    scale = jnp.where(energy > 0, 1.0 / jnp.sqrt(jnp.where(energy > 0, energy, 1.0)), 1.0)

    def scaled(u, d):
        return residual(u, d) * scale

    budget = {"args": data, "max_steps": problem.max_steps, "throw": False}
    if problem.solver.least_squares:
        sol = optx.least_squares(scaled, solver, u0, **budget)
    else:
        sol = optx.minimise(lambda u, d: 0.5 * jnp.sum(scaled(u, d) ** 2), solver, u0, **budget)
    return sol.value, sol.stats["num_steps"], sol.result


def projected_measures(loss, data: Mapping):
    """(rmse, relative error) of a variable-projection ("ngan") loss."""
    rmse = jnp.sqrt(loss)  # the ngan loss is the mean square of d (see metrics)
    energy = data["energy"]
    rel = jnp.where(loss > 0, jnp.sqrt(loss / jnp.where(energy > 0, energy, 1.0)), 0.0)
    rel = jnp.where((energy > 0) | (loss == 0), rel, jnp.inf)
    return rmse, rel


def losses(problem: Problem, params: dict, data: dict):
    """(params with the closed-form albedos, loss, rmse, relative error) at `params`."""
    if problem.projection:
        coefficients, columns = albedos(problem, params, data)
        params = {**params, **linear_params(problem, coefficients)}
        loss = projected_square_sum(coefficients, columns, data) + data.get("constant", 0.0)
        return params, loss, *projected_measures(loss, data)
    fitted = model_values(problem, params, data)
    r = metric_residual(problem.metric, data["values"], fitted, data["cos_i"], data["root_w"])
    rmse, rel = error_measures(data["values"], fitted, data["cos_i"], data["weight"])
    return params, jnp.sum(r * r), rmse, rel


def _solve(u0: dict, data: dict, problem: Problem) -> dict:
    residual, transforms = residual_fn(problem)
    if u0:
        u, steps, result = _optimise(residual, u0, data, problem)
    else:
        u, steps, result = u0, jnp.asarray(0), optx.RESULTS.successful
    bound_gradient = {}
    held = {k: data[k] for k in ("fixed", "held_channels") if k in data}
    if held:  # d loss / d (each held value), for the KKT check

        def loss_of_held(values):
            r = residual(u, {**data, **values})
            return jnp.sum(r * r)

        bound_gradient = jax.grad(loss_of_held)(held)
    params, loss, rmse, rel = losses(problem, physical(transforms, u, data), data)
    return {
        "u": u,
        "params": params,
        "loss": loss,
        "rmse": rmse,
        "relative_error": rel,
        "steps": steps,
        "result": result,
        "bound_gradient": bound_gradient,
    }


def _standard_errors(params: dict, data: dict, problem: Problem) -> dict:
    """Gauss-Newton standard errors: cov = s^2 (J^T J)^+ with J the Jacobian of the metric
    residual with respect to the physical parameters (equal to the delta method through
    the transforms), s^2 = sum r^2 / (m - p), m counting the fitted residual entries."""
    names = problem.model.parameter_names
    flat, unravel = jax.flatten_util.ravel_pytree({k: params[k] for k in names})

    def residual(p):
        fitted = model_values(problem, unravel(p), data)
        r = metric_residual(problem.metric, data["values"], fitted, data["cos_i"], data["root_w"])
        return r.reshape(-1)

    r = residual(flat)
    jac = jax.jacfwd(residual)(flat)
    m = 3 * jnp.sum(data["weight"] > 0)
    dof = jnp.maximum(m - flat.size, 1)
    s2 = jnp.sum(r * r) / dof
    cov = jnp.linalg.pinv(jac.T @ jac) * s2
    return unravel(jnp.sqrt(jnp.maximum(jnp.diag(cov), 0.0)))


def _kernel(kind: str):
    """The function of a solve `kind`: "solve" (optimistix), "newton" (the exact 1-D search of
    `fitting.newton`) or "se" (standard errors); (a, b, problem) -> outputs."""
    if kind == "newton":
        from .newton import newton_solve

        return newton_solve
    return _solve if kind == "solve" else _standard_errors


def _signature(tree) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((leaf.shape, str(leaf.dtype)) for leaf in leaves)


def _lowered(kind: str, problem: Problem, a, b, signatures: tuple, x64: bool, directory):
    """The solver lowered for these argument shapes: deserialised from the traced-solver
    cache in `directory` (`fitting.trace_cache`; None: no cache) where it holds it, else
    traced (and stored there)."""
    from . import trace_cache

    fn = jax.jit(functools.partial(_kernel(kind), problem=problem))
    key = trace_cache.cache_key(kind, problem, signatures, x64) if directory else None
    if key is None:
        return fn.lower(a, b)
    exported = trace_cache.load(directory, key)
    if exported is None:
        exported = trace_cache.export(fn, a, b)
        if exported is None:
            return fn.lower(a, b)
        trace_cache.store(directory, key, exported)
    return jax.jit(exported.call).lower(a, b)


@functools.lru_cache(maxsize=64)
def _compiled(kind: str, problem: Problem, sig_a: tuple, sig_b: tuple, x64: bool):
    """Ahead-of-time compiled solver for these shapes (memoised); returns (fn, compile_s)."""

    def structs(sig):
        treedef, leaves = sig
        return jax.tree_util.tree_unflatten(
            treedef, [jax.ShapeDtypeStruct(s, jnp.dtype(d)) for s, d in leaves]
        )

    from .trace_cache import traced_dir

    t0 = time.perf_counter()
    with jax.enable_x64(x64):
        lowered = _lowered(kind, problem, structs(sig_a), structs(sig_b), (sig_a, sig_b), x64,
                           traced_dir())  # fmt: skip
        compiled = lowered.compile()
    return compiled, time.perf_counter() - t0


def run_compiled(kind: str, problem: Problem, a, b, x64: bool):
    key = (_signature(a), _signature(b))
    before = _compiled.cache_info().hits
    compiled, compile_s = _compiled(kind, problem, *key, x64)
    paid = compile_s if _compiled.cache_info().hits == before else 0.0
    with jax.enable_x64(x64):
        out = compiled(a, b)
    return jax.tree_util.tree_map(np.asarray, out), paid  # (jax.device_get: 0.15 ms more)
