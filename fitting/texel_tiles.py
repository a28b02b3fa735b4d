"""Texel maps from per-texel samples: tiles of texels, fitted tile by tile, over devices.

The tile API, three pure functions a scheduler can run anywhere (a tile is a few MB of
numpy arrays; Dask's ``client.map(fit_tile, ...)`` takes them as they are):

1. `make_tiles(texel, n_texels, options)`: the texels that have samples, ordered by their
   sample count and cut into tiles of `TexelOptions.chunk` texels, each padded to S
   samples (the next power of two of its largest count, at least 8, at most
   `max_samples`, beyond which a texel's samples are thinned evenly): `TileIndex` records
   (texel ids, sample rows);
2. `tile_arrays(index, wi, wo, y, a)` -> `fitting.texels.Tile`, and
   `fitting.texels.fit_tile(model, tile, options)` -> `fitting.texels.TileFit`;
3. `assemble(model, size, indices, fits)` -> `TexelMaps`: every texel's maps, the texels
   without samples ``undetermined`` with NaN parameters.

`fit_texels` runs the three in this process. With several devices (`devices`, default
every device JAX sees) the texels are sharded over them by tiles: one thread per device
takes every n-th tile, its arrays on that device, and each device runs its own tiles'
Newton loops, so no device waits for another's slowest texel (a `jax.shard_map` of the
tile's kernels over a ``('texels',)`` mesh did the same with one tile split over the
devices, but with the normals' search XLA's CPU runtime stalled with two devices). On a
CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (or
``jax.config.update('jax_num_cpu_devices', N)``) before JAX starts gives N devices, one
core each.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from brdf.checks import check_integer
from brdf.registry import get_model

from .texels import RESTART_FACTOR, STATUSES, TexelOptions, Tile, TileFit, fit_tile

MAX_SAMPLES = 256
MIN_SAMPLE_PAD = 8
NEIGHBOUR_PASSES = 2
"""Passes that search poor texels again from their neighbours' solutions (`fit_texels`)."""


@dataclass(frozen=True, eq=False)
class TileIndex:
    """Which texels a tile holds (C,) and, per texel, its S sample rows (C, S; -1 pads)."""

    texels: np.ndarray
    rows: np.ndarray


@dataclass(frozen=True, eq=False)
class TexelMaps:
    """Every texel's fit (flat, row-major texel index over size x size): params and stderr
    name -> (n, C); normal (n, 3); loss, energy, count, steps, status (n,); z (n, q) the
    search variables; time_s the fit's wall time; model the registry model."""

    model: str
    size: int
    params: dict
    stderr: dict
    normal: np.ndarray
    loss: np.ndarray
    energy: np.ndarray
    count: np.ndarray
    steps: np.ndarray
    status: np.ndarray
    z: np.ndarray
    time_s: float = 0.0

    def status_counts(self) -> dict[str, int]:
        flat = np.bincount(self.status.astype(np.int64), minlength=len(STATUSES))
        return {name: int(flat[i]) for i, name in enumerate(STATUSES)}

    def relative_error(self) -> float:
        """sqrt(sum of the texels' losses / their energy): the fit's relative L2 on the
        images' used pixels."""
        ok = np.isfinite(self.loss)
        total = float(np.sum(self.energy[ok]))
        return float(np.sqrt(max(float(np.sum(self.loss[ok])), 0.0) / total)) if total > 0 else 0.0


def _pad_size(count: int, max_samples: int) -> int:
    size = MIN_SAMPLE_PAD
    while size < min(count, max_samples):
        size *= 2
    return size


def make_tiles(
    texel: np.ndarray, n_texels: int, options: TexelOptions, *, max_samples: int = MAX_SAMPLES
) -> list[TileIndex]:
    """The tiles of the texels that have samples (see the module docstring)."""
    check_integer("max_samples", max_samples, MIN_SAMPLE_PAD, 1 << 16)
    texel = np.asarray(texel, dtype=np.int64)
    order = np.argsort(texel, kind="stable")
    counts = np.bincount(texel, minlength=n_texels)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    have = np.flatnonzero(counts)
    have = have[np.argsort(-counts[have], kind="stable")]
    tiles = []
    for begin in range(0, have.size, options.chunk):
        ids = have[begin : begin + options.chunk]
        width = _pad_size(int(counts[ids].max()), max_samples)
        rows = np.full((ids.size, width), -1, dtype=np.int64)
        for k, t in enumerate(ids):
            mine = order[offsets[t] : offsets[t + 1]]
            if mine.size > width:
                mine = mine[np.linspace(0, mine.size - 1, width).round().astype(np.int64)]
            rows[k, : mine.size] = mine
        tiles.append(TileIndex(ids, rows))
    return tiles


def tile_arrays(index: TileIndex, wi, wo, y, a) -> Tile:
    """The padded samples of one tile (padding: a = 0, directions +z)."""
    rows = np.where(index.rows < 0, 0, index.rows)
    pad = index.rows < 0
    up = np.array([0.0, 0.0, 1.0])
    return Tile(
        np.where(pad[..., None], up, wi[rows]),
        np.where(pad[..., None], up, wo[rows]),
        np.where(pad[..., None], 0.0, y[rows]),
        np.where(pad, 0.0, a[rows]),
    )


def assemble(model: str, size: int, indices: Sequence[TileIndex], fits: Sequence[TileFit],
             time_s: float = 0.0) -> TexelMaps:  # fmt: skip
    """The `TexelMaps` of the tiles' fits; texels in no tile are ``undetermined``."""
    m = get_model(model)
    n = size * size
    widths = {p.name: 3 if p.colour else 1 for p in m.parameters}
    params = {k: np.full((n, w), np.nan) for k, w in widths.items()}
    stderr = {k: np.full((n, w), np.inf) for k, w in widths.items()}
    normal = np.tile(np.array([0.0, 0.0, 1.0]), (n, 1))
    loss, energy = np.zeros(n), np.zeros(n)
    count, steps = np.zeros(n, np.int64), np.zeros(n, np.int64)
    status = np.full(n, STATUSES.index("undetermined"), np.int8)
    z = np.zeros((n, fits[0].z.shape[1] if fits else 0))
    for index, fit in zip(indices, fits, strict=True):
        ids = index.texels
        for k in widths:
            params[k][ids] = np.asarray(fit.params[k]).reshape(ids.size, -1)
            stderr[k][ids] = np.asarray(fit.stderr[k]).reshape(ids.size, -1)
        normal[ids], loss[ids], energy[ids] = fit.normal, fit.loss, fit.energy
        count[ids], steps[ids], status[ids], z[ids] = fit.count, fit.steps, fit.status, fit.z
    return TexelMaps(m.name, int(size), params, stderr, normal, loss, energy, count, steps, status,
                     z, time_s)  # fmt: skip


def poor_texels(maps: TexelMaps) -> np.ndarray:
    """Texels whose relative loss is more than `RESTART_FACTOR` times the median and above
    1e-10 (a local minimum, most likely, where the neighbours fit)."""
    fitted = maps.count > 0
    relative = np.where(fitted, maps.loss / np.maximum(maps.energy, 1e-300), 0.0)
    if not np.any(fitted):
        return np.zeros_like(fitted)
    return fitted & (relative > max(1e-10, RESTART_FACTOR * float(np.median(relative[fitted]))))


def neighbour_starts(maps: TexelMaps, poor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(texels, z): each poor texel with a fitted 8-neighbour that is not poor, and the search
    variables of its neighbour of lowest relative loss."""
    size = maps.size
    relative = np.where(maps.count > 0, maps.loss / np.maximum(maps.energy, 1e-300), np.inf)
    relative = np.where(poor, np.inf, relative).reshape(size, size)
    padded = np.pad(relative, 1, constant_values=np.inf)
    rows, cols = np.divmod(np.flatnonzero(poor), size)
    offsets = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    scores = np.stack([padded[rows + 1 + dr, cols + 1 + dc] for dr, dc in offsets], axis=1)
    best = np.argmin(scores, axis=1)
    ok = np.isfinite(scores[np.arange(rows.size), best])
    dr = np.array([o[0] for o in offsets])[best]
    dc = np.array([o[1] for o in offsets])[best]
    source = (rows + dr) * size + (cols + dc)
    return (rows * size + cols)[ok], maps.z[source[ok]]


def use_cpu_devices(n: int) -> list:
    """Ask for `n` CPU devices (one core each) where JAX's CPU backend has not started yet
    (``jax_num_cpu_devices``; an ``XLA_FLAGS`` device count set before JAX starts wins);
    returns the devices JAX sees."""
    import jax

    check_integer("devices", n, 1, 1024)
    try:
        if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
            jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:  # the backend has started: its devices stay
        pass
    return list(jax.devices())


def fit_texels(
    model: str,
    texel: np.ndarray,
    wi: np.ndarray,
    wo: np.ndarray,
    y: np.ndarray,
    a: np.ndarray,
    size: int,
    options: TexelOptions | None = None,
    *,
    devices: Sequence | None = None,
    max_samples: int = MAX_SAMPLES,
    progress: Callable[[int, int], None] | None = None,
    map_tiles: Callable | None = None,
) -> TexelMaps:
    """Fit `model` to every texel of a size x size grid from its samples.

    **Arguments:**

    - `model`: a registry model name.
    - `texel`: (N,) each sample's flat texel index (row-major, row = v).
    - `wi`, `wo`: (N, 3) local unit directions; `y`: (N, 3) targets (f_r cos theta_i);
      `a`: (N,) weights (see `fitting.texels`).
    - `size`: texels per side.
    - `options`: `TexelOptions`.
    - `devices`: the devices to shard tiles over (None: all JAX sees; one: no sharding).
    - `max_samples`: samples per texel at most (more are thinned evenly).
    - `progress`: called with (tiles done, tiles) after each tile.
    - `map_tiles`: fits the tiles elsewhere instead of on `devices`:
      ``map_tiles(model, tiles, options)`` takes the tiles' `Tile`s (a lazy iterator, in
      order) and yields ``(tile number, fit_tile(model, tile, options))`` as each
      completes (`studies.cluster.texels`: one task per tile on a Dask cluster). The
      neighbour passes stay on the first of `devices`.

    **Returns:**

    The `TexelMaps`.
    """
    import jax

    options = options or TexelOptions()
    start = time.perf_counter()
    devices = list(jax.devices() if devices is None else devices)
    indices = make_tiles(texel, size * size, options, max_samples=max_samples)
    arrays = [np.asarray(x, dtype=np.float64) for x in (wi, wo, y, a)]
    if map_tiles is None:
        fits = _fit_tiles(model, indices, arrays, options, devices, progress)
    else:
        fits = [None] * len(indices)
        tiles = (tile_arrays(index, *arrays) for index in indices)
        for done, (k, fit) in enumerate(map_tiles(model, tiles, options), start=1):
            fits[k] = fit
            if progress is not None:
                progress(done, len(indices))
    maps = assemble(model, size, indices, fits)
    for _ in range(NEIGHBOUR_PASSES):
        maps, improved = _neighbour_pass(model, maps, indices, fits, arrays, options, devices[0])
        if not improved:
            break
    return dataclasses.replace(maps, time_s=time.perf_counter() - start)


def _fit_tiles(model, indices, arrays, options, devices, progress) -> list[TileFit]:
    """Every tile's fit; with several devices, one thread per device takes the tiles in
    turn (each tile's arrays on its device)."""
    if len(devices) == 1 or len(indices) == 1:
        fits = []
        for k, index in enumerate(indices):
            fits.append(fit_tile(model, tile_arrays(index, *arrays), options, device=devices[0]))
            if progress is not None:
                progress(k + 1, len(indices))
        return fits
    fits: list = [None] * len(indices)
    lock = threading.Lock()
    done = [0]

    def work(device, share):
        for k in share:
            fits[k] = fit_tile(model, tile_arrays(indices[k], *arrays), options, device=device)
            with lock:
                done[0] += 1
                if progress is not None:
                    progress(done[0], len(indices))

    shares = [range(j, len(indices), len(devices)) for j in range(len(devices))]
    with ThreadPoolExecutor(len(devices)) as pool:
        for future in [
            pool.submit(work, d, share) for d, share in zip(devices, shares, strict=True)
        ]:
            future.result()
    return fits


def _neighbour_pass(model, maps: TexelMaps, indices, fits, arrays, options, device):
    """Search the poor texels again from their best neighbours' solutions (spatial
    coherence: a texture is mostly smooth); keep what lowers the loss."""
    texels, z = neighbour_starts(maps, poor_texels(maps))
    if texels.size == 0:
        return maps, 0
    rows = {int(t): r for index in indices for t, r in zip(index.texels, index.rows, strict=True)}
    width = max(index.rows.shape[1] for index in indices)
    table = np.full((texels.size, width), -1, np.int64)
    for k, t in enumerate(texels):
        table[k, : rows[int(t)].size] = rows[int(t)]
    index = TileIndex(texels, table)
    fit = fit_tile(model, tile_arrays(index, *arrays), options, starts=z, device=device)
    better = fit.loss < maps.loss[texels]
    if not np.any(better):
        return maps, 0
    keep = TileIndex(texels[better], table[better])
    picked = TileFit(*(
        {k: v[better] for k, v in field.items()} if isinstance(field, dict) else field[better]
        for field in fit
    ))  # fmt: skip
    merged = assemble(model, maps.size, [*indices, keep], [*fits, picked])
    return merged, int(np.count_nonzero(better))
