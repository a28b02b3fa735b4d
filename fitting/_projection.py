"""The algebra of variable projection, shared by the solves (`fitting.solve`) and the exact
searches (`fitting.newton`, `fitting.lobe_sums`): the closed-form linear coefficients of a
trial shape, the projected residual and loss, and the fitted values of a joint search.

Classic forms (kd/pi + ks lobe): kd and ks are the exact non-negative least-squares
solution of two columns per channel, b1 = a/pi and b2 = a lobe (`nnls2`). Column forms
(the GGX models): the bounded least squares of their columns (`fitting.column_sums`).
The data enter through a = sqrt(w / (3 sum w)) cos theta_i ("s2"), b1 = a / pi and the
targets ya = a y (see `fitting.prepare`).
"""

from __future__ import annotations

from collections.abc import Mapping

import jax.numpy as jnp

from . import column_sums
from .metrics import error_measures, metric_residual
from .nnls import nnls2, safe_div
from .problem import Problem


def lobe_columns(problem: Problem, shape: Mapping, data: Mapping) -> tuple:
    """The linear column beyond b1 = a/pi of a classic form for given shape parameters:
    (s2 * lobe,) (the merged rows' `core` where the rows were merged)."""
    form = problem.form
    lobe_fn = form.core if "constant" in data else form.lobe
    return (data["s2"] * lobe_fn(shape, data["features"]),)


def weighted_values(data: Mapping, channel: int | None = None) -> jnp.ndarray:
    """ya = a y (3, N), the targets of variable projection, or its row `channel` (N,): held
    as "ya", or formed from s2 = a and the values "y" where a power lobe's rows keep only
    those (see `fitting.prepare`)."""
    if "ya" in data:
        return data["ya"] if channel is None else data["ya"][channel]
    return data["s2"] * (data["y"] if channel is None else data["y"][channel])


def albedos(problem: Problem, shape: Mapping, data: Mapping):
    """Closed-form linear coefficients for given shape parameters (one (3,) array per
    column: kd, ks; a column form's own, its offset's ones) and their weighted columns."""
    if problem.form.is_columns:
        return column_sums.albedos(problem, shape, data)
    b1, ya = data["b1"], weighted_values(data)
    g11 = jnp.sum(b1 * b1)
    h1 = jnp.sum(b1 * ya, axis=-1)
    if problem.form.lobe is None:
        return (safe_div(jnp.maximum(h1, 0.0), g11),), (b1,)
    (b2,) = lobe_columns(problem, shape, data)
    kd, ks = nnls2(g11, jnp.sum(b1 * b2), jnp.sum(b2 * b2), h1, jnp.sum(b2 * ya, axis=-1))
    return (kd, ks), (b1, b2)


def linear_params(problem: Problem, coefficients: tuple) -> dict:
    """The public parameters of closed-form coefficients (kd and ks, or a column form's)."""
    if problem.form.is_columns:
        return column_sums.linear_params(problem, coefficients)
    params = {"kd": coefficients[0]}
    if len(coefficients) == 2:
        params["ks"] = coefficients[1]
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
    if form.is_columns:
        return column_sums.model_values(problem, params, data)
    value = jnp.broadcast_to((params["kd"] / jnp.pi)[:, None], data["values"].shape)
    if form.lobe is not None:
        lobe = form.lobe(params, data["features"])[None, :]
        value = value + params["ks"][:, None] * lobe
    return value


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
