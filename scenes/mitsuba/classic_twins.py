"""Dr.Jit twins of the classic models (Lambert, Phong, Blinn-Phong, Torrance-Sparrow): f_r,
lobe sampling and pdf, the lobe albedo for the sampling mixture. Each f_r takes (mi, p, wi,
wo) with p a dict of Dr.Jit values (RGB as mi.Color3f, scalars mi.Float) and returns f_r (no
cosine, no horizon mask) as mi.Color3f; the formulas are the JAX models' (tests check that they
agree). The GGX family's twins are in `microfacet_twins`.
"""

from __future__ import annotations

import math

INV_PI = 1.0 / math.pi
SCHLICK_MEAN = 1.0 / 21.0  # integral of (1 - mu)^5 2 mu dmu over [0, 1]


def diffuse(mi, p, wi, wo):
    return p["kd"] * INV_PI


def pow(dr, x, n):
    """max(0, x)^n, exactly 0 where x <= 0."""
    positive = x > 0
    return dr.select(positive, dr.exp(n * dr.log(dr.select(positive, x, 1.0))), 0.0)


def phong(mi, p, wi, wo):
    import drjit as dr

    n = p["exponent"]
    mirror = mi.Vector3f(-wi.x, -wi.y, wi.z)
    lobe = (n + 2.0) / (2.0 * dr.pi) * pow(dr, dr.dot(mirror, wo), n)
    return diffuse(mi, p, wi, wo) + p["ks"] * lobe


def half(dr, mi, wi, wo):
    v = wi + wo
    norm2 = dr.squared_norm(v)
    ok = norm2 > 0
    return dr.select(ok, v * dr.rsqrt(dr.select(ok, norm2, 1.0)), mi.Vector3f(0, 0, 1))


def blinn_phong(mi, p, wi, wo):
    import drjit as dr

    n = p["exponent"]
    h = half(dr, mi, wi, wo)
    lobe = (n + 8.0) / (8.0 * dr.pi) * pow(dr, h.z, n)
    return diffuse(mi, p, wi, wo) + p["ks"] * lobe


_COS_FLOOR = 1e-9


def beckmann(dr, cos_h, m):
    c = dr.maximum(cos_h, _COS_FLOOR)
    c2 = c * c
    log_d = -(1.0 - c2) / (c2 * m * m) - math.log(math.pi) - 2.0 * dr.log(m) - 4.0 * dr.log(c)
    return dr.select(cos_h > 0, dr.exp(log_d), 0.0)


def torrance_sparrow(mi, p, wi, wo):
    """The JAX model's formulation: from the unnormalised half vector v = wi + wo, tan^2
    theta_h as a sum of squared slopes and 1/cos^4 as (1 + tan^2)^2 (finite at the horizon)."""
    import drjit as dr

    v = wi + wo
    n2 = dr.maximum(v.x * v.x + v.y * v.y + v.z * v.z, _COS_FLOOR * _COS_FLOOR)
    vz_safe = dr.maximum(v.z, _COS_FLOOR)
    up = dr.maximum(v.z, 0.0)
    cos_i = dr.maximum(wi.z, _COS_FLOOR)
    cos_o = dr.maximum(wo.z, _COS_FLOOR)
    wo_h = dr.maximum(0.5 * dr.sqrt(n2), _COS_FLOOR)
    inv_wo_h = 1.0 / wo_h
    ratio = up * inv_wo_h
    g = dr.minimum(1.0, dr.minimum(ratio * (cos_o * inv_wo_h), ratio * (cos_i * inv_wo_h)))
    f0 = p["f0"]
    fresnel = f0 + (1.0 - f0) * dr.power(dr.clip(1.0 - wo_h, 0.0, 1.0), 5)
    slope_x, slope_y = v.x / vz_safe, v.y / vz_safe
    tan2 = slope_x * slope_x + slope_y * slope_y
    inv_m = 1.0 / p["roughness"]
    log_d = (-tan2 * inv_m * inv_m + 2.0 * dr.log(1.0 + tan2) - math.log(math.pi)
             + 2.0 * dr.log(inv_m))  # fmt: skip
    d = dr.select(v.z > 0, dr.exp(log_d), 0.0)
    lobe = d * g * fresnel * 0.25 / cos_i / cos_o
    return diffuse(mi, p, wi, wo) + p["ks"] * lobe


# --- Lobe sampling: (mi, p, wi, u2) -> wo and (mi, p, wi, wo) -> pdf(wo) over solid angle --------


def lobe_frame_sample(mi, cos_t, u):
    import drjit as dr

    sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
    s, c = dr.sincos(2.0 * dr.pi * u)
    return mi.Vector3f(sin_t * c, sin_t * s, cos_t)


def phong_sample(mi, p, wi, u2):
    import drjit as dr

    cos_a = dr.power(u2.x, 1.0 / (p["exponent"] + 1.0))
    mirror = mi.Vector3f(-wi.x, -wi.y, wi.z)
    return mi.Frame3f(mirror).to_world(lobe_frame_sample(mi, cos_a, u2.y))


def phong_pdf(mi, p, wi, wo):
    import drjit as dr

    n = p["exponent"]
    mirror = mi.Vector3f(-wi.x, -wi.y, wi.z)
    return (n + 1.0) / (2.0 * dr.pi) * pow(dr, dr.dot(mirror, wo), n)


def reflect(dr, wi, h):
    return 2.0 * dr.dot(wi, h) * h - wi


def half_pdf_to_wo(dr, mi, pdf_h_fn, p, wi, wo):
    h = half(dr, mi, wi, wo)
    wo_h = dr.dot(wo, h)
    ok = (wo_h > 0) & (h.z > 0)
    return dr.select(ok, pdf_h_fn(dr, p, h.z) / (4.0 * dr.select(ok, wo_h, 1.0)), 0.0)


def blinn_pdf_h(dr, p, cos_h):
    n = p["exponent"]
    return (n + 1.0) / (2.0 * dr.pi) * pow(dr, cos_h, n)


def blinn_phong_sample(mi, p, wi, u2):
    import drjit as dr

    cos_h = dr.power(u2.x, 1.0 / (p["exponent"] + 1.0))
    return reflect(dr, wi, lobe_frame_sample(mi, cos_h, u2.y))


def blinn_phong_pdf(mi, p, wi, wo):
    import drjit as dr

    return half_pdf_to_wo(dr, mi, blinn_pdf_h, p, wi, wo)


def beckmann_pdf_h(dr, p, cos_h):
    return beckmann(dr, cos_h, p["roughness"]) * dr.maximum(cos_h, 0.0)


def beckmann_sample(mi, p, wi, u2):
    import drjit as dr

    m = p["roughness"]
    tan2 = -m * m * dr.log(dr.maximum(1.0 - u2.x, 1e-12))
    cos_h = dr.rsqrt(1.0 + tan2)
    return reflect(dr, wi, lobe_frame_sample(mi, cos_h, u2.y))


def beckmann_pdf(mi, p, wi, wo):
    import drjit as dr

    return half_pdf_to_wo(dr, mi, beckmann_pdf_h, p, wi, wo)


def mean(dr, c):
    return (c.x + c.y + c.z) / 3.0


def albedo_ks(mi, p):
    import drjit as dr

    return mean(dr, p["ks"])


def albedo_ks_schlick(mi, p):
    import drjit as dr

    f0 = p["f0"]
    return mean(dr, p["ks"]) * (f0 + (1.0 - f0) * SCHLICK_MEAN)
