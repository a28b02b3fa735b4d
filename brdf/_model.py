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
    """One physical parameter of a model.

    `colour` parameters are RGB triples, the others scalars shared by the channels.
    The allowed range is [lower, upper], or (lower, upper] when `lower_open`.
    """

    name: str
    colour: bool
    lower: float
    upper: float
    description: str
    lower_open: bool = False
    default: float = 0.5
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

    ``eval(params, wi, wo)`` takes a mapping of parameter name -> array (RGB parameters of
    shape (3,), scalars of shape ()) and direction batches of shape (..., 3); it returns f_r
    (1/sr, no cosine) of shape (..., 3). It does not validate: call `validate` at the boundary.
    """

    name: str
    formula: str
    parameters: tuple[Parameter, ...]
    eval_fn: Callable[[Params, jnp.ndarray, jnp.ndarray], jnp.ndarray]
    energy_note: str = ""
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
        return self.eval_fn(params, wi, wo)

    def evaluate(self, params: Mapping[str, object], wi, wo) -> np.ndarray:
        """f_r (..., 3) at `params` for directions `wi`, `wo` (..., 3), in float64, as numpy:
        one compiled call (compiled once per model and shape, for every caller)."""
        import jax

        with jax.enable_x64(True):
            p = {k: jnp.asarray(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
            value = _compiled(self.eval_fn)(
                p, jnp.asarray(wi, dtype=jnp.float64), jnp.asarray(wo, dtype=jnp.float64)
            )
            return np.asarray(value, dtype=np.float64)

    def validate(self, params: Mapping[str, object]) -> dict[str, np.ndarray]:
        """Check names, shapes, finiteness and ranges; return float64 numpy arrays.

        A scalar given for a colour parameter is broadcast to RGB.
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
