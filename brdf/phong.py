"""Energy-normalised Phong (Lafortune & Willems 1994).

f_r = kd / pi + ks (n + 2) / (2 pi) max(0, r . wo)^n, with r = (-wi.x, -wi.y, wi.z) the
mirror direction of wi and n = `exponent`.
"""

from __future__ import annotations

from ._geometry import dot, mask_horizon, mirror, pow_unit
from ._lazy import jnp
from ._model import BRDFModel, Params
from .lambert import diffuse_term
from .shared import EXPONENT, KD, KS


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    n = params["exponent"]
    lobe = (n + 2.0) / (2.0 * jnp.pi) * pow_unit(dot(mirror(wi), wo), n)
    value = diffuse_term(params["kd"], wi) + params["ks"] * lobe[..., None]
    return mask_horizon(value, wi, wo)


MODEL = BRDFModel(
    name="phong",
    formula="f_r = kd/pi + ks (n+2)/(2 pi) max(0, r.wo)^n, r = mirror(wi), n = exponent",
    parameters=(KD, KS, EXPONENT),
    eval_fn=evaluate,
    energy_note="directional albedo <= kd + ks; energy-conserving for kd + ks <= 1",
)
