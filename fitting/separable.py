"""Each registry model written as  f_r = kd / pi + ks * lobe(shape; geometry).

kd and ks (RGB) enter linearly (GGX: kd, ks f0 and ks (1 - f0), see `fresnel`); the lobe depends on the shape parameters (exponent, or
roughness and f0) and on geometric terms that depend only on the directions. Those terms
are computed once per data set (`features`), so evaluating a lobe during a fit costs a few
flops per sample. The formulas mirror the model modules exactly (tests compare them with
`model.eval`); they are valid for directions strictly above the horizon, which is all a
fit ever sees.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import jax.numpy as jnp
import numpy as np

from brdf import COS_FLOOR, ggx_d, smith_visibility

Features = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class SeparableForm:
    """A model split into linear albedos and a nonlinear lobe.

    `features(wi, wo)` (numpy float64, directions above the horizon) returns the geometric
    terms; `lobe(shape, features)` returns the lobe (N,) that multiplies ks, for a mapping
    of the shape parameters. Lambert has no lobe (`shape_names` empty, `lobe` None).

    For compression the lobe also factors as  lobe = exp(log_scale) * core(shape, g), where
    the feature `log_scale` (None: a scale of 1) does not depend on the shape and `core`
    reads only the features named in `group_features`: samples sharing those features can
    be merged exactly (see `merge`).

    `fresnel` (GGX): the name of the feature w = (1 - wo.h)^5. The lobe is then the lobe
    without Fresnel, L, and ks F L = (ks f0) L + (ks (1 - f0)) w L: three linear columns per
    channel (a/pi, a L, a w L) with coefficients kd, p = ks f0, q = ks (1 - f0), all >= 0.
    Such forms have no `core` (three columns do not merge).

    `power_scale` (Phong, Blinn-Phong): the lobe is a power lobe, power_scale(n) x^n with
    n = `exponent` and the features log_x = log x, positive = x > 0 (0 where x <= 0). Its
    derivatives in n are those of x^n = exp(n log x), so the exact Newton search needs only
    moments of x^n (log x)^k per pass (`fitting.lobe_sums`).
    """

    model_name: str
    shape_names: tuple[str, ...]
    features: Callable[[np.ndarray, np.ndarray], dict[str, np.ndarray]]
    lobe: Callable[[Mapping[str, jnp.ndarray], Features], jnp.ndarray] | None
    core: Callable[[Mapping[str, jnp.ndarray], Features], jnp.ndarray] | None = None
    group_features: tuple[str, ...] = ()
    log_scale: str | None = None
    fresnel: str | None = None
    power_scale: Callable[[jnp.ndarray], jnp.ndarray] | None = None

    @property
    def n_columns(self) -> int:
        """Linear columns per channel: 1 (Lambert), 2 (kd, ks) or 3 (kd, ks f0, ks (1 - f0))."""
        if self.lobe is None:
            return 1
        return 3 if self.fresnel is not None else 2


def _safe_log_positive(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    positive = x > 0
    return np.log(np.where(positive, x, 1.0)), positive


def _power_lobe(log_x: jnp.ndarray, positive: jnp.ndarray, n: jnp.ndarray) -> jnp.ndarray:
    return jnp.where(positive, jnp.exp(n * log_x), 0.0)


def _no_features(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    return {}


def _phong_features(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    r_dot_wo = -wi[:, 0] * wo[:, 0] - wi[:, 1] * wo[:, 1] + wi[:, 2] * wo[:, 2]
    log_x, positive = _safe_log_positive(r_dot_wo)
    return {"log_x": log_x, "positive": positive}


def _phong_scale(n: jnp.ndarray) -> jnp.ndarray:
    return (n + 2.0) / (2.0 * jnp.pi)


def _phong_lobe(shape: Mapping[str, jnp.ndarray], f: Features) -> jnp.ndarray:
    n = shape["exponent"]
    return _phong_scale(n) * _power_lobe(f["log_x"], f["positive"], n)


def _half_terms(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos theta_h, wo . h) of the half vector h = (wi + wo) / |wi + wo| (+z where
    wi + wo = 0)."""
    h = wi + wo
    norm2 = np.einsum("ij,ij->i", h, h)
    ok = norm2 > 0
    inv_norm = np.where(ok, 1.0 / np.sqrt(np.where(ok, norm2, 1.0)), 0.0)
    cos_h = np.where(ok, h[:, 2] * inv_norm, 1.0)
    wo_h = np.where(ok, np.einsum("ij,ij->i", wo, h) * inv_norm, wo[:, 2])
    return cos_h, wo_h


def _blinn_features(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    h = wi + wo
    norm2 = np.einsum("ij,ij->i", h, h)
    cos_h = np.where(norm2 > 0, h[:, 2] / np.sqrt(np.where(norm2 > 0, norm2, 1.0)), 1.0)
    log_x, positive = _safe_log_positive(cos_h)
    return {"log_x": log_x, "positive": positive}


def _blinn_scale(n: jnp.ndarray) -> jnp.ndarray:
    return (n + 8.0) / (8.0 * jnp.pi)


def _blinn_lobe(shape: Mapping[str, jnp.ndarray], f: Features) -> jnp.ndarray:
    n = shape["exponent"]
    return _blinn_scale(n) * _power_lobe(f["log_x"], f["positive"], n)


def _torrance_features(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    cos_h, wo_h = _half_terms(wi, wo)
    cos_i = np.maximum(wi[:, 2], COS_FLOOR)
    cos_o = np.maximum(wo[:, 2], COS_FLOOR)
    wo_h = np.maximum(wo_h, COS_FLOOR)
    c = np.maximum(cos_h, 0.0)
    g = np.minimum(1.0, np.minimum(2.0 * c * cos_o / wo_h, 2.0 * c * cos_i / wo_h))
    cf = np.maximum(cos_h, COS_FLOOR)
    c2 = cf * cf
    # log of everything in D G / (4 cos_i cos_o) that does not depend on the roughness
    log_geometry = (
        np.log(np.maximum(g, 1e-300)) - np.log(4.0 * cos_i * cos_o) - np.log(np.pi) - 4 * np.log(cf)
    )
    return {
        "tan2": (1.0 - c2) / c2,
        "log_geometry": np.where((cos_h > 0) & (g > 0), log_geometry, -np.inf),
        "schlick": np.clip(1.0 - wo_h, 0.0, 1.0) ** 5,
    }


def _torrance_lobe(shape: Mapping[str, jnp.ndarray], f: Features) -> jnp.ndarray:
    m = shape["roughness"]
    f0 = shape["f0"]
    finite = jnp.isfinite(f["log_geometry"])
    log_geometry = jnp.where(finite, f["log_geometry"], 0.0)
    log_d = log_geometry - f["tan2"] / (m * m) - 2.0 * jnp.log(m)
    fresnel = f0 + (1.0 - f0) * f["schlick"]
    return jnp.where(finite, jnp.exp(log_d), 0.0) * fresnel


def _torrance_core(shape: Mapping[str, jnp.ndarray], f: Features) -> jnp.ndarray:
    m = shape["roughness"]
    f0 = shape["f0"]
    fresnel = f0 + (1.0 - f0) * f["schlick"]
    return jnp.exp(-f["tan2"] / (m * m) - 2.0 * jnp.log(m)) * fresnel


def _ggx_features(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    cos_h, wo_h = _half_terms(wi, wo)
    cf = np.maximum(cos_h, COS_FLOOR)
    c2 = cf * cf
    return {
        "tan2": np.where(cos_h > 0, (1.0 - c2) / c2, np.inf),
        "cos_i": np.maximum(wi[:, 2], COS_FLOOR),
        "cos_o": np.maximum(wo[:, 2], COS_FLOOR),
        "schlick": np.clip(1.0 - np.maximum(wo_h, COS_FLOOR), 0.0, 1.0) ** 5,
    }


def _ggx_lobe(shape: Mapping[str, jnp.ndarray], f: Features) -> jnp.ndarray:
    """D G2 / (4 cos_i cos_o) of `brdf.microfacet` (no Fresnel); 0 where theta_h >= 90 deg."""
    alpha = shape["roughness"]
    up = jnp.isfinite(f["tan2"])
    d = ggx_d(jnp.where(up, f["tan2"], 0.0), alpha)
    return jnp.where(up, d * smith_visibility(f["cos_i"], f["cos_o"], alpha), 0.0)


SEPARABLE_FORMS: Mapping[str, SeparableForm] = MappingProxyType(
    {
        "lambert": SeparableForm("lambert", (), _no_features, None),
        "phong": SeparableForm(
            "phong", ("exponent",), _phong_features, _phong_lobe, _phong_lobe,
            ("log_x", "positive"), power_scale=_phong_scale,
        ),
        "blinn-phong": SeparableForm(
            "blinn-phong", ("exponent",), _blinn_features, _blinn_lobe, _blinn_lobe,
            ("log_x", "positive"), power_scale=_blinn_scale,
        ),
        "torrance-sparrow": SeparableForm(
            "torrance-sparrow", ("roughness", "f0"), _torrance_features, _torrance_lobe,
            _torrance_core, ("tan2", "schlick"), "log_geometry",
        ),
        "ggx": SeparableForm(
            "ggx", ("roughness",), _ggx_features, _ggx_lobe, fresnel="schlick",
        ),
    }
)  # fmt: skip
"""Separable forms of the registry models, by model name."""
