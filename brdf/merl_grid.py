"""The MERL half/difference grid: cell directions, index math and cell measures.

Index math (the reference's `BRDFRead.cpp`): theta_half -> ``floor(sqrt(theta_h / (pi/2) * 90 *
90))``, theta_diff -> ``floor(theta_d / (pi/2) * 90)``, phi_diff -> (+pi if negative,
reciprocity) ``floor(phi_d / pi * 180)``, each clamped to its range; nearest bin, no
interpolation. Half/difference angles (Rusinkiewicz 1998) are computed as in the reference,
except that polar angles use ``atan2(|xy|, z)`` instead of ``acos(z)`` (same value, no
precision loss near 0).

Bin position: the direction pair a cell stands for. ``"centre"`` (default) puts it at the
middle of the cell in index space: theta_h = ((i + 0.5) / 90)^2 pi/2 (theta_half's bins are
not uniform), theta_d = (j + 0.5) / 90 * pi/2, phi_d = (k + 0.5) / 180 * pi. ``"edge"`` puts it
at the lower edge, nudged inwards by `EDGE_OFFSET` of a bin (in index units) so that
floating-point rounding cannot move it into the neighbouring bin (at theta_d = 0 all phi_d
edges would be the same direction pair). phi_half is 0 for grid directions.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from .checks import BIN_POSITIONS, check_bin_position  # noqa: F401  (re-exported)

MERL_SHAPE = (90, 90, 180)
"""Cells along theta_half, theta_diff, phi_diff."""
N_CELLS = MERL_SHAPE[0] * MERL_SHAPE[1] * MERL_SHAPE[2]
EDGE_OFFSET = 1e-4
"""Inward nudge of "edge" directions, as a fraction of a bin (index units)."""
PHI_FOLD = 2.0
"""phi_diff covers [0, pi): each cell also stands for phi_diff + pi (reciprocity)."""


def _index_coordinates(bin_position: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    offset = 0.5 if bin_position == "centre" else EDGE_OFFSET
    return tuple(np.arange(n) + offset for n in MERL_SHAPE)


def grid_angles(bin_position: str = "centre") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta_half (90,), theta_diff (90,), phi_diff (180,) in radians of each cell's pair."""
    check_bin_position(bin_position)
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
    arrays, shared by every caller while any holds them (`_held`)."""
    check_bin_position(bin_position)
    wi, wo = (_HELD.get((name, bin_position)) for name in ("wi", "wo"))
    if wi is None or wo is None:
        wi, wo = cell_directions(bin_position, slice(None))
        for name, a in (("wi", wi), ("wo", wo)):
            _held((name, bin_position), a)
    return wi.reshape(*MERL_SHAPE, 3), wo.reshape(*MERL_SHAPE, 3)


_HELD: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
"""The grid's shared read-only arrays, (name, bin position) -> the array that owns its
memory, while anything holds them (or a view of them): computed again when nothing does,
so that a process does not keep 80 MB of them for its life."""


def _held(key: tuple, a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    _HELD[key] = a
    return a


_ROW = MERL_SHAPE[1] * MERL_SHAPE[2]
"""Cells per theta_half."""


def _pair(dx, dy, dz, cos_h, sin_h) -> tuple[np.ndarray, np.ndarray]:
    """wi, wo (..., 3): the difference vector (dx, dy, dz) and its mirror (-dx, -dy, dz)
    rotated by theta_half about +y (`directions_from_half_diff`'s operations)."""
    wi = np.stack([dx * cos_h + dz * sin_h, dy, dz * cos_h - dx * sin_h], axis=-1)
    wo = np.stack([-dx * cos_h + dz * sin_h, -dy, dz * cos_h + dx * sin_h], axis=-1)
    return wi, wo


def cell_directions(bin_position: str, cells: slice | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """wi, wo (n, 3) of the cells `cells` (a slice of the flat cell order, or their flat
    indices): the values `grid_directions` holds there (`directions_from_half_diff`, the
    same operations on the same numbers), computed without the whole grid."""
    check_bin_position(bin_position)
    theta_h, theta_d, phi_d = grid_angles(bin_position)
    sin_td, cos_td = np.sin(theta_d), np.cos(theta_d)
    cos_pd, sin_pd = np.cos(phi_d), np.sin(phi_d)
    cos_h, sin_h = np.cos(theta_h), np.sin(theta_h)
    if not isinstance(cells, slice):  # scattered cells: their own angles
        i_h, rest = np.divmod(np.asarray(cells), _ROW)
        i_d, i_p = np.divmod(rest, MERL_SHAPE[2])
        dx, dy = sin_td[i_d] * cos_pd[i_p], sin_td[i_d] * sin_pd[i_p]
        return _pair(dx, dy, cos_td[i_d], cos_h[i_h], sin_h[i_h])
    start, stop, step = cells.indices(N_CELLS)
    if step != 1:
        return cell_directions(bin_position, np.arange(start, stop, step))
    # whole theta_half rows (one (90, 180) plane of difference vectors), then cut
    first, last = start // _ROW, -(-stop // _ROW)
    dx = (sin_td[:, None] * cos_pd).reshape(-1)
    dy = (sin_td[:, None] * sin_pd).reshape(-1)
    dz = np.repeat(cos_td, MERL_SHAPE[2])
    wi, wo = np.empty((max(stop - start, 0), 3)), np.empty((max(stop - start, 0), 3))
    for i in range(first, last):
        rows = slice(max(start - i * _ROW, 0), min(stop - i * _ROW, _ROW))
        out = slice(i * _ROW + rows.start - start, i * _ROW + rows.stop - start)
        wi[out], wo[out] = _pair(dx[rows], dy[rows], dz[rows], cos_h[i], sin_h[i])
    return wi, wo


def _views(a: object, shared: np.ndarray, shape: tuple[int, ...]) -> bool:
    """`a` is a read-only float64 C-order view of all of `shared`, of shape `shape`."""
    return (
        isinstance(a, np.ndarray)
        and not a.flags.writeable
        and a.dtype == np.float64
        and a.shape == shape
        and a.flags.c_contiguous
        and a.ctypes.data == shared.ctypes.data
    )


def grid_position_of(wi: object, wo: object) -> str | None:
    """The bin position whose full cached grid `wi` and `wo` (N_CELLS, 3) are, in cell order
    (read-only views of `grid_directions`' arrays, as `MERLTable.to_samples` gives at
    stride 1), or None. Lets a fit reuse what it derived from the grid once, for every table
    of the same grid; copies and subsets are never recognised."""
    for position in BIN_POSITIONS:
        grid_wi, grid_wo = (_HELD.get((name, position)) for name in ("wi", "wo"))
        if grid_wi is None or grid_wo is None:
            continue
        if _views(wi, grid_wi, (N_CELLS, 3)) and _views(wo, grid_wo, (N_CELLS, 3)):
            return position
    return None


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


def shared_cell_weights() -> np.ndarray:
    """`cell_weights` as one read-only array shared while anything holds it (what
    `MERLTable.to_samples` gives at stride 1, so that fits can recognise it with
    `is_shared_cell_weights`)."""
    weights = _HELD.get(("weights",))
    return _held(("weights",), cell_weights()) if weights is None else weights


def is_shared_cell_weights(weights: object) -> bool:
    """`weights` is a read-only view of all of `shared_cell_weights`, flattened in cell order."""
    shared = _HELD.get(("weights",))
    return shared is not None and _views(weights, shared, (N_CELLS,))
