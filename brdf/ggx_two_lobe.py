"""GGX plus a grey clear-coat GGX lobe, for clear coats and layered paints.

f_r = kd / pi + ks F D(alpha) G2(alpha) / (4 cos_i cos_o)
             + coat F_c D(alpha_c) G2(alpha_c) / (4 cos_i cos_o),
the first two terms exactly `ggx` (RGB kd, ks, f0; alpha = `roughness`), the coat a grey
weight `coat` >= 0 with alpha_c = `coat_roughness` and Schlick F_c = 0.04 + 0.96 (1 - wo.h)^5
(a dielectric coat of ior 1.5). The coat is added, not layered: nothing is taken from the base.
"""

from __future__ import annotations

import math

from ._geometry import mask_horizon
from ._lazy import jnp, np
from ._model import BRDFModel, Parameter, Params
from .ggx import F0, ROUGHNESS
from .lambert import diffuse_term
from .microfacet import ggx_lobe, half_geometry, schlick_weight
from .shared import KD, KS

COAT_F0 = 0.04
COAT = Parameter("coat", False, 0.0, math.inf, "clear-coat lobe weight, grey", default=0.05)
COAT_ROUGHNESS = Parameter(
    "coat_roughness", False, 0.0, 1.0, "clear-coat GGX alpha", lower_open=True, default=0.03
)


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    geometry = half_geometry(wi, wo)
    w = schlick_weight(geometry)[..., None]
    f0 = params["f0"]
    base = params["ks"] * (f0 + (1.0 - f0) * w) * ggx_lobe(geometry, params["roughness"])[..., None]
    coat_lobe = ggx_lobe(geometry, params["coat_roughness"])[..., None]
    coat = params["coat"] * (COAT_F0 + (1.0 - COAT_F0) * w) * coat_lobe
    return mask_horizon(diffuse_term(params["kd"], wi) + base + coat, wi, wo)


def _energy_conserving(params) -> bool:
    kd, ks = np.asarray(params["kd"]), np.asarray(params["ks"])
    return bool(np.all(kd + ks + np.asarray(params["coat"]) <= 1.0))


MODEL = BRDFModel(
    name="ggx-two-lobe",
    formula="f_r = ggx(kd, ks, roughness, f0) + coat F_c D G2 / (4 cos_i cos_o); the coat a "
    "grey GGX lobe with alpha = coat_roughness, height-correlated Smith G2, "
    "Schlick F_c = 0.04 + 0.96 (1 - wo.h)^5",
    parameters=(KD, KS, ROUGHNESS, F0, COAT, COAT_ROUGHNESS),
    eval_fn=evaluate,
    energy_note="energy-conserving for kd + ks + coat <= 1",
    plausible=_energy_conserving,
)
