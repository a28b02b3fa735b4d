"""Smooth maps between unconstrained fitting variables u and physical parameters.

They live only inside the fitting code; results are always reported in physical units.
Chosen from a parameter's documented range:

- [lower, inf)             value = lower + softplus(u)                      (kd, ks)
- [lower, upper], ratio upper/lower > 1e3, lower > 0:
                           value = lower * (upper/lower) ** sigmoid(u)      (exponent in [1, 1e6])
- [lower, upper] otherwise value = lower + (upper - lower) * sigmoid(u)      (roughness, f0)

The open end of roughness (0, 1] is reached only in the limit u -> -inf, so a fit never
produces roughness 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from brdf import BRDFModel, Parameter

# Inverse maps clip into the open interval by this fraction of the range (float64 init only).
_EDGE = 1e-9


@dataclass(frozen=True)
class Transform:
    """The transform of one parameter: `kind` is "softplus", "log-sigmoid" or "sigmoid"."""

    name: str
    kind: str
    lower: float
    upper: float

    def to_physical(self, u: jnp.ndarray) -> jnp.ndarray:
        if self.kind == "softplus":
            return self.lower + jax.nn.softplus(u)
        s = jax.nn.sigmoid(u)
        if self.kind == "log-sigmoid":
            return self.lower * jnp.exp(math.log(self.upper / self.lower) * s)
        return self.lower + (self.upper - self.lower) * s

    def to_unconstrained(self, value: np.ndarray) -> np.ndarray:
        """Inverse map in float64 numpy; values at or beyond the range edges are clipped inside."""
        v = np.asarray(value, dtype=np.float64)
        if self.kind == "softplus":
            x = np.maximum(v - self.lower, 1e-12)
            return x + np.log(-np.expm1(-x))
        if self.kind == "log-sigmoid":
            s = np.log(np.maximum(v, self.lower) / self.lower) / math.log(self.upper / self.lower)
        else:
            s = (v - self.lower) / (self.upper - self.lower)
        s = np.clip(s, _EDGE, 1.0 - _EDGE)
        return np.log(s) - np.log1p(-s)


def transform_for(parameter: Parameter) -> Transform:
    """The transform matching a parameter's range (see the module docstring)."""
    lower, upper = float(parameter.lower), float(parameter.upper)
    if math.isinf(upper):
        return Transform(parameter.name, "softplus", lower, upper)
    if lower > 0 and upper / lower > 1e3:
        return Transform(parameter.name, "log-sigmoid", lower, upper)
    return Transform(parameter.name, "sigmoid", lower, upper)


def model_transforms(model: BRDFModel) -> dict[str, Transform]:
    return {p.name: transform_for(p) for p in model.parameters}


def to_physical(transforms: dict[str, Transform], u: dict) -> dict:
    """Physical parameters (JAX) from unconstrained ones, for the names present in `u`."""
    return {name: transforms[name].to_physical(value) for name, value in u.items()}


def to_unconstrained(transforms: dict[str, Transform], params: dict) -> dict[str, np.ndarray]:
    """Unconstrained float64 numpy values from physical ones, for the names present."""
    return {name: transforms[name].to_unconstrained(value) for name, value in params.items()}
