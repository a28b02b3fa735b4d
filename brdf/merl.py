"""The MERL BRDF table: reader, writer, grid directions, cell weights and nearest-bin lookup.

Format, exactly as MERL's reference reader `BRDFRead.cpp`: a header of three little-endian
int32 dimensions ``90 90 180`` (theta_half, theta_diff, phi_diff), then 3 x 1,458,000
little-endian float64: all red, then all green, then all blue (34,992,012 bytes). Cell
``(i_th, i_td, i_pd)`` is at ``i_pd + i_td * 180 + i_th * 180 * 90``. Stored values are scaled
on read by 1/1500 (red), 1.15/1500 (green), 1.66/1500 (blue). Negative stored values mark
cells that were not measured: they are NaN in memory and written back as -1 (stored units).

Index math (the reference's): theta_half -> ``floor(sqrt(theta_h / (pi/2) * 90 * 90))``,
theta_diff -> ``floor(theta_d / (pi/2) * 90)``, phi_diff -> (+pi if negative, reciprocity)
``floor(phi_d / pi * 180)``, each clamped to its range; nearest bin, no interpolation.
Half/difference angles (Rusinkiewicz 1998) are computed as in the reference, except that
polar angles use ``atan2(|xy|, z)`` instead of ``acos(z)`` (same value, no precision loss
near 0).

Bin position: the direction pair a cell stands for. ``"centre"`` (default) puts it at the
middle of the cell in index space: theta_h = ((i + 0.5) / 90)^2 pi/2 (theta_half's bins are
not uniform), theta_d = (j + 0.5) / 90 * pi/2, phi_d = (k + 0.5) / 180 * pi. ``"edge"`` puts it
at the lower edge, nudged inwards by `EDGE_OFFSET` of a bin (in index units) so that
floating-point rounding cannot move it into the neighbouring bin (at theta_d = 0 all phi_d
edges would be the same direction pair). phi_half is 0 for grid directions.

Metadata is kept in a JSON sidecar ``FILE.binary.json`` (keys sorted); a file without one
(e.g. a real MERL file) reads with ``bin_position`` ``"centre"`` assumed.
"""

from __future__ import annotations

import functools
import math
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
from .outputs import check_output_file, replace_together
from .samples import MAX_REFLECTANCE, Samples, metadata_json

MERL_SHAPE = (90, 90, 180)
"""Cells along theta_half, theta_diff, phi_diff."""
BIN_POSITIONS = ("centre", "edge")
N_CELLS = MERL_SHAPE[0] * MERL_SHAPE[1] * MERL_SHAPE[2]
MERL_SCALES = (1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0)
"""Stored value times scale = f_r (1/sr), per channel R, G, B."""
HEADER_BYTES = 12
MERL_FILE_BYTES = HEADER_BYTES + 3 * N_CELLS * 8
MAX_SIDECAR_BYTES = 1024 * 1024
MISSING_STORED = -1.0
"""Stored value written for a missing (NaN) cell."""
EDGE_OFFSET = 1e-4
"""Inward nudge of "edge" directions, as a fraction of a bin (index units)."""
PHI_FOLD = 2.0
"""phi_diff covers [0, pi): each cell also stands for phi_diff + pi (reciprocity)."""

_HEADER = np.array(MERL_SHAPE, dtype="<i4")


@dataclass(frozen=True, eq=False)
class MERLTable:
    """A MERL table: f_r (1/sr) on the half/difference grid.

    values: (90, 90, 180, 3) float64 RGB f_r, NaN where missing (negative on disk); read-only.
    metadata: provenance (material, source, bin_position, noise, seed, ...).
    """

    values: np.ndarray
    metadata: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        values = np.array(self.values, dtype=np.float64)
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
        _check_bin_position(position)
        if recorded is not None and position != recorded:
            source = self.metadata.get("source") or self.metadata.get("material", "table")
            warnings.warn(
                f"{source}: recorded with bin position {recorded!r}, read as {position!r} as asked",
                InputWarning,
                stacklevel=2,
            )
        if not isinstance(stride, int | np.integer) or stride < 1:
            raise InvalidParameterError(f"stride: {stride!r}, expected an integer >= 1")
        wi, wo = grid_directions(position)
        step = slice(None, None, int(stride))
        weights = cell_weights()
        for axis, n in enumerate(MERL_SHAPE):
            weights = np.add.reduceat(weights, np.arange(0, n, stride), axis=axis)
        metadata = dict(self.metadata)
        metadata.update(
            bin_position=position, assumed_bin_position=position, stride=int(stride), grid="merl"
        )
        if recorded is not None:
            metadata["recorded_bin_position"] = recorded
        return Samples(
            wi[step, step, step].reshape(-1, 3),
            wo[step, step, step].reshape(-1, 3),
            self.values[step, step, step].reshape(-1, 3),
            weights.reshape(-1),
            metadata,
        )


def _check_bin_position(bin_position: object) -> None:
    if bin_position not in BIN_POSITIONS:
        raise InvalidParameterError(
            f"bin position: {bin_position!r}, expected one of {', '.join(BIN_POSITIONS)}"
        )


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


def _index_coordinates(bin_position: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    offset = 0.5 if bin_position == "centre" else EDGE_OFFSET
    return tuple(np.arange(n) + offset for n in MERL_SHAPE)


def grid_angles(bin_position: str = "centre") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta_half (90,), theta_diff (90,), phi_diff (180,) in radians of each cell's pair."""
    _check_bin_position(bin_position)
    u_h, u_d, u_p = _index_coordinates(bin_position)
    theta_h = (u_h / MERL_SHAPE[0]) ** 2 * (math.pi / 2)
    theta_d = u_d / MERL_SHAPE[1] * (math.pi / 2)
    phi_d = u_p / MERL_SHAPE[2] * math.pi
    return theta_h, theta_d, phi_d


def _rotate_y(v: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) vectors by angle a about +y."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([x * cos_a + z * sin_a, y, z * cos_a - x * sin_a], axis=-1)


def directions_from_half_diff(
    theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """wi, wo (..., 3) of half/difference angles (broadcast together), with phi_half = 0.

    The difference vector d (and its mirror about the half vector) rotated by theta_h about
    +y: the inverse of `half_diff_angles`.
    """
    theta_h, theta_d, phi_d = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_h, theta_d, phi_d))
    )
    sin_td = np.sin(theta_d)
    dx = sin_td * np.cos(phi_d)
    dy = sin_td * np.sin(phi_d)
    dz = np.cos(theta_d)
    cos_h, sin_h = np.cos(theta_h), np.sin(theta_h)
    wi = _rotate_y(np.stack([dx, dy, dz], axis=-1), cos_h, sin_h)
    wo = _rotate_y(np.stack([-dx, -dy, dz], axis=-1), cos_h, sin_h)
    return wi, wo


def grid_directions(bin_position: str = "centre") -> tuple[np.ndarray, np.ndarray]:
    """wi, wo (90, 90, 180, 3) of every cell's direction pair (phi_half = 0); read-only
    arrays, computed once per bin position."""
    _check_bin_position(bin_position)
    return _grid_directions(bin_position)


@functools.lru_cache(maxsize=len(BIN_POSITIONS))
def _grid_directions(bin_position: str) -> tuple[np.ndarray, np.ndarray]:
    theta_h, theta_d, phi_d = grid_angles(bin_position)
    wi, wo = directions_from_half_diff(
        theta_h[:, None, None], theta_d[None, :, None], phi_d[None, None, :]
    )
    for a in (wi, wo):
        a.setflags(write=False)
    return wi, wo


def half_diff_angles(
    wi: np.ndarray, wo: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """theta_half, phi_half, theta_diff, phi_diff (radians) of direction pairs (..., 3)."""
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    theta_h = np.arctan2(np.hypot(h[..., 0], h[..., 1]), h[..., 2])
    phi_h = np.arctan2(h[..., 1], h[..., 0])
    # diff = rotate(rotate(wi, z, -phi_h), y, -theta_h), as in the reference
    c, s = np.cos(phi_h), np.sin(phi_h)
    x, y, z = wi[..., 0], wi[..., 1], wi[..., 2]
    tmp = np.stack([x * c + y * s, y * c - x * s, z], axis=-1)
    diff = _rotate_y(tmp, np.cos(theta_h), -np.sin(theta_h))
    theta_d = np.arctan2(np.hypot(diff[..., 0], diff[..., 1]), diff[..., 2])
    phi_d = np.arctan2(diff[..., 1], diff[..., 0])
    return theta_h, phi_h, theta_d, phi_d


def merl_indices(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest-bin cell indices (i_th, i_td, i_pd) of direction pairs (..., 3), int64."""
    theta_h, _, theta_d, phi_d = half_diff_angles(wi, wo)
    n_h, n_d, n_p = MERL_SHAPE
    with np.errstate(invalid="ignore"):
        th_index = np.sqrt(theta_h / (math.pi / 2.0) * n_h * n_h)
        th_index = np.where(theta_h <= 0.0, 0.0, th_index)
        td_index = theta_d / (math.pi * 0.5) * n_d
        phi_d = np.where(phi_d < 0.0, phi_d + math.pi, phi_d)
        pd_index = phi_d / math.pi * (2 * n_p) / 2
    i_th = np.clip(np.trunc(np.nan_to_num(th_index)), 0, n_h - 1).astype(np.int64)
    i_td = np.clip(np.trunc(np.nan_to_num(td_index)), 0, n_d - 1).astype(np.int64)
    i_pd = np.clip(np.trunc(np.nan_to_num(pd_index)), 0, n_p - 1).astype(np.int64)
    return i_th, i_td, i_pd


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


def cell_weights() -> np.ndarray:
    """(90, 90, 180) measure of each cell in direction-pair space (sr^2).

    dwi dwo = 4 cos(theta_d) dw_h dw_d (Rusinkiewicz change of variables), integrated
    exactly over the cell: 2 pi (phi_half) * PHI_FOLD (phi_diff and phi_diff + pi) * 4
    * [cos a_h - cos b_h] * [(sin^2 b_d - sin^2 a_d) / 2] * (pi / 180), with the true,
    non-uniform theta_half bin edges a_h = (i / 90)^2 pi/2. The cells whose pairs lie above
    the horizon on both sides sum to about (2 pi)^2, the measure of hemisphere x hemisphere.
    """
    n_h, n_d, n_p = MERL_SHAPE
    edges_h = (np.arange(n_h + 1) / n_h) ** 2 * (math.pi / 2)
    edges_d = np.arange(n_d + 1) / n_d * (math.pi / 2)
    band_h = -np.diff(np.cos(edges_h))
    band_d = np.diff(np.sin(edges_d) ** 2) / 2.0
    d_phi = math.pi / n_p
    w = 2.0 * math.pi * PHI_FOLD * 4.0 * band_h[:, None, None] * band_d[None, :, None] * d_phi
    return np.broadcast_to(w, MERL_SHAPE).copy()
