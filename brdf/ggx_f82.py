"""GGX with height-correlated Smith G2 and the F82-tint Fresnel of OpenPBR's metal.

f_r = kd / pi + ks F D G2 / (4 cos_i cos_o), with alpha = `roughness`, a2 = alpha^2, D and G2
as `brdf.ggx` (GGX, Walter 2007; height-correlated Smith, Heitz 2014), and F the F82-tint
Fresnel (Hoffman 2019; Kutz et al. 2021) exactly as MaterialX codes it
(`mx_fresnel_hoffman_schlick`, F90 = 1, exponent 5), with mu = wo . h and mu_bar = 1/7:

  S(mu) = f0 + (1 - f0) (1 - mu)^5                                     (Schlick)
  a     = S(mu_bar) (1 - f82) / (mu_bar (1 - mu_bar)^6)
  F(mu) = max(0, S(mu) - a mu (1 - mu)^6)

kd, ks, f0 and f82 are RGB; f0, f82 in [0, 1]. F(1) = f0, F(0) = 1, F(mu_bar) = f82 S(mu_bar):
f82 tints Schlick's curve where mu (1 - mu)^6 peaks (about 82 degrees), so the dip of a metal
such as chromium before grazing is followed; f82 = 1 is `ggx` exactly.

What F guarantees, for every f0, f82 in [0, 1]: F <= 1 (a >= 0 and S <= 1), so the
single-scattering albedo is at most kd + ks. MaterialX's expression itself is >= 0 whenever
f82 >= 25/49 = 0.5102 (for every f0; the bound falls with f0: 0.336 at f0 = 0.04, 0.137 at
0.2, 0.030 at 0.5, 0 at f0 = 1); below it, for a small f0, it dips under 0 around mu = 1/2
(to -0.127 at f0 = f82 = 0). The model clamps F there at 0 (MaterialX does not clamp: its
shader would return a negative reflectance), and equals MaterialX's F everywhere else.

For a fixed f82, F is affine in f0: F = f0 (1 - s5 - (1 - f82)(1 - s5b) w6 / w6b)
+ (s5 - (1 - f82) s5b w6 / w6b), s5 = (1 - mu)^5, w6 = mu (1 - mu)^6, s5b and w6b their values
at mu_bar; so ks F is linear in ks f0 and ks (1 - f0) as Schlick's is (while the clamp is
inactive). See `brdf.microfacet` for the float32-safe formulation of D and G2.
"""

from __future__ import annotations

from ._lazy import jnp
from ._model import BRDFModel, Parameter, Params
from .ggx import ROUGHNESS, kd_ks_lobe
from .shared import KD, KS

MU_BAR = 1.0 / 7.0
"""The cosine at which f82 tints the Fresnel (about 81.8 degrees), as MaterialX's
``COS_THETA_MAX``."""
F82_FACTOR = 1.0 / (MU_BAR * (1.0 - MU_BAR) ** 6)
"""1 / (mu_bar (1 - mu_bar)^6) = 7^7 / 6^6 (MaterialX's ``COS_THETA_FACTOR``)."""
SCHLICK_AT_MU_BAR = (1.0 - MU_BAR) ** 5
"""(1 - mu_bar)^5, the weight of (1 - f0) in S(mu_bar)."""
NONNEGATIVE_F82 = 25.0 / 49.0
"""f82 at or above which MaterialX's unclamped F is >= 0 for every f0 (at f0 = 0 its minimum,
at mu = 1/2, is (1/2)^5 (1 - (1 - f82) 49/24))."""

F0 = Parameter(
    "f0", True, 0.0, 1.0, "reflectance at normal incidence F(1), RGB, dimensionless", default=0.5
)
F82 = Parameter(
    "f82",
    True,
    0.0,
    1.0,
    "F82 tint: F(1/7) / S(1/7), Schlick's curve scaled near 82 degrees, RGB (1: Schlick)",
    default=0.8,
)


def f82_fresnel(f0: jnp.ndarray, f82: jnp.ndarray, wo_h: jnp.ndarray) -> jnp.ndarray:
    """F(mu) of MaterialX's ``mx_fresnel_hoffman_schlick`` (F90 = 1, exponent 5), clamped at 0.

    **Arguments:**

    - `f0`, `f82`: RGB arrays (3,) in [0, 1].
    - `wo_h`: mu = wo . h, shape (...,), in [0, 1].

    **Returns:**

    F, shape (..., 3), in [0, 1].
    """
    mu = jnp.clip(wo_h, 0.0, 1.0)[..., None]
    one_minus = 1.0 - mu
    s5 = one_minus**5
    w6 = mu * one_minus**6
    schlick = f0 + (1.0 - f0) * s5
    a = (f0 + (1.0 - f0) * SCHLICK_AT_MU_BAR) * (1.0 - f82) * F82_FACTOR
    return jnp.maximum(schlick - a * w6, 0.0)


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    return kd_ks_lobe(
        params, wi, wo, lambda geometry: f82_fresnel(params["f0"], params["f82"], geometry.wo_h)
    )


MODEL = BRDFModel(
    name="ggx-f82",
    formula="f_r = kd/pi + ks F D G2 / (4 cos_i cos_o); GGX D(alpha = roughness), "
    "height-correlated Smith G2 as ggx; F82-tint F = max(0, S(mu) - a mu (1 - mu)^6), "
    "mu = wo.h, S(mu) = f0 + (1 - f0) (1 - mu)^5, a = S(1/7) (1 - f82) / ((1/7) (6/7)^6) "
    "(MaterialX mx_fresnel_hoffman_schlick), RGB f0 and f82 in [0, 1]",
    parameters=(KD, KS, ROUGHNESS, F0, F82),
    eval_fn=evaluate,
    energy_note="F <= 1 for f0, f82 in [0, 1]: single-scattering albedo <= kd + ks; "
    "energy-conserving for kd + ks <= 1",
)
