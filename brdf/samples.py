"""Scattered reflectance samples and their `.npz` file format.

A `Samples` value holds f_r (1/sr, no cosine, linear RGB) at direction pairs in the local
frame (z = normal; `wi` towards the light, `wo` towards the viewer). Missing samples are NaN.

File format (`.npz`, written with `numpy.savez`, read with ``allow_pickle=False``):
``wi`` (N, 3), ``wo`` (N, 3), ``values`` (N, 3) float64; optional ``weights`` (N,) float64
(when absent: equal weights summing to (2 pi)^2 sr^2, the measure of hemisphere x hemisphere);
optional ``metadata``: a 0-d string array holding JSON (keys sorted). Negative stored values mark
missing samples (as in MERL files) and are read as NaN; inf is rejected.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from .errors import DataFormatError, InvalidParameterError
from .outputs import atomic_output

HEMISPHERE_PAIR_MEASURE = (2.0 * math.pi) ** 2
"""Measure of (wi, wo) over hemisphere x hemisphere, in sr^2."""

UNIT_TOLERANCE = 1e-6


def jsonable(value: object) -> object:
    """`value` converted to plain JSON types (numpy scalars/arrays, mappings, tuples)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def metadata_json(metadata: Mapping[str, object]) -> str:
    """Metadata as JSON text with sorted keys."""
    return json.dumps(jsonable(metadata), sort_keys=True, indent=2, allow_nan=False)


@dataclass(frozen=True, eq=False)
class Samples:
    """Reflectance samples: f_r (1/sr, no cosine) at direction pairs, local frame, z = normal.

    wi, wo: (N, 3) float64 unit vectors, towards the light / the viewer.
    values: (N, 3) float64 RGB f_r, NaN where the sample is missing.
    weights: (N,) float64 >= 0, the measure of each sample in direction-pair space (sr^2):
    on the MERL grid the cell's dwi*dwo integrated over phi_half (see `brdf.merl.cell_weights`);
    for scattered samples equal weights summing to the sampled measure.
    metadata: provenance (material, source, bin_position, noise, seed, ...).
    Arrays are made read-only on construction.
    """

    wi: np.ndarray
    wo: np.ndarray
    values: np.ndarray
    weights: np.ndarray
    metadata: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("wi", "wo", "values"):
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.ndim != 2 or a.shape[1] != 3:
                raise InvalidParameterError(f"Samples.{name}: shape {a.shape}, expected (N, 3)")
            arrays[name] = a
        w = np.array(self.weights, dtype=np.float64)
        n = arrays["wi"].shape[0]
        if w.shape != (n,) or arrays["wo"].shape[0] != n or arrays["values"].shape[0] != n:
            raise InvalidParameterError(
                f"Samples: inconsistent lengths (wi {arrays['wi'].shape}, wo {arrays['wo'].shape},"
                f" values {arrays['values'].shape}, weights {w.shape})"
            )
        arrays["weights"] = w
        for name, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: all channels finite and both cosines > 0."""
        return np.all(np.isfinite(self.values), axis=1) & (self.wi[:, 2] > 0) & (self.wo[:, 2] > 0)

    def __len__(self) -> int:
        return self.wi.shape[0]

    def subset(self, mask_or_index) -> Samples:
        """The samples selected by a boolean mask, an index array or a slice (same metadata)."""
        sel = mask_or_index
        return Samples(
            self.wi[sel], self.wo[sel], self.values[sel], self.weights[sel], dict(self.metadata)
        )


def _fail(path: os.PathLike | str, problem: str) -> DataFormatError:
    return DataFormatError(f"{path}: {problem}")


def read_samples(path: str | os.PathLike) -> Samples:
    """Read a `.npz` samples file; `DataFormatError` naming the file and the problem."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            contents = {key: archive[key] for key in archive.files}
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except (OSError, ValueError, EOFError) as exc:
        raise _fail(path, f"not a readable .npz samples file ({exc})") from None
    missing = [k for k in ("wi", "wo", "values") if k not in contents]
    if missing:
        raise _fail(path, f"missing array(s) {', '.join(missing)} (has {sorted(contents)})")
    arrays = {}
    for key in ("wi", "wo", "values", "weights"):
        if key not in contents:
            continue
        a = contents[key]
        if a.dtype.kind not in "fiu":
            raise _fail(path, f"array {key!r} has non-numeric dtype {a.dtype}")
        arrays[key] = a.astype(np.float64)
    n = arrays["wi"].shape[0] if arrays["wi"].ndim == 2 else -1
    for key in ("wi", "wo", "values"):
        if arrays[key].shape != (n, 3):
            raise _fail(path, f"array {key!r} has shape {arrays[key].shape}, expected (N, 3)")
    if n == 0:
        raise _fail(path, "holds no samples")
    for key in ("wi", "wo"):
        a = arrays[key]
        if not np.all(np.isfinite(a)):
            raise _fail(path, f"array {key!r} holds NaN or inf")
        if np.max(np.abs(np.linalg.norm(a, axis=1) - 1.0)) > UNIT_TOLERANCE:
            raise _fail(path, f"array {key!r} holds directions that are not unit vectors")
    values = arrays["values"]
    if np.any(np.isinf(values)):
        raise _fail(path, "array 'values' holds inf")
    values = np.where(values < 0, np.nan, values)
    if "weights" in arrays:
        weights = arrays["weights"]
        if weights.shape != (n,):
            raise _fail(path, f"array 'weights' has shape {weights.shape}, expected ({n},)")
        if not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise _fail(path, "array 'weights' must be finite and >= 0")
    else:
        weights = np.full(n, HEMISPHERE_PAIR_MEASURE / n)
    metadata: dict[str, object] = {}
    if "metadata" in contents:
        try:
            metadata = json.loads(str(contents["metadata"]))
        except json.JSONDecodeError as exc:
            raise _fail(path, f"metadata is not valid JSON ({exc})") from None
        if not isinstance(metadata, dict):
            raise _fail(path, "metadata is not a JSON object")
    metadata.setdefault("source", str(path))
    metadata.setdefault("material", path.stem)
    return Samples(arrays["wi"], arrays["wo"], values, weights, metadata)


def write_samples(samples: Samples, path: str | os.PathLike, *, force: bool = False) -> None:
    """Write `samples` to a `.npz` file atomically (existing file replaced only with `force`).

    Missing (NaN) values are written as NaN.
    """
    text = metadata_json(samples.metadata)
    with atomic_output(path, force=force) as tmp, open(tmp, "wb") as handle:
        np.savez(
            handle,
            wi=samples.wi,
            wo=samples.wo,
            values=samples.values,
            weights=samples.weights,
            metadata=np.array(text),
        )
