"""Smooth maps between unconstrained fitting variables u and physical parameters.

They live only inside the fitting code; results are always reported in physical units.
Chosen from a parameter's documented range, with s(u) = (1 + sin u) / 2 in [0, 1]:

- [lower, inf)             value = lower + softplus(u)                      (kd, ks)
- [lower, upper], ratio upper/lower > 1e3, lower > 0:
                           value = lower * (upper/lower) ** s(u)            (exponent in [1, 1e6])
- [lower, upper] otherwise value = lower + (upper - lower) * s(u)           (roughness, f0)

The sine map (as in MINUIT) reaches both ends at finite u with zero slope, so a fit whose
optimum lies on a bound (f0 = 1 for a metal, say) converges there instead of drifting
towards u = infinity. An open lower end (roughness in (0, 1]) is replaced by
MIN_OPEN_LOWER = 1e-4, far below what a MERL table resolves.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from brdf import BRDFModel, Parameter

MIN_OPEN_LOWER = 1e-4


@dataclass(frozen=True)
class Transform:
    """The transform of one parameter: `kind` is "softplus", "log-sine" or "sine"."""

    name: str
    kind: str
    lower: float
    upper: float

    def to_physical(self, u: jnp.ndarray) -> jnp.ndarray:
        if self.kind == "softplus":
            return self.lower + jax.nn.softplus(u)
        s = 0.5 * (1.0 + jnp.sin(u))
        if self.kind == "log-sine":
            return self.lower * jnp.exp(math.log(self.upper / self.lower) * s)
        return self.lower + (self.upper - self.lower) * s

    def to_unconstrained(self, value: np.ndarray) -> np.ndarray:
        """Inverse map in float64 numpy (u in [-pi/2, pi/2]); values beyond the range are
        clipped to it."""
        v = np.asarray(value, dtype=np.float64)
        if self.kind == "softplus":
            x = np.maximum(v - self.lower, 1e-12)
            return x + np.log(-np.expm1(-x))
        if self.kind == "log-sine":
            s = np.log(np.maximum(v, self.lower) / self.lower) / math.log(self.upper / self.lower)
        else:
            s = (v - self.lower) / (self.upper - self.lower)
        return np.arcsin(np.clip(2.0 * s - 1.0, -1.0, 1.0))


def transform_for(parameter: Parameter) -> Transform:
    """The transform matching a parameter's range (see the module docstring)."""
    lower, upper = float(parameter.lower), float(parameter.upper)
    if math.isinf(upper):
        return Transform(parameter.name, "softplus", lower, upper)
    if parameter.fit_lower is not None:
        lower = float(parameter.fit_lower)
    elif parameter.lower_open:
        lower = max(lower, MIN_OPEN_LOWER * (upper - lower))
    if lower > 0 and upper / lower > 1e3:
        return Transform(parameter.name, "log-sine", lower, upper)
    return Transform(parameter.name, "sine", lower, upper)


def model_transforms(model: BRDFModel) -> dict[str, Transform]:
    return {p.name: transform_for(p) for p in model.parameters}


def to_physical(transforms: dict[str, Transform], u: dict) -> dict:
    """Physical parameters (JAX) from unconstrained ones, for the names present in `u`."""
    return {name: transforms[name].to_physical(value) for name, value in u.items()}


def physical(transforms: Mapping[str, Transform], u: Mapping, data: Mapping) -> dict:
    """Physical parameters of the searched `u`, plus those a solve holds in its `data`
    ("fixed": whole parameters; "held_channels" where "held_mask" is set: channels of one)."""
    params = {k: transforms[k].to_physical(v) for k, v in u.items()}
    for k, mask in data.get("held_mask", {}).items():
        params[k] = jnp.where(mask, data["held_channels"][k], params[k])
    return {**params, **data.get("fixed", {})}


def to_unconstrained(transforms: dict[str, Transform], params: dict) -> dict[str, np.ndarray]:
    """Unconstrained float64 numpy values from physical ones, for the names present."""
    return {name: transforms[name].to_unconstrained(value) for name, value in params.items()}
