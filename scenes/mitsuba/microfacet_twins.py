"""Dr.Jit twins of the GGX-based models (see `scenes.mitsuba.plugins` for the conventions).

f_r mirrors `brdf.microfacet` term by term (unnormalised half vector, D from tan^2 theta_h,
V = G2 / (4 cos_i cos_o) without dividing by a cosine). Lobe sampling draws the GGX half
vector from D(h) cos theta_h (tan^2 theta_h = alpha^2 u / (1 - u), uniform azimuth) and
reflects wi about it; the pdf over wo is D(h) cos theta_h / (4 wo . h).
"""

from __future__ import annotations

import math

_COS_FLOOR = 1e-9
_INV_PI = 1.0 / math.pi
SCHLICK_MEAN = 1.0 / 21.0  # integral of (1 - mu)^5 2 mu dmu over [0, 1]


def half_geometry(dr, wi, wo):
    """(tan^2 theta_h, wo . h, cos_i, cos_o, half vector above the horizon)."""
    v = wi + wo
    n2 = dr.maximum(v.x * v.x + v.y * v.y + v.z * v.z, _COS_FLOOR * _COS_FLOOR)
    vz_safe = dr.maximum(v.z, _COS_FLOOR)
    slope_x, slope_y = v.x / vz_safe, v.y / vz_safe
    return (
        slope_x * slope_x + slope_y * slope_y,
        dr.maximum(0.5 * dr.sqrt(n2), _COS_FLOOR),
        dr.maximum(wi.z, _COS_FLOOR),
        dr.maximum(wo.z, _COS_FLOOR),
        v.z > 0,
    )


def ggx_d(dr, tan2, alpha):
    a2 = alpha * alpha
    ratio = (1.0 + tan2) / (a2 + tan2)
    return a2 * ratio * ratio * _INV_PI


def smith_visibility(dr, cos_i, cos_o, alpha):
    a2 = alpha * alpha
    root_i = dr.sqrt(cos_i * cos_i * (1.0 - a2) + a2)
    root_o = dr.sqrt(cos_o * cos_o * (1.0 - a2) + a2)
    return 0.5 / (cos_o * root_i + cos_i * root_o)


def ggx_lobe(dr, geometry, alpha):
    tan2, _, cos_i, cos_o, up = geometry
    return dr.select(up, ggx_d(dr, tan2, alpha) * smith_visibility(dr, cos_i, cos_o, alpha), 0.0)


def schlick_weight(dr, geometry):
    return dr.power(dr.clip(1.0 - geometry[1], 0.0, 1.0), 5)


def ggx_f_r(mi, p, wi, wo, fresnel=None):
    """`brdf.ggx`; with `fresnel` (``fresnel(dr, p, geometry)``) another Fresnel in its place."""
    import drjit as dr

    geometry = half_geometry(dr, wi, wo)
    lobe = ggx_lobe(dr, geometry, p["roughness"])
    if fresnel is None:
        f0 = p["f0"]
        f = f0 + (1.0 - f0) * schlick_weight(dr, geometry)
    else:
        f = fresnel(dr, p, geometry)
    return p["kd"] * _INV_PI + p["ks"] * f * lobe


_MU_BAR = 1.0 / 7.0
_F82_FACTOR = 1.0 / (_MU_BAR * (1.0 - _MU_BAR) ** 6)
_SCHLICK_AT_MU_BAR = (1.0 - _MU_BAR) ** 5
F82_MEAN = 1.0 / 126.0  # integral of mu (1 - mu)^6 2 mu dmu over [0, 1]


def _f82_a(p):
    f0 = p["f0"]
    return (f0 + (1.0 - f0) * _SCHLICK_AT_MU_BAR) * (1.0 - p["f82"]) * _F82_FACTOR


def f82_fresnel(dr, p, geometry):
    """`brdf.ggx_f82.f82_fresnel`: max(0, S(mu) - a mu (1 - mu)^6), mu = wo . h."""
    mu = dr.clip(geometry[1], 0.0, 1.0)
    one_minus = 1.0 - mu
    f0 = p["f0"]
    schlick = f0 + (1.0 - f0) * dr.power(one_minus, 5)
    return dr.maximum(schlick - _f82_a(p) * (mu * dr.power(one_minus, 6)), 0.0)


def ggx_f82_f_r(mi, p, wi, wo):
    """`brdf.ggx_f82`: ggx with the F82-tint Fresnel."""
    return ggx_f_r(mi, p, wi, wo, f82_fresnel)


def ggx_f82_albedo(mi, p):
    """mean(ks) times the cosine-weighted hemispherical mean of the F82-tint F (unclamped,
    floored at 0: a sampling weight)."""
    import drjit as dr

    f0 = p["f0"]
    mean = f0 + (1.0 - f0) * SCHLICK_MEAN - _f82_a(p) * F82_MEAN
    return _mean(p["ks"]) * dr.maximum(_mean(mean), 0.0)


def _frame(mi, cos_t, u):
    import drjit as dr

    sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
    s, c = dr.sincos(2.0 * dr.pi * u)
    return mi.Vector3f(sin_t * c, sin_t * s, cos_t)


def ggx_half_sample(mi, alpha, wi, u2):
    """wo reflected about a half vector drawn from D(h) cos theta_h."""
    import drjit as dr

    u = dr.minimum(u2.x, 1.0 - 1e-7)
    tan2 = alpha * alpha * u / (1.0 - u)
    h = _frame(mi, dr.rsqrt(1.0 + tan2), u2.y)
    return 2.0 * dr.dot(wi, h) * h - wi


def ggx_half_pdf(mi, alpha, wi, wo):
    """Density over wo of `ggx_half_sample`."""
    import drjit as dr

    v = wi + wo
    norm2 = dr.squared_norm(v)
    ok0 = norm2 > 0
    h = dr.select(ok0, v * dr.rsqrt(dr.select(ok0, norm2, 1.0)), mi.Vector3f(0, 0, 1))
    wo_h = dr.dot(wo, h)
    ok = (wo_h > 0) & (h.z > 0)
    cos_h = dr.maximum(h.z, _COS_FLOOR)
    tan2 = dr.maximum(1.0 - cos_h * cos_h, 0.0) / (cos_h * cos_h)
    pdf_h = ggx_d(dr, tan2, alpha) * cos_h
    return dr.select(ok, pdf_h / (4.0 * dr.select(ok, wo_h, 1.0)), 0.0)


def _mean(c):
    return (c.x + c.y + c.z) / 3.0


def ggx_sample(mi, p, wi, u2):
    return ggx_half_sample(mi, p["roughness"], wi, u2)


def ggx_pdf(mi, p, wi, wo):
    return ggx_half_pdf(mi, p["roughness"], wi, wo)


def ggx_albedo(mi, p):
    """mean(ks) times the cosine-weighted hemispherical mean of Schlick's F."""
    f0 = p["f0"]
    return _mean(p["ks"]) * _mean(f0 + (1.0 - f0) * SCHLICK_MEAN)


_DIELECTRIC_F0 = 0.04


def gltf_f_r(mi, p, wi, wo):
    """glTF 2.0 metallic-roughness (`brdf.gltf`): mix(fresnel_mix, conductor_fresnel, m)."""
    import drjit as dr

    geometry = half_geometry(dr, wi, wo)
    rough = p["roughness"]
    specular = ggx_lobe(dr, geometry, dr.maximum(rough * rough, 1e-4))
    w = schlick_weight(dr, geometry)
    c, m = p["base_color"], p["metallic"]
    fresnel_d = _DIELECTRIC_F0 + (1.0 - _DIELECTRIC_F0) * w
    dielectric = (1.0 - fresnel_d) * c * _INV_PI + fresnel_d * specular
    metal = (c + (1.0 - c) * w) * specular
    return (1.0 - m) * dielectric + m * metal


def gltf_alpha(p):
    import drjit as dr

    return dr.maximum(p["roughness"] * p["roughness"], 1e-4)


def gltf_sample(mi, p, wi, u2):
    return ggx_half_sample(mi, gltf_alpha(p), wi, u2)


def gltf_pdf(mi, p, wi, wo):
    return ggx_half_pdf(mi, gltf_alpha(p), wi, wo)


def gltf_albedo(mi, p):
    """Lobe weight of the sampling mixture: the mean Fresnel of both layers."""
    c, m = p["base_color"], p["metallic"]
    dielectric = _DIELECTRIC_F0 + (1.0 - _DIELECTRIC_F0) * SCHLICK_MEAN
    return (1.0 - m) * dielectric + m * _mean(c + (1.0 - c) * SCHLICK_MEAN)


def gltf_diffuse_albedo(mi, p):
    return (1.0 - p["metallic"]) * _mean(p["base_color"]) * (1.0 - _DIELECTRIC_F0)


def two_lobe_f_r(mi, p, wi, wo):
    """`brdf.ggx_two_lobe`: GGX plus a grey coat lobe with Schlick F0 0.04."""
    import drjit as dr

    geometry = half_geometry(dr, wi, wo)
    w = schlick_weight(dr, geometry)
    coat = p["coat"] * (_DIELECTRIC_F0 + (1.0 - _DIELECTRIC_F0) * w)
    return ggx_f_r(mi, p, wi, wo) + coat * ggx_lobe(dr, geometry, p["coat_roughness"])


def _coat_albedo(p):
    return p["coat"] * (_DIELECTRIC_F0 + (1.0 - _DIELECTRIC_F0) * SCHLICK_MEAN)


def _base_share(mi, p):
    """Probability of the base lobe among the two (by their mean Fresnel albedos)."""
    import drjit as dr

    a_base, a_coat = ggx_albedo(mi, p), _coat_albedo(p)
    total = a_base + a_coat
    return dr.select(total > 0, a_base / dr.select(total > 0, total, 1.0), 1.0)


def two_lobe_sample(mi, p, wi, u2):
    """The base or the coat lobe, chosen with u2.x (rescaled to [0, 1) for the lobe)."""
    import drjit as dr

    t = _base_share(mi, p)
    base = u2.x < t
    u = dr.select(base, u2.x / dr.maximum(t, 1e-30), (u2.x - t) / dr.maximum(1.0 - t, 1e-30))
    alpha = dr.select(base, p["roughness"], p["coat_roughness"])
    return ggx_half_sample(mi, alpha, wi, mi.Point2f(dr.clip(u, 0.0, 1.0 - 1e-7), u2.y))


def two_lobe_pdf(mi, p, wi, wo):
    t = _base_share(mi, p)
    base = ggx_half_pdf(mi, p["roughness"], wi, wo)
    return t * base + (1.0 - t) * ggx_half_pdf(mi, p["coat_roughness"], wi, wo)


def two_lobe_albedo(mi, p):
    return ggx_albedo(mi, p) + _coat_albedo(p)


def _clearcoat_weight(p, cos_view):
    """clearcoat F_c, F_c = 0.04 + 0.96 (1 - |N.V|)^5 of the camera-side cosine."""
    import drjit as dr

    s = dr.clip(1.0 - dr.abs(cos_view), 0.0, 1.0)
    return p["clearcoat"] * (_DIELECTRIC_F0 + (1.0 - _DIELECTRIC_F0) * dr.power(s, 5))


def _clearcoat_alpha(p):
    import drjit as dr

    return dr.maximum(p["clearcoat_roughness"] * p["clearcoat_roughness"], 1e-4)


def clearcoat_f_r(mi, p, wi, wo):
    """`brdf.gltf_clearcoat`: mix(gltf, V D(alpha_c), clearcoat F_c(wo.z)); `wo` is the view
    (camera) direction, which the plugin takes from Mitsuba's ``si.wi``."""
    import drjit as dr

    weight = _clearcoat_weight(p, wo.z)
    coat = ggx_lobe(dr, half_geometry(dr, wi, wo), _clearcoat_alpha(p))
    return (1.0 - weight) * gltf_f_r(mi, p, wi, wo) + weight * coat


def _clearcoat_mean(p):
    """Hemispherical cosine-weighted mean of clearcoat F_c."""
    return p["clearcoat"] * (_DIELECTRIC_F0 + (1.0 - _DIELECTRIC_F0) * SCHLICK_MEAN)


def _clearcoat_base_share(mi, p):
    """Probability of the base lobe among the base and coat lobes (by their albedo weights)."""
    import drjit as dr

    a_base = (1.0 - _clearcoat_mean(p)) * gltf_albedo(mi, p)
    total = a_base + _clearcoat_mean(p)
    return dr.select(total > 0, a_base / dr.select(total > 0, total, 1.0), 1.0)


def clearcoat_sample(mi, p, wi, u2):
    """The base (alpha = roughness^2) or the coat lobe (alpha_c), chosen with u2.x."""
    import drjit as dr

    t = _clearcoat_base_share(mi, p)
    base = u2.x < t
    u = dr.select(base, u2.x / dr.maximum(t, 1e-30), (u2.x - t) / dr.maximum(1.0 - t, 1e-30))
    alpha = dr.select(base, gltf_alpha(p), _clearcoat_alpha(p))
    return ggx_half_sample(mi, alpha, wi, mi.Point2f(dr.clip(u, 0.0, 1.0 - 1e-7), u2.y))


def clearcoat_pdf(mi, p, wi, wo):
    t = _clearcoat_base_share(mi, p)
    base = ggx_half_pdf(mi, gltf_alpha(p), wi, wo)
    return t * base + (1.0 - t) * ggx_half_pdf(mi, _clearcoat_alpha(p), wi, wo)


def clearcoat_albedo(mi, p):
    return (1.0 - _clearcoat_mean(p)) * gltf_albedo(mi, p) + _clearcoat_mean(p)


def clearcoat_diffuse_albedo(mi, p):
    return (1.0 - _clearcoat_mean(p)) * gltf_diffuse_albedo(mi, p)
