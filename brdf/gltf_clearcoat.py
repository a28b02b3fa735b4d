"""The glTF 2.0 metallic-roughness material under a KHR_materials_clearcoat coat.

As the extension's specification writes it (normative layering; the coat normal is the
surface normal z, the coat's index of refraction 1.5):

  material        = `brdf.gltf` f_r(base_color, metallic, roughness)
  clearcoat_brdf  = specular_brdf(alpha_c) = V_GGX D_GGX,  alpha_c = clearcoat_roughness^2
  coated_material = fresnel_coat(normal, ior 1.5, clearcoat, material, clearcoat_brdf)
                  = mix(material, clearcoat_brdf, clearcoat * F_c)
                  = (1 - clearcoat F_c) material + clearcoat F_c clearcoat_brdf,
  F_c             = 0.04 + 0.96 (1 - |N.V|)^5

with V the view direction: in the toolkit's `eval(params, wi, wo)` that is `wo`, so F_c is
0.04 + 0.96 (1 - cos theta_o)^5 of the outgoing direction only (not of wo.h as the base's
Fresnel). alpha_c is floored at `brdf.gltf.ALPHA_FLOOR`, as the base's alpha.

The coat's Fresnel reads N.V alone, so the model is not reciprocal:
f(wi, wo) - f(wo, wi) = clearcoat (F_c(wo) - F_c(wi)) (clearcoat_brdf - material), which
vanishes only where cos theta_i = cos theta_o. The direction that takes F_c is the camera
side: a Mitsuba plugin passes Mitsuba's ``si.wi`` as `wo` (`scenes.mitsuba.plugins`), a shader
passes V as `wo`. What the specification buys with N.V is that the view-side albedo, the
integral of f cos theta_i over wi, is a convex mix of the two layers' albedos.
"""

from __future__ import annotations

from ._geometry import mask_horizon
from ._lazy import jnp, np
from ._model import BRDFModel, Parameter, Params
from .gltf import (
    BASE_COLOR,
    DIELECTRIC_F0,
    METALLIC,
    ROUGHNESS,
    ROUGHNESS_FLOOR,
    alpha_of,
    metallic_roughness,
)
from .microfacet import ggx_lobe, half_geometry

COAT_F0 = DIELECTRIC_F0
"""Schlick F0 of the coat, ((1 - 1.5) / (1 + 1.5))^2."""

CLEARCOAT = Parameter(
    "clearcoat", False, 0.0, 1.0, "clear-coat layer weight (clearcoatFactor)", default=0.5
)
CLEARCOAT_ROUGHNESS = Parameter(
    "clearcoat_roughness",
    False,
    0.0,
    1.0,
    "clear-coat perceptual roughness (alpha_c = clearcoat_roughness^2, clearcoatRoughnessFactor)",
    default=0.1,
    fit_lower=ROUGHNESS_FLOOR,
)


def coat_fresnel(cos_view: jnp.ndarray) -> jnp.ndarray:
    """F_c = 0.04 + 0.96 (1 - |N.V|)^5 of the view cosine."""
    return COAT_F0 + (1.0 - COAT_F0) * jnp.clip(1.0 - jnp.abs(cos_view), 0.0, 1.0) ** 5


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    geometry = half_geometry(wi, wo)
    material = metallic_roughness(
        geometry, params["base_color"], params["metallic"], params["roughness"]
    )
    coat = ggx_lobe(geometry, alpha_of(params["clearcoat_roughness"]))[..., None]
    weight = (params["clearcoat"] * coat_fresnel(wo[..., 2]))[..., None]
    return mask_horizon((1.0 - weight) * material + weight * coat, wi, wo)


def _energy_conserving(params) -> bool:
    return bool(np.all(np.asarray(params["metallic"]) >= 1.0))


MODEL = BRDFModel(
    name="gltf-clearcoat",
    formula="KHR_materials_clearcoat over glTF 2.0 metallic-roughness: f_r = mix(gltf(base_color, "
    "metallic, roughness), V D(alpha_c), clearcoat F_c), F_c = 0.04 + 0.96 (1 - |N.V|)^5 of the "
    "view direction wo (not reciprocal), alpha_c = clearcoat_roughness^2",
    parameters=(BASE_COLOR, METALLIC, ROUGHNESS, CLEARCOAT, CLEARCOAT_ROUGHNESS),
    eval_fn=evaluate,
    energy_note="not reciprocal (the coat's Fresnel reads N.V only); the view-side albedo "
    "(integral of f_r cos_i over wi) is a convex mix of the two layers', so it is <= 1 for "
    "metallic = 1; the light-side albedo is not bounded (about 1.1 for a white metal, "
    "roughness 0.55, under a full coat of clearcoat_roughness 0.3, lit at 89 degrees), and a "
    "dielectric base gains energy at grazing incidence as gltf's does",
    plausible=_energy_conserving,
)
