"""Closed-form non-negative least squares of 2 or 3 columns, per channel, in JAX.

Variable projection's linear step: for given shape parameters the linear coefficients c >= 0
of each channel minimise c^T G c - 2 c^T h (G the Gram matrix of the columns, h their
products with the target). `nnls2` is the two-column form (kd, ks); `nnls` handles k <= 3
columns (GGX: kd, ks f0, ks (1 - f0)) by enumerating the active sets: the optimum of the
convex problem is the unconstrained optimum on its support, which is feasible, and every
feasible candidate's objective is at least the optimum's, so the best feasible candidate
over the 2^k - 1 supports (or c = 0) is the exact solution.
"""

from __future__ import annotations

import itertools

import jax.numpy as jnp

WELL_CONDITIONED = 1e-12
"""A support is solved only when det(G_S) > WELL_CONDITIONED * prod(diag G_S)."""


def safe_div(a, b):
    ok = b > 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def nnls2(g11, g12, g22, h1, h2):
    """argmin over c1, c2 >= 0 of c^T G c - 2 c^T h, per channel (h1, h2 of shape (3,))."""
    det = g11 * g22 - g12 * g12
    well = det > WELL_CONDITIONED * g11 * g22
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


def _support_solution(gram, h, support: tuple[int, ...]):
    """(c (3, k) zero off the support, feasible (3,)) of the unconstrained optimum on it."""
    k = gram.shape[0]
    index = jnp.asarray(support)
    g = gram[index][:, index]
    hs = h[:, index]  # (3, s)
    scale = jnp.prod(jnp.diag(g))
    well = (jnp.linalg.det(g) > WELL_CONDITIONED * scale) & (scale > 0)
    safe = jnp.where(well, g, jnp.eye(len(support), dtype=g.dtype))
    cs = jnp.linalg.solve(safe, hs.T).T  # (3, s)
    feasible = well & jnp.all(cs >= 0, axis=1)
    c = jnp.zeros((h.shape[0], k), h.dtype).at[:, index].set(jnp.where(well, cs, 0.0))
    return c, feasible


def nnls(gram, h):
    """argmin over c >= 0 of c^T G c - 2 c^T h per channel: G (k, k), h (3, k), k <= 3;
    returns c (3, k)."""
    k = gram.shape[0]
    candidates = [jnp.zeros_like(h)]
    feasible = [jnp.ones(h.shape[0], bool)]
    for size in range(1, k + 1):
        for support in itertools.combinations(range(k), size):
            c, ok = _support_solution(gram, h, support)
            candidates.append(c)
            feasible.append(ok)
    c_all = jnp.stack(candidates)  # (n, 3, k)
    objective = jnp.einsum("ncj,jk,nck->nc", c_all, gram, c_all) - 2.0 * jnp.sum(c_all * h, -1)
    objective = jnp.where(jnp.stack(feasible), objective, jnp.inf)
    best = jnp.argmin(objective, axis=0)  # (3,)
    choose = (jnp.arange(len(candidates))[:, None] == best[None, :]).astype(h.dtype)
    return jnp.einsum("nc,nck->ck", choose, c_all)
