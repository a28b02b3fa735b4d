"""The value types every model is made of: `Parameter` and `BRDFModel`."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from ._lazy import jnp, np
from .errors import InvalidParameterError

Params = Mapping[str, "jnp.ndarray"]


@dataclass(frozen=True)
class Parameter:
    """One physical parameter of a model: its name, whether it is RGB, its allowed range
    [lower, upper] (or (lower, upper] when `lower_open`) and its units."""

    name: str
    """The name in parameter mappings, tables and shader sources (``kd``, ``roughness``)."""
    colour: bool
    """True for an RGB triple (shape (3,)); False for a scalar shared by the channels."""
    lower: float
    """The smallest allowed value (excluded when `lower_open`)."""
    upper: float
    """The largest allowed value (``math.inf``: unbounded)."""
    description: str
    """What the parameter is, with its units (``"diffuse albedo, RGB, dimensionless"``)."""
    lower_open: bool = False
    """True when `lower` itself is not allowed (an exponent or a roughness of 0)."""
    default: float = 0.5
    """The value of `BRDFModel.default_params`: mid-range, for a plausible material."""
    fit_lower: float | None = None
    """Lower end the fitting transforms use instead of `lower` (a tiny positive value where
    the range's own end is a degenerate limit, as glTF's roughness 0, a perfect mirror)."""

    @property
    def shape(self) -> tuple[int, ...]:
        return (3,) if self.colour else ()

    def range_text(self) -> str:
        upper = "inf)" if math.isinf(self.upper) else f"{self.upper:g}]"
        return f"{'(' if self.lower_open else '['}{self.lower:g}, {upper}"

    def contains(self, value: np.ndarray) -> bool:
        above = value > self.lower if self.lower_open else value >= self.lower
        return bool(np.all(above) and np.all(value <= self.upper))


@dataclass(frozen=True)
class BRDFModel:
    """An analytic BRDF: a name, its exact formula, its parameters and a pure JAX `eval`.

    Directions are in the local shading frame (z the normal), unit, pointing away from the
    surface: `wi` towards the light, `wo` towards the viewer. f_r is in 1/sr, without the
    cosine, linear RGB, 0 at or below the horizon.
    """

    name: str
    """The registry name (``"blinn-phong"``): CLI choices, tables and plugin names."""
    formula: str
    """The exact formula implemented, in one line (`brdf-fit models` prints it)."""
    parameters: tuple[Parameter, ...]
    """The physical parameters, in the order tables and exports list them."""
    eval_fn: Callable[[Params, jnp.ndarray, jnp.ndarray], jnp.ndarray]
    """The pure JAX function behind `eval`: ``eval_fn(params, wi, wo) -> f_r``."""
    energy_note: str = ""
    """When the model conserves energy, in words (`brdf-fit models` prints it)."""
    specular_albedo_bound: float = 1.0
    """Largest directional albedo of the specular term per unit ks (0 for a diffuse-only model)."""
    plausible: Callable[[Mapping[str, object]], bool] | None = None
    """The energy-conservation test of a model without kd and ks (glTF)."""

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise InvalidParameterError(
            f"model {self.name!r} has no parameter {name!r} (has {', '.join(self.parameter_names)})"
        )

    def eval(self, params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
        """f_r of the model, as a pure JAX function (traceable, differentiable, vmappable).

        It does not validate: call `validate` at the boundary.

        **Arguments:**

        - `params`: parameter name -> JAX array, of shape (3,) for a colour parameter and ()
          for a scalar.
        - `wi`: unit directions towards the light, shape (..., 3).
        - `wo`: unit directions towards the viewer, shape (..., 3).

        **Returns:**

        f_r in 1/sr (no cosine), shape (..., 3); 0 where either direction is at or below the
        horizon.
        """
        return self.eval_fn(params, wi, wo)

    def evaluate(self, params: Mapping[str, object], wi, wo) -> np.ndarray:
        """f_r at `params`, in float64, as numpy: one compiled call (compiled once per model
        and shape, for every caller).

        **Arguments:**

        - `params`: parameter name -> value (array-like, RGB (3,) or scalar), as `validate`
          returns them.
        - `wi`: unit directions towards the light, array-like of shape (..., 3).
        - `wo`: unit directions towards the viewer, array-like of shape (..., 3).

        **Returns:**

        f_r in 1/sr (no cosine), a float64 numpy array of shape (..., 3).
        """
        import jax

        with jax.enable_x64(True):
            p = {k: jnp.asarray(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
            value = _compiled(self.eval_fn)(
                p, jnp.asarray(wi, dtype=jnp.float64), jnp.asarray(wo, dtype=jnp.float64)
            )
            return np.asarray(value, dtype=np.float64)

    def validate(self, params: Mapping[str, object]) -> dict[str, np.ndarray]:
        """Check a parameter mapping at the boundary: names, shapes, finiteness and ranges.

        **Arguments:**

        - `params`: parameter name -> value for every parameter of the model (a scalar given
          for a colour parameter is broadcast to RGB).

        **Returns:**

        Parameter name -> float64 numpy array, of shape (3,) or (). An unknown or missing name,
        a wrong shape, a non-finite value or a value outside the range raises
        `InvalidParameterError` naming the parameter and its range.
        """
        unknown = set(params) - set(self.parameter_names)
        if unknown:
            raise InvalidParameterError(
                f"model {self.name!r} has no parameter(s) {', '.join(sorted(unknown))} "
                f"(has {', '.join(self.parameter_names)})"
            )
        checked: dict[str, np.ndarray] = {}
        for p in self.parameters:
            if p.name not in params:
                raise InvalidParameterError(f"model {self.name!r}: parameter {p.name!r} is missing")
            value = np.asarray(params[p.name], dtype=np.float64)
            if p.colour and value.shape == ():
                value = np.full(3, float(value))
            if value.shape != p.shape:
                raise InvalidParameterError(
                    f"model {self.name!r}: {p.name} must have shape {p.shape or 'scalar'}, "
                    f"got {value.shape}"
                )
            if not np.all(np.isfinite(value)) or not p.contains(value):
                raise InvalidParameterError(
                    f"model {self.name!r}: {p.name}={value.tolist()} is outside {p.range_text()}"
                )
            checked[p.name] = value
        return checked

    def is_physically_plausible(self, params: Mapping[str, object]) -> bool:
        """True when kd + specular_albedo_bound * ks <= 1 in every channel (energy conserving),
        or the model's own `plausible` test where it has one."""
        if self.plausible is not None:
            return bool(self.plausible(params))
        kd = np.asarray(params["kd"], dtype=np.float64)
        ks = np.asarray(params.get("ks", 0.0), dtype=np.float64)
        return bool(np.all(kd + self.specular_albedo_bound * ks <= 1.0))

    def default_params(self) -> dict[str, np.ndarray]:
        """Each parameter at its documented default (a mid-range, plausible material)."""
        return {p.name: np.full(p.shape, p.default) for p in self.parameters}


@functools.cache
def _compiled(eval_fn: Callable) -> Callable:
    import jax

    return jax.jit(eval_fn)


def albedo_parameter(name: str, description: str, default: float) -> Parameter:
    return Parameter(name, True, 0.0, math.inf, description, default=default)
