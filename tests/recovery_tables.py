"""Synthetic MERL tables of the registry models for the recovery tests, and their errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from brdf import MODELS
from brdf.merl import MERLTable


def model_table(name, params, directions, noise, seed):
    """The table of model `name` at `params` on the grid `directions` (wi, wo), times
    (1 + noise N(0, 1)) per entry (seeded), clipped at 0."""
    wi, wo = directions
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}
        values = np.asarray(MODELS[name].eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    if noise:
        values = values * (1.0 + noise * np.random.default_rng(seed).standard_normal(values.shape))
    return MERLTable(np.maximum(values, 0.0), {"material": f"{name}-synthetic"})


def relative_errors(result, truth):
    """|estimate / truth - 1| per parameter and channel (|estimate| where the truth is 0)."""
    errors = {}
    for k, true in truth.items():
        est, true = np.asarray(result.params[k]), np.asarray(true)
        errors[k] = np.where(
            true > 0, np.abs(est / np.where(true > 0, true, 1.0) - 1.0), np.abs(est)
        )
    return errors
