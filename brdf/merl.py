"""The MERL BRDF table: reader, writer and nearest-bin lookup.

Format, exactly as MERL's reference reader `BRDFRead.cpp`: a header of three little-endian
int32 dimensions ``90 90 180`` (theta_half, theta_diff, phi_diff), then 3 x 1,458,000
little-endian float64: all red, then all green, then all blue (34,992,012 bytes). Cell
``(i_th, i_td, i_pd)`` is at ``i_pd + i_td * 180 + i_th * 180 * 90``. Stored values are scaled
on read by 1/1500 (red), 1.15/1500 (green), 1.66/1500 (blue). Negative stored values mark
cells that were not measured: they are NaN in memory and written back as -1 (stored units).

The grid (index math, bin positions, directions, cell measures) is in `brdf.merl_grid`.

Metadata is kept in a JSON sidecar ``FILE.binary.json`` (keys sorted); a file without one
(e.g. a real MERL file) reads with ``bin_position`` ``"centre"`` assumed.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from .errors import DataFormatError, InvalidParameterError
from .inputs import (
    InputWarning,
    check_name,
    name_from_filename,
    open_input,
    parse_json_text,
    read_input_bytes,
)
from .merl_grid import (  # noqa: F401  (re-exported: the grid belongs to the format)
    BIN_POSITIONS,
    EDGE_OFFSET,
    MERL_SHAPE,
    N_CELLS,
    PHI_FOLD,
    cell_directions,
    cell_weights,
    check_bin_position,
    directions_from_half_diff,
    grid_angles,
    grid_directions,
    half_diff_angles,
    merl_indices,
    shared_cell_weights,
)
from .outputs import check_output_file, replace_together
from .samples import MAX_REFLECTANCE, Samples, metadata_json

MERL_SCALES = (1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0)
"""Stored value times scale = f_r (1/sr), per channel R, G, B."""
HEADER_BYTES = 12
MERL_FILE_BYTES = HEADER_BYTES + 3 * N_CELLS * 8
MAX_SIDECAR_BYTES = 1024 * 1024
MISSING_STORED = -1.0
"""Stored value written for a missing (NaN) cell."""

_HEADER = np.array(MERL_SHAPE, dtype="<i4")


def _unwritable(a: object) -> bool:
    """`a` is a numpy array that neither it nor any array it views can write."""
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        a = a.base
    return a is None or isinstance(a, bytes)


@dataclass(frozen=True, eq=False)
class MERLTable:
    """A MERL table: f_r (1/sr) on the half/difference grid.

    values: (90, 90, 180, 3) float64 RGB f_r, NaN where missing (negative on disk); read-only.
    A float64 array that nothing can write through (read-only, as is every array it views) is
    kept as it is; any other is copied.
    metadata: provenance (material, source, bin_position, noise, seed, ...).
    """

    values: np.ndarray
    metadata: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        values = self.values
        if not _unwritable(values) or values.dtype != np.float64:
            values = np.array(values, dtype=np.float64)
        if values.shape != (*MERL_SHAPE, 3):
            raise InvalidParameterError(
                f"MERLTable.values: shape {values.shape}, expected {(*MERL_SHAPE, 3)}"
            )
        values.setflags(write=False)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    @property
    def bin_position(self) -> str:
        """The bin position recorded in the metadata ("centre" when none is recorded)."""
        return str(self.metadata.get("bin_position", "centre"))

    def to_samples(self, *, bin_position: str | None = None, stride: int = 1) -> Samples:
        """One sample per cell, every `stride`-th cell along each axis (starting at 0).

        `bin_position` is where each cell's direction pair is assumed to sit ("centre" or
        "edge"; None: the one recorded in the metadata, "centre" when none is). An explicit
        choice that differs from a recorded one is used, with an `InputWarning`. The samples'
        metadata says what was used: ``bin_position`` (and ``assumed_bin_position``) is the
        position used, ``recorded_bin_position`` the table's own, when it records one.
        Each sample's weight is the summed `cell_weights` of the stride^3 block of cells it
        stands for, so the weights keep the grid's total measure. Missing cells stay NaN
        (see `Samples.valid`).
        """
        recorded = self.metadata.get("bin_position")
        position = self.bin_position if bin_position is None else bin_position
        check_bin_position(position)
        if recorded is not None and position != recorded:
            source = self.metadata.get("source") or self.metadata.get("material", "table")
            warnings.warn(
                f"{source}: recorded with bin position {recorded!r}, read as {position!r} as asked",
                InputWarning,
                stacklevel=2,
            )
        if not isinstance(stride, int | np.integer) or stride < 1:
            raise InvalidParameterError(f"stride: {stride!r}, expected an integer >= 1")
        metadata = self.samples_metadata(position, int(stride))
        if stride == 1:  # views of the grid's shared read-only arrays (fits recognise them)
            wi, wo = (a.reshape(-1, 3) for a in grid_directions(position))
            return Samples(wi, wo, self.values.reshape(-1, 3),
                           shared_cell_weights().reshape(-1), metadata)  # fmt: skip
        kept = [np.arange(0, n, stride) for n in MERL_SHAPE]
        cells = np.ravel_multi_index(np.meshgrid(*kept, indexing="ij"), MERL_SHAPE).reshape(-1)
        weights = shared_cell_weights()
        for axis, start in enumerate(kept):
            weights = np.add.reduceat(weights, start, axis=axis)
        values = np.take(self.values.reshape(-1, 3), cells, axis=0)
        return Samples(*cell_directions(position, cells), values, weights.reshape(-1), metadata)

    def samples_metadata(self, position: str, stride: int = 1) -> dict:
        """The metadata of `to_samples` at bin position `position` and `stride`: the
        table's, and which position was used (and the recorded one, where it records one)."""
        metadata = dict(self.metadata)
        metadata.update(
            bin_position=position, assumed_bin_position=position, stride=int(stride), grid="merl"
        )
        recorded = self.metadata.get("bin_position")
        if recorded is not None:
            metadata["recorded_bin_position"] = recorded
        return metadata


def sidecar_path(path: str | os.PathLike) -> Path:
    """The metadata sidecar of a MERL file: ``FILE.binary.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def _fail(path: os.PathLike | str, problem: str) -> DataFormatError:
    return DataFormatError(f"{path}: {problem}")


def read_merl(path: str | os.PathLike) -> MERLTable:
    """Read a MERL `.binary` file with the reference reader's semantics, and its sidecar.

    Raises `DataFormatError` naming the file for a missing/unreadable or special file (FIFO,
    device, directory: refused unopened), a wrong header, a truncated or oversized payload,
    NaN or inf in the payload, f_r above `brdf.samples.MAX_REFLECTANCE` (1e12 1/sr, so no
    metric can overflow), or a bad sidecar (see `read_sidecar`). The metadata's
    ``bin_position`` is the sidecar's ("centre" without one); ``material`` is the sidecar's
    (checked by `brdf.inputs.check_name`: never a path) or else the file's name without
    ``.binary`` (sanitised by `brdf.inputs.name_from_filename`).
    """
    path = Path(path)
    with open_input(path) as handle:
        data = handle.read(MERL_FILE_BYTES + 1)
        size = len(data) if len(data) <= MERL_FILE_BYTES else os.fstat(handle.fileno()).st_size
    if len(data) < HEADER_BYTES:
        raise _fail(path, f"truncated: {len(data)} bytes, shorter than the 12-byte header")
    dims = np.frombuffer(data, dtype="<i4", count=3)
    if not np.array_equal(dims, _HEADER):
        raise _fail(
            path,
            f"wrong header: dimensions {' '.join(map(str, dims.tolist()))}, expected 90 90 180",
        )
    if len(data) != MERL_FILE_BYTES:
        kind = "truncated" if size < MERL_FILE_BYTES else "oversized"
        raise _fail(path, f"{kind}: {size} bytes, a MERL file has {MERL_FILE_BYTES}")
    stored = np.frombuffer(data, dtype="<f8", offset=HEADER_BYTES).reshape(3, *MERL_SHAPE)
    bad = ~np.isfinite(stored)
    if bad.any():
        channel, i, j, k = (int(x[0]) for x in np.nonzero(bad))
        raise _fail(
            path,
            f"{int(bad.sum())} non-finite value(s) (NaN or inf) in the payload, first in "
            f"channel {'RGB'[channel]} at cell ({i}, {j}, {k})",
        )
    values = _from_stored(stored)
    huge = values > MAX_REFLECTANCE
    if huge.any():
        i, j, k, channel = (int(x[0]) for x in np.nonzero(huge))
        raise _fail(
            path,
            f"{int(huge.sum())} value(s) above {MAX_REFLECTANCE:g} 1/sr (implausible f_r), "
            f"first in channel {'RGB'[channel]} at cell ({i}, {j}, {k})",
        )
    metadata = read_sidecar(path)
    metadata.setdefault("material", name_from_filename(path, ".binary"))
    metadata.setdefault("bin_position", "centre")
    metadata["source"] = str(path)
    metadata["format"] = "merl"
    return MERLTable(values, metadata)


def read_sidecar(path: str | os.PathLike) -> dict[str, object]:
    """The metadata sidecar of MERL file `path` as a dict; {} when there is none.

    Strict JSON (see `brdf.inputs.parse_json_text`), a JSON object, at most
    `MAX_SIDECAR_BYTES`; ``bin_position`` one of `BIN_POSITIONS`; ``material`` a safe name
    (`brdf.inputs.check_name`). Anything else is a `DataFormatError` naming the sidecar.
    """
    side = sidecar_path(path)
    if not os.path.lexists(side):
        return {}
    data = read_input_bytes(side, max_bytes=MAX_SIDECAR_BYTES)
    try:
        metadata = parse_json_text(data, str(side))
    except DataFormatError as exc:
        problem = str(exc).removeprefix(f"{side}: ")
        raise _fail(side, f"metadata sidecar is not valid JSON ({problem})") from None
    if not isinstance(metadata, dict):
        raise _fail(side, "metadata sidecar is not a JSON object")
    position = metadata.get("bin_position", "centre")
    if not isinstance(position, str) or position not in BIN_POSITIONS:
        shown = repr(position)[:40]
        raise _fail(side, f"bin_position {shown} is not one of {', '.join(BIN_POSITIONS)}")
    if "material" in metadata:
        check_name(metadata["material"], str(side))
    return metadata


def _from_stored(stored: np.ndarray) -> np.ndarray:
    """(3, 90, 90, 180) stored values -> (90, 90, 180, 3) f_r, NaN where negative."""
    scales = np.array(MERL_SCALES).reshape(3, 1, 1, 1)
    values = np.where(stored < 0, np.nan, stored * scales)
    return np.moveaxis(values, 0, -1)


def _to_stored(values: np.ndarray) -> np.ndarray:
    """(..., 3) f_r -> (3, ...) stored values that read back to exactly `values` where possible.

    For each value the stored number closest to value/scale whose product with the scale
    equals the value is chosen (searched within 2 ulps); a value no stored number reproduces
    is within 1 ulp of its read-back. NaN -> `MISSING_STORED`.
    """
    scales = np.array(MERL_SCALES).reshape(3, *([1] * (values.ndim - 1)))
    target = np.moveaxis(values, -1, 0)
    missing = np.isnan(target)
    target = np.where(missing, 0.0, target)
    stored = target / scales
    scale_of = np.broadcast_to(scales, target.shape)
    miss = np.nonzero(stored * scales != target)  # only these need a search
    want, scale, first = target[miss], scale_of[miss], stored[miss]
    best = first.copy()
    found = np.zeros(first.shape, dtype=bool)
    up, down = first, first
    for _ in range(2):  # nearest first: +1, -1, +2, -2 ulps
        up, down = np.nextafter(up, np.inf), np.nextafter(down, -np.inf)
        for candidate in (up, down):
            hit = ~found & (candidate * scale == want)
            best = np.where(hit, candidate, best)
            found |= hit
    stored[miss] = best
    return np.where(missing, MISSING_STORED, stored)


def representable(values: np.ndarray) -> np.ndarray:
    """`values` (..., 3) rounded to what a MERL file stores (write then read gives them back)."""
    stored = _to_stored(np.asarray(values, dtype=np.float64))
    scales = np.array(MERL_SCALES).reshape(3, *([1] * (stored.ndim - 1)))
    out = np.where(stored < 0, np.nan, stored * scales)
    return np.moveaxis(out, 0, -1)


def representable_ceiling(limit: float) -> np.ndarray:
    """(3,) per channel: the largest f_r <= `limit` that a MERL file stores exactly."""
    caps = []
    for channel in range(3):
        x = float(limit)
        while True:
            probe = np.full(3, x)
            value = representable(probe[None])[0, channel]
            if value <= limit:
                caps.append(value)
                break
            x = float(np.nextafter(x, -np.inf))
    return np.array(caps)


def write_merl(table: MERLTable, path: str | os.PathLike, *, force: bool = False) -> None:
    """Write `table` as a MERL `.binary` file plus its metadata sidecar, atomically together.

    An existing file is replaced only with `force`. Values must be >= 0 or NaN (missing).
    Both files are written to temporary files first and renamed together
    (`brdf.outputs.replace_together`): when either write fails, neither final file is
    changed and nothing is left behind. `OutputError` for an unwritable location (a
    directory at `path` or at its sidecar's path, a missing folder, ...).
    """
    values = table.values
    if np.any(np.isinf(values)) or np.any(values < 0) or np.any(values > MAX_REFLECTANCE):
        raise InvalidParameterError(
            f"MERL table: values must be finite, >= 0 and <= {MAX_REFLECTANCE:g}, or NaN"
        )
    path = Path(path)
    side = sidecar_path(path)
    check_output_file(path, force=force)
    check_output_file(side, force=True)
    stored = _to_stored(values).astype("<f8")
    metadata = dict(table.metadata)
    metadata["format"] = "merl"
    metadata.setdefault("bin_position", "centre")
    metadata.pop("source", None)  # read_merl records the file it read
    text = metadata_json(metadata)

    def write_table(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            handle.write(_HEADER.tobytes())
            handle.write(np.ascontiguousarray(stored).tobytes())

    def write_side(tmp: Path) -> None:
        tmp.write_text(text + "\n", encoding="utf-8")

    replace_together([(path, write_table), (side, write_side)])


def lookup(table: MERLTable, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """Nearest-bin f_r (..., 3) at direction pairs (..., 3).

    NaN where the cell is missing; 0 where either direction is at or below the horizon.
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    i_th, i_td, i_pd = merl_indices(wi, wo)
    values = table.values[i_th, i_td, i_pd]
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    return np.where(above[..., None], values, 0.0)
