"""Directional albedo a(wo) = integral of f_r(wi, wo) cos(theta_i) over wi, for ambient light.

Under a constant environment of radiance L the reflected radiance is L a(wo) (reciprocity), so
the exported programs light a constant environment with a table of a over cos(theta_o). The
integral is a product quadrature in spherical coordinates about the mirror direction of wo
(where every lobe of the registry peaks), with Gauss-Legendre panels in the angle alpha from
the mirror that are scaled to the lobe's half width, measured numerically, so that exponents
up to 1e6 and roughness down to 1e-4 are resolved. The diffuse part (kd / pi) integrates to kd
exactly and is added in closed form.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from brdf import get_model

ALBEDO_TABLE_SIZE = 33
"""Entries of the exported table, at cos(theta_o) = i / (size - 1)."""

_PHI_NODES = 96
_PANEL_NODES = 24


def _frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[2]) > 0.9 else np.array([0.0, 0.0, 1.0])
    t = np.cross(helper, axis)
    t /= np.linalg.norm(t)
    return t, np.cross(axis, t)


def _specular(model, params: Mapping[str, np.ndarray], wi: np.ndarray, wo: np.ndarray):
    """f_r minus the diffuse kd / pi, per unit (RGB) specular colour; float64 (N, 3)."""
    value = model.evaluate(params, wi, wo)
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    return np.where(above[..., None], value - _kd(params) / np.pi, 0.0)


def _kd(params: Mapping[str, np.ndarray]) -> np.ndarray:
    """The closed-form diffuse albedo kd (0 for a model without one, glTF: its whole f_r is
    integrated by the quadrature, whose panels reach the horizon)."""
    return np.asarray(params["kd"]) if "kd" in params else np.zeros(3)


def _lobe_half_width(model, params) -> float:
    """Angle from the mirror direction (normal view) where the lobe falls to half its peak."""
    alpha = np.geomspace(1e-6, np.pi / 2 - 1e-6, 400)
    wo = np.array([0.0, 0.0, 1.0])
    wi = np.stack([np.sin(alpha), np.zeros_like(alpha), np.cos(alpha)], axis=-1)
    lobe = _specular(model, params, wi, np.broadcast_to(wo, wi.shape)).sum(axis=-1)
    if lobe[0] <= 0:
        return np.pi / 4
    below = np.nonzero(lobe < 0.5 * lobe[0])[0]
    return float(alpha[below[0]]) if len(below) else np.pi / 4


def _alpha_nodes(width: float) -> tuple[np.ndarray, np.ndarray]:
    edges = [0.0] + [w for w in (width, 3 * width, 8 * width, 25 * width) if w < np.pi] + [np.pi]
    x, w = np.polynomial.legendre.leggauss(_PANEL_NODES)
    nodes, weights = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        nodes.append(0.5 * (b - a) * x + 0.5 * (b + a))
        weights.append(0.5 * (b - a) * w)
    return np.concatenate(nodes), np.concatenate(weights)


def directional_albedo(
    model_name: str, params: Mapping[str, object], cos_o: np.ndarray
) -> np.ndarray:
    """a(wo) for each cos(theta_o) in `cos_o` (isotropic models), RGB, shape (len(cos_o), 3)."""
    model = get_model(model_name)
    p = model.validate(params)
    cos_o = np.clip(np.asarray(cos_o, dtype=np.float64), 1e-4, 1.0)
    if set(model.parameter_names) == {"kd"}:
        return np.broadcast_to(p["kd"], (len(cos_o), 3)).copy()
    alpha, w_alpha = _alpha_nodes(_lobe_half_width(model, p))
    phi = (np.arange(_PHI_NODES) + 0.5) * (2 * np.pi / _PHI_NODES)
    a, ph = np.meshgrid(alpha, phi, indexing="ij")
    weight = (w_alpha[:, None] * np.sin(a) * (2 * np.pi / _PHI_NODES)).ravel()
    sin_o = np.sqrt(1.0 - cos_o * cos_o)
    wo = np.stack([sin_o, np.zeros_like(cos_o), cos_o], axis=-1)  # (K, 3)
    mirror = wo * np.array([-1.0, -1.0, 1.0])
    frames = [_frame(m) for m in mirror]
    t = np.stack([f[0] for f in frames])[:, None, :]
    b = np.stack([f[1] for f in frames])[:, None, :]
    sa, ca = np.sin(a).ravel()[None, :, None], np.cos(a).ravel()[None, :, None]
    cp, sp = np.cos(ph).ravel()[None, :, None], np.sin(ph).ravel()[None, :, None]
    wi = sa * (cp * t + sp * b) + ca * mirror[:, None, :]  # (K, N, 3)
    f = _specular(model, p, wi, np.broadcast_to(wo[:, None, :], wi.shape))
    lit = np.maximum(wi[..., 2], 0.0) * weight[None, :]
    return _kd(p)[None, :] + np.einsum("knc,kn->kc", f, lit)


def albedo_table(model_name: str, params: Mapping[str, object]) -> np.ndarray:
    """`directional_albedo` at cos(theta_o) = i / (ALBEDO_TABLE_SIZE - 1), shape (size, 3)."""
    return directional_albedo(model_name, params, np.linspace(0.0, 1.0, ALBEDO_TABLE_SIZE))
