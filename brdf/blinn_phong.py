"""Normalised Blinn-Phong.

f_r = kd / pi + ks (n + 8) / (8 pi) max(0, n . h)^n, with h = normalize(wi + wo) and
n = `exponent` (the normal in n . h is z).
"""

from __future__ import annotations

from ._geometry import cos_theta, half_vector, mask_horizon, pow_unit
from ._lazy import jnp
from ._model import BRDFModel, Params
from .lambert import diffuse_term
from .shared import EXPONENT, KD, KS


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    n = params["exponent"]
    lobe = (n + 8.0) / (8.0 * jnp.pi) * pow_unit(cos_theta(half_vector(wi, wo)), n)
    value = diffuse_term(params["kd"], wi) + params["ks"] * lobe[..., None]
    return mask_horizon(value, wi, wo)


MODEL = BRDFModel(
    name="blinn-phong",
    formula="f_r = kd/pi + ks (n+8)/(8 pi) max(0, n.h)^n, h = normalize(wi + wo), n = exponent",
    parameters=(KD, KS, EXPONENT),
    eval_fn=evaluate,
    energy_note="the (n+8)/(8 pi) factor is an approximation: the lobe's albedo peaks at "
    "1.075 ks (n = 8, normal incidence); energy-conserving for kd + 1.076 ks <= 1",
    specular_albedo_bound=1.076,
)
