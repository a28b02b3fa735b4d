"""Exact Newton search for variable-projection problems: the lobe's shape parameters (the
exponent of Phong and Blinn-Phong; roughness and f0 of Torrance-Sparrow) with kd and ks in
closed form.

After the closed-form albedos the loss L(u) is a function of the p <= 2 searched variables
only, and it depends on them only through five sums over the rows, S = (b1.b2, b2.b2,
b2.ya_c) with b2 = s2 * lobe(u): L = F(S). (With k linear columns, GGX's three, S is the
Gram matrix of the columns and their products with ya_c.) One pass over the rows gives S, its Jacobian and
its Hessian from the lobe's first and second derivatives (elementwise, forward mode); the
gradient and the exact Hessian of L follow from the derivatives of F on those five numbers.
So a step costs about one pass over the rows and the search converges quadratically, where
Gauss-Newton and Levenberg-Marquardt converge only linearly on data the model does not fit
exactly (large residuals: Phong on a metal took 17 full-grid steps, Newton takes 3).

Steps are taken in the solver's variables u (the sine transforms of `transforms`, each u in
[-pi/2, pi/2] covering the parameter's range, so a bound optimum is an interior point of
zero slope) and safeguarded: a Hessian that is not positive definite is shifted until it is,
a step is at most MAX_STEP long, and a step that does not lower the loss is halved up to
HALVINGS times. Converged when the accepted step is below atol + rtol |u| (a Newton step
already that small is taken unchecked: checking it would cost passes over the rows at
rounding level), the gradient vanishes, or no halving lowers the loss. The search is one
loop that evaluates the derivatives at one point per pass, so they are traced (and
compiled) once.

Power lobes (Phong, Blinn-Phong: c(n) x^n) need no derivatives per row: one pass gives the
moments of x^n (log x)^k, k <= 4, hence the sums as a Taylor series in the exponent: a
model of the loss near the pass's exponent, on which the search takes its steps there
without passing over the rows again (`fitting.lobe_sums.power_loss_derivatives`). A
polish from the thinned search's answer then takes one or two passes over the full grid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optimistix as optx

from ._projection import (
    linear_params,
    lobe_columns,
    projected_measures,
    projected_square_sum,
    weighted_values,
)
from .lobe_sums import power_loss_derivatives, two_column_loss
from .problem import Problem
from .transforms import model_transforms, physical

MAX_STEP = 0.5
HALVINGS = 8
EXACT_SUM_RTOL = 1e-6
"""Below this fraction of the data's energy the final loss is summed from the residual."""


def is_power_search(problem: Problem) -> bool:
    """Whether the search is a power lobe's exponent alone, on the lobe's moments."""
    form = problem.form
    return (
        problem.projection
        and form is not None
        and form.power_scale is not None
        and problem.search_names == ("exponent",)
    )


def _loss_derivatives(problem: Problem, data: dict):
    """(derivatives, final) of the projected loss.

    derivatives: (u (p,), the last expansion, whether to pass over the rows anyway) ->
    (L, gradient (p,), Hessian (p, p), expansion, error), the error being how far the
    Newton step from u may be off (0: from a pass over the rows at u; see
    `fitting.lobe_sums.power_loss_derivatives`); final: (expansion at u_a, u_a, u) -> (the
    closed-form coefficients, L) at u near u_a, from no pass (None: sum the residual)."""
    if is_power_search(problem):
        return power_loss_derivatives(problem, data)
    pass_derivatives, final = _pass_loss_derivatives(problem, data)

    def derivatives(u, previous, fresh):  # every point from a pass: exact
        return (*pass_derivatives(u), jnp.zeros((), u.dtype))

    return derivatives, final


def _pass_loss_derivatives(problem: Problem, data: dict):
    """(derivatives, final) of a lobe with two linear columns, from one pass per point."""
    transforms = model_transforms(problem.model)
    names = problem.search_names
    b1, ya, s2 = data["b1"], weighted_values(data), data["s2"]
    lobe_fn = problem.form.core if "constant" in data else problem.form.lobe
    loss_of_sums, coefficients = two_column_loss(data)

    def lobe(u):
        shape = physical(transforms, dict(zip(names, u, strict=True)), data)
        return s2 * lobe_fn(shape, data["features"])

    def sums(b, c, factor=1.0):  # (b1.b, factor c.b, ya_c.b): S of b2 = b = c; with c = b2
        # and factor 2 (exact: no array 2 b2), its derivatives. Elementwise products and
        # sums (no matrix product), so that XLA fuses them with the lobe's evaluation.
        return jnp.concatenate(
            [jnp.stack([jnp.sum(b1 * b), factor * jnp.sum(c * b)]), jnp.sum(ya * b, axis=-1)]
        )

    def derivatives(u):
        b2 = lobe(u)
        jac = jax.jacfwd(lobe)(u)  # (N, p)
        hess = jax.jacfwd(jax.jacfwd(lobe))(u)  # (N, p, p)
        p = len(names)
        s_u = jnp.stack([sums(jac[:, j], b2, 2.0) for j in range(p)], axis=1)  # (5, p)
        products = jnp.sum(jac[:, :, None] * jac[:, None, :], axis=0)
        s_uu = jnp.stack(
            [jnp.stack([sums(hess[:, j, k], b2, 2.0) for k in range(p)], axis=1) for j in range(p)],
            axis=1,
        )  # (5, p, p)
        s_uu = s_uu.at[1].add(2.0 * products)
        s = sums(b2, b2)
        value, f_s = jax.value_and_grad(loss_of_sums)(s)
        f_ss = jax.hessian(loss_of_sums)(s)
        hessian = s_u.T @ f_ss @ s_u + jnp.einsum("a,ajk->jk", f_s, s_uu)
        return value, f_s @ s_u, hessian, (s, s_u, s_uu)

    def final(taylor, at, u):
        """The coefficients and loss at u from the sums and their derivatives at `at`
        (`derivatives(at)[3]`): u - at is 0 or a last step below the tolerance, so the
        second-order expansion is exact to rounding (its error is O(|u - at|^3)), and no
        pass over the rows is needed."""
        s, s_u, s_uu = taylor
        delta = u - at
        s = s + s_u @ delta + 0.5 * jnp.einsum("ajk,j,k->a", s_uu, delta, delta)
        return coefficients(s), loss_of_sums(s)

    return derivatives, final


def newton_direction(gradient, hessian):
    """The Newton direction of a positive definite shift of the Hessian, at most MAX_STEP."""
    if len(gradient) == 1:  # the same in scalars (no LAPACK calls)
        h, g = hessian[0, 0], gradient[0]
        h = jnp.maximum(h, 1e-8 * jnp.abs(h))
        step = jnp.where(h > 0, -g / jnp.where(h > 0, h, 1.0), -g)
        return jnp.clip(step, -MAX_STEP, MAX_STEP)[None]
    eigenvalues = jnp.linalg.eigvalsh(hessian)
    scale = jnp.max(jnp.abs(eigenvalues))
    shift = jnp.maximum(0.0, 1e-8 * scale - jnp.min(eigenvalues))
    shifted = hessian + shift * jnp.eye(len(gradient), dtype=hessian.dtype)
    singular = ~(jnp.min(eigenvalues) + shift > 0)
    newton = -jnp.linalg.solve(jnp.where(singular, jnp.eye(len(gradient)), shifted), gradient)
    direction = jnp.where(singular, -gradient, newton)
    length = jnp.sqrt(jnp.sum(direction * direction))
    return direction * jnp.minimum(1.0, MAX_STEP / jnp.where(length > 0, length, 1.0))


def _search(derivatives, u_start, atol, rtol, max_steps):
    """The safeguarded Newton search from `u_start`: (u, steps, converged, expansion), the
    last (the derivatives' fourth output at the last point evaluated, and that point).

    One loop that evaluates the derivatives at one point per pass (the start, then each
    trial), so that they are traced once. An accepted trial (a lower loss) ends a step; a
    full step below the tolerance is taken unchecked and converges (at the minimum that
    check is at rounding level, and halving would follow); after HALVINGS rejected trials,
    or when the accepted step is below the tolerance or the gradient vanishes, it has
    converged. Only at a point whose error (the derivatives' fifth output) is below the
    tolerance, though: elsewhere the small step is re-evaluated from a pass over the rows
    ("fresh", accepted as it is)."""
    half_pi = jnp.asarray(jnp.pi / 2, u_start.dtype)
    shapes = jax.eval_shape(lambda u: derivatives(u, None, True)[:4], u_start)
    value0 = shapes[0]
    zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes[1:])
    carry = {
        "u": u_start, "value": jnp.asarray(jnp.inf, value0.dtype), "gradient": zeros[0],
        "hessian": zeros[1], "taylor": zeros[2], "at": u_start, "trial": u_start,
        "halve": jnp.zeros_like(u_start),
        "started": jnp.asarray(False), "fresh": jnp.asarray(True), "tries": jnp.asarray(0),
        "steps": jnp.asarray(0),
        "done": jnp.asarray(False), "stop": jnp.asarray(False),
    }  # fmt: skip

    def tolerance(u):
        return atol + rtol * jnp.max(jnp.abs(u))

    def accepted(c, value, gradient, hessian, taylor, error):
        start = ~c["started"]
        u = c["trial"]
        exact = error <= tolerance(u)
        moved = jnp.max(jnp.abs(u - c["u"]))
        # (A fresh pass re-evaluates a small step: its own Newton step decides.)
        moved_little = ~c["fresh"] & (moved <= tolerance(c["u"]))
        converged = ~start & exact & (moved_little | jnp.all(gradient == 0))
        steps = c["steps"] + jnp.where(start, 0, 1)
        direction = newton_direction(gradient, hessian)
        last = jnp.clip(u + direction, -half_pi, half_pi)
        small = jnp.max(jnp.abs(last - u)) <= tolerance(u)
        more = ~converged & (steps < max_steps)
        take_small = more & small & exact
        return {
            "u": jnp.where(take_small, last, u), "value": value, "gradient": gradient,
            "hessian": hessian, "taylor": taylor, "at": u, "trial": last,
            "halve": direction * 0.5, "started": True, "fresh": more & small & ~exact,
            "tries": jnp.asarray(1), "steps": steps + jnp.where(take_small, 1, 0),
            "done": converged | take_small, "stop": ~more | take_small,
        }  # fmt: skip

    def rejected(c):
        if_more = c["tries"] < HALVINGS
        return {
            **c,
            "trial": jnp.clip(c["u"] + c["halve"], -half_pi, half_pi),
            "halve": c["halve"] * 0.5,
            "tries": c["tries"] + 1,
            "steps": c["steps"] + jnp.where(if_more, 0, 1),
            "fresh": False,
            "done": ~if_more,
            "stop": ~if_more,
        }

    def body(c):
        value, gradient, hessian, taylor, error = derivatives(c["trial"], c["taylor"], c["fresh"])
        lower = ~c["started"] | c["fresh"] | (value < c["value"])
        return jax.lax.cond(
            lower,
            lambda _: accepted(c, value, gradient, hessian, taylor, error),
            lambda _: rejected(c),
            None,
        )

    out = jax.lax.while_loop(lambda c: ~c["stop"], body, carry)
    return out["u"], out["steps"], out["done"], (out["taylor"], out["at"])


def newton_solve(u0: dict, data: dict, problem: Problem) -> dict:
    """The search from `u0`, with the same outputs as `solve`'s compiled solve."""
    names = problem.search_names
    derivatives, final = _loss_derivatives(problem, data)
    atol, rtol = problem.solver.atol, problem.solver.rtol
    u_start = jnp.stack([jnp.asarray(u0[n]) for n in names])
    u, steps, done, (taylor, at) = _search(derivatives, u_start, atol, rtol, problem.max_steps)
    transforms = model_transforms(problem.model)
    u_dict = dict(zip(names, u, strict=True))
    # The loss from the five sums, as the search saw them (expanded to a last step below
    # the tolerance): no pass over the rows, where summing the squared residual takes two.
    # That form loses digits as the loss nears rounding level (an exact fit), where the
    # squared residual is summed instead.
    shape = physical(transforms, u_dict, data)
    coefficients, loss = final(taylor, at, u)

    def exact_loss(coefficients):
        columns = (data["b1"], *lobe_columns(problem, shape, data))
        return projected_square_sum(coefficients, columns, data) + data.get("constant", 0.0)

    loss = jax.lax.cond(
        loss > EXACT_SUM_RTOL * data["energy"],
        lambda _: loss,
        lambda _: exact_loss(coefficients),
        None,
    )
    params = {**shape, **linear_params(problem, coefficients)}
    rmse, rel = projected_measures(loss, data)
    return _outputs(u_dict, params, loss, rmse, rel, steps, done)


def _outputs(u_dict, params, loss, rmse, rel, steps, done) -> dict:
    result = optx.RESULTS.where(done, optx.RESULTS.successful, optx.RESULTS.max_steps_reached)
    return {
        "u": u_dict,
        "params": params,
        "loss": loss,
        "rmse": rmse,
        "relative_error": rel,
        "steps": steps,
        "result": result,
        "bound_gradient": {},
    }
