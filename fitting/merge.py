"""Exact merging of samples that share the lobe's features (variable projection only).

On the MERL grid many cells share the values the lobe depends on (Blinn-Phong: theta_h), so
their rows can be merged into two per group without changing the loss (up to a constant),
its gradient or its Gauss-Newton matrix: Blinn-Phong 900k rows -> about 105.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .separable import SeparableForm

_HASH_BITS = 20
_HASH_MULTIPLIERS = (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9)


def _hash_groups(bits: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(slot per row, slot owner row, row equals its owner, groups among those rows)."""
    mixed = np.zeros(len(bits), dtype=np.uint64)
    for column, multiplier in zip(bits.T, _HASH_MULTIPLIERS, strict=False):
        mixed ^= column * np.uint64(multiplier)
        mixed ^= mixed >> np.uint64(31)
    slot = (mixed * np.uint64(_HASH_MULTIPLIERS[0]) >> np.uint64(64 - _HASH_BITS)).astype(np.intp)
    owner = np.empty(2**_HASH_BITS, dtype=np.intp)
    owner[slot] = np.arange(len(bits))
    same = np.all(bits[owner[slot]] == bits, axis=1)
    return slot, owner, same, int(np.count_nonzero(owner[slot[same]] == np.flatnonzero(same)))


@dataclass(frozen=True, eq=False)
class Groups:
    """Rows in groups: the group of each row, one row of each group, or, where equal keys
    came in runs of consecutive rows, the runs (first row of each run, its group) instead
    of the group of each row."""

    group: np.ndarray | None
    first: np.ndarray
    run_starts: np.ndarray | None = None
    run_group: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.first)

    def totals(self, x: np.ndarray) -> np.ndarray:
        """Sums over each group of the rows of `x` (..., N) -> (..., groups)."""
        x = np.atleast_2d(x)
        if self.run_starts is not None:
            per_run = np.add.reduceat(x, self.run_starts, axis=-1)
            return np.stack([np.bincount(self.run_group, r, len(self)) for r in per_run])
        return np.stack([np.bincount(self.group, r, len(self)) for r in x])


def _group_ids(keys: np.ndarray, limit: int) -> Groups | None:
    """Group index per row of float64 `keys` (N, k <= 3), rows equal up to a relative
    2**-40 (the keys' 40 leading mantissa bits) sharing a group, and one row of each group;
    None as soon as there are more than `limit` groups.

    Exact, in O(N): rows are hashed into a table; a row whose key equals its slot owner's
    joins that slot's group, and the few rows whose key lost a collision are grouped by
    sorting. Where equal keys come in runs of consecutive rows (the MERL grid's theta_h
    slabs), only one row per run is hashed.
    """
    bits = np.ascontiguousarray(keys, dtype=np.float64).view(np.uint64) >> np.uint64(12)
    n = len(bits)
    if n >= 64:
        starts = np.flatnonzero(np.r_[True, np.any(bits[1:] != bits[:-1], axis=1)])
        if len(starts) <= n // 8:
            grouped = _hashed_group_ids(bits[starts], limit)
            if grouped is None:
                return None
            run_group, run_first = grouped
            return Groups(None, starts[run_first], starts, run_group)
    grouped = _hashed_group_ids(bits, limit)
    return None if grouped is None else Groups(*grouped)


def _hashed_group_ids(bits: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray] | None:
    """`_group_ids` of the key bits (N, k) by hashing every row."""
    n = len(bits)
    if n >= 64 and _hash_groups(bits[::4])[3] > limit:  # a subset has no more groups
        return None
    slot, owner, same, hashed = _hash_groups(bits)
    if hashed > limit:
        return None
    used = np.zeros(2**_HASH_BITS, dtype=bool)
    used[slot[same]] = True
    remap = np.cumsum(used) - 1
    group = remap[slot]
    first = owner[np.flatnonzero(used)]
    if not same.all():
        rest = np.flatnonzero(~same)
        _, index, inverse = np.unique(bits[rest], axis=0, return_index=True, return_inverse=True)
        if hashed + len(index) > limit:
            return None
        group[rest] = hashed + inverse.reshape(-1)
        first = np.concatenate([first, rest[index]])
    return group, first


COLUMN_MERGE_LIMIT = 0.75
"""Rows of a column form merge when that leaves at most this fraction of them (reciprocal
pairs of the MERL grid leave half)."""


def group_rows(form: SeparableForm, features: Mapping) -> Groups | None:
    """The groups of rows that share the lobe's group features, or None when they do not
    merge: more than one group per 8 rows (merging would not shrink the data 4 times).
    A symmetric column form's rows share a group when their features are equal up to the
    exchange of cos_i and cos_o (a cell and its reciprocal partner); a column form that is
    not symmetric does not merge."""
    if form.is_columns:
        if not form.symmetric:
            return None
        low = np.minimum(features["cos_i"], features["cos_o"])
        high = np.maximum(features["cos_i"], features["cos_o"])
        keys = np.stack([features["tan2"], features["schlick"], low, high], 1)
        return _group_ids(keys, limit=int(COLUMN_MERGE_LIMIT * len(keys)))
    if form.core is None:
        return None
    keys = np.stack([np.asarray(features[k], dtype=np.float64) for k in form.group_features], 1)
    return _group_ids(keys, limit=len(keys) // 8)


def _group_totals(groups: Groups, u: np.ndarray, a: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(3, m) sums over each group of u * ya_c, ya_c = a * y_c, from the values y (N, 3), one
    channel at a time (no (3, N) temporary)."""
    return np.stack([groups.totals(u * (a * values[:, c]))[0] for c in range(3)])


@dataclass(frozen=True, eq=False)
class MergeBasis:
    """What merging rows into `groups` takes from the rows' geometry alone (not their values):
    u2 per row (None: u2 = u1 = a), per group the eigenvectors `vec` (m, 2, 2) of the Gram
    matrix of (u1, u2), which of its two eigenvalues are kept (`keep`, (m, 2)) and their
    square roots (`root`), and the merged rows' b1, s2 and features (see `merge_rows`)."""

    groups: Groups
    a: np.ndarray
    u2: np.ndarray | None
    vec: np.ndarray
    keep: np.ndarray
    root: np.ndarray
    b1: np.ndarray
    s2: np.ndarray
    features: dict


@dataclass(frozen=True, eq=False)
class ColumnMergeBasis:
    """What merging a column form's rows into `groups` takes from their geometry: every
    column of a row is a times a function of its features, so a group of rows with equal
    features is one row of weight sqrt(sum a^2) (`root`), with the features of its first
    row."""

    groups: Groups
    a: np.ndarray
    root: np.ndarray
    features: dict


def merge_basis(form: SeparableForm, features: Mapping, a, groups: Groups):
    """The `MergeBasis` (a column form: `ColumnMergeBasis`) of rows with lobe `features`
    and weighted vector `a` (N,)."""
    if form.is_columns:
        root = np.sqrt(groups.totals(a * a)[0])
        first = {k: np.asarray(v)[groups.first] for k, v in features.items()}
        return ColumnMergeBasis(groups, a, root, first)
    m = len(groups)
    gram = np.empty((m, 2, 2))
    u2 = None
    if form.log_scale is None:  # u2 = u1: every sum over u2 repeats one over u1
        gram[:] = groups.totals(a * a)[0][:, None, None]
    else:
        log_scale = features[form.log_scale]
        finite = np.isfinite(log_scale)
        u2 = a * np.where(finite, np.exp(np.where(finite, log_scale, 0.0)), 0.0)
        gram[:, 0, 0] = groups.totals(a * a)[0]
        gram[:, 0, 1] = gram[:, 1, 0] = groups.totals(a * u2)[0]
        gram[:, 1, 1] = groups.totals(u2 * u2)[0]
    lam, vec = np.linalg.eigh(gram)  # vec[:, :, i] is the eigenvector of lam[:, i]
    keep = lam > 1e-13 * np.maximum(lam.max(axis=1, keepdims=True), 1e-300)
    root = np.sqrt(np.where(keep, lam, 0.0))
    r_rows = root[:, :, None] * np.swapaxes(vec, 1, 2)  # row i = sqrt(lam_i) v_i^T
    rows = keep.reshape(-1)
    merged = {k: np.asarray(features[k])[groups.first] for k in form.group_features}
    if "positive" in merged:
        merged["log_x"] = np.where(merged["positive"], merged["log_x"], 0.0)
    return MergeBasis(
        groups=groups, a=a, u2=u2, vec=vec, keep=keep, root=root,
        b1=r_rows[:, :, 0].reshape(-1)[rows] / np.pi,
        s2=r_rows[:, :, 1].reshape(-1)[rows],
        features={k: np.repeat(v, 2)[rows] for k, v in merged.items()},
    )  # fmt: skip


def merge_values(basis, values: np.ndarray, energy: float) -> dict:
    """The merged rows of the rows' values y (N, 3) in `basis` (`merge_rows`); `energy`: the
    rows' sum of (a y)^2."""
    a = basis.a
    if isinstance(basis, ColumnMergeBasis):  # target sum a (a y) / root per group
        root = basis.root
        z = _group_totals(basis.groups, a, a, values) / np.where(root > 0, root, 1.0)
        return {
            "s2": root,
            "ya": z,
            "features": basis.features,
            "energy": np.asarray(energy),
            "constant": np.asarray(max(energy - float(np.sum(z * z)), 0.0)),
        }
    h = _group_totals(basis.groups, a, a, values)[:, :, None]  # (3, m, 1)
    if basis.u2 is None:
        h = h.repeat(2, axis=2)
    else:
        u2_totals = _group_totals(basis.groups, basis.u2, a, values)
        h = np.concatenate([h, u2_totals[:, :, None]], axis=2)
    proj = np.einsum("mji,cmj->cmi", basis.vec, h)  # V^T h
    keep = basis.keep
    z = np.where(keep, proj / np.where(keep, basis.root, 1.0), 0.0)  # (3, m, 2)
    constant = max(energy - float(np.sum(z * z)), 0.0)
    return {
        "b1": basis.b1,
        "s2": basis.s2,
        "ya": z.reshape(3, -1)[:, keep.reshape(-1)],
        "features": basis.features,
        "energy": np.asarray(energy),
        "constant": np.asarray(constant),
    }


def merge_rows(
    form: SeparableForm, features: Mapping, a, values, energy: float, groups: Groups
) -> dict:
    """Merge the rows of each of `groups` (`group_rows`), exactly.

    Within a group the residual is t - kd/pi u1 - ks core u2 with u1 = a, u2 = a * scale
    (t = a y per channel). Projecting onto an orthonormal basis of span(u1, u2), from the
    2 x 2 Gram matrix G = V diag(lam) V^T (rows R = sqrt(lam) V^T, targets
    z = lam^-1/2 V^T U^T t), keeps the loss up to a constant and its gradient and
    Gauss-Newton matrix exactly. `values`: the rows' y (N, 3).
    """
    return merge_values(merge_basis(form, features, a, groups), values, energy)
