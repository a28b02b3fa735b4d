"""Scattered reflectance samples and their `.npz` file format.

A `Samples` value holds f_r (1/sr, no cosine, linear RGB) at direction pairs in the local
frame (z = normal; `wi` towards the light, `wo` towards the viewer). Missing samples are NaN.

File format (`.npz`, written with `numpy.savez`, read with ``allow_pickle=False``):
``wi`` (N, 3), ``wo`` (N, 3), ``values`` (N, 3) float64; optional ``weights`` (N,) float64
(when absent: equal weights summing to (2 pi)^2 sr^2, the measure of hemisphere x hemisphere);
optional ``metadata``: a 0-d string array holding JSON (keys sorted). Negative stored values mark
missing samples (as in MERL files) and are read as NaN; inf is rejected.

Reading goes through `brdf.inputs` (no pickle, every member read in full and checked, strict
JSON metadata); weights must be finite, >= 0, not all 0, with a total of at most
`MAX_TOTAL_WEIGHT` sr^2, and values at most `MAX_REFLECTANCE` 1/sr, so that no metric can
overflow.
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
from .inputs import MAX_JSON_BYTES, check_name, name_from_filename, parse_json_text, read_npz
from .outputs import atomic_output

HEMISPHERE_PAIR_MEASURE = (2.0 * math.pi) ** 2
"""Measure of (wi, wo) over hemisphere x hemisphere, in sr^2."""

UNIT_TOLERANCE = 1e-6
MAX_TOTAL_WEIGHT = 1e6 * HEMISPHERE_PAIR_MEASURE
"""Largest total weight (sr^2) a samples file may hold: a million times hemisphere x hemisphere."""
MAX_REFLECTANCE = 1e12
"""Largest f_r (1/sr) a samples file may hold (a mirror sampled finely stays far below)."""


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
            a = _immutable(getattr(self, name))
            if a.ndim != 2 or a.shape[1] != 3:
                raise InvalidParameterError(f"Samples.{name}: shape {a.shape}, expected (N, 3)")
            arrays[name] = a
        w = _immutable(self.weights)
        n = arrays["wi"].shape[0]
        if w.shape != (n,) or arrays["wo"].shape[0] != n or arrays["values"].shape[0] != n:
            raise InvalidParameterError(
                f"Samples: inconsistent lengths (wi {arrays['wi'].shape}, wo {arrays['wo'].shape},"
                f" values {arrays['values'].shape}, weights {w.shape})"
            )
        problem = weights_problem(w, allow_all_zero=True)
        if problem:
            raise InvalidParameterError(f"Samples.weights {problem}")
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


def _immutable(value) -> np.ndarray:
    """`value` as float64; a read-only float64 array is shared, anything else copied (so a
    `Samples` never sees its arrays change)."""
    a = np.asarray(value, dtype=np.float64)
    return a if isinstance(value, np.ndarray) and a is value and not a.flags.writeable else a.copy()


def _fail(path: os.PathLike | str, problem: str) -> DataFormatError:
    return DataFormatError(f"{path}: {problem}")


def read_samples(path: str | os.PathLike) -> Samples:
    """Read a `.npz` samples file; `DataFormatError` naming the file and the problem.

    The metadata's ``material`` is checked by `brdf.inputs.check_name` (never a path);
    without one it is the file's name without ``.npz`` (`brdf.inputs.name_from_filename`).
    """
    path = Path(path)
    contents = read_npz(path)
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
        with np.errstate(over="ignore"):
            arrays[key] = a.astype(np.float64)
    n = arrays["wi"].shape[0] if arrays["wi"].ndim == 2 else -1
    for key in ("wi", "wo", "values"):
        if arrays[key].shape != (n, 3):
            expected = "(N, 3)" if n < 0 or key == "wi" else f"({n}, 3) like 'wi'"
            raise _fail(path, f"array {key!r} has shape {arrays[key].shape}, expected {expected}")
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
    if np.any(values > MAX_REFLECTANCE):
        raise _fail(path, f"array 'values' holds f_r above {MAX_REFLECTANCE:g} 1/sr")
    values = np.where(values < 0, np.nan, values)
    if "weights" in arrays:
        weights = arrays["weights"]
        if weights.shape != (n,):
            raise _fail(path, f"array 'weights' has shape {weights.shape}, expected ({n},)")
        problem = weights_problem(weights)
        if problem:
            raise _fail(path, f"array 'weights' {problem}")
    else:
        weights = np.full(n, HEMISPHERE_PAIR_MEASURE / n)
    metadata = _read_metadata(path, contents)
    metadata.setdefault("source", str(path))
    metadata.setdefault("material", name_from_filename(path, ".npz"))
    return Samples(arrays["wi"], arrays["wo"], values, weights, metadata)


def weights_problem(weights: np.ndarray, *, allow_all_zero: bool = False) -> str | None:
    """Why per-sample weights (sr^2) are unusable, or None: they must be finite and >= 0,
    not all 0 (unless `allow_all_zero`), and total at most `MAX_TOTAL_WEIGHT` (so sums and
    metrics cannot overflow)."""
    weights = np.asarray(weights, dtype=np.float64)
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        return "must be finite and >= 0 (has NaN, inf or negative values)"
    largest = float(np.max(weights)) if weights.size else 0.0
    if largest > MAX_TOTAL_WEIGHT:
        return f"must total at most {MAX_TOTAL_WEIGHT:.4g} sr^2 (largest is {largest:.4g})"
    total = float(np.sum(weights))
    if not total > 0 and not allow_all_zero:
        return "are all 0"
    if total > MAX_TOTAL_WEIGHT:
        return f"must total at most {MAX_TOTAL_WEIGHT:.4g} sr^2 (total {total:.4g})"
    return None


def _read_metadata(path: Path, contents: dict[str, np.ndarray]) -> dict[str, object]:
    if "metadata" not in contents:
        return {}
    raw = contents["metadata"]
    if raw.shape != () or raw.dtype.kind not in "US":
        raise _fail(path, f"metadata must be a 0-d string array, got {raw.dtype} {raw.shape}")
    text = raw.item()
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    if len(text) > MAX_JSON_BYTES:
        raise _fail(path, "metadata is too large")
    try:
        metadata = parse_json_text(text, f"{path}: metadata")
    except DataFormatError as exc:
        problem = str(exc).removeprefix(f"{path}: metadata: ")
        raise _fail(path, f"metadata is not valid JSON ({problem})") from None
    if not isinstance(metadata, dict):
        raise _fail(path, "metadata is not a JSON object")
    if "material" in metadata:
        check_name(metadata["material"], f"{path}: metadata")
    return metadata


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
