"""Torrance-Sparrow / Cook-Torrance with Beckmann D, V-cavity G and Schlick F.

f_r = kd / pi + ks D G F / (4 cos_i cos_o), where with c = n . h, m = `roughness`:
  D = exp(-tan^2(theta_h) / m^2) / (pi m^2 c^4)                  (Beckmann)
  G = min(1, 2 c cos_o / (wo . h), 2 c cos_i / (wo . h))          (V-cavity)
  F = f0 + (1 - f0) (1 - wo . h)^5                                (Schlick, scalar f0)
D is evaluated in the log domain so that tiny roughness and grazing half vectors stay finite.
"""

from __future__ import annotations

from ._geometry import COS_FLOOR, cos_theta, mask_horizon
from ._lazy import jnp
from ._model import BRDFModel, Parameter, Params
from .lambert import diffuse_term
from .shared import KD, KS

ROUGHNESS = Parameter(
    "roughness",
    False,
    0.0,
    1.0,
    "Beckmann RMS slope m, dimensionless",
    lower_open=True,
    default=0.2,
)
F0 = Parameter("f0", False, 0.0, 1.0, "Schlick reflectance at normal incidence", default=0.5)


def beckmann_from_tan2(tan2: jnp.ndarray, roughness: jnp.ndarray) -> jnp.ndarray:
    """Beckmann D from tan^2(theta_h) >= 0: exp(-tan2 / m^2) (1 + tan2)^2 / (pi m^2).

    (1 + tan2)^2 is 1 / cos^4(theta_h); everything is in the log domain, so tiny roughness
    and grazing half vectors stay finite, with finite gradients.
    """
    # tan^2 * (1/m)^2 rather than tan^2 / m^2: the latter's derivative overflows float32.
    inv_m = 1.0 / roughness
    log_d = -tan2 * inv_m * inv_m + 2.0 * jnp.log1p(tan2) - jnp.log(jnp.pi) + 2.0 * jnp.log(inv_m)
    return jnp.exp(log_d)


def beckmann(cos_h: jnp.ndarray, roughness: jnp.ndarray) -> jnp.ndarray:
    """Beckmann distribution D(h), normalised so that the integral of D cos_h over h is 1."""
    c = jnp.maximum(cos_h, COS_FLOOR)
    c2 = c * c
    return jnp.where(cos_h > 0, beckmann_from_tan2((1.0 - c2) / c2, roughness), 0.0)


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    # Everything from the unnormalised half vector v = wi + wo (unit wi, wo): with
    # r2 = vx^2 + vy^2, tan^2(theta_h) = r2 / vz^2, cos_h = vz / |v| and wo . h = |v| / 2
    # (= cos theta_d). No normalisation means no 1/|v|^3 in the gradient, which overflowed
    # float32 at mirror pairs near the horizon (|v| ~ 2e-7).
    v = wi + wo
    vz = v[..., 2]
    r2 = v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]
    # |v|^2 = 4 (wo . h)^2; its floor stays below that of wo . h (no tie in the gradient)
    n2 = jnp.maximum(r2 + vz * vz, COS_FLOOR * COS_FLOOR)
    vz_safe = jnp.maximum(vz, COS_FLOOR)
    up = jnp.maximum(vz, 0.0)
    cos_i = jnp.maximum(cos_theta(wi), COS_FLOOR)
    cos_o = jnp.maximum(cos_theta(wo), COS_FLOOR)
    wo_h = jnp.maximum(0.5 * jnp.sqrt(n2), COS_FLOOR)
    # V-cavity: 2 cos_h cos_o / (wo . h) = (vz / wo.h) (cos_o / wo.h), as two ratios of order
    # one, so that no intermediate of the gradient overflows float32 near the cosine floor.
    inv_wo_h = 1.0 / wo_h
    ratio = up * inv_wo_h
    g = jnp.minimum(1.0, jnp.minimum(ratio * (cos_o * inv_wo_h), ratio * (cos_i * inv_wo_h)))
    f0 = params["f0"]
    fresnel = f0 + (1.0 - f0) * jnp.clip(1.0 - wo_h, 0.0, 1.0) ** 5
    # tan^2 as a sum of squared slopes: d/d(r2) would overflow where d/d(slope) does not.
    slope_x, slope_y = v[..., 0] / vz_safe, v[..., 1] / vz_safe
    tan2 = slope_x * slope_x + slope_y * slope_y
    d = jnp.where(vz > 0, beckmann_from_tan2(tan2, params["roughness"]), 0.0)
    lobe = d * g * fresnel * 0.25 / cos_i / cos_o  # two divisions: no 1/(cos_i cos_o)^2
    value = diffuse_term(params["kd"], wi) + params["ks"] * lobe[..., None]
    return mask_horizon(value, wi, wo)


MODEL = BRDFModel(
    name="torrance-sparrow",
    formula="f_r = kd/pi + ks D G F / (4 cos_i cos_o); Beckmann D(m = roughness), "
    "V-cavity G, Schlick F(f0)",
    parameters=(KD, KS, ROUGHNESS, F0),
    eval_fn=evaluate,
    energy_note="single-scattering albedo <= kd + ks for f0 <= 1; energy-conserving for kd + ks <= 1",
)
