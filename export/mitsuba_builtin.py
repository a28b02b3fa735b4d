"""The closest built-in Mitsuba BSDF of a fitted record: the candidate substitutions.

For ``ggx``, ``ggx-f82``, ``gltf``, ``gltf-clearcoat`` and ``ggx-two-lobe`` the file also
carries the closest *built-in* Mitsuba BSDF, which stock Mitsuba loads without the toolkit. It
is not exact, so
`builtin_candidates` lists the candidate substitutions and ``scenes.mitsuba.substitution`` renders
them against the plugin and keeps the one with the lower in-scene error:

- ``ggx`` -> ``roughconductor`` (``distribution`` ggx, ``alpha`` = roughness,
  ``sample_visible``), ``specular_reflectance`` carrying ks, a per-channel complex IOR whose
  normal-incidence reflectance is f0, blended with ``diffuse`` (kd) by ``blendbsdf`` when kd >
  0. The candidates differ in the IOR: ``schlick-fit`` (Gulbrandsen 2014's family
  n = g n_min + (1 - g) n_max, k from r = f0, with the edge tint g per channel chosen so the
  conductor Fresnel is closest to Schlick's over angle, cosine-weighted) and ``k-only``
  (eta = 1, k = 2 sqrt(f0 / (1 - f0))). What differs either way: Mitsuba's separable Smith
  G1 G1 instead of the height-correlated G2 and the conductor Fresnel instead of Schlick's.
- ``ggx-f82`` -> as ``ggx``; candidates ``f82-fit`` (Gulbrandsen's family for r = f0 with
  the edge tint g per channel chosen so the conductor Fresnel is closest to the F82-tint
  curve of f0 and f82, cosine-weighted: a real conductor's Fresnel dips before grazing as
  the F82 tint does) and ``k-only``.
- ``gltf`` -> ``principled`` (base_color, metallic, roughness; Mitsuba's alpha is also
  roughness^2; ``specular`` 0.5, i.e. eta 1.5 and F0 0.04). Its diffuse is Burley's (with
  retro-reflection) weighted by (1 - metallic), not glTF's (1 - F) c / pi, and its dielectric
  Fresnel is exact, not Schlick's. The other candidate, ``plastic+conductor``, blends
  ``roughplastic`` (ggx, int_ior 1.5, diffuse_reflectance = base_color) and ``roughconductor``
  (f0 = base_color, as for ggx) with weight = metallic.
- ``ggx-two-lobe`` -> the ``ggx`` substitution plus the coat as a second ``roughconductor``
  (alpha = coat_roughness, F0 0.04), three terms in nested ``blendbsdf``.
- ``gltf-clearcoat`` -> ``principled`` with its own coat: ``clearcoat`` = min(1, 4 clearcoat)
  (principled scales its coat by 1/4) and ``clearcoat_gloss`` from GTR1's alpha =
  lerp(0.1, 0.001, gloss) = clearcoat_roughness^2 (clamped to [0.001, 0.1]); GTR1's long
  tail is not GGX's, so the other candidate, ``principled+ggx-coat``, blends principled
  without a coat with a GGX ``roughconductor`` coat (F0 0.04; see `_gltf_clearcoat`).

A blend of terms with reflectances r_i (max over RGB m_i) uses weights m_i / T, T = sum m_i,
and reflectances r_i T / m_i, all <= 1 when T <= 1. A fit with T > 1 (fitted ggx often has a
ks slightly above 1, e.g. gold's blue 1.05) keeps every smaller term <= 1 and writes the
largest one's reflectance, above 1 like the fit's own, as an unbounded ``srgb`` spectrum
(``<texture type="srgb">`` with ``unbounded`` true; plain ``rgb`` reflectances above 1 are
refused by Mitsuba); when the smaller terms alone reach 1 there is no built-in and the file
says why.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf import InvalidParameterError, get_model

DIELECTRIC_ETA = 1.5
DIELECTRIC_F0 = 0.04
F0_CEILING = 1.0 - 1e-4
"""f0 = 1 needs k = infinity; it is written as this f0 (k = 200)."""
GTR1_ALPHA_RANGE = (0.001, 0.1)
"""Principled's clear-coat GTR1 alpha = lerp(0.1, 0.001, clearcoat_gloss)."""


# --- Fresnel: Schlick against the exact conductor ----------------------------------------------


def conductor_fresnel(cos_theta, eta, k) -> np.ndarray:
    """Unpolarised Fresnel reflectance of a conductor of complex IOR eta + i k (numpy; the
    formula of Mitsuba's ``fresnel_conductor``). Broadcasts `cos_theta` against eta, k."""
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)
    eta, k = np.asarray(eta, dtype=np.float64), np.asarray(k, dtype=np.float64)
    cos2 = c * c
    sin2 = 1.0 - cos2
    eta2, k2 = eta * eta, k * k
    t0 = eta2 - k2 - sin2
    a2pb2 = np.sqrt(t0 * t0 + 4.0 * eta2 * k2)
    a = np.sqrt(np.maximum(0.5 * (a2pb2 + t0), 0.0))
    t1 = a2pb2 + cos2
    t2 = 2.0 * c * a
    rs = (t1 - t2) / (t1 + t2)
    t3 = cos2 * a2pb2 + sin2 * sin2
    t4 = t2 * sin2
    rp = rs * (t3 - t4) / (t3 + t4)
    return 0.5 * (rp + rs)


def schlick_fresnel(cos_theta, f0) -> np.ndarray:
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)
    return f0 + (1.0 - f0) * (1.0 - c) ** 5


def gulbrandsen_ior(f0, edge_tint) -> tuple[np.ndarray, np.ndarray]:
    """(eta, k) with normal-incidence reflectance `f0` (Gulbrandsen 2014, JCGT 3(4)):
    n = g (1 - r)/(1 + r) + (1 - g)(1 + sqrt r)/(1 - sqrt r), k^2 = (r (n+1)^2 - (n-1)^2)/(1 - r)."""
    r = np.clip(np.asarray(f0, dtype=np.float64), 0.0, F0_CEILING)
    g = np.asarray(edge_tint, dtype=np.float64)
    sqrt_r = np.sqrt(r)
    n = g * (1.0 - r) / (1.0 + r) + (1.0 - g) * (1.0 + sqrt_r) / (1.0 - sqrt_r)
    k2 = (r * (n + 1.0) ** 2 - (n - 1.0) ** 2) / (1.0 - r)
    return n, np.sqrt(np.maximum(k2, 0.0))


def k_only_ior(f0) -> tuple[np.ndarray, np.ndarray]:
    """(eta, k) = (1, 2 sqrt(f0 / (1 - f0))): R(0) = k^2 / (4 + k^2) = f0."""
    r = np.clip(np.asarray(f0, dtype=np.float64), 0.0, F0_CEILING)
    return np.ones_like(r), 2.0 * np.sqrt(r / (1.0 - r))


_ANGLES = np.linspace(0.0, 0.5 * math.pi, 181)[:-1]
_WEIGHTS = np.sin(_ANGLES) * np.cos(_ANGLES)


def fresnel_mismatch(f0, eta, k, target=None) -> np.ndarray:
    """Cosine-weighted RMS difference over the incidence angle between the conductor
    Fresnel of (eta, k) and Schlick's with `f0` (or the curve `target`, one value per angle
    of `_ANGLES` and channel), per channel."""
    cos = np.cos(_ANGLES)[:, None]
    f0 = np.atleast_1d(np.asarray(f0, dtype=np.float64))
    reference = schlick_fresnel(cos, f0) if target is None else np.reshape(target, (-1, f0.size))
    d = conductor_fresnel(cos, np.atleast_1d(eta), np.atleast_1d(k)) - reference
    w = _WEIGHTS[:, None] / _WEIGHTS.sum()
    return np.sqrt(np.sum(w * d * d, axis=0))


def f82_curve(f0, f82) -> np.ndarray:
    """The F82-tint Fresnel of `brdf.ggx_f82` at the angles `_ANGLES`, (angles, channels)."""
    from brdf import f82_fresnel

    f0 = np.atleast_1d(np.asarray(f0, dtype=np.float64))
    f82 = np.broadcast_to(np.asarray(f82, dtype=np.float64), f0.shape)
    return np.asarray(f82_fresnel(f0, f82, np.cos(_ANGLES)), dtype=np.float64)


def schlick_fit_ior(f0, f82=None) -> tuple[np.ndarray, np.ndarray]:
    """Per channel, the (eta, k) of Gulbrandsen's family for r = f0 whose Fresnel curve is
    closest to Schlick's (or, given `f82`, to the F82-tint curve of f0 and f82)
    (`fresnel_mismatch`), by a grid over the edge tint g in [0, 1] and a golden-section
    refinement."""
    f0 = np.atleast_1d(np.asarray(f0, dtype=np.float64))
    targets = [None] * f0.size if f82 is None else list(f82_curve(f0, f82).T)
    tints = []
    for r, target in zip(f0, targets, strict=True):

        def error(g, r=r, target=target):
            return float(fresnel_mismatch(r, *gulbrandsen_ior(r, g), target)[0])

        grid = np.linspace(0.0, 1.0, 41)
        i = int(np.argmin([error(g) for g in grid]))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        ratio = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(40):
            a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
            lo, hi = (lo, b) if error(a) <= error(b) else (a, hi)
        tints.append(0.5 * (lo + hi))
    return gulbrandsen_ior(f0, np.array(tints))


IOR_RULES = {"schlick-fit": schlick_fit_ior, "k-only": k_only_ior}
"""Complex-IOR rules of the roughconductor candidates, in the order they are tried."""


# --- Built-in candidates -------------------------------------------------------------------------


@dataclass(frozen=True)
class BuiltinCandidate:
    """A built-in Mitsuba BSDF standing in for a record: its `label` (candidate name, e.g.
    ``schlick-fit``), `name` (the plugins it uses, e.g. ``roughconductor+diffuse``), the
    Mitsuba `bsdf` dict (plain data, ``{"type": "rgb", "value": [...]}`` for colours) and a
    one-line `mapping` of the parameters."""

    label: str
    name: str
    bsdf: Mapping = field(repr=False)
    mapping: str = ""


def _rgb(values) -> dict:
    return {"type": "rgb", "value": [float(v) for v in np.broadcast_to(values, (3,))]}


def _conductor(alpha: float, f0, reflectance, rule: str, f82=None) -> dict:
    f0 = np.broadcast_to(np.asarray(f0, dtype=np.float64), (3,))
    eta, k = schlick_fit_ior(f0, f82) if rule == "f82-fit" else IOR_RULES[rule](f0)
    bsdf = {
        "type": "roughconductor",
        "distribution": "ggx",
        "alpha": float(alpha),
        "sample_visible": True,
        "eta": _rgb(eta),
        "k": _rgb(k),
    }
    if not np.allclose(reflectance, 1.0, rtol=0.0, atol=1e-12):
        bsdf["specular_reflectance"] = _reflectance(reflectance)
    return bsdf


def _reflectance(values) -> dict:
    """An ``rgb`` reflectance, or an unbounded ``srgb`` one where a channel exceeds 1."""
    rgb = _rgb(values)
    if max(rgb["value"]) <= 1.0:
        return rgb
    return {"type": "srgb", "color": rgb["value"], "unbounded": True}


def _additive_blend(terms: Sequence[tuple[np.ndarray, object]]) -> dict | str:
    """Nested ``blendbsdf`` of the sum of `terms`, each (RGB reflectance r_i, make(scaled r)
    -> BSDF dict); zero terms dropped. A str (the reason) when it cannot be expressed.

    With m_i = max(r_i) and T = sum m_i <= 1: weights m_i / T and reflectances r_i T / m_i,
    all <= 1. With T > 1 (a fit whose ks exceeds 1): every term but the largest gets weight
    m_i (reflectance <= 1) and the largest the rest, its reflectance above 1 written as an
    unbounded ``srgb`` spectrum; impossible when the others alone reach 1.
    """
    terms = [(np.asarray(r, dtype=np.float64), make) for r, make in terms if np.max(r) > 0.0]
    if not terms:  # black
        return {"type": "diffuse", "reflectance": _rgb(0.0)}
    maxima = [float(np.max(r)) for r, _ in terms]
    total = sum(maxima)
    if total <= 1.0:
        weights = [m / total for m in maxima]
    else:
        largest = int(np.argmax(maxima))
        rest = total - maxima[largest]
        if rest >= 1.0:
            return (
                f"the terms' reflectances sum to {total:.4g} > 1 (max over RGB) and the "
                f"smaller ones alone to {rest:.4g} >= 1, which no blendbsdf expresses"
            )
        weights = list(maxima)
        weights[largest] = 1.0 - rest
    dicts = [make(r / w) for (r, make), w in zip(terms, weights, strict=True)]
    # folded from the right: blend(weight = mass / (mass + w_j), a = term j, b = the rest)
    bsdf, mass = dicts[-1], weights[-1]
    for d, w in zip(reversed(dicts[:-1]), reversed(weights[:-1]), strict=True):
        bsdf = {"type": "blendbsdf", "weight": mass / (mass + w), "a": d, "b": bsdf}
        mass += w
    return bsdf


def _unbounded(bsdf: Mapping) -> bool:
    return any(
        isinstance(v, Mapping) and (v.get("unbounded") or _unbounded(v)) for v in bsdf.values()
    )


def _ggx_terms(p: Mapping, rule: str) -> list:
    kd, ks = np.asarray(p["kd"]), np.asarray(p["ks"])
    return [
        (kd, lambda r: {"type": "diffuse", "reflectance": _reflectance(r)}),
        (ks, lambda r: _conductor(p["roughness"], p["f0"], r, rule, p.get("f82"))),
    ]


def _candidate(label: str, bsdf: Mapping, mapping: str) -> BuiltinCandidate:
    if _unbounded(bsdf):
        mapping += "; a reflectance above 1 (the fit's) as an unbounded srgb spectrum"
    return BuiltinCandidate(label, "+".join(_plugins(bsdf)), bsdf, mapping)


def _ggx(p: Mapping) -> list[BuiltinCandidate] | str:
    out = []
    for rule in IOR_RULES:
        bsdf = _additive_blend(_ggx_terms(p, rule))
        if isinstance(bsdf, str):
            return bsdf
        out.append(_candidate(rule, bsdf, f"alpha = roughness, IOR {rule} of f0"))
    return out


def _ggx_f82(p: Mapping) -> list[BuiltinCandidate] | str:
    out = []
    for rule in ("f82-fit", "k-only"):
        bsdf = _additive_blend(_ggx_terms(p, rule))
        if isinstance(bsdf, str):
            return bsdf
        what = "closest to the F82-tint curve of f0, f82" if rule == "f82-fit" else "k-only of f0"
        out.append(_candidate(rule, bsdf, f"alpha = roughness, IOR {what}"))
    return out


def _ggx_two_lobe(p: Mapping) -> list[BuiltinCandidate] | str:
    out = []
    for rule in IOR_RULES:
        coat = (
            np.full(3, float(p["coat"])),
            lambda r, rule=rule: _conductor(p["coat_roughness"], DIELECTRIC_F0, r, rule),
        )
        bsdf = _additive_blend([*_ggx_terms(p, rule), coat])
        if isinstance(bsdf, str):
            return bsdf
        out.append(_candidate(rule, bsdf, f"alphas = roughnesses, coat F0 0.04, IOR {rule}"))
    return out


def principled_dict(params: Mapping[str, object]) -> dict:
    """The ``principled`` dict of glTF metallic-roughness parameters (plain mapping:
    base_color, metallic, roughness, and optional clearcoat, clearcoat_roughness)."""
    bsdf = {
        "type": "principled",
        "base_color": _rgb(params["base_color"]),
        "metallic": float(params["metallic"]),
        "roughness": float(params["roughness"]),
        "specular": 0.5,  # eta = 2 / (1 - sqrt(0.08 * 0.5)) - 1 = 1.5, F0 0.04
    }
    clearcoat = float(params.get("clearcoat", 0.0))
    if clearcoat < 0.0 or not math.isfinite(clearcoat):
        raise InvalidParameterError(f"clearcoat must be finite and >= 0, got {clearcoat}")
    if clearcoat > 0.0:
        coat_roughness = float(params.get("clearcoat_roughness", 0.0))
        if not 0.0 <= coat_roughness <= 1.0:
            raise InvalidParameterError(
                f"clearcoat_roughness must be in [0, 1], got {coat_roughness}"
            )
        lo, hi = GTR1_ALPHA_RANGE
        alpha = min(max(coat_roughness**2, lo), hi)
        bsdf["clearcoat"] = min(1.0, 4.0 * clearcoat)
        bsdf["clearcoat_gloss"] = (hi - alpha) / (hi - lo)
    return bsdf


def _gltf(p: Mapping) -> list[BuiltinCandidate]:
    alpha = max(float(p["roughness"]) ** 2, 1e-4)
    base = np.asarray(p["base_color"], dtype=np.float64)
    metallic = float(p["metallic"])
    plastic = {
        "type": "roughplastic",
        "distribution": "ggx",
        "alpha": alpha,
        "int_ior": DIELECTRIC_ETA,
        "ext_ior": 1.0,
        "diffuse_reflectance": _rgb(base),
        "nonlinear": False,
    }
    metal = _conductor(alpha, base, 1.0, "schlick-fit")
    if metallic <= 0.0:
        blend = plastic
    elif metallic >= 1.0:
        blend = metal
    else:
        blend = {"type": "blendbsdf", "weight": metallic, "a": plastic, "b": metal}
    principled = BuiltinCandidate(
        "principled", "principled", principled_dict(p), "specular 0.5 (eta 1.5, F0 0.04)"
    )
    return [
        principled,
        BuiltinCandidate(
            "plastic+conductor",
            "+".join(_plugins(blend)),
            blend,
            "weight = metallic, alpha = roughness^2, conductor f0 = base_color",
        ),
    ]


def _gltf_clearcoat(p: Mapping) -> list[BuiltinCandidate]:
    """principled with its own coat (GTR1, Smith alpha 0.25), and principled without a coat
    blended with a GGX coat: roughconductor (alpha_c = clearcoat_roughness^2, F0 0.04) of
    weight w = 0.04 clearcoat and reflectance clearcoat / w (unbounded), so the coat adds
    clearcoat F D G and the base is darkened by 1 - 0.04 clearcoat, the specification's
    1 - clearcoat F_c at normal incidence."""
    coated = BuiltinCandidate(
        "principled", "principled", principled_dict(p),
        "specular 0.5 (eta 1.5, F0 0.04); clearcoat = 4 clearcoat, GTR1 gloss of alpha_c",
    )  # fmt: skip
    clearcoat = float(p["clearcoat"])
    if clearcoat <= 0.0:
        return [coated]
    base = principled_dict({k: p[k] for k in ("base_color", "metallic", "roughness")})
    weight = DIELECTRIC_F0 * clearcoat
    alpha_c = max(float(p["clearcoat_roughness"]) ** 2, 1e-4)
    coat = _conductor(alpha_c, DIELECTRIC_F0, np.full(3, clearcoat / weight), "schlick-fit")
    blend = {"type": "blendbsdf", "weight": weight, "a": base, "b": coat}
    return [
        coated,
        _candidate(
            "principled+ggx-coat",
            blend,
            "principled (no coat) and a roughconductor coat (alpha_c = clearcoat_roughness^2, "
            "F0 0.04), blend weight 0.04 clearcoat",
        ),
    ]


def _plugins(bsdf: Mapping) -> list[str]:
    """The built-in plugins a (blended) dict uses, ``diffuse`` last."""
    if bsdf["type"] != "blendbsdf":
        return [bsdf["type"]]
    names = dict.fromkeys([*_plugins(bsdf["a"]), *_plugins(bsdf["b"])])
    return sorted(names, key=lambda name: name == "diffuse")


_BUILDERS = {
    "ggx": _ggx, "ggx-f82": _ggx_f82, "gltf": _gltf, "ggx-two-lobe": _ggx_two_lobe,
    "gltf-clearcoat": _gltf_clearcoat,
}  # fmt: skip
"""Model name -> candidate builder."""


def builtin_candidates(
    model_name: str, params: Mapping[str, object]
) -> tuple[list[BuiltinCandidate], str]:
    """(candidates, reason): the built-in substitutions of a record, the default first, and
    when there are none, why (empty for a model with an exact or no built-in element)."""
    model = get_model(model_name)
    checked = model.validate(params)
    builder = _BUILDERS.get(model.name)
    if builder is None:
        return [], ""
    found = builder(checked)
    if isinstance(found, str):
        return [], found
    return found, ""
