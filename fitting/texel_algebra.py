"""Small dense linear algebra of the per-texel fits, batched over a tile's texels.

The Newton step's eigenproblem is at most 4 x 4 and the standard errors' at most 14 x 14;
through LAPACK each costs about a microsecond per texel.
"""

from __future__ import annotations

import jax.numpy as jnp


def damped_step(hessian, gradient, mu):
    """-V diag(1 / (|w| + mu scale)) V^T g of the Hessian's eigenpairs (w, V), scale = max |w|:
    Newton's step where H is positive definite (mu -> 0), and along a direction of negative
    curvature a step downhill, not towards the saddle."""
    w, v = jnp.linalg.eigh(hessian)
    scale = jnp.maximum(jnp.max(jnp.abs(w), axis=-1), 1e-300)
    coefficients = jnp.einsum("...ji,...j->...i", v, gradient)
    return -jnp.einsum("...ij,...j->...i", v, coefficients / (jnp.abs(w) + mu * scale + 1e-300))


def inverse_diagonal_eigh(a):
    """diag(a^-1) of a symmetric positive semi-definite a through its eigenpairs: infinite
    for every parameter that takes part in a direction a does not see (an eigenvalue below
    1e-12 of the largest)."""
    w, v = jnp.linalg.eigh(a)
    seen = w > 1e-12 * jnp.maximum(jnp.max(w), 1e-300)
    inverse = jnp.where(seen, 1.0 / jnp.where(seen, w, 1.0), jnp.inf)
    weight = v * v
    return jnp.sum(jnp.where(weight > 1e-20, weight * inverse[None, :], 0.0), axis=1)
