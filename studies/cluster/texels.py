"""Tiles of texels as tasks on a Dask cluster: `fit-svbrdf`'s per-texel fits, one task per
tile (`fitting.texel_tiles`).

A tile travels as arrays (its texels' padded samples: `fitting.texels.Tile`, at most
``chunk x max_samples`` of them, 21 MB for 4096 texels of 64 samples), through the
scheduler, which keeps them until the task has ended (so that it can run it again if its
worker dies); the worker fits it with `fitting.texels.fit_tile` on its default device and
sends back the `TileFit`. The tiles are cut here (`fitting.texel_tiles.make_tiles`) and
made one at a time as the tasks take them, so this process holds the samples and at most
two tiles per worker thread. The maps are assembled here from the fits, in tile order, as
`fit_texels` assembles them in this process; the neighbour passes (the poor texels
searched again from their neighbours) run here too.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from .tasks import DEFAULT_RETRIES, iter_tasks, use_caches


def tile_mapper(
    client,
    *,
    cache_dir: str | os.PathLike | None = None,
    retries: int = DEFAULT_RETRIES,
) -> Callable[..., Iterator[tuple[int, object]]]:
    """The `map_tiles` of `fitting.texel_tiles.fit_texels` (and `studies.svbrdf.fit_svbrdf`)
    that fits each tile as a task on `client`'s cluster (a `distributed.Client`).

    **Arguments:**

    - `client`: the cluster's client (`studies.cluster.open_client`).
    - `cache_dir`: the workers' compilation caches (``cache_dir/jax``); None: each
      worker's own ``~/.cache/brdf-fit``.
    - `retries`: re-runs of a task that failed with something other than a `BRDFError`.
    """
    cache = None if cache_dir is None else str(Path(cache_dir).absolute())

    def map_tiles(model: str, tiles: Iterable, options) -> Iterator[tuple[int, object]]:
        return iter_tasks(_tile_task, tiles, model, options, cache, client=client,
                          retries=retries, name="tile")  # fmt: skip

    return map_tiles


def _tile_task(tile, model: str, options, cache_dir: str | None):
    """One tile's fit, on a worker."""
    from fitting.texels import fit_tile

    use_caches(cache_dir)
    return fit_tile(model, tile, options)
