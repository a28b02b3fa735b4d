"""The glTF 2.0 metallic-roughness material, as the specification's Appendix B writes it.

With c = `base_color`, m = `metallic`, alpha = `roughness`^2, w = (1 - |V.H|)^5 and
specular_brdf = V_GGX D_GGX (height-correlated Smith visibility, GGX D; `brdf.microfacet`):

  metal_brdf      = conductor_fresnel(f0 = c, specular_brdf) = (c + (1 - c) w) specular_brdf
  dielectric_brdf = fresnel_mix(ior = 1.5, base = c / pi, layer = specular_brdf)
                  = (1 - F_d) c / pi + F_d specular_brdf,  F_d = 0.04 + 0.96 w
  f_r             = mix(dielectric_brdf, metal_brdf, m)
                  = (1 - m) dielectric_brdf + m metal_brdf

(0.04 = ((1 - ior) / (1 + ior))^2 for ior 1.5). Roughness 0 is a perfect mirror, a limit no
function reaches: alpha is floored at ALPHA_FLOOR = 1e-4 (roughness 0.01), far below what a
measurement resolves.
"""

from __future__ import annotations

from ._geometry import mask_horizon
from ._lazy import jnp, np
from ._model import BRDFModel, Parameter, Params
from .microfacet import HalfGeometry, ggx_lobe, half_geometry, schlick_weight

DIELECTRIC_F0 = 0.04
ALPHA_FLOOR = 1e-4
ROUGHNESS_FLOOR = 1e-2
"""The fitting transforms' lower end of roughness (alpha = ALPHA_FLOOR)."""

BASE_COLOR = Parameter("base_color", True, 0.0, 1.0, "base colour, linear RGB", default=0.5)
METALLIC = Parameter("metallic", False, 0.0, 1.0, "metalness, dimensionless", default=0.5)
ROUGHNESS = Parameter(
    "roughness",
    False,
    0.0,
    1.0,
    "perceptual roughness (alpha = roughness^2), dimensionless",
    default=0.5,
    fit_lower=ROUGHNESS_FLOOR,
)


def alpha_of(roughness: jnp.ndarray) -> jnp.ndarray:
    return jnp.maximum(roughness * roughness, ALPHA_FLOOR)


def metallic_roughness(geometry: HalfGeometry, base_color, metallic, roughness) -> jnp.ndarray:
    """f_r (..., 3) of the metallic-roughness material, no horizon mask."""
    specular = ggx_lobe(geometry, alpha_of(roughness))[..., None]
    w = schlick_weight(geometry)[..., None]
    fresnel_d = DIELECTRIC_F0 + (1.0 - DIELECTRIC_F0) * w
    dielectric = (1.0 - fresnel_d) * base_color / jnp.pi + fresnel_d * specular
    metal = (base_color + (1.0 - base_color) * w) * specular
    return (1.0 - metallic) * dielectric + metallic * metal


def _energy_conserving(params) -> bool:
    return bool(np.all(np.asarray(params["metallic"]) >= 1.0))


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    geometry = half_geometry(wi, wo)
    value = metallic_roughness(
        geometry, params["base_color"], params["metallic"], params["roughness"]
    )
    return mask_horizon(value, wi, wo)


MODEL = BRDFModel(
    name="gltf",
    formula="glTF 2.0 metallic-roughness (Appendix B): f_r = mix(fresnel_mix(ior 1.5, "
    "base_color/pi, V D), conductor_fresnel(base_color, V D), metallic); GGX D and "
    "height-correlated Smith V with alpha = roughness^2, Schlick (1 - |V.H|)^5, dielectric F0 0.04",
    parameters=(BASE_COLOR, METALLIC, ROUGHNESS),
    eval_fn=evaluate,
    energy_note="energy-conserving for metallic = 1 (base_color <= 1); the specification's "
    "dielectric is not at grazing incidence: fresnel_mix weights the diffuse term by "
    "1 - F(V.H) of each outgoing direction, so a white dielectric (roughness 0.22) reflects "
    "1.44 of the light arriving at 89 degrees",
    plausible=_energy_conserving,
)
