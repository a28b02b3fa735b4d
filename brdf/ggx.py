"""GGX with height-correlated Smith G2 and a per-channel Schlick Fresnel.

f_r = kd / pi + ks F D G2 / (4 cos_i cos_o), with alpha = `roughness`, a2 = alpha^2:
  D  = a2 / (pi ((n.h)^2 (a2 - 1) + 1)^2)                              (GGX, Walter 2007)
  G2 = 1 / (1 + Lambda(wi) + Lambda(wo)),
       Lambda(w) = (-1 + sqrt(1 + a2 tan^2 theta_w)) / 2               (Heitz 2014)
  F  = f0 + (1 - f0) (1 - wo . h)^5                                    (Schlick, RGB f0)
kd, ks and f0 are RGB. See `brdf.microfacet` for the float32-safe formulation.
"""

from __future__ import annotations

from collections.abc import Callable

from ._geometry import mask_horizon
from ._lazy import jnp
from ._model import BRDFModel, Parameter, Params
from .lambert import diffuse_term
from .microfacet import HalfGeometry, ggx_lobe, half_geometry, schlick_weight
from .shared import KD, KS

ROUGHNESS = Parameter(
    "roughness", False, 0.0, 1.0, "GGX alpha, dimensionless", lower_open=True, default=0.2
)
F0 = Parameter("f0", True, 0.0, 1.0, "Schlick reflectance at normal incidence, RGB", default=0.5)


def kd_ks_lobe(
    params: Params, wi: jnp.ndarray, wo: jnp.ndarray, fresnel: Callable[[HalfGeometry], jnp.ndarray]
) -> jnp.ndarray:
    """kd / pi + ks F D G2 / (4 cos_i cos_o), masked at the horizon, for a Fresnel
    ``fresnel(geometry) -> (..., 3)`` (Schlick's here, the F82 tint in `brdf.ggx_f82`)."""
    geometry = half_geometry(wi, wo)
    lobe = ggx_lobe(geometry, params["roughness"])[..., None]
    value = diffuse_term(params["kd"], wi) + params["ks"] * fresnel(geometry) * lobe
    return mask_horizon(value, wi, wo)


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    f0 = params["f0"]
    return kd_ks_lobe(
        params, wi, wo, lambda geometry: f0 + (1.0 - f0) * schlick_weight(geometry)[..., None]
    )


MODEL = BRDFModel(
    name="ggx",
    formula="f_r = kd/pi + ks F D G2 / (4 cos_i cos_o); GGX D(alpha = roughness) = "
    "alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2), height-correlated Smith "
    "G2 = 1 / (1 + L(wi) + L(wo)), L(w) = (-1 + sqrt(1 + alpha^2 tan^2 theta_w)) / 2, "
    "Schlick F = f0 + (1 - f0) (1 - wo.h)^5 with RGB f0",
    parameters=(KD, KS, ROUGHNESS, F0),
    eval_fn=evaluate,
    energy_note="single-scattering albedo <= kd + ks for f0 <= 1; energy-conserving for kd + ks <= 1",
)
