"""Torrance-Sparrow / Cook-Torrance with Beckmann D, V-cavity G and Schlick F.

f_r = kd / pi + ks D G F / (4 cos_i cos_o), where with c = n . h, m = `roughness`:
  D = exp(-tan^2(theta_h) / m^2) / (pi m^2 c^4)                  (Beckmann)
  G = min(1, 2 c cos_o / (wo . h), 2 c cos_i / (wo . h))          (V-cavity)
  F = f0 + (1 - f0) (1 - wo . h)^5                                (Schlick, scalar f0)
D is evaluated in the log domain so that tiny roughness and grazing half vectors stay finite.
"""

from __future__ import annotations

from ._geometry import COS_FLOOR, cos_theta, dot, half_vector, mask_horizon, safe_log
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


def beckmann(cos_h: jnp.ndarray, roughness: jnp.ndarray) -> jnp.ndarray:
    """Beckmann distribution D(h), normalised so that the integral of D cos_h over h is 1."""
    c = jnp.maximum(cos_h, COS_FLOOR)
    c2 = c * c
    tan2 = (1.0 - c2) / c2
    # tan^2 * (1/m)^2 rather than tan^2 / m^2: the latter's derivative overflows float32.
    inv_m = 1.0 / roughness
    log_d = -tan2 * inv_m * inv_m - jnp.log(jnp.pi) + 2.0 * jnp.log(inv_m) - 4.0 * safe_log(c)
    return jnp.where(cos_h > 0, jnp.exp(log_d), 0.0)


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    h = half_vector(wi, wo)
    cos_h = cos_theta(h)
    cos_i = jnp.maximum(cos_theta(wi), COS_FLOOR)
    cos_o = jnp.maximum(cos_theta(wo), COS_FLOOR)
    wo_h = jnp.maximum(dot(wo, h), COS_FLOOR)
    c = jnp.maximum(cos_h, 0.0)
    g = jnp.minimum(1.0, jnp.minimum(2.0 * c * cos_o / wo_h, 2.0 * c * cos_i / wo_h))
    f0 = params["f0"]
    fresnel = f0 + (1.0 - f0) * jnp.clip(1.0 - wo_h, 0.0, 1.0) ** 5
    lobe = beckmann(cos_h, params["roughness"]) * g * fresnel / (4.0 * cos_i * cos_o)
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
