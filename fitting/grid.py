"""What a fit derives from the MERL grid alone, computed once per grid and shared.

Every full-resolution MERL table has the same direction pairs and cell weights (the cached,
read-only arrays of `brdf.merl_grid`, which `MERLTable.to_samples` hands out at stride 1),
and so the same fitted rows, the same geometric features of each model's lobe, the same
groups of rows that share those features, and the same bases those groups merge into
(`fitting.merge.MergeBasis`). `GridGeometry`
holds them, read-only, for one (bin position, grazing cut-off); a fit of such a table only
gathers its values (`fitting.prepare.fit_rows` takes a `MERLTable` as it is, and recognises
its samples at stride 1 by identity, never by metadata; it falls back to the general path
when a fitted cell is missing). The arrays are those the general path computes, in the same
order, so fits are unchanged. No array of the whole grid's directions is needed.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from brdf.merl_grid import N_CELLS, cell_directions, shared_cell_weights

from ._padding import (
    FEATURE_FILLS,
    aligned_empty,
    fitted_rows_mask,
    padded,
    padded_empty,
    padded_length,
)
from .merge import MergeBasis, group_rows, merge_basis
from .separable import SeparableForm

FEATURE_CHUNK = 1 << 17
"""Rows whose features are computed at once (the features are row by row)."""


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _projection_scale(weight: np.ndarray, cos_i: np.ndarray, length: int) -> np.ndarray:
    """a = sqrt(w / (3 sum w)) cos(theta_i) of rows, padded to `length`, read-only."""
    return _frozen(padded(np.sqrt(weight / (3.0 * float(weight.sum()))) * cos_i, length))


@dataclass(frozen=True, eq=False)
class GridGeometry:
    """The fitted rows of the full MERL grid at one bin position and cut-off (see the
    module docstring): `index` of the fitted cells, their cos(theta_i) and weights, the
    padded length, and per separable form (on first use) the basis its rows merge in, or,
    where they do not merge, their padded features.
    Their directions are computed from their cells when asked for (`directions`), not held."""

    bin_position: str
    index: np.ndarray
    cos_i: np.ndarray
    weight: np.ndarray
    n_padded: int
    _cache: dict = field(default_factory=dict, repr=False)

    def directions(self, rows: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(wi, wo) (n, 3) of the fitted `rows`, computed from their cells."""
        return cell_directions(self.bin_position, self.index[rows])

    def every_directions(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """`directions` of every `step`-th row, read-only, kept (a fit's subsamples of the
        grid's rows, the same for every table)."""
        rows = slice(None, None, step)
        return self._cached(
            ("directions", step), lambda: tuple(map(_frozen, self.directions(rows)))
        )

    def every_features(self, form: SeparableForm, step: int) -> dict:
        """`form.features` of every `step`-th row, read-only, kept."""

        def compute():
            return {k: _frozen(v) for k, v in form.features(*self.every_directions(step)).items()}

        return self._cached(("features", form.model_name, step), compute)

    def every_solver_columns(self, form: SeparableForm, step: int) -> dict:
        """What `fitting.prepare.solver_arrays` takes from the grid alone for every `step`-th
        row under variable projection (unmerged), padded to `padded_length`, read-only,
        kept: "s2" = a = sqrt(w / (3 sum w)) cos(theta_i) (sum over those rows), "b1" =
        a / pi and the form's "features"."""

        def compute():
            weight, cos_i = self.weight[::step], self.cos_i[::step]
            n = len(weight)
            length = padded_length(n)
            a = _projection_scale(weight, cos_i, length)
            features = {
                k: padded(v, length, FEATURE_FILLS.get(k))
                for k, v in self.every_features(form, step).items()
            }
            return {"s2": a, "b1": _frozen(padded(a[:n] / np.pi, length)),
                    "features": {k: _frozen(v) for k, v in features.items()}}  # fmt: skip

        return self._cached(("columns", form.model_name, step), compute)

    def __len__(self) -> int:
        return len(self.index)

    def _cached(self, key, compute):
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    def a_padded(self) -> np.ndarray:
        """(n_padded,) a = sqrt(w / (3 sum w)) cos(theta_i), zero on padding rows."""

        return self._cached("a", lambda: _projection_scale(self.weight, self.cos_i, self.n_padded))

    def a_dot_a(self) -> float:
        """sum a^2 over the rows (`a_padded`)."""
        return self._cached("a_dot_a", lambda: float(np.dot(self.a_padded(), self.a_padded())))

    def b1_padded(self) -> np.ndarray:
        """(n_padded,) kd's basis a / pi, zero on padding rows."""

        def compute():
            b1 = aligned_empty(self.n_padded)
            np.divide(self.a_padded(), np.pi, out=b1)
            return _frozen(b1)

        return self._cached("b1", compute)

    def fitted_values(self, values: np.ndarray) -> np.ndarray:
        """The fitted cells' values of a table's `values` (N_CELLS, 3), channel-major
        (3, n_padded), zero on the padding rows (aligned: the solver reads them in place)."""
        n = len(self)
        out = padded_empty((3, self.n_padded), n, np.float64)
        for c in range(3):
            np.take(values[:, c], self.index, out=out[c, :n], mode="clip")  # unbuffered
        return out

    def _computed_features(self, form: SeparableForm) -> dict:
        out = {}
        n = len(self)
        for start in range(0, n, FEATURE_CHUNK):  # chunks bound the temporaries' memory
            rows = slice(start, min(start + FEATURE_CHUNK, n))
            for k, v in form.features(*self.directions(rows)).items():
                if k not in out:
                    shape = (*v.shape[:-1], self.n_padded)
                    out[k] = padded_empty(shape, n, v.dtype, FEATURE_FILLS.get(k))
                out[k][..., rows] = v
        return {k: _frozen(v) for k, v in out.items()}

    def padded_features(self, form: SeparableForm) -> dict:
        """`form.features` of the rows, padded (`FEATURE_FILLS`), read-only."""
        key = ("features", form.model_name)
        return self._cached(key, lambda: self._computed_features(form))

    def features(self, form: SeparableForm) -> dict:
        """`form.features` of the rows (views of `padded_features`)."""
        n = len(self)
        return {k: v[..., :n] for k, v in self.padded_features(form).items()}

    def merge_basis(self, form: SeparableForm) -> MergeBasis | None:
        """`fitting.merge.merge_basis` of the rows grouped by `group_rows` (None: they do not
        merge). The rows' own features are not kept when they merge (only the basis is)."""

        def compute():
            key = ("features", form.model_name)
            padded = self._cache.get(key) or self._computed_features(form)
            features = {k: v[..., : len(self)] for k, v in padded.items()}
            groups = group_rows(form, features)
            if groups is None:  # the solver reads the features row by row: keep them
                self._cache[key] = padded
                return None
            return merge_basis(form, features, self.a_padded()[: len(self)], groups)

        return self._cached(("merge", form.model_name), compute)


@functools.lru_cache(maxsize=4)
def grid_geometry(bin_position: str, cutoff_deg: float) -> GridGeometry:
    """The `GridGeometry` of the full grid at `bin_position` for a grazing cut-off."""
    weights = shared_cell_weights().reshape(-1)
    mask, cos_i = np.empty(N_CELLS, dtype=bool), np.empty(N_CELLS)
    for start in range(0, N_CELLS, FEATURE_CHUNK):  # the grid's directions are not held
        cells = slice(start, start + FEATURE_CHUNK)
        wi, wo = cell_directions(bin_position, cells)
        mask[cells] = fitted_rows_mask(wi, wo, weights[cells], cutoff_deg)
        cos_i[cells] = wi[:, 2]
    index = np.flatnonzero(mask)
    return GridGeometry(
        bin_position=bin_position,
        index=_frozen(index),
        cos_i=_frozen(np.take(cos_i, index)),
        weight=_frozen(np.take(weights, index)),
        n_padded=padded_length(len(index)),
    )
