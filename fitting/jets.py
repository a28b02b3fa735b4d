"""Second-order forward derivatives that keep only what is not zero: `Jet`.

A column form's columns (`fitting.column_forms`) are products and sums of a few shape
parameters (metallic, clear coat) and GGX lobes of one roughness each. Their first and
second derivatives in the searched variables u are mostly zero: a lobe depends on one
roughness only, metallic enters linearly. A `Jet` carries a value with its nonzero
derivatives only, keyed by the variables (indices into u), and its arithmetic applies the
product and chain rules term by term, so one evaluation of the columns gives every
derivative the pass needs, each computed once (`fitting.column_sums`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp


def _add(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = out[k] + v if k in out else v
    return out


def _scale(a: dict, s) -> dict:
    return {k: v * s for k, v in a.items()}


@dataclass(frozen=True)
class Jet:
    """f with df/du_v (`d1`, by v) and d2f/du_v du_w (`d2`, by (v, w), v <= w), the
    derivatives that are not identically zero only."""

    value: object
    d1: dict = field(default_factory=dict)
    d2: dict = field(default_factory=dict)

    def __add__(self, other):
        if isinstance(other, Jet):
            return Jet(self.value + other.value, _add(self.d1, other.d1), _add(self.d2, other.d2))
        return Jet(self.value + other, self.d1, self.d2)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.value, _scale(self.d1, -1.0), _scale(self.d2, -1.0))

    def __sub__(self, other):
        return self + (-other)

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if not isinstance(other, Jet):
            return Jet(self.value * other, _scale(self.d1, other), _scale(self.d2, other))
        d1 = _add(_scale(self.d1, other.value), _scale(other.d1, self.value))
        d2 = _add(_scale(self.d2, other.value), _scale(other.d2, self.value))
        for v, a in self.d1.items():  # f_v g_w + f_w g_v, each pair once
            for w, b in other.d1.items():
                d2 = _add(d2, {(min(v, w), max(v, w)): a * b if v != w else 2.0 * a * b})
        return Jet(self.value * other.value, d1, d2)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Jet):
            return self * other.__rtruediv__(1.0)
        return self * (1.0 / other)

    def __rtruediv__(self, other):
        return self.apply(lambda x: 1.0 / x, lambda x: -1.0 / (x * x),
                          lambda x: 2.0 / (x * x * x)) * other  # fmt: skip

    def apply(self, f: Callable, df: Callable, d2f: Callable) -> Jet:
        """phi(f) by the chain rule, phi' = df, phi'' = d2f."""
        first, second = df(self.value), d2f(self.value)
        d1 = _scale(self.d1, first)
        d2 = _scale(self.d2, first)
        for v, a in self.d1.items():
            for w, b in self.d1.items():
                if v <= w:
                    d2 = _add(d2, {(v, w): second * a * b})
        return Jet(f(self.value), d1, d2)


def variable(value, index: int, first, second) -> Jet:
    """A parameter that depends on the searched variable `index` with d/du = first and
    d2/du2 = second."""
    return Jet(value, {index: first}, {(index, index): second})


def of_scalar(fn: Callable, x: Jet, *args) -> Jet:
    """fn(x, *args) for a scalar jet x: fn's first and second derivatives in x by forward
    mode (one nested jvp of fn), then the chain rule."""

    def first(y):
        return jax.jvp(lambda z: fn(z, *args), (y,), (jnp.ones_like(y),))

    (value, d), (_, dd) = jax.jvp(first, (x.value,), (jnp.ones_like(x.value),))
    return x.apply(lambda _: value, lambda _: d, lambda _: dd)


def maximum(x, floor: float):
    """max(x, floor) of a scalar jet (the derivatives of the branch taken)."""
    if not isinstance(x, Jet):
        return jnp.maximum(x, floor)
    above = x.value > floor
    keep = jnp.where(above, 1.0, 0.0)
    return Jet(jnp.where(above, x.value, floor), _scale(x.d1, keep), _scale(x.d2, keep))


def value_of(x):
    return x.value if isinstance(x, Jet) else x


def first(x, v: int):
    """d x / d u_v, or None where it is zero."""
    return x.d1.get(v) if isinstance(x, Jet) else None


def second(x, v: int, w: int):
    """d2 x / d u_v d u_w (v <= w), or None where it is zero."""
    return x.d2.get((v, w)) if isinstance(x, Jet) else None
