"""The compiled solve: residuals, closed-form albedos, the optimistix call, standard errors.

Variable projection (the linear "ngan" metric): kd and ks enter linearly, so for given shape
parameters (exponent, or roughness and f0) they are the exact non-negative least-squares
solution of a 2-column problem per channel, computed in closed form; the optimistix solver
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
import optimistix as optx

from .metrics import error_measures, metric_residual
from .problem import Problem
from .transforms import Transform, model_transforms


def solve_outcome(result) -> tuple[str, str]:
    """("successful" | "max_steps" | "failed", the solver's reason) of an optimistix result."""
    if bool(result == optx.RESULTS.successful):
        return "successful", ""
    if bool(result == optx.RESULTS.max_steps_reached) or bool(
        result == optx.RESULTS.nonlinear_max_steps_reached
    ):
        return "max_steps", ""
    text = optx.RESULTS[result] or "solver failure"
    return "failed", text.strip().splitlines()[0]


def safe_div(a, b):
    ok = b > 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def nnls2(g11, g12, g22, h1, h2):
    """argmin over c1, c2 >= 0 of c^T G c - 2 c^T h, per channel (h1, h2 of shape (3,))."""
    det = g11 * g22 - g12 * g12
    well = det > 1e-12 * g11 * g22
    c1u = safe_div(g22 * h1 - g12 * h2, jnp.where(well, det, 0.0))
    c2u = safe_div(g11 * h2 - g12 * h1, jnp.where(well, det, 0.0))
    only1 = safe_div(jnp.maximum(h1, 0.0), g11)
    only2 = safe_div(jnp.maximum(h2, 0.0), g22)
    # Objective (up to a constant) of the two one-column candidates; the unconstrained
    # solution is the optimum of the convex problem whenever it is feasible.
    obj1 = only1 * only1 * g11 - 2.0 * only1 * h1
    obj2 = only2 * only2 * g22 - 2.0 * only2 * h2
    inside = well & (c1u >= 0) & (c2u >= 0)
    use1 = obj1 <= obj2
    c1 = jnp.where(inside, c1u, jnp.where(use1, only1, 0.0))
    c2 = jnp.where(inside, c2u, jnp.where(use1, 0.0, only2))
    return c1, c2


def albedos(problem: Problem, shape: Mapping, data: Mapping):
    """Closed-form kd, ks (3,) for given shape parameters, and the lobe basis s2 * lobe."""
    b1, ya = data["b1"], data["ya"]
    g11 = jnp.sum(b1 * b1)
    h1 = jnp.sum(b1 * ya, axis=-1)
    if problem.form.lobe is None:
        return safe_div(jnp.maximum(h1, 0.0), g11), jnp.zeros(3, b1.dtype), jnp.zeros_like(b1)
    lobe_fn = problem.form.core if "constant" in data else problem.form.lobe
    b2 = data["s2"] * lobe_fn(shape, data["features"])
    kd, ks = nnls2(g11, jnp.sum(b1 * b2), jnp.sum(b2 * b2), h1, jnp.sum(b2 * ya, axis=-1))
    return kd, ks, b2


def projected_residual(kd, ks, b2, data):
    return data["ya"] - kd[:, None] * data["b1"] - ks[:, None] * b2


def model_values(problem: Problem, params: Mapping, data: Mapping) -> jnp.ndarray:
    """Fitted f_r, channel-major (3, N)."""
    form = problem.form
    if form is None:
        return problem.model.eval(params, data["wi"], data["wo"]).T
    value = jnp.broadcast_to((params["kd"] / jnp.pi)[:, None], data["values"].shape)
    if form.lobe is not None:
        value = value + params["ks"][:, None] * form.lobe(params, data["features"])
    return value


def physical(transforms: Mapping[str, Transform], u: Mapping, data: Mapping) -> dict:
    """Physical parameters of the searched `u`, plus those held fixed in `data`."""
    return {**{k: transforms[k].to_physical(v) for k, v in u.items()}, **data.get("fixed", {})}


def residual_fn(problem: Problem):
    transforms = model_transforms(problem.model)

    if problem.projection:

        def residual(u, data):
            kd, ks, b2 = albedos(problem, physical(transforms, u, data), data)
            return projected_residual(kd, ks, b2, data)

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


def losses(problem: Problem, params: dict, data: dict):
    """(params with the closed-form albedos, loss, rmse, relative error) at `params`."""
    if problem.projection:
        kd, ks, b2 = albedos(problem, params, data)
        params = {**params, "kd": kd}
        if "ks" in problem.model.parameter_names:
            params["ks"] = ks
        r = projected_residual(kd, ks, b2, data)
        loss = jnp.sum(r * r) + data.get("constant", 0.0)
        rmse = jnp.sqrt(loss)  # the ngan loss is the mean square of d (see metrics)
        energy = data["energy"]
        rel = jnp.where(loss > 0, jnp.sqrt(loss / jnp.where(energy > 0, energy, 1.0)), 0.0)
        rel = jnp.where((energy > 0) | (loss == 0), rel, jnp.inf)
        return params, loss, rmse, rel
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
    if problem.fixed:  # d loss / d (each held parameter), for the KKT check

        def loss_of_fixed(values):
            r = residual(u, {**data, "fixed": values})
            return jnp.sum(r * r)

        bound_gradient = jax.grad(loss_of_fixed)(data["fixed"])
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


_solve_jit = jax.jit(_solve, static_argnames=("problem",))
_se_jit = jax.jit(_standard_errors, static_argnames=("problem",))


def _kernel(kind: str):
    """The jitted function of a solve `kind`: "solve" (optimistix), "newton" (the exact 1-D
    search of `fitting.newton`) or "se" (standard errors)."""
    if kind == "newton":
        from .newton import newton_solve

        return jax.jit(newton_solve, static_argnames=("problem",))
    return _solve_jit if kind == "solve" else _se_jit


def _signature(tree) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((leaf.shape, str(leaf.dtype)) for leaf in leaves)


@functools.lru_cache(maxsize=64)
def _compiled(kind: str, problem: Problem, sig_a: tuple, sig_b: tuple, x64: bool):
    """Ahead-of-time compiled solver for these shapes (memoised); returns (fn, compile_s)."""

    def structs(sig):
        treedef, leaves = sig
        return jax.tree_util.tree_unflatten(
            treedef, [jax.ShapeDtypeStruct(s, jnp.dtype(d)) for s, d in leaves]
        )

    fn = _kernel(kind)
    t0 = time.perf_counter()
    with jax.enable_x64(x64):
        compiled = fn.lower(structs(sig_a), structs(sig_b), problem=problem).compile()
    return compiled, time.perf_counter() - t0


def run_compiled(kind: str, problem: Problem, a, b, x64: bool):
    key = (_signature(a), _signature(b))
    before = _compiled.cache_info().hits
    compiled, compile_s = _compiled(kind, problem, *key, x64)
    paid = compile_s if _compiled.cache_info().hits == before else 0.0
    with jax.enable_x64(x64):
        out = compiled(a, b)
    return jax.device_get(out), paid
