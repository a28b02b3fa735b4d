"""What the data determine when single parameters are not: Schlick's ks / f0 split.

A lobe ks F L with Schlick's F = f0 + (1 - f0) w, w = (1 - wo.h)^5, is p L + q w L with
p = ks f0, the specular reflectance at normal incidence, and q = ks (1 - f0). Data without
grazing pairs (w near 0 wherever the lobe is, as in photographs lit and seen from the front)
determine p but hardly q: ks and f0 then trade along a ridge of nearly equal loss, and the
point a search stops at is arbitrary (ks 53 with f0 6e-4 for the same image that a table fit
gives ks 0.15 with f0 0.23).

`resolve_split` measures it at the fitted shape from the Gram matrix G of the linear columns
(a/pi, a L, a w L, and a coat's): conditional on the shape, the coefficients' covariance is
s^2 G^-1 with s^2 = loss / (3 n - k), and f0 = p / (p + q) gets its standard error by the
delta method, reported beside; what decides is the ridge's flatness (a statistical error
does not see that noiseless data the model fits closely leave f0 free to move 350 times
along it): the loss with f0 at either end of its range, kd and ks re-solved. Where the
split is undetermined the fit is re-solved at
the physically plausible point of the ridge, f0 = DIELECTRIC_F0 (index 1.5) where
p <= DIELECTRIC_F0 and else f0 = p (ks = 1, the largest specular albedo, a metal), kd and ks
in closed form at that f0 (a coat keeps its fitted weight: the split does not move it), and
the record reports p with its standard error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

RIDGE = 0.002
"""f0 is undetermined when moving it to 0.04 or 1 raises the fit's relative error by at
most this (0.2 %, a tenth of what the classic models leave on smooth catalog materials)."""
DIELECTRIC_F0 = 0.04
SPLIT_MODELS = ("torrance-sparrow", "ggx", "ggx-two-lobe")


def split_sums(problem, params: Mapping, u: Mapping, arrays: Mapping, run):
    """(Gram (m, m), h (3, m)) of the columns (b1, L, w L[, coat]) at the fitted shape on the
    fit's rows `arrays` (merged rows keep these sums exactly): a column form's from its pass
    at `u` (`run` runs the compiled kernels), a classic lobe's (Torrance-Sparrow) from its
    lobe at f0 = 1 and f0 = 0."""
    import jax

    from . import column_search, column_sums
    from ._projection import lobe_columns, weighted_values

    if problem.form.is_columns:
        vector = np.array([np.asarray(u[n]) for n in problem.search_names])
        s = sum(
            run("column-sums", problem, vector, chunk) for chunk in column_search.chunks(arrays)
        )
        with jax.enable_x64(True):
            gram, h = column_sums.unpack_sums(jax.numpy.asarray(s), problem.form.n_columns)
            return np.asarray(gram), np.asarray(h)
    with jax.enable_x64(True):
        data = jax.tree_util.tree_map(jax.numpy.asarray, dict(arrays))
        shape = {k: jax.numpy.asarray(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
        columns = [data["b1"]] + [
            lobe_columns(problem, {**shape, "f0": jax.numpy.asarray(f0)}, data)[0]
            for f0 in (1.0, 0.0)
        ]  # fmt: skip
        basis = jax.numpy.stack(columns)
        return np.asarray(basis @ basis.T), np.asarray(weighted_values(data) @ basis.T)


def _channel_split(gram: np.ndarray, loss: float, dof: int, p: float, q: float, copies=1):
    """(SE of f0, SE of p) of one channel from the Gram matrix of (b1, L, w L[, coat]);
    `copies` channels summed (p, q their sums: Torrance-Sparrow's f0 is one for all)."""
    try:
        inverse = np.linalg.inv(gram)
    except np.linalg.LinAlgError:
        return math.inf, math.inf
    cov = copies * (loss / max(dof, 1)) * inverse[1:3, 1:3]
    total = p + q
    if total <= 0:
        return math.inf, math.sqrt(max(cov[0, 0], 0.0))
    grad = np.array([q, -p]) / total**2
    return math.sqrt(max(float(grad @ cov @ grad), 0.0)), math.sqrt(max(cov[0, 0], 0.0))


def _at_f0(f0: np.ndarray, params: Mapping, gram: np.ndarray, h: np.ndarray, energy: float):
    """(kd, ks, loss) with f0 (3,) held: kd and ks in closed form from the sums; a coat
    (column 3) keeps its fitted weight and moves to the targets' side."""
    coat = float(params.get("coat", 0.0))
    kd, ks, loss = np.zeros(3), np.zeros(3), energy
    for c in range(3):
        t = np.array([[1.0, 0.0, 0.0], [0.0, f0[c], 1.0 - f0[c]]])
        g2, h2, constant = t @ gram[:3, :3] @ t.T, t @ h[c, :3], 0.0
        if gram.shape[0] > 3:
            h2 = h2 - coat * (t @ gram[:3, 3])
            constant = coat * coat * gram[3, 3] - 2.0 * coat * h[c, 3]
        (kd[c], ks[c]), value = _nnls2(g2, h2)
        loss += value + constant
    return kd, ks, float(loss)


def resolve_split(model_name: str, params: Mapping, gram: np.ndarray, h: np.ndarray,
                  energy: float, loss: float, n_samples: int):  # fmt: skip
    """None where the data determine f0; else (params at the plausible f0, their loss,
    the note for the record). `gram` (m, m) and `h` (3, m): the columns (b1, L, w L[, coat])
    at the fitted shape and their products with each channel's targets; `energy`: the
    targets' sum of squares; `loss`: the fit's.

    Undetermined: the ridge is flat, moving f0 to either end of its range (0.04 or 1, kd
    and ks re-solved) raises the relative error by at most RIDGE. (A standard error alone
    misleads both ways: noiseless data the model fits closely give a small one however
    far along the ridge the fit stops, and two lobes of one width a large one however
    steep the ridge; it is reported beside.)"""
    ks = np.broadcast_to(np.asarray(params["ks"], dtype=np.float64), (3,))
    f0 = np.broadcast_to(np.asarray(params["f0"], dtype=np.float64), (3,))
    p, q = ks * f0, ks * (1.0 - f0)
    dof = 3 * int(n_samples) - sum(np.size(v) for v in params.values())
    if model_name == "torrance-sparrow":  # one f0 for the channels: their sums
        se_f0, _ = _channel_split(gram, loss, dof, float(p.sum()), float(q.sum()), copies=3)
        se_p = np.array([_channel_split(gram, loss, dof, p[c], q[c])[1] for c in range(3)])
    else:
        splits = [_channel_split(gram, loss, dof, p[c], q[c]) for c in range(3)]
        se_f0 = max(s[0] for s in splits)
        se_p = np.array([s[1] for s in splits])

    def relative(value: float) -> float:
        return math.sqrt(max(value, 0.0) / energy) if energy > 0 else 0.0

    ends = [_at_f0(np.full(3, end), params, gram, h, energy)[2] for end in (DIELECTRIC_F0, 1.0)]
    rise = max(relative(v) for v in ends) - relative(loss)
    flat = rise <= RIDGE
    if not flat:
        return None
    reflectance = np.full(3, float(np.max(p))) if model_name == "torrance-sparrow" else p
    chosen = np.clip(np.maximum(reflectance, DIELECTRIC_F0), 0.0, 1.0)
    kd, ks_new, new_loss = _at_f0(chosen, params, gram, h, energy)
    out = dict(params)
    out["kd"], out["ks"] = kd, ks_new
    out["f0"] = float(chosen[0]) if model_name == "torrance-sparrow" else chosen
    note = (
        f"f0 not determined by the data (moving it across its range raises the relative "
        f"error by {rise:.2%} at most, standard error {se_f0:.2g}: no grazing pairs separate "
        "ks from f0); "
        "the data determine the specular reflectance at normal incidence ks f0 = ("
        + ", ".join(f"{x:.3g}" for x in p)
        + ") +- ("
        + ", ".join(f"{x:.2g}" for x in se_p)
        + "); reported at the plausible f0 = ("
        + ", ".join(f"{x:.3g}" for x in chosen)
        + ") (0.04, a dielectric's, unless ks > 1 "
        "would follow: then ks = 1)"
    )
    return out, new_loss, note


def _nnls2(g: np.ndarray, h: np.ndarray) -> tuple[tuple[float, float], float]:
    """((x1, x2) >= 0 minimising x^T g x - 2 h.x, that minimum) for a 2 x 2 Gram matrix."""
    candidates = [np.zeros(2)]
    for j in (0, 1):
        if g[j, j] > 0:
            x = np.zeros(2)
            x[j] = max(h[j], 0.0) / g[j, j]
            candidates.append(x)
    det = g[0, 0] * g[1, 1] - g[0, 1] ** 2
    if det > 1e-12 * g[0, 0] * g[1, 1]:
        x = np.linalg.solve(g, h)
        if np.all(x >= 0):
            candidates.append(x)
    values = [float(x @ g @ x - 2.0 * h @ x) for x in candidates]
    best = int(np.argmin(values))
    return (float(candidates[best][0]), float(candidates[best][1])), values[best]
