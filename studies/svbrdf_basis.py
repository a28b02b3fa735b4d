"""Basis BRDFs for captures with few lights, after Lensch et al. 2003 (TOG 22(2)): a few
BRDFs fitted to clusters of texels, each texel a non-negative combination of them.

1. Cluster: every texel's Lambert albedo (closed form) and the relative residual of that
   Lambert fit (how specular it is), standardised, into K clusters by seeded k-means.
2. Basis: per cluster, the model fitted by the engine (`fitting.fit`) to all its texels'
   samples together (f_r = y / cos theta_i with weights a^2, so the ngan metric is the
   images' squared error; at most `POOLED_SAMPLES` per cluster, evenly thinned).
3. Combination: per texel, weights t_k >= 0 minimising sum_s a_s^2 |y_s - sum_k t_k
   f_k(wi_s, wo_s) cos theta_i|^2 (exact: the best feasible solution over the supports).
4. Maps: per texel, the shape of its dominant basis BRDF (largest t_k times its mean
   albedo) with the linear coefficients solved again in closed form at that shape
   (`fitting.texels.fit_tile` with the basis shape as start and no Newton step): the
   parameters an export takes. The combination's own relative error is reported too.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np

from brdf.registry import get_model
from brdf.samples import Samples
from fitting import FitOptions, fit
from fitting.texel_tiles import assemble, make_tiles, tile_arrays
from fitting.texels import TexelOptions, fit_tile
from fitting.transforms import model_transforms

POOLED_SAMPLES = 20000
ENUMERATED = 6


def _lambert_features(texel, wi, y, a, n: int) -> tuple[np.ndarray, np.ndarray]:
    b = a * np.maximum(wi[:, 2], 0.0) / np.pi
    gram = np.bincount(texel, b * b, minlength=n)
    have = gram > 0
    kd = np.stack([np.bincount(texel, b * a * y[:, c], minlength=n) for c in range(3)], 1)
    kd = np.where(have[:, None], kd / np.where(have, gram, 1.0)[:, None], 0.0)
    residual = (a[:, None] * y - b[:, None] * kd[texel]) ** 2
    energy = np.bincount(texel, np.sum((a[:, None] * y) ** 2, 1), minlength=n)
    relative = np.sqrt(
        np.bincount(texel, residual.sum(1), minlength=n) / np.maximum(energy, 1e-300)
    )
    return np.column_stack([kd, relative]), have


def kmeans(points: np.ndarray, k: int, seed: int, iterations: int = 30) -> np.ndarray:
    """Cluster labels (n,) of standardised `points` (k-means++ seeding, Lloyd's steps)."""
    rng = np.random.default_rng(seed)
    x = (points - points.mean(0)) / np.maximum(points.std(0), 1e-12)
    k = min(k, len(x))
    centres = [x[rng.integers(len(x))]]
    for _ in range(1, k):
        d2 = np.min([np.sum((x - c) ** 2, 1) for c in centres], axis=0)
        centres.append(
            x[rng.choice(len(x), p=d2 / d2.sum())] if d2.sum() > 0 else x[rng.integers(len(x))]
        )
    centres = np.array(centres)
    for _ in range(iterations):
        labels = np.argmin(((x[:, None] - centres[None]) ** 2).sum(-1), 1)
        for j in range(k):
            if np.any(labels == j):
                centres[j] = x[labels == j].mean(0)
    return labels


def nonnegative_weights(columns: np.ndarray, target: np.ndarray) -> np.ndarray:
    """argmin_{t >= 0} |target - columns t|^2 per texel: columns (n, m, K), target (n, m);
    the best feasible unconstrained solution over every support where K <= ENUMERATED,
    Lawson-Hanson (`scipy.optimize.nnls`) texel by texel beyond."""
    n, _, k = columns.shape
    if k > ENUMERATED:
        from scipy.optimize import nnls

        return np.array([nnls(c, t)[0] for c, t in zip(columns, target, strict=True)]).reshape(n, k)
    gram = np.einsum("nmi,nmj->nij", columns, columns)
    h = np.einsum("nmi,nm->ni", columns, target)
    best, best_t = np.full(n, np.inf), np.zeros((n, k))
    for size in range(1, k + 1):
        for support in itertools.combinations(range(k), size):
            s = list(support)
            g = (
                gram[:, s][:, :, s]
                + 1e-12 * np.eye(size) * np.trace(gram, axis1=1, axis2=2)[:, None, None]
            )
            t = np.linalg.solve(g, h[:, s][..., None])[..., 0]
            ok = np.all(t >= 0, axis=1)
            value = np.einsum("ni,nij,nj->n", t, gram[:, s][:, :, s], t) - 2 * np.sum(
                t * h[:, s], 1
            )
            better = ok & (value < best)
            best[better] = value[better]
            full = np.zeros((n, k))
            full[:, s] = t
            best_t[better] = full[better]
    return best_t


def fit_basis(model: str, texel, wi, wo, y, a, size: int, options: TexelOptions, k: int, *,
              seed: int = 0, devices=None):  # fmt: skip
    """(`fitting.texel_tiles.TexelMaps`, record) of a K-basis fit (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    start = time.perf_counter()
    name = get_model(model).name
    n = size * size
    points, have = _lambert_features(texel, wi, y, a, n)
    points = np.column_stack([np.log(np.maximum(points[:, :3], 1e-4)), points[:, 3:]])
    labels = np.full(n, -1)
    labels[have] = kmeans(points[have], k, seed)
    per_sample = labels[texel]
    bases, record = [], []
    for j in range(labels.max() + 1):
        rows = np.flatnonzero(per_sample == j)
        if rows.size > POOLED_SAMPLES:
            rows = rows[np.linspace(0, rows.size - 1, POOLED_SAMPLES).round().astype(int)]
        cos = np.maximum(wi[rows, 2], 1e-9)
        samples = Samples(wi[rows], wo[rows], y[rows] / cos[:, None], a[rows] ** 2,
                          {"material": f"basis-{j}"})  # fmt: skip
        result = fit(name, samples, FitOptions(grazing_cutoff_deg=90.0, restarts=1))
        bases.append(result.params)
        record.append({"texels": int(np.count_nonzero(labels == j)), "params": {
            p: np.asarray(v).tolist() for p, v in result.params.items()}, "status": result.status})  # fmt: skip
    m = get_model(name)
    with jax.enable_x64(True):
        f = np.stack([np.asarray(m.eval({p: jnp.asarray(v) for p, v in base.items()},
                      jnp.asarray(wi), jnp.asarray(wo))) for base in bases], -1)  # fmt: skip
    f = f * np.maximum(wi[:, 2], 0.0)[:, None, None]  # (N, 3, K)
    indices = make_tiles(texel, n, options)
    weights = np.zeros((n, len(bases)))
    combined_loss = np.zeros(n)
    for index in indices:
        rows = np.where(index.rows < 0, 0, index.rows)
        mask = (index.rows >= 0)[..., None]
        columns = (a[rows][..., None, None] * f[rows] * mask[..., None]).reshape(
            len(rows), -1, len(bases)
        )
        target = (a[rows][..., None] * y[rows] * mask).reshape(len(rows), -1)
        t = nonnegative_weights(columns, target)
        weights[index.texels] = t
        combined_loss[index.texels] = np.sum((target - np.einsum("nmk,nk->nm", columns, t)) ** 2, 1)
    albedo = np.array(
        [np.mean(np.atleast_1d(b.get("kd", b.get("base_color", 1.0)))) for b in bases]
    )
    dominant = np.argmax(weights * np.maximum(albedo, 1e-6)[None], axis=1)
    transforms = model_transforms(m)
    shape_z = np.array(
        [
            [transforms[s].to_unconstrained(np.asarray(b[s])) for s in texel_shape(name)]
            for b in bases
        ]
    )
    fits = []
    for index in indices:
        starts = shape_z[dominant[index.texels]].reshape(index.texels.size, -1)
        fixed = dataclasses.replace(options, max_steps=0, restarts=0, normals=False)
        fits.append(fit_tile(name, tile_arrays(index, wi, wo, y, a), fixed, starts=starts))
    maps = dataclasses.replace(
        assemble(name, size, indices, fits), time_s=time.perf_counter() - start
    )
    energy = maps.energy
    relative = float(np.sqrt(combined_loss.sum() / max(float(energy.sum()), 1e-300)))
    info = {"k": len(bases), "bases": record, "combination_relative_error": relative,
            "weights": weights.reshape(size, size, -1)}  # fmt: skip
    return maps, info


def texel_shape(model: str) -> tuple[str, ...]:
    from fitting.separable import SEPARABLE_FORMS

    return SEPARABLE_FORMS[get_model(model).name].shape_names
