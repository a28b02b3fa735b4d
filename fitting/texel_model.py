"""One texel's projected loss, its derivatives and its standard errors (`fitting.texels`).

A texel's data `d`: its samples' local directions wi, wo (S, 3), targets y (S, 3) = the
model's f_r(wi, wo) cos(theta_i), weights a (S,) (0: padding), and ``energy`` = sum a^2 |y|^2.
With b = a cos(theta_i) (0 below either horizon) the columns of f_r are weighted b E_j, and the
loss of the linear coefficients x at a shape is sum_s |a_s y_s - sum_j x_j b_s E_j|^2
(`TexelForm`). Its projected value comes from the sums S of `fitting.column_sums`'s layout
(the Gram matrix of the weighted columns and their products with a y) through the exact
bounded solution (`fitting.box_qp`).

Derivatives in the searched variables z (the shape u through its sine maps, then two
normal slopes with normals): for column forms with fixed directions, S and its derivatives
in u from one pass of `fitting.jets` (`fitting.column_sums.column_sums`, the engine's pass);
otherwise by forward differentiation of S (the classic lobes, and every model when the
normal moves the directions). Either way the loss's derivatives in S are the bounded
solution's (`fitting.column_sums.sums_loss_derivatives`), chained with S's.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from brdf.registry import get_model

from . import box_qp
from .box_qp import spd_solve
from .column_sums import column_sums, sum_layout, sums_loss_derivatives, unpack_sums
from .problem import Problem
from .separable import SEPARABLE_FORMS
from .solvers import SolverConfig
from .texel_algebra import inverse_diagonal_eigh
from .texel_features import features, normal_of, slopes_of, to_normal_frame
from .transforms import model_transforms

CLASSIC = box_qp.Layout((True, True), (math.inf, math.inf))
"""kd, ks of a classic lobe as the columns (1/pi, lobe): RGB, >= 0 (the problem
`fitting.nnls.nnls2` solves, here by `fitting.box_qp` like a column form's)."""
DIFFUSE = box_qp.Layout((True,), (math.inf,))


@dataclass(frozen=True)
class TexelForm:
    """A registry model as the per-texel fit uses it: its shape, its columns E_j (a classic
    lobe as the two columns 1/pi and the lobe) and their bounded coefficients."""

    model: str
    shape_names: tuple[str, ...]

    @property
    def form(self):
        return SEPARABLE_FORMS[self.model]

    @property
    def transforms(self):
        return model_transforms(get_model(self.model))

    @property
    def layout(self) -> box_qp.Layout:
        form = self.form
        if form.is_columns:
            return form.layout
        return DIFFUSE if form.lobe is None else CLASSIC

    @property
    def has_offset(self) -> bool:
        return self.form.has_offset

    @property
    def n_columns(self) -> int:
        return self.layout.k + (1 if self.has_offset else 0)

    @property
    def problem(self) -> Problem:
        """The engine's description of the column form (its pass reads it)."""
        return Problem(get_model(self.model), "ngan", SolverConfig(), 1, True)

    def columns(self, shape: dict, f: dict, like) -> tuple:
        form = self.form
        if form.is_columns:
            return tuple(form.columns(shape, f))
        diffuse = jnp.full_like(like, 1.0 / jnp.pi)
        return (diffuse,) if form.lobe is None else (diffuse, form.lobe(shape, f))

    def to_params(self, y, t) -> dict:
        coefficients = self.layout.coefficients(y, t)
        form = self.form
        if form.is_columns:
            return dict(form.to_params(coefficients))
        names = ("kd",) if form.lobe is None else ("kd", "ks")
        return dict(zip(names, coefficients, strict=True))

    def shape(self, z) -> dict:
        transforms = self.transforms
        return {name: transforms[name].to_physical(z[k]) for k, name in enumerate(self.shape_names)}


@functools.cache
def texel_form(model: str) -> TexelForm:
    name = get_model(model).name
    return TexelForm(name, SEPARABLE_FORMS[name].shape_names)


def min_samples(model: str, normals: bool = False) -> int:
    """The unknowns per channel of `model` (linear + shape, + 2 slopes with normals)."""
    tf = texel_form(model)
    return tf.layout.k + len(tf.shape_names) + (2 if normals else 0)


def frame(normals: bool, slopes, wi, wo):
    """(wi, wo) in the frame of the normal of `slopes` (unchanged without normals)."""
    if not normals:
        return wi, wo
    n = normal_of(slopes)
    return to_normal_frame(n, wi), to_normal_frame(n, wo)


def weights(wi, wo, a):
    """b = a cos(theta_i), 0 where either direction is at or below the horizon."""
    return jnp.where((wi[:, 2] > 0) & (wo[:, 2] > 0), a * wi[:, 2], 0.0)


def prepare(tf: TexelForm, normals: bool, d: dict) -> dict:
    """The texel's data with its energy and, for fixed directions, b and the features."""
    d = {**d, "energy": jnp.sum((d["a"][:, None] * d["y"]) ** 2)}
    if not normals:
        d["b"] = weights(d["wi"], d["wo"], d["a"])
        d["features"] = features(tf.model, d["wi"], d["wo"])
    return d


def sums(tf: TexelForm, normals: bool, z, d):
    """The flat sums S of one texel at z (shape u, then the slopes)."""
    p = len(tf.shape_names)
    if normals:
        wi, wo = frame(normals, z[p:], d["wi"], d["wo"])
        b, f = weights(wi, wo, d["a"]), features(tf.model, wi, wo)
    else:
        b, f = d["b"], d["features"]
    columns = jnp.stack(tf.columns(tf.shape(z), f, b)) * b
    ay = d["a"][:, None] * d["y"]
    pairs, _ = sum_layout(tf.n_columns)
    gram = jnp.stack([jnp.sum(columns[j] * columns[k]) for j, k in pairs])
    return jnp.concatenate([gram, (ay.T @ columns.T).reshape(-1)])


def blocks(tf: TexelForm, s):
    gram, h = unpack_sums(s, tf.n_columns)
    return box_qp.blocks(tf.layout, gram, h, tf.has_offset)


def value(tf: TexelForm, normals: bool, z, d):
    """(L(z), y, t): the projected loss of one texel and its linear solution."""
    loss, y, t = box_qp.profile(tf.layout, blocks(tf, sums(tf, normals, z, d)))
    return loss + d["energy"], y, t


def derivatives(tf: TexelForm, normals: bool, z, d):
    """(L, dL/dz, d2L/dz2) at z (see the module docstring)."""
    if tf.form.is_columns and not normals:
        data = {"s2": d["b"], "ya": (d["a"][:, None] * d["y"]).T, "features": d["features"]}
        s, s_z, s_zz = column_sums(tf.problem, tf.transforms, data, 2)(z)
        loss, f_s, f_ss, _ = sums_loss_derivatives(tf.problem, s)
    else:

        def first(x):
            j = jax.jacfwd(lambda q: sums(tf, normals, q, d))(x)
            return j, (j, sums(tf, normals, x, d))

        s_zz, (s_z, s) = jax.jacfwd(first, has_aux=True)(z)
        loss, f_s, f_ss, _ = box_qp.loss_derivatives(tf.layout, lambda x: blocks(tf, x), s)
    gradient = f_s @ s_z
    hessian = s_z.T @ f_ss @ s_z + jnp.einsum("a,ajk->jk", f_s, s_zz)
    return loss + d["energy"], gradient, hessian


def photometric_stereo(d):
    """Slopes of the normal of a Lambertian fit y ~ b . wi (Cauchy-reweighted, 3 passes)."""
    grey = jnp.mean(d["y"], axis=1)
    w = d["a"] ** 2
    b = jnp.zeros(3, grey.dtype)
    for _ in range(3):
        m = (d["wi"] * w[:, None]).T @ d["wi"] + 1e-12 * jnp.eye(3, dtype=grey.dtype)
        b, _ = spd_solve(m, d["wi"].T @ (w * grey))
        r = grey - d["wi"] @ b
        scale = jnp.sqrt(jnp.sum(d["a"] ** 2 * r * r) / jnp.maximum(jnp.sum(d["a"] ** 2), 1e-30))
        w = d["a"] ** 2 / (1.0 + (r / jnp.maximum(2.0 * scale, 1e-30)) ** 2)
    up = jnp.array([0.0, 0.0, 1.0], b.dtype)
    n = jnp.where(b[2] > 0, b / jnp.maximum(jnp.linalg.norm(b), 1e-30), up)
    return slopes_of(n)


def _flat_params(model, params: dict):
    """(theta (q,), unflatten) of a public parameter dict in the model's order."""
    parts = [jnp.atleast_1d(params[p.name]) for p in model.parameters]
    sizes = [x.shape[0] for x in parts]

    def unflatten(theta):
        out, start = {}, 0
        for p, size in zip(model.parameters, sizes, strict=True):
            out[p.name] = theta[start : start + size] if p.colour else theta[start]
            start += size
        return out

    return jnp.concatenate(parts), unflatten


def standard_errors(tf: TexelForm, normals: bool, params: dict, slopes, d) -> dict:
    """Gauss-Newton standard errors of the public parameters (see `fitting.texels`)."""
    model = get_model(tf.model)
    theta, unflatten = _flat_params(model, params)
    q = theta.shape[0]
    valid = d["a"] > 0

    def residuals(x):
        wi, wo = frame(normals, x[q:], d["wi"], d["wo"])
        f = model.eval(unflatten(x[:q]), wi, wo)
        cos = jnp.where(valid, jnp.maximum(wi[:, 2], 0.0), 0.0)
        return (d["a"][:, None] * (d["y"] - f * cos[:, None])).reshape(-1)

    x = jnp.concatenate([theta, slopes]) if normals else theta
    r = residuals(x)
    j = jax.jacfwd(residuals)(x)
    diagonal = inverse_diagonal_eigh(j.T @ j)
    dof = jnp.maximum(3.0 * jnp.sum(valid) - x.shape[0], 1.0)
    return unflatten(jnp.sqrt(diagonal * (jnp.sum(r * r) / dof))[:q])
