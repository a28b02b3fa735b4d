"""Sums over the rows for the exact search of `fitting.newton` on a classic form: the
projected loss as a function of a lobe's sums (`two_column_loss`), and the power lobes'
moments and the model of the loss they give (`power_loss_derivatives`)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ._projection import weighted_values
from ._rows import row_sums
from .nnls import nnls2
from .problem import Problem
from .transforms import model_transforms, physical


def _power_moments(n, data: dict, order: int) -> jnp.ndarray:
    """(order + 1, 5) moments of a power lobe (`SeparableForm.power_scale`) at exponent n:
    row k sums e L^k times (b1, ya_0, ya_1, ya_2, e), with e = s2 x^n (0 where x <= 0) and
    L = log x, in one pass over the rows (`row_sums`)."""
    log_x, s2 = data["features"]["log_x"], data["s2"]
    e = jnp.where(data["features"]["positive"], s2 * jnp.exp(n * log_x), 0.0)
    if "ya" in data:
        weights = [e]
        for _ in range(order):
            weights.append(weights[-1] * log_x)
        terms = []
        for w in weights:
            terms += [w * data["b1"], *(w * ya_c for ya_c in data["ya"]), w * e]
        return jnp.stack(row_sums(tuple(terms))).reshape(order + 1, 5)
    # Rows that keep the values y have b1 = s2 / pi (`fitting.prepare`): with q = e s2,
    # e b1 = q / pi and e ya_c = q y_c, products that depend on n (XLA holds no a y), and
    # the pass takes a sixth fewer operations.
    q, square = [e * s2], [e * e]
    for _ in range(order):
        q.append(q[-1] * log_x)
        square.append(square[-1] * log_x)
    terms = []
    for q_k, square_k in zip(q, square, strict=True):
        terms += [q_k, *(q_k * y_c for y_c in data["y"]), square_k]
    moments = jnp.stack(row_sums(tuple(terms))).reshape(order + 1, 5)
    return moments.at[:, 0].divide(jnp.pi)


def two_column_loss(data: dict):
    """(S -> L, S -> (kd, ks)): the projected loss and the closed-form coefficients of the
    sums S = (b1.b2, b2.b2, ya_c.b2) of a lobe column b2."""
    b1 = data["b1"]
    if "h1" in data:  # summed once for the rows (`fitting.prepare.FitRows.lambert_sums`)
        g11, h1 = data["g11"], data["h1"]
    else:
        g11, *h1 = row_sums((b1 * b1, *(b1 * weighted_values(data, c) for c in range(3))))
        h1 = jnp.stack(h1)
    constant = data["energy"]  # sum ya^2 + the merged rows' constant (see `merge_values`)

    def coefficients(s):
        return nnls2(g11, s[0], s[1], h1, s[2:])

    def loss_of_sums(s):
        kd, ks = coefficients(s)
        quadratic = kd * kd * g11 + 2.0 * kd * ks * s[0] + ks * ks * s[1]
        return jnp.sum(quadratic - 2.0 * (kd * h1 + ks * s[2:])) + constant

    return loss_of_sums, coefficients


POWER_ORDER = 4
"""Moments per pass of a power lobe: the sums' Taylor series in the exponent to this order."""
POWER_TRUST = 0.01
"""A point within |log(n / n_pass)| <= this of the last pass is evaluated on its model."""


def power_loss_derivatives(problem: Problem, data: dict):
    """`fitting.newton._loss_derivatives` of a power lobe c(n) x^n (`SeparableForm.power_scale`).

    One pass at exponent n_a gives the moments sum e L^k (b1, ya_c, e), k <= POWER_ORDER,
    with e = s2 x^n_a and L = log x (`_power_moments`). Since x^(n_a + d) = e e^(d L), they
    give every sum S at n_a + d as a Taylor series in d: exact in value and derivatives at
    d = 0, and a model of the loss near n_a with an error O(d^(POWER_ORDER + 1)).

    A point within POWER_TRUST of the last pass is evaluated on that pass's model, with no
    pass over the rows; its error (the search's fifth output) is the Newton step's change
    from the series' next term, estimated as the last term's times the ratio of the last
    two. The search converges only where that error is below its tolerance."""
    transforms = model_transforms(problem.model)
    loss_of_sums, coefficients = two_column_loss(data)
    scale = problem.form.power_scale
    factorial = [float(math.factorial(k)) for k in range(POWER_ORDER + 1)]

    def exponent(u):
        return physical(transforms, {"exponent": u[0]}, data)["exponent"]

    def model_sums(taylor, u, orders=range(POWER_ORDER + 1)):
        m, n_a = taylor
        d = exponent(u) - n_a
        series = sum(m[k] * d**k / factorial[k] for k in orders)
        square = sum(m[k, 4] * (2.0 * d) ** k / factorial[k] for k in orders)
        c = scale(n_a + d)
        return jnp.concatenate([c * series[:1], (c * c * square)[None], c * series[1:4]])

    def derivatives(u, previous, fresh):
        n = exponent(u)

        def passed():
            return _power_moments(n, data, POWER_ORDER), n

        if previous is None:  # no pass before
            taylor = passed()
        else:
            far = ~(jnp.abs(jnp.log(n / previous[1])) <= POWER_TRUST)
            taylor = jax.lax.cond(fresh | far, passed, lambda: previous)
        s, s_u = model_sums(taylor, u), jax.jacfwd(model_sums, argnums=1)(taylor, u)
        s_uu = jax.jacfwd(jax.jacfwd(model_sums, argnums=1), argnums=1)(taylor, u)
        value, f_s = jax.value_and_grad(loss_of_sums)(s)
        f_ss = jax.hessian(loss_of_sums)(s)
        gradient = f_s @ s_u
        hessian = s_u.T @ f_ss @ s_u + jnp.einsum("a,ajk->jk", f_s, s_uu)
        # The gradient's part from the series' last term, times the ratio of the last two.
        m, d = taylor[0], n - taylor[1]
        last = jax.jacfwd(model_sums, argnums=1)(taylor, u, (POWER_ORDER,))  # (5, 1)
        per_column = jnp.abs(jnp.stack([d, d, d, d, 2.0 * d]) * m[POWER_ORDER]) / POWER_ORDER
        before = jnp.abs(m[POWER_ORDER - 1])
        ratio = jnp.max(jnp.where(before > 0, per_column / jnp.where(before > 0, before, 1.0), 0))
        slip = jnp.abs(f_s @ last[:, 0]) * ratio
        curvature = hessian[0, 0]  # none (<= 0): no minimum near, the step is never trusted
        step_slip = slip / jnp.where(curvature > 0, curvature, 1.0)
        error = jnp.where(slip > 0, jnp.where(curvature > 0, step_slip, jnp.inf), 0.0)
        return value, gradient, hessian, taylor, error

    def final(taylor, at, u):
        s = model_sums(taylor, u)
        return coefficients(s), loss_of_sums(s)

    return derivatives, final
