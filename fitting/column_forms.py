"""The GGX models engines use, written as linear columns: f_r = sum_j x_j E_j + O.

Once the lobe shapes (roughnesses, and glTF's metallic and clear coat) are fixed, each of
these models is affine in its remaining parameters, per channel (`SeparableForm.columns`;
w = (1 - wo.h)^5, V(alpha) = D G2 / (4 cos_i cos_o) the GGX lobe of `brdf.microfacet`):

- `ggx`: columns (1/pi, V, w V) with coefficients kd, p = ks f0, q = ks (1 - f0), all
  >= 0 (Schlick's ks F = ks f0 + ks (1 - f0) w, so the bound f0 in [0, 1] becomes p, q >= 0);
  shape: roughness.
- `ggx-two-lobe`: those three plus the coat's column F_c V(alpha_c), F_c = 0.04 + 0.96 w,
  whose coefficient `coat` is one grey value for the three channels; shape: roughness,
  coat_roughness.
- `ggx-f82`: Schlick's F with MaterialX's F82 tint, F = S(mu) - (1 - F82) S(mu_bar) k(mu),
  S = F0 + (1 - F0) w, k = mu (1 - mu)^6 / (mu_bar (1 - mu_bar)^6), mu = wo.h, mu_bar = 1/7.
  ks F = p + q w - r k with p = ks F0, q = ks (1 - F0), r = (1 - F82) ks S(mu_bar) =
  (1 - F82)(p + w_bar q): columns (1/pi, V, w V, -k V) with kd, p, q, r >= 0 (F82 <= 1) and
  r <= (1 - 25/49)(p + w_bar q) (F82 >= 25/49, where the model's F is >= 0 for every F0 and
  its clamp at 0 never acts; w_bar = (1 - mu_bar)^5): a cone, not a box
  (`box_qp.Layout.rows`). So ks, F0 and F82 all come in closed form, and only the
  roughness is searched.
- `gltf` (Appendix B): with F_d = 0.04 + 0.96 w and m = metallic,
  f = base_color A + O,  A = (1 - m)(1 - F_d)/pi + m (1 - w) V,  O = ((1 - m) F_d + m w) V,
  base_color in [0, 1] per channel; shape: metallic, roughness (alpha = roughness^2).
- `gltf-clearcoat`: the base times g = 1 - clearcoat F_c(N.V) plus clearcoat F_c V(alpha_c):
  column g A, offset g O + clearcoat F_c V(alpha_c); shape: metallic, roughness, clearcoat,
  clearcoat_roughness.

Every column is grey (the same for the three channels) and a function of the features
(tan^2 theta_h, w, cos_i, cos_o), so rows that share them merge exactly (`fitting.merge`);
all but the clear coat's are symmetric in (cos_i, cos_o), so a cell and its reciprocal
partner on the MERL grid share them.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax.numpy as jnp

from brdf import ggx_d, smith_visibility
from brdf.ggx_f82 import NONNEGATIVE_F82
from brdf.gltf import ALPHA_FLOOR, DIELECTRIC_F0

from . import jets
from .box_qp import Layout

COAT_F0 = 0.04
UNBOUNDED = float("inf")


def _lobe_values(alpha, f: Mapping) -> jnp.ndarray:
    up = jnp.isfinite(f["tan2"])
    d = ggx_d(jnp.where(up, f["tan2"], 0.0), alpha)
    return jnp.where(up, d * smith_visibility(f["cos_i"], f["cos_o"], alpha), 0.0)


def ggx_lobe(alpha, f: Mapping):
    """V(alpha) = D G2 / (4 cos_i cos_o) of the rows' features; 0 where theta_h >= 90 deg.
    `alpha` may be a `fitting.jets.Jet` (the lobe is then one too)."""
    if isinstance(alpha, jets.Jet):
        return jets.of_scalar(_lobe_values, alpha, f)
    return _lobe_values(alpha, f)


def _gltf_alpha(roughness):
    return jets.maximum(roughness * roughness, ALPHA_FLOOR)


def ggx_columns(shape: Mapping, f: Mapping) -> tuple:
    v = ggx_lobe(shape["roughness"], f)
    return (jnp.full_like(f["schlick"], 1.0 / jnp.pi), v, v * f["schlick"])


def ggx_two_lobe_columns(shape: Mapping, f: Mapping) -> tuple:
    coat = ggx_lobe(shape["coat_roughness"], f) * (COAT_F0 + (1.0 - COAT_F0) * f["schlick"])
    return (*ggx_columns(shape, f), coat)


F82_MU_BAR = 1.0 / 7.0
F82_W_BAR = (1.0 - F82_MU_BAR) ** 5
F82_NORM = F82_MU_BAR * (1.0 - F82_MU_BAR) ** 6


def f82_weight(wo_h):
    """k(mu) = mu (1 - mu)^6 / (mu_bar (1 - mu_bar)^6) of mu = wo.h (numpy or JAX)."""
    return wo_h * (1.0 - wo_h) ** 6 / F82_NORM


def ggx_f82_columns(shape: Mapping, f: Mapping) -> tuple:
    kd, v, wv = ggx_columns(shape, f)
    return (kd, v, wv, v * (-f["f82"]))


def ggx_f82_params(x: tuple) -> dict:
    """kd, ks, f0 and f82 of (kd, p, q, r): ks = p + q, f0 = p / ks, f82 = 1 - r / (p +
    w_bar q) (f0 0.5 and f82 1 where the lobe is 0: undetermined)."""
    params = _split_params(x)
    tint = x[1] + F82_W_BAR * x[2]
    ok = tint > 0
    params["f82"] = jnp.where(ok, 1.0 - x[3] / jnp.where(ok, tint, 1.0), 1.0)
    return params


def ggx_f82_coefficients(params: Mapping) -> tuple:
    p, q = params["ks"] * params["f0"], params["ks"] * (1.0 - params["f0"])
    return params["kd"], p, q, (1.0 - params["f82"]) * (p + F82_W_BAR * q)


def _gltf_base(shape: Mapping, f: Mapping) -> tuple:
    """(A, O) of the metallic-roughness base."""
    m = shape["metallic"]
    w = f["schlick"]
    v = ggx_lobe(_gltf_alpha(shape["roughness"]), f)
    fresnel_d = DIELECTRIC_F0 + (1.0 - DIELECTRIC_F0) * w
    a = (1.0 - m) * ((1.0 - fresnel_d) / jnp.pi) + m * v * (1.0 - w)
    o = ((1.0 - m) * fresnel_d + m * w) * v
    return a, o


def gltf_columns(shape: Mapping, f: Mapping) -> tuple:
    return _gltf_base(shape, f)


def coat_fresnel(cos_view: jnp.ndarray) -> jnp.ndarray:
    """KHR_materials_clearcoat's F_c = 0.04 + 0.96 (1 - N.V)^5 of the view cosine."""
    return DIELECTRIC_F0 + (1.0 - DIELECTRIC_F0) * jnp.clip(1.0 - cos_view, 0.0, 1.0) ** 5


def gltf_clearcoat_columns(shape: Mapping, f: Mapping) -> tuple:
    a, o = _gltf_base(shape, f)
    weight = shape["clearcoat"] * coat_fresnel(f["cos_o"])
    coat = ggx_lobe(_gltf_alpha(shape["clearcoat_roughness"]), f)
    return (1.0 - weight) * a, (1.0 - weight) * o + weight * coat


def _split_params(x: tuple) -> dict:
    """kd, ks = p + q and f0 = p / ks (0.5 where ks = 0: undetermined) of (kd, p, q)."""
    kd, p, q = x[:3]
    ks = p + q
    return {"kd": kd, "ks": ks, "f0": jnp.where(ks > 0, p / jnp.where(ks > 0, ks, 1.0), 0.5)}


def split_coefficients(params: Mapping) -> tuple:
    ks, f0 = params["ks"], params["f0"]
    return params["kd"], ks * f0, ks * (1.0 - f0)


def ggx_params(x: tuple) -> dict:
    return _split_params(x)


def ggx_two_lobe_params(x: tuple) -> dict:
    return {**_split_params(x), "coat": jnp.mean(x[3])}


def ggx_two_lobe_coefficients(params: Mapping) -> tuple:
    return (*split_coefficients(params), params["coat"])


def base_color_params(x: tuple) -> dict:
    return {"base_color": x[0]}


def base_color_coefficients(params: Mapping) -> tuple:
    return (params["base_color"],)


ALBEDOS = Layout((True, True, True), (UNBOUNDED,) * 3)
"""kd, ks f0, ks (1 - f0): RGB, >= 0."""
F82_LOWEST = NONNEGATIVE_F82
"""The fits' lowest f82: from it up, F >= 0 for every f0, so the model's clamp of F at 0 never
acts and ks F is exactly linear in (p, q, r)."""
ALBEDOS_AND_TINT = Layout(
    (True,) * 4, (UNBOUNDED,) * 4,
    rows=((0.0, 1.0 - F82_LOWEST, (1.0 - F82_LOWEST) * F82_W_BAR, -1.0),),
)  # fmt: skip
"""kd, p = ks f0, q = ks (1 - f0), r = (1 - F82) ks S(mu_bar): RGB, >= 0, and
r <= (1 - F82_LOWEST)(p + w_bar q), that is f82 >= F82_LOWEST."""
ALBEDOS_AND_COAT = Layout((True, True, True, False), (UNBOUNDED,) * 4)
"""kd, ks f0, ks (1 - f0) (RGB) and the grey coat weight, >= 0."""
BASE_COLOR = Layout((True,), (1.0,))
"""glTF's base colour: RGB in [0, 1]."""
