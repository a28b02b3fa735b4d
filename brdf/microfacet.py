"""GGX (Trowbridge-Reitz) microfacet terms shared by the GGX and glTF models.

All from the unnormalised half vector v = wi + wo of unit wi, wo (as in Torrance-Sparrow):
tan^2(theta_h) = (v_x / v_z)^2 + (v_y / v_z)^2, wo . h = |v| / 2. With a2 = alpha^2:

  D  = a2 / (pi ((n.h)^2 (a2 - 1) + 1)^2) = (a2 / pi) ((1 + tan2) / (a2 + tan2))^2
  G2 = 1 / (1 + Lambda(wi) + Lambda(wo)),  Lambda(w) = (-1 + sqrt(1 + a2 tan^2 theta_w)) / 2
  V  = G2 / (4 cos_i cos_o) = 0.5 / (cos_o sqrt(cos_i^2 (1 - a2) + a2)
                                     + cos_i sqrt(cos_o^2 (1 - a2) + a2))

(the last line is an identity: Heitz 2014's height-correlated Smith, the glTF 2.0 V_GGX).
Written this way nothing divides by a cosine: values and gradients stay finite at the horizon
and for alpha down to 1e-4, in float32.
"""

from __future__ import annotations

from dataclasses import dataclass

from ._geometry import COS_FLOOR, cos_theta
from ._lazy import jnp


@dataclass(frozen=True)
class HalfGeometry:
    """Direction terms of a batch of pairs: tan^2(theta_h), wo . h, the floored cosines and
    whether the half vector is above the horizon."""

    tan2_h: jnp.ndarray
    wo_h: jnp.ndarray
    cos_i: jnp.ndarray
    cos_o: jnp.ndarray
    up: jnp.ndarray


def half_geometry(wi: jnp.ndarray, wo: jnp.ndarray) -> HalfGeometry:
    v = wi + wo
    vz = v[..., 2]
    n2 = jnp.maximum(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + vz * vz, COS_FLOOR**2)
    vz_safe = jnp.maximum(vz, COS_FLOOR)
    slope_x, slope_y = v[..., 0] / vz_safe, v[..., 1] / vz_safe
    return HalfGeometry(
        tan2_h=slope_x * slope_x + slope_y * slope_y,
        wo_h=jnp.maximum(0.5 * jnp.sqrt(n2), COS_FLOOR),
        cos_i=jnp.maximum(cos_theta(wi), COS_FLOOR),
        cos_o=jnp.maximum(cos_theta(wo), COS_FLOOR),
        up=vz > 0,
    )


def ggx_d(tan2_h: jnp.ndarray, alpha: jnp.ndarray) -> jnp.ndarray:
    """GGX D(h) from tan^2(theta_h) >= 0 (normalised: the integral of D cos_h over h is 1)."""
    a2 = alpha * alpha
    ratio = (1.0 + tan2_h) / (a2 + tan2_h)
    return a2 * ratio * ratio / jnp.pi


def smith_visibility(cos_i: jnp.ndarray, cos_o: jnp.ndarray, alpha: jnp.ndarray) -> jnp.ndarray:
    """V = G2 / (4 cos_i cos_o), height-correlated Smith G2 of GGX (cosines floored > 0)."""
    a2 = alpha * alpha
    root_i = jnp.sqrt(cos_i * cos_i * (1.0 - a2) + a2)
    root_o = jnp.sqrt(cos_o * cos_o * (1.0 - a2) + a2)
    return 0.5 / (cos_o * root_i + cos_i * root_o)


def ggx_lobe(geometry: HalfGeometry, alpha: jnp.ndarray) -> jnp.ndarray:
    """D G2 / (4 cos_i cos_o) (no Fresnel), 0 where the half vector is below the horizon."""
    d = ggx_d(geometry.tan2_h, alpha)
    value = d * smith_visibility(geometry.cos_i, geometry.cos_o, alpha)
    return jnp.where(geometry.up, value, 0.0)


def schlick_weight(geometry: HalfGeometry) -> jnp.ndarray:
    """(1 - wo . h)^5, the weight of (1 - f0) in Schlick's Fresnel."""
    return jnp.clip(1.0 - geometry.wo_h, 0.0, 1.0) ** 5
