"""Padding and alignment of the solver's arrays, and the rows a fit keeps: shared by the
preparation of a fit's data (`fitting.prepare`) and the MERL grid's (`fitting.grid`), a leaf
of the engine's modules.

Arrays are padded with zero-weight rows to a bucketed length so that tables of similar size
share one compiled solver.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import jax
import numpy as np

PAD_BUCKETS = 16
FEATURE_FILLS = {"log_geometry": -np.inf, "cos_i": 1.0, "cos_o": 1.0}
"""Values of padding rows, per feature (0 or False otherwise): they keep every lobe finite."""


def fitted_rows_mask(wi, wo, weights, cutoff_deg: float) -> np.ndarray:
    """Both cosines >= cos(cut-off) (and > 0), weights finite and > 0: the part of
    `fitted_mask` that does not read the values."""
    # Both cosines > 0 and >= cos(cut-off), in one comparison of the smaller one.
    lowest = max(math.cos(math.radians(cutoff_deg)), np.finfo(np.float64).tiny)
    mask = np.minimum(wi[:, 2], wo[:, 2]) >= lowest
    mask &= np.isfinite(weights) & (weights > 0)
    return mask


def padded_length(n: int) -> int:
    step = max(1, 2 ** max(0, int(math.floor(math.log2(max(n, 1)))) - int(math.log2(PAD_BUCKETS))))
    return int(math.ceil(n / step) * step)


def pad_rows(arrays: Mapping, n: int, fills: Mapping) -> dict:
    """Pad every array's last axis from n to the bucketed length (fill per key, default 0)."""
    return pad_to(arrays, n, padded_length(n), fills)


def pad_to(arrays: Mapping, n: int, length: int, fills: Mapping) -> dict:
    """Pad every array's last axis from n to `length` (fill per key, default 0); arrays of
    another length (scalars) are kept as they are."""
    extra = length - n
    out = {}
    for key, a in arrays.items():
        if isinstance(a, Mapping):
            out[key] = pad_to(a, n, length, fills)
        elif extra == 0 or np.ndim(a) == 0:
            out[key] = a
        else:
            a = np.asarray(a)[..., :n]
            fill = fills.get(key, False if a.dtype == bool else 0.0)
            widths = [(0, 0)] * (a.ndim - 1) + [(0, extra)]
            out[key] = np.pad(a, widths, constant_values=fill)
    return out


ALIGNMENT = 64
"""Bytes: JAX on the CPU reads a C-contiguous numpy argument so aligned in place; any other
is copied on every call of a compiled solver (about 10 ms per 22 MB)."""


def aligned_empty(shape, dtype=np.float64) -> np.ndarray:
    """An uninitialised C-contiguous array whose data starts on an `ALIGNMENT` boundary."""
    dtype = np.dtype(dtype)
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    size = math.prod(shape) * dtype.itemsize
    buffer = np.empty(size + ALIGNMENT, dtype=np.uint8)
    offset = -buffer.ctypes.data % ALIGNMENT
    return buffer[offset : offset + size].view(dtype).reshape(shape)


def aligned(a: np.ndarray) -> np.ndarray:
    """`a` itself when C-contiguous and aligned (`ALIGNMENT`), else an aligned copy."""
    if a.flags.c_contiguous and a.ctypes.data % ALIGNMENT == 0:
        return a
    out = aligned_empty(a.shape, a.dtype)
    out[...] = a
    return out


def padded_empty(shape: tuple, n: int, dtype, fill=None) -> np.ndarray:
    """An aligned array (read by JAX in place) of `shape`, its last axis filled from `n` on
    with `fill` (default 0/False)."""
    out = aligned_empty(shape, dtype)
    out[..., n:] = (False if out.dtype == bool else 0.0) if fill is None else fill
    return out


def padded(a: np.ndarray, length: int, fill=None) -> np.ndarray:
    """`a` (..., n) padded along its last axis to `length` with `fill` (default 0/False)."""
    out = padded_empty((*a.shape[:-1], length), a.shape[-1], a.dtype, fill)
    out[..., : a.shape[-1]] = a
    return out


def cast_arrays(arrays: dict, dtype) -> dict:
    """The arrays as the solver reads them: floats in `dtype`, each aligned (`aligned`)."""

    def cast(a):
        a = np.asarray(a)
        return aligned(a.astype(dtype, copy=False) if a.dtype.kind == "f" else a)

    return jax.tree_util.tree_map(cast, arrays)
