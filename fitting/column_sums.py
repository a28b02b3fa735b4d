"""Variable projection for column forms (`SeparableForm.columns`: the GGX models engines use).

With the rows' weights a (the metric's sqrt(w / (3 sum w)) cos theta_i) and targets ya_c,
the projected loss of shape parameters u depends on the data only through the sums

    S = ( Gram_jl = sum a^2 E_j E_l ,  h_cj = sum a ya_c E_j )

of the columns E (the offset O last), and is the exact bounded least-squares optimum over
the linear coefficients (`fitting.box_qp`). One fused pass over the rows gives
S and its first and second derivatives in u (the columns evaluated once as `fitting.jets`,
which keep only the nonzero derivatives); the exact Newton search of
`fitting.column_search` takes the loss's gradient and Hessian from them.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp

from . import box_qp, jets
from ._rows import row_sums
from .problem import Problem


def column_values(problem: Problem, shape: Mapping, data: Mapping) -> tuple:
    """The form's columns E_j (N,), the offset last where the form has one."""
    return tuple(problem.form.columns(shape, data["features"]))


def sum_layout(m: int) -> tuple[list[tuple[int, int]], int]:
    """The Gram entries (j <= k) in the order S holds them, and len(S) (h follows, (3, m))."""
    pairs = [(j, k) for j in range(m) for k in range(j, m)]
    return pairs, len(pairs) + 3 * m


def unpack_sums(s: jnp.ndarray, m: int) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(Gram (m, m), h (3, m)) of the flat sums S."""
    pairs, _ = sum_layout(m)
    rows, cols = (list(x) for x in zip(*pairs, strict=True))
    gram = jnp.zeros((m, m), s.dtype).at[rows, cols].set(s[: len(pairs)])
    gram = gram.at[cols, rows].set(s[: len(pairs)])
    return gram, s[len(pairs) :].reshape(3, m)


def sums_blocks(problem: Problem, s) -> box_qp.Blocks:
    """The blocks of the linear step's loss (`box_qp.blocks`) from the flat sums S."""
    form = problem.form
    gram, h = unpack_sums(s, form.n_columns)
    return box_qp.blocks(form.layout, gram, h, form.has_offset)


def sums_loss_derivatives(problem: Problem, s):
    """(loss without the targets' energy, its gradient and Hessian in S, the coefficients
    y (3, k') and t) of the exact linear solution of the sums S, its pattern held."""
    return box_qp.loss_derivatives(problem.form.layout, lambda s: sums_blocks(problem, s), s)


def coefficient_tuple(problem: Problem, linear) -> tuple:
    """Per column its (3,) coefficients (the offset's: ones) from the linear solution
    (y, t) of `box_qp.profile`."""
    form = problem.form
    y, t = linear
    coefficients = form.layout.coefficients(y, t)
    if form.has_offset:
        coefficients = (*coefficients, jnp.ones(3, y.dtype))
    return coefficients


def albedos(problem: Problem, shape: Mapping, data: Mapping):
    """(coefficients, weighted columns a E_j) at `shape`, as `fitting._projection.albedos`."""
    form = problem.form
    a, ya = data["s2"], data["ya"]
    weighted = tuple(a * e for e in column_values(problem, shape, data))
    basis = jnp.stack(weighted)
    blocks = box_qp.blocks(form.layout, basis @ basis.T, ya @ basis.T, form.has_offset)
    _, y, t = box_qp.profile(form.layout, blocks)
    return coefficient_tuple(problem, (y, t)), weighted


def linear_params(problem: Problem, coefficients: tuple) -> dict:
    k = problem.form.layout.k
    return problem.form.to_params(tuple(coefficients[:k]))


def model_values(problem: Problem, params: Mapping, data: Mapping) -> jnp.ndarray:
    """Fitted f_r (3, N) at the physical `params`."""
    form = problem.form
    columns = column_values(problem, params, data)
    x = form.from_params(params)
    value = jnp.zeros((3, columns[0].shape[-1]), columns[0].dtype)
    for coefficient, column in zip(x, columns, strict=False):
        value = value + jnp.broadcast_to(jnp.asarray(coefficient), (3,))[:, None] * column
    if form.has_offset:
        value = value + columns[-1][None, :]
    return value


class _Terms:
    """The (N,) terms of one pass, each recorded with where its sum goes: (index in S,
    None | v | (v, w)) for the value, the derivative in u_v or in u_v u_w."""

    def __init__(self, order: int) -> None:
        self.order = order
        self.arrays: list = []
        self.slots: list = []

    def add(self, x, index: int) -> None:
        """x (an array, or a `jets.Jet`) and its nonzero derivatives up to the order."""
        self.arrays.append(jets.value_of(x))
        self.slots.append((index, None))
        if isinstance(x, jets.Jet):
            derivatives = [*x.d1.items()] if self.order >= 1 else []
            derivatives += [*x.d2.items()] if self.order >= 2 else []
            for slot, array in derivatives:
                self.arrays.append(array)
                self.slots.append((index, slot))


def _shape_jets(problem: Problem, transforms, u, data: Mapping, order: int) -> dict:
    """The physical shape at u, each searched parameter a `jets.Jet` in u (with order 0: a
    plain value), and the parameters held in the data ("fixed")."""
    shape = dict(data.get("fixed", {}))
    for i, name in enumerate(problem.search_names):
        to_physical = transforms[name].to_physical

        def first(x, to_physical=to_physical):
            return jax.jvp(to_physical, (x,), (jnp.ones_like(x),))

        (value, d), (_, dd) = jax.jvp(first, (u[i],), (jnp.ones_like(u[i]),))
        shape[name] = jets.variable(value, i, d, dd) if order else value
    return shape


def column_sums(problem: Problem, transforms, data: Mapping, order: int):
    """A function u (p,) -> (S, S_u (|S|, p), S_uu (|S|, p, p)) of the sums at u and their
    derivatives up to `order` (zeros beyond it), from one pass over the rows: the columns
    are evaluated once, as jets in u (`fitting.jets`), so each nonzero derivative of each
    product is one term of the pass's sums."""
    form = problem.form
    p = len(problem.search_names)
    m = form.n_columns
    pairs, size = sum_layout(m)
    a, ya = data["s2"], data["ya"]

    def sums(u):
        e = column_values(problem, _shape_jets(problem, transforms, u, data, order), data)
        terms = _Terms(order)
        aa = a * a
        for index, (j, k) in enumerate(pairs):
            terms.add(e[j] * e[k] * aa, index)
        for c in range(3):
            aya = a * ya[c]
            for j in range(m):
                terms.add(e[j] * aya, len(pairs) + c * m + j)
        s = jnp.zeros(size, a.dtype)
        s_u = jnp.zeros((size, p), a.dtype)
        s_uu = jnp.zeros((size, p, p), a.dtype)
        if not terms.arrays:
            return s, s_u, s_uu
        totals = row_sums(tuple(terms.arrays))
        for total, (index, slot) in zip(totals, terms.slots, strict=True):
            if slot is None:
                s = s.at[index].add(total)
            elif isinstance(slot, int):
                s_u = s_u.at[index, slot].add(total)
            else:
                v, w = slot
                s_uu = s_uu.at[index, v, w].add(total)
                if v != w:
                    s_uu = s_uu.at[index, w, v].add(total)
        return s, s_u, s_uu

    return sums
