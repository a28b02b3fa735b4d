"""Studies as tasks on Dask.distributed: many data sets fitted, many materials measured,
one task per data set or material, on a `LocalCluster` or any scheduler, or in this process.

- `tasks`: the client (`open_client`) and the map of a task function over items
  (`iter_tasks`, `map_tasks`), with the faults, bounds and interrupts of a run; what a
  study needs to run on a cluster.
- `fits`: `fit_many_distributed`, the same records as `fitting.fit_many`, and `data_specs`
  (folders and patterns of data files).
- `measure`: `synthesize_many`, measurements written here as they arrive.
- `reports`: `build_report_distributed`, the report with one task per material.
- `bench`: `run_catalog_bench_distributed`, the catalog benchmark with one task per
  material, timed on the workers.
- `texels`: `tile_mapper`, `fit-svbrdf`'s tiles of texels as tasks.

Names load on first use (`brdf.lazy_names`); Dask is imported only when a client is opened.
"""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {
    "bench": ("ClusterCatalogRecord", "cluster_catalog_markdown", "run_catalog_bench_distributed"),
    "fits": ("Loading", "data_specs", "fit_many_distributed"),
    "measure": ("output_paths", "synthesize_many", "write_measurement"),
    "reports": ("build_report_distributed",),
    "tasks": (
        "CONNECT_TIMEOUT_S",
        "DEFAULT_RETRIES",
        "ClusterError",
        "iter_tasks",
        "map_tasks",
        "open_client",
        "use_caches",
    ),
    "texels": ("tile_mapper",),
}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
