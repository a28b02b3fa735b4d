"""`row_sums`: many sums over the rows in one pass (a leaf of the engine's modules)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

ROW_BLOCK = 4096
"""Rows per partial sum of `row_sums` (at most: the largest power of two that divides the
rows)."""


def row_sums(terms: tuple) -> list:
    """The sums over the rows (the last axis) of (N,) arrays, in one variadic reduction, so
    that what they share is computed once per row and none is held (XLA would give each
    sum its own loop): blocks of rows first, then the blocks' partial sums."""
    total = terms[0].shape[-1]
    block = math.gcd(total, ROW_BLOCK)
    blocks = tuple(t.reshape(total // block, block) for t in terms)
    zeros = tuple(jnp.zeros((), t.dtype) for t in terms)
    partial = jax.lax.reduce(blocks, zeros, lambda a, b: tuple(map(jnp.add, a, b)), (1,))
    return [p.sum() for p in partial]
