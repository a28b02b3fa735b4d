"""The one source of each model's shader code: a GLSL snippet per registry model.

A snippet is the body of ``vec3 brdf(vec3 wi, vec3 wo)`` in the local frame (z = normal, both
unit, pointing away from the surface), returning f_r in 1/sr without the cosine, 0 at or
below the horizon. Parameters appear as ``${name}`` placeholders (``${kd}``, ``${exponent}``)
that each target replaces by its own spelling: a ``const`` (GLSL, HLSL) or a uniform (BRDF
Explorer). Snippets use only the subset that GLSL 330, GLSL ES 3.00 and HLSL share after
`export.hlsl`'s token translation: ``vec3``/``vec2``, ``dot``, ``exp``, ``log``, ``min``,
``max``, ``clamp``, ``inversesqrt``, swizzles, three-argument vector constructors.

Precision (float32): lobes are written with tan^2(theta_h) = |h_xy|^2 / h_z^2 of the
unnormalised half vector and 1 - r.wo = |r - wo|^2 / 2, through a series ``brdf_log1p``, so
that exponents up to 1e6 and roughness down to 1e-4 keep their float32 accuracy near the peak
(1 - cos computed as a difference would lose it).

The GGX helpers (`brdf_ggx`, `brdf_schlick`) are in the PRELUDE, shared by the GGX-based
snippets. Adding a model is one entry in `SNIPPETS`.
"""

from __future__ import annotations

import string
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from brdf import BRDFModel, InvalidParameterError, UnknownNameError, get_model

PRELUDE = """\
const float BRDF_PI = 3.14159265358979;

// log(1 + t) for t > -1, accurate to float32 rounding also for |t| << 1.
float brdf_log1p(float t) {
    if (abs(t) < 1e-2) {
        return t * (1.0 - t * (0.5 - t * (1.0 / 3.0 - t * 0.25)));
    }
    return log(1.0 + t);
}

// GGX D G2 / (4 cos_i cos_o), height-correlated Smith, from the unnormalised half vector:
// D = (a2 / pi) ((1 + tan^2) / (a2 + tan^2))^2, V = 0.5 / (cos_o root_i + cos_i root_o).
float brdf_ggx(vec3 wi, vec3 wo, float alpha) {
    vec3 v = wi + wo;
    if (v.z <= 0.0) {
        return 0.0;
    }
    float tan2 = dot(v.xy, v.xy) / (v.z * v.z);
    float a2 = alpha * alpha;
    float ratio = (1.0 + tan2) / (a2 + tan2);
    float d = a2 * ratio * ratio / BRDF_PI;
    float root_i = sqrt(wi.z * wi.z * (1.0 - a2) + a2);
    float root_o = sqrt(wo.z * wo.z * (1.0 - a2) + a2);
    return d * 0.5 / (wo.z * root_i + wi.z * root_o);
}

// Schlick's (1 - wo . h)^5 with wo . h = |wi + wo| / 2.
float brdf_schlick(vec3 wi, vec3 wo) {
    vec3 v = wi + wo;
    float s = clamp(1.0 - max(0.5 * sqrt(dot(v, v)), 1e-9), 0.0, 1.0);
    return s * s * s * s * s;
}
"""

_HORIZON = """\
    if (wi.z <= 0.0 || wo.z <= 0.0) {
        return vec3(0.0, 0.0, 0.0);
    }
"""

_GLTF_MATERIAL = """\
    // glTF 2.0 Appendix B: mix(fresnel_mix(1.5, base / pi, V D), conductor_fresnel(base, V D),
    // metallic) with alpha = roughness^2 (floored at 1e-4, as the toolkit's model).
    float specular = brdf_ggx(wi, wo, max(${roughness} * ${roughness}, 1e-4));
    float w = brdf_schlick(wi, wo);
    float fresnel_d = 0.04 + 0.96 * w;
    vec3 dielectric = (1.0 - fresnel_d) * ${base_color} / BRDF_PI
        + vec3(fresnel_d * specular, fresnel_d * specular, fresnel_d * specular);
    vec3 metal = (${base_color} + (vec3(1.0, 1.0, 1.0) - ${base_color}) * w) * specular;
    vec3 material = (1.0 - ${metallic}) * dielectric + ${metallic} * metal;
"""
"""The glTF metallic-roughness material into ``material``, shared by both glTF snippets."""

SNIPPETS: Mapping[str, str] = MappingProxyType(
    {
        "lambert": _HORIZON
        + """\
    return ${kd} / BRDF_PI;
""",
        "phong": _HORIZON
        + """\
    vec3 r = vec3(-wi.x, -wi.y, wi.z);
    vec3 d = r - wo;
    float one_minus_cos = 0.5 * dot(d, d);
    float lobe = 0.0;
    if (one_minus_cos < 1.0) {
        lobe = (${exponent} + 2.0) / (2.0 * BRDF_PI)
            * exp(${exponent} * brdf_log1p(-one_minus_cos));
    }
    return ${kd} / BRDF_PI + ${ks} * lobe;
""",
        "blinn-phong": _HORIZON
        + """\
    vec3 h = wi + wo;
    float tan2 = dot(h.xy, h.xy) / (h.z * h.z);
    float lobe = (${exponent} + 8.0) / (8.0 * BRDF_PI)
        * exp(-0.5 * ${exponent} * brdf_log1p(tan2));
    return ${kd} / BRDF_PI + ${ks} * lobe;
""",
        "torrance-sparrow": _HORIZON
        + """\
    // From the unnormalised half vector v = wi + wo: tan^2(theta_h) = |v_xy|^2 / v_z^2,
    // wo . h = |v| / 2, V-cavity 2 cos_h cos_o / (wo . h) = 4 v_z cos_o / |v|^2.
    vec3 v = wi + wo;
    float n2 = max(dot(v, v), 4e-18);
    float tan2 = dot(v.xy, v.xy) / (v.z * v.z);
    float inv_m2 = 1.0 / (${roughness} * ${roughness});
    // Beckmann D = exp(-tan^2 / m^2) / (pi m^2 cos^4), with 1 / cos^4 = (1 + tan^2)^2
    float d = exp(-tan2 * inv_m2) * (1.0 + tan2) * (1.0 + tan2) * inv_m2 / BRDF_PI;
    float wo_h = max(0.5 * sqrt(n2), 1e-9);
    float g = min(1.0, min(4.0 * v.z * wo.z / n2, 4.0 * v.z * wi.z / n2));
    float s = clamp(1.0 - wo_h, 0.0, 1.0);
    float f = ${f0} + (1.0 - ${f0}) * (s * s * s * s * s);
    return ${kd} / BRDF_PI + ${ks} * (d * g * f * 0.25 / wi.z / wo.z);
""",
        "ggx": _HORIZON
        + """\
    float lobe = brdf_ggx(wi, wo, ${roughness});
    vec3 f = ${f0} + (vec3(1.0, 1.0, 1.0) - ${f0}) * brdf_schlick(wi, wo);
    return ${kd} / BRDF_PI + ${ks} * f * lobe;
""",
        "ggx-f82": _HORIZON
        + """\
    // F82 tint (MaterialX mx_fresnel_hoffman_schlick, mu_bar = 1/7), clamped at 0:
    // F = S(mu) - a mu (1 - mu)^6, S = f0 + (1 - f0) (1 - mu)^5, mu = wo . h = |wi + wo| / 2,
    // a = S(1/7) (1 - f82) 7^7 / 6^6, S(1/7) = f0 + (1 - f0) (6/7)^5.
    vec3 v = wi + wo;
    float mu = clamp(max(0.5 * sqrt(dot(v, v)), 1e-9), 0.0, 1.0);
    float s = 1.0 - mu;
    float s5 = s * s * s * s * s;
    vec3 one = vec3(1.0, 1.0, 1.0);
    vec3 a = (${f0} + (one - ${f0}) * 0.46266436603796) * (one - ${f82}) * 17.6513846021948;
    vec3 f = max(${f0} + (one - ${f0}) * s5 - a * (mu * s5 * s), vec3(0.0, 0.0, 0.0));
    return ${kd} / BRDF_PI + ${ks} * f * brdf_ggx(wi, wo, ${roughness});
""",
        "gltf": _HORIZON + _GLTF_MATERIAL + "    return material;\n",
        "gltf-clearcoat": _HORIZON
        + _GLTF_MATERIAL
        + """\
    // KHR_materials_clearcoat: mix(material, V D(clearcoat_roughness^2), clearcoat F_c),
    // F_c = 0.04 + 0.96 (1 - N.V)^5 of the view direction wo.
    float coat = brdf_ggx(wi, wo, max(${clearcoat_roughness} * ${clearcoat_roughness}, 1e-4));
    float s = clamp(1.0 - wo.z, 0.0, 1.0);
    float weight = ${clearcoat} * (0.04 + 0.96 * (s * s * s * s * s));
    return (1.0 - weight) * material + vec3(weight * coat, weight * coat, weight * coat);
""",
        "ggx-two-lobe": _HORIZON
        + """\
    float w = brdf_schlick(wi, wo);
    vec3 f = ${f0} + (vec3(1.0, 1.0, 1.0) - ${f0}) * w;
    vec3 base = ${ks} * f * brdf_ggx(wi, wo, ${roughness});
    float coat = ${coat} * (0.04 + 0.96 * w) * brdf_ggx(wi, wo, ${coat_roughness});
    return ${kd} / BRDF_PI + base + vec3(coat, coat, coat);
""",
    }
)
"""Registry model name -> GLSL body of ``brdf(wi, wo)`` with ``${parameter}`` placeholders."""


def snippet(model: str | BRDFModel) -> str:
    """The snippet of `model`; `UnknownNameError` when the model has none yet."""
    m = get_model(model)
    try:
        return SNIPPETS[m.name]
    except KeyError:
        raise UnknownNameError(
            f"model {m.name!r} has no shader snippet (have {', '.join(SNIPPETS)})"
        ) from None


def const_name(parameter: str) -> str:
    """Shader constant of a parameter: ``kd`` -> ``BRDF_KD``."""
    return "BRDF_" + parameter.upper()


def format_float(x: float) -> str:
    """The shortest literal valid in GLSL and HLSL that round-trips the float32 value of x
    (`InvalidParameterError` when x is beyond float32's range)."""
    if not abs(float(x)) <= float(np.finfo(np.float32).max):
        raise InvalidParameterError(f"{x!r} is beyond float32's range: no shader constant holds it")
    text = str(np.float32(x))
    if "e" not in text and "." not in text:
        text += ".0"
    return text


def brdf_body(model: str | BRDFModel, names: Mapping[str, str]) -> str:
    """The body of `model`'s snippet with each ``${parameter}`` replaced by ``names[parameter]``."""
    return string.Template(snippet(model)).substitute(names)


def checked_params(model: str | BRDFModel, params: Mapping[str, object]) -> dict[str, np.ndarray]:
    """`model.validate(params)`: float64 arrays, RGB parameters of shape (3,)."""
    return get_model(model).validate(params)
