"""The compiled solve: residuals, closed-form albedos, the optimistix call, standard errors.

Variable projection (the linear "ngan" metric): the linear parameters (kd and ks; a GGX
model's columns) are solved in closed form for given shape parameters
(`fitting._projection`), and the solver searches only the shape. Otherwise every
parameter is searched jointly through the smooth transforms of `fitting.transforms`.

Each is one jitted function (`solve_kernel`, `standard_errors_kernel`), compiled by
`fitting.compiled`.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._projection import albedos, losses, model_values, projected_residual
from .metrics import metric_residual
from .problem import Problem
from .transforms import model_transforms, physical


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


def solve_kernel(u0: dict, data: dict, problem: Problem) -> dict:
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


def standard_errors_kernel(params: dict, data: dict, problem: Problem) -> dict:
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
