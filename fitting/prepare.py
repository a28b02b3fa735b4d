"""Preparing a fit's data: the sample mask, the solver's arrays, padding.

Samples are masked once: missing values, directions at or below the horizon, samples with
theta_i or theta_o beyond the grazing cut-off and samples of zero weight never enter. The
arrays are padded with zero-weight rows to a bucketed length so that tables of similar size
share one compiled solver.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from brdf.errors import FitError, InvalidParameterError
from brdf.merl import MERLTable
from brdf.merl_grid import grid_position_of, is_shared_cell_weights

from ._padding import (
    FEATURE_FILLS,
    aligned_empty,
    cast_arrays,
    fitted_rows_mask,
    pad_rows,
    padded,
)
from .grid import GridGeometry, grid_geometry
from .merge import group_rows, merge_rows, merge_values
from .metrics import DEFAULT_GRAZING_CUTOFF_DEG
from .problem import Problem


def fitted_mask(
    samples, extra_weights=None, cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG
) -> np.ndarray:
    """The samples every metric uses: finite values, both cosines >= cos(cut-off), weight > 0
    (and extra weight > 0 when given)."""
    wi = np.asarray(samples.wi, dtype=np.float64)
    wo = np.asarray(samples.wo, dtype=np.float64)
    weights = np.asarray(samples.weights, dtype=np.float64)
    mask = fitted_rows_mask(wi, wo, weights, cutoff_deg)
    mask &= np.isfinite(np.asarray(samples.values, dtype=np.float64)).all(axis=1)
    if extra_weights is not None:
        mask &= extra_weights > 0
    return mask


def solver_rows(arrays: Mapping) -> int:
    for key in ("b1", "s2", "cos_i"):
        if key in arrays:
            return len(arrays[key])
    raise KeyError("no per-row array")


def solver_arrays(problem: Problem, rows: FitRows, dtype, *, compress: bool = True) -> dict:
    """Padded arrays the compiled solver reads for `rows`; padding rows carry zero weight.

    Under variable projection the data enter through the weighted vectors b1 = a / pi
    (kd's basis), s2 = a (ks's basis, times the lobe) and ya = a * y (3, rows) with
    a = sqrt(w / (3 sum w)) cos(theta_i); when many samples share the lobe's features (the
    MERL grid) they are merged exactly (`merge`), and `constant` holds the part of the
    loss no parameter can change. Rows of the full MERL grid (`rows.grid`) take what
    depends on the grid alone from its `fitting.grid.GridGeometry`.
    """
    if rows.grid is not None and problem.projection:
        if rows.step == 1:
            return _grid_projection_arrays(problem, rows, rows.grid, dtype, compress)
        if not compress and (problem.form.lobe is not None or problem.form.is_columns):
            return _grid_subsample_arrays(problem, rows, rows.grid, dtype)
    values, weight = rows.values, rows.weight
    n = len(values)
    total = float(weight.sum())
    cos_i = rows.cos_i
    root_w = np.sqrt(weight / (3.0 * total))
    form = problem.form
    features = rows.features(form) if form is not None else {}
    if problem.projection:
        a = root_w * cos_i
        ya = a * values.T
        energy = float(np.sum(ya * ya))
        groups = group_rows(form, features) if compress else None
        if groups is not None:
            merged = merge_rows(form, features, a, values, energy, groups)
            return cast_arrays(pad_rows(merged, solver_rows(merged), FEATURE_FILLS), dtype)
        arrays = {"s2": a, "ya": ya, "features": features, "energy": np.asarray(energy)}
        if not form.is_columns:
            arrays["b1"] = a / np.pi
        return cast_arrays(pad_rows(arrays, n, FEATURE_FILLS), dtype)
    arrays: dict[str, Any] = {
        "values": values.T,
        "cos_i": cos_i,
        "weight": weight / total,
        "root_w": root_w,
    }
    if form is not None:
        arrays["features"] = features
    else:
        arrays["wi"], arrays["wo"] = (a.T for a in rows.directions())
    out = pad_rows(arrays, n, FEATURE_FILLS)
    if form is None:  # padding directions: straight up, so that any model stays finite
        out["wi"][2, n:] = 1.0
        out["wo"][2, n:] = 1.0
        out["wi"], out["wo"] = out["wi"].T.copy(), out["wo"].T.copy()
    return cast_arrays(out, dtype)


def _grid_projection_arrays(problem: Problem, rows: FitRows, grid, dtype, compress: bool):
    """`solver_arrays` under variable projection for rows of the full MERL grid: a, b1 and
    the features (padded, read-only) or the merge basis come from `grid`; only ya = a * y
    (from the channel-major padded values) and what depends on it are computed. A power
    lobe's rows keep the padded values themselves ("y", no copy): its search forms a y as
    it sums (`fitting._projection.weighted_values`)."""
    form = problem.form
    energy = rows.energy  # sum(ya * ya), computed once for the rows (shared by the models)
    basis = grid.merge_basis(form) if compress else None
    if basis is not None:
        merged = merge_values(basis, rows.values, energy)
        return cast_arrays(pad_rows(merged, solver_rows(merged), FEATURE_FILLS), dtype)
    features = grid.padded_features(form) if form.lobe is not None or form.is_columns else {}
    a_pad = grid.a_padded()
    arrays = {"s2": a_pad, "features": features, "energy": np.asarray(energy)}
    if not form.is_columns:
        arrays.update(b1=grid.b1_padded(), **rows.lambert_sums())
    if form.power_scale is not None:
        arrays["y"] = rows.padded_values
    else:
        arrays["ya"] = aligned_empty(rows.padded_values.shape)
        np.multiply(a_pad, rows.padded_values, out=arrays["ya"])
    return cast_arrays(arrays, dtype)


def _grid_subsample_arrays(problem: Problem, rows: FitRows, grid, dtype) -> dict:
    """`solver_arrays` under variable projection, unmerged, for every `rows.step`-th row of
    the full grid: a, b1 and the features come from `grid` (kept there); only the values
    are gathered ("y" for a power lobe, as in `_grid_projection_arrays`, else "ya")."""
    form = problem.form
    columns = grid.every_solver_columns(form, rows.step)
    a = columns["s2"]
    n = len(rows)
    ya = a[:n] * rows.values.T
    arrays = {**columns, "energy": np.asarray(float(np.sum(ya * ya)))}
    if form.is_columns:
        del arrays["b1"]
    if form.power_scale is not None:
        arrays["y"] = padded(rows.values.T, len(a))
    else:
        arrays["ya"] = padded(ya, len(a))
    return cast_arrays(arrays, dtype)


@dataclass(frozen=True)
class FitRows:
    """The fitted samples, float64: directions (n, 3), values (n, 3) f_r, weights (n,)
    (the samples' weights times the extra weights)."""

    wi: np.ndarray | None
    wo: np.ndarray | None
    values: np.ndarray
    weight: np.ndarray
    grid: GridGeometry | None = None
    """Set when the rows are the full MERL grid's fitted cells (`fitting.grid`), or every
    `step`-th of them: `wi`, `wo` are then None (the grid gives them), and for all of them
    `weight` is the grid's shared read-only array and `values` a view of `padded_values`."""
    padded_values: np.ndarray | None = None
    """All grid rows: the values channel-major (3, n_padded), zero on the padding rows
    (`GridGeometry.fitted_values`)."""
    step: int = 1
    """Grid rows: every `step`-th of the grid's fitted rows."""

    def __len__(self) -> int:
        return len(self.values)

    def directions(self, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(wi, wo) of every `step`-th row."""
        rows = slice(None, None, step)
        if self.wi is None:
            step *= self.step
            return self.grid.every_directions(step) if step > 1 else self.grid.directions()
        return self.wi[rows], self.wo[rows]

    @property
    def cos_i(self) -> np.ndarray:
        return self.grid.cos_i[:: self.step] if self.wi is None else self.wi[:, 2]

    def features(self, form) -> dict:
        """`form.features` of the rows (a subsample of the grid's: kept by the grid)."""
        if self.wi is not None:
            return form.features(self.wi, self.wo)
        return (
            self.grid.every_features(form, self.step) if self.step > 1 else self.grid.features(form)
        )

    def every(self, step: int) -> FitRows:
        """A regular subsample: every `step`-th row."""
        sub = slice(None, None, step)
        if self.wi is None:
            return FitRows(None, None, self.values[sub], self.weight[sub], self.grid,
                           step=self.step * step)  # fmt: skip
        return FitRows(self.wi[sub], self.wo[sub], self.values[sub], self.weight[sub])

    @functools.cached_property
    def largest(self) -> float:
        """max |f_r| over the rows (0 for no rows)."""
        if not len(self):
            return 0.0
        return max(float(self.values.max()), -float(self.values.min()))

    @functools.cached_property
    def energy(self) -> float:
        """The ngan loss of a zero fit: sum w (y cos_i)^2 / (3 sum w) = sum (a y)^2."""
        if self.padded_values is not None and self.step == 1:
            return self._grid_sums[0]
        total = np.einsum("i,ij,ij->", self.weight * self.cos_i**2, self.values, self.values)
        return float(total / (3.0 * self.weight.sum()))

    def lambert_sums(self) -> dict:
        """Full-grid rows: the sums of kd's column b1 = a / pi with itself ("g11") and with
        the targets a y ("h1", per channel), as `fitting.lobe_sums.two_column_loss` takes them."""
        return {"g11": np.asarray(self.grid.a_dot_a() / np.pi**2), "h1": self._grid_sums[1] / np.pi}

    @functools.cached_property
    def _grid_sums(self) -> tuple[float, np.ndarray]:
        """Full-grid rows: (sum (a y)^2, sum a (a y_c) per channel), one channel at a time
        from the channel-major padded values (zero on the padding rows)."""
        a = self.grid.a_padded()
        ya = np.empty_like(a)
        energy, sums = 0.0, np.empty(3)
        for c, y in enumerate(self.padded_values):
            np.multiply(a, y, out=ya)
            energy += float(np.dot(ya, ya))
            sums[c] = np.dot(a, ya)
        return energy, sums


def _grid_rows(position: str, values, cutoff_deg: float) -> FitRows | None:
    """The full grid's fitted rows of a table's cell `values` (..., 3) at `position` (None
    where a fitted cell is missing, or none is fitted: the general path then drops it, or
    says that nothing is left)."""
    grid = grid_geometry(position, float(cutoff_deg))
    if not len(grid):
        return None
    padded = grid.fitted_values(values.reshape(-1, 3))
    fitted = padded[:, : len(grid)].T
    if not np.isfinite(fitted).all():
        return None
    return FitRows(None, None, fitted, grid.weight, grid, padded)


def _shared_grid_position(samples) -> str | None:
    """The bin position of samples that are a whole MERL grid, as `MERLTable.to_samples`
    gives at stride 1 (recognised by identity), or None."""
    if not is_shared_cell_weights(samples.weights):
        return None
    return grid_position_of(samples.wi, samples.wo)


def fit_rows(data, extra_weights, cutoff_deg: float, material: str) -> FitRows:
    """The rows of `data` (`Samples`, or a `MERLTable`: its cells at its recorded bin
    position) that a fit uses (`fitted_mask`), extra weights multiplied in."""
    table = data if isinstance(data, MERLTable) else None
    values = data.values.reshape(-1, 3) if table is not None else data.values
    n_total = len(values)
    if extra_weights is not None:
        extra_weights = np.asarray(extra_weights, dtype=np.float64)
        if extra_weights.shape != (n_total,) or not np.all(np.isfinite(extra_weights)):
            raise InvalidParameterError(
                f"weights must be {n_total} finite numbers (one per sample), got shape "
                f"{extra_weights.shape}"
            )
        if np.any(extra_weights < 0):
            raise InvalidParameterError("weights must be >= 0")
    else:  # the grid's own rows, where every fitted cell of the full grid is measured
        position = table.bin_position if table is not None else _shared_grid_position(data)
        rows = None if position is None else _grid_rows(position, values, cutoff_deg)
        if rows is not None:
            return rows
    samples = table.to_samples() if table is not None else data
    mask = fitted_mask(samples, extra_weights, cutoff_deg)
    if not mask.any():
        raise FitError(
            f"{material}: no samples left to fit after masking ({n_total} samples; missing "
            f"values, below-horizon directions and theta beyond {cutoff_deg:g} deg removed)"
        )
    index = None if mask.all() else np.flatnonzero(mask)

    def fitted(a) -> np.ndarray:
        a = np.asarray(a, dtype=np.float64)
        return a if index is None else np.take(a, index, axis=0)

    weight = fitted(samples.weights)
    if extra_weights is not None:
        weight = weight * fitted(extra_weights)
    if not np.isfinite(weight.sum()):
        raise InvalidParameterError(
            f"{material}: the sample weights overflow (their sum is not finite)"
        )
    return FitRows(fitted(samples.wi), fitted(samples.wo), fitted(samples.values), weight)
