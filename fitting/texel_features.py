"""The separable forms' geometric features in JAX, and per-texel normals.

`fitting.separable.SEPARABLE_FORMS[m].features` computes each sample's geometric terms in
numpy, once per data set. A per-texel fit with `--normals` moves the shading frame with the
searched normal, so the same terms are needed as differentiable functions of the directions:
`features(model, wi, wo)` returns exactly what the numpy form returns (same names, same
floors; tests compare them), written with jnp so that derivatives in the normal exist
(every branch a `jnp.where` discards is finite, so no NaN leaks into a gradient).

`normal_of(slopes)` is the unit normal (-s_x, -s_y, 1) / |.| of two unconstrained slopes,
and `to_normal_frame` expresses local directions in the frame of a normal n (Mitsuba's
``normalmap``: s' = normalize(e_x - n n_x), t' = n x s'); the isotropic models read only
rotation-invariant terms, so the choice of s' does not matter.
"""

from __future__ import annotations

import jax.numpy as jnp

from brdf import COS_FLOOR

from .column_forms import f82_weight

GGX_FAMILY = ("ggx", "gltf", "gltf-clearcoat", "ggx-two-lobe", "ggx-f82")


def _safe_log_positive(x):
    positive = x > 0
    return jnp.log(jnp.where(positive, x, 1.0)), positive


def _half(wi, wo):
    """(cos theta_h, wo . h) of h = normalize(wi + wo), (+z, wo_z) where wi + wo = 0."""
    h = wi + wo
    norm2 = jnp.sum(h * h, axis=-1)
    ok = norm2 > 0
    inv = jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, norm2, 1.0)), 0.0)
    cos_h = jnp.where(ok, h[..., 2] * inv, 1.0)
    wo_h = jnp.where(ok, jnp.sum(wo * h, axis=-1) * inv, wo[..., 2])
    return cos_h, wo_h


def features(model: str, wi, wo) -> dict:
    """The features of `fitting.separable.SEPARABLE_FORMS[model]` (jnp, (..., 3) inputs)."""
    if model == "lambert":
        return {}
    if model == "phong":
        r_dot_wo = -wi[..., 0] * wo[..., 0] - wi[..., 1] * wo[..., 1] + wi[..., 2] * wo[..., 2]
        log_x, positive = _safe_log_positive(r_dot_wo)
        return {"log_x": log_x, "positive": positive}
    cos_h, wo_h = _half(wi, wo)
    if model == "blinn-phong":
        log_x, positive = _safe_log_positive(cos_h)
        return {"log_x": log_x, "positive": positive}
    cf = jnp.maximum(cos_h, COS_FLOOR)
    c2 = cf * cf
    tan2 = (1.0 - c2) / c2
    cos_i = jnp.maximum(wi[..., 2], COS_FLOOR)
    cos_o = jnp.maximum(wo[..., 2], COS_FLOOR)
    if model == "torrance-sparrow":
        wo_hf = jnp.maximum(wo_h, COS_FLOOR)
        c = jnp.maximum(cos_h, 0.0)
        g = jnp.minimum(1.0, jnp.minimum(2.0 * c * cos_o / wo_hf, 2.0 * c * cos_i / wo_hf))
        log_geometry = (
            jnp.log(jnp.maximum(g, 1e-300)) - jnp.log(4.0 * cos_i * cos_o) - jnp.log(jnp.pi)
            - 4 * jnp.log(cf)
        )  # fmt: skip
        return {
            "tan2": tan2,
            "log_geometry": jnp.where((cos_h > 0) & (g > 0), log_geometry, -jnp.inf),
            "schlick": jnp.clip(1.0 - wo_hf, 0.0, 1.0) ** 5,
        }
    if model in GGX_FAMILY:
        out = {
            "tan2": jnp.where(cos_h > 0, tan2, jnp.inf),
            "cos_i": cos_i,
            "cos_o": cos_o,
            "schlick": jnp.clip(1.0 - jnp.maximum(wo_h, COS_FLOOR), 0.0, 1.0) ** 5,
        }
        if model == "ggx-f82":
            out["f82"] = f82_weight(jnp.clip(jnp.maximum(wo_h, COS_FLOOR), 0.0, 1.0))
        return out
    raise KeyError(f"no JAX features for model {model!r}")


def normal_of(slopes):
    """Unit normal (-s_x, -s_y, 1) / |.| of slopes (..., 2)."""
    n = jnp.concatenate([-slopes, jnp.ones_like(slopes[..., :1])], axis=-1)
    return n / jnp.linalg.norm(n, axis=-1, keepdims=True)


def slopes_of(normal):
    """The slopes of unit normals (..., 3) with n_z > 0 (`normal_of`'s inverse)."""
    z = jnp.maximum(normal[..., 2:3], 1e-6)
    return -normal[..., :2] / z


def to_normal_frame(n, w):
    """Directions w (..., 3) of the local frame in the frame of the unit normal n (3,)."""
    s = jnp.array([1.0, 0.0, 0.0], dtype=n.dtype) - n * n[0]
    s = s / jnp.sqrt(jnp.maximum(jnp.sum(s * s), 1e-30))
    t = jnp.cross(n, s)
    return jnp.stack([w @ s, w @ t, w @ n], axis=-1)
