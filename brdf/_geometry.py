"""Local-frame geometry shared by the models.

Convention (stated once for the whole toolkit): directions are unit 3-vectors in the local
shading frame, z is the surface normal, `wi` points towards the light and `wo` towards the
viewer, both away from the surface. A BRDF is 0 when either direction is at or below the
horizon (cos theta <= 0). Models return f_r in 1/sr, without the cosine factor.
"""

from __future__ import annotations

from ._lazy import jnp

# Smallest cosine used in a denominator or a logarithm. Representable in float32, and its
# fourth power (Beckmann's cos^4) stays finite inside the log-domain formulas.
COS_FLOOR = 1e-9


def cos_theta(w: jnp.ndarray) -> jnp.ndarray:
    """cos(theta) of local-frame directions, shape (...,)."""
    return w[..., 2]


def above_horizon(wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    """True where both directions are strictly above the horizon."""
    return (cos_theta(wi) > 0) & (cos_theta(wo) > 0)


def dot(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    return jnp.sum(a * b, axis=-1)


def safe_normalize(v: jnp.ndarray) -> jnp.ndarray:
    """v / |v|, with a zero vector mapped to +z instead of NaN."""
    norm2 = dot(v, v)[..., None]
    ok = norm2 > 0
    safe = jnp.where(ok, v, jnp.array([0.0, 0.0, 1.0], dtype=v.dtype))
    return safe / jnp.sqrt(jnp.where(ok, norm2, 1.0))


def half_vector(wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    """Unit half vector normalize(wi + wo)."""
    return safe_normalize(wi + wo)


def mirror(w: jnp.ndarray) -> jnp.ndarray:
    """Mirror direction of `w` about the normal z."""
    return w * jnp.array([-1.0, -1.0, 1.0], dtype=w.dtype)


def safe_log(x: jnp.ndarray) -> jnp.ndarray:
    """log(max(x, COS_FLOOR)), finite with finite gradients."""
    return jnp.log(jnp.maximum(x, COS_FLOOR))


def pow_unit(x: jnp.ndarray, exponent: jnp.ndarray) -> jnp.ndarray:
    """max(0, x)^exponent for x <= 1 and exponent >= 1, as exp(exponent * log x).

    Exactly 0 where x <= 0; finite with finite gradients for exponents up to 1e6 in float32.
    """
    positive = x > 0
    log_x = jnp.log(jnp.where(positive, x, 1.0))
    return jnp.where(positive, jnp.exp(exponent * log_x), 0.0)


def mask_horizon(value: jnp.ndarray, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    """Zero an RGB value (..., 3) where either direction is at or below the horizon."""
    return jnp.where(above_horizon(wi, wo)[..., None], value, 0.0)
