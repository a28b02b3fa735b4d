"""Each registry model split into linear coefficients and a nonlinear shape.

The classic models are  f_r = kd / pi + ks * lobe(shape; geometry): kd and ks (RGB) enter
linearly, the lobe depends on the shape parameters (exponent, or roughness and f0). The
GGX models engines use are general linear forms, f_r = sum_j x_j E_j(shape) + O(shape)
with bounded coefficients x (`fitting.column_forms`). Both read geometric terms that
depend only on the directions, computed once per data set (`features`), so evaluating a
lobe during a fit costs a few flops per sample. The formulas mirror the model modules
exactly (tests compare them with `model.eval`); they are valid for directions strictly
above the horizon, which is all a fit ever sees.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import jax.numpy as jnp
import numpy as np

from brdf import COS_FLOOR

from . import column_forms as cf
from .box_qp import Layout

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

    Column forms (the GGX models, `fitting.column_forms`; `lobe` None): `columns(shape,
    features)` returns the grey columns E_j (N,) of f_r = sum_j x_j E_j + O, the offset O
    last where `has_offset`; `layout` states the coefficients x (RGB or grey, their bounds),
    `to_params` maps the coefficients (one (3,) array each) to the public parameters and
    `from_params` back. `symmetric`: the columns are symmetric in (cos_i, cos_o), so
    reciprocal cells of the MERL grid merge. The columns take plain shape values or
    `fitting.jets.Jet`s (their derivatives in the searched variables).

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
    power_scale: Callable[[jnp.ndarray], jnp.ndarray] | None = None
    columns: Callable[[Mapping[str, jnp.ndarray], Features], tuple] | None = None
    layout: Layout | None = None
    has_offset: bool = False
    to_params: Callable[[tuple], dict] | None = None
    from_params: Callable[[Mapping], tuple] | None = None
    symmetric: bool = False

    @property
    def is_columns(self) -> bool:
        """A general linear form (`columns`), not kd/pi + ks lobe."""
        return self.columns is not None

    @property
    def n_columns(self) -> int:
        """A column form's columns, the offset included."""
        return self.layout.k + (1 if self.has_offset else 0)


def _safe_log_positive(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    positive = x > 0
    return np.log(np.where(positive, x, 1.0)), positive


def _power_lobe(log_x: jnp.ndarray, positive: jnp.ndarray, n: jnp.ndarray) -> jnp.ndarray:
    return jnp.where(positive, jnp.exp(n * log_x), 0.0)


def _ggx_f82_features(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    _, wo_h = _half_terms(wi, wo)
    mu = np.clip(np.maximum(wo_h, COS_FLOOR), 0.0, 1.0)
    return {**_ggx_features(wi, wo), "f82": cf.f82_weight(mu)}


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
            "ggx", ("roughness",), _ggx_features, None, columns=cf.ggx_columns,
            layout=cf.ALBEDOS, to_params=cf.ggx_params, from_params=cf.split_coefficients, symmetric=True,
        ),
        "ggx-f82": SeparableForm(
            "ggx-f82", ("roughness",), _ggx_f82_features, None, columns=cf.ggx_f82_columns,
            layout=cf.ALBEDOS_AND_TINT, to_params=cf.ggx_f82_params,
            from_params=cf.ggx_f82_coefficients, symmetric=True,
        ),
        "gltf": SeparableForm(
            "gltf", ("metallic", "roughness"), _ggx_features, None, columns=cf.gltf_columns,
            layout=cf.BASE_COLOR, has_offset=True, to_params=cf.base_color_params, from_params=cf.base_color_coefficients,
            symmetric=True,
        ),
        "gltf-clearcoat": SeparableForm(
            "gltf-clearcoat", ("metallic", "roughness", "clearcoat", "clearcoat_roughness"),
            _ggx_features, None, columns=cf.gltf_clearcoat_columns, layout=cf.BASE_COLOR,
            has_offset=True, to_params=cf.base_color_params, from_params=cf.base_color_coefficients,
        ),
        "ggx-two-lobe": SeparableForm(
            "ggx-two-lobe", ("roughness", "coat_roughness"), _ggx_features, None,
            columns=cf.ggx_two_lobe_columns, layout=cf.ALBEDOS_AND_COAT,
            to_params=cf.ggx_two_lobe_params, from_params=cf.ggx_two_lobe_coefficients,
            symmetric=True,
        ),
    }
)  # fmt: skip
"""Separable forms of the registry models, by model name."""
