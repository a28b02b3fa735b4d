"""The catalog benchmark on a Dask cluster: `fit --catalog` as one task per material, timed
end to end here and per task on the workers.

Each task measures its material on the full MERL grid (or every `stride`-th cell) and fits
it with every model (`fitting.fit_many` on that material alone), as
`studies.bench_catalog.run_catalog_bench` does in one process; it also times itself on
its worker: its wall time, the CPU time of its worker process over the task (every thread:
Mitsuba's, XLA's, the task's), and the peak growth of that process's resident memory.
From these, the cluster's cost is the run's wall time against the tasks' own, and the CPU
per task against the in-process run's (`time` of ``brdf-fit fit --catalog``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from studies.bench_catalog import CATALOG_MODELS, CatalogRecord

from .tasks import DEFAULT_RETRIES, iter_tasks, use_caches


@dataclass(frozen=True)
class ClusterCatalogRecord(CatalogRecord):
    """`CatalogRecord`'s figures for a run on a cluster, and the tasks' own: `workers` (worker
    threads of the cluster), `tasks` (one per material), `task_wall_s` and `task_cpu_s` their
    wall and CPU times summed (on the workers), `synthesis_s` the measurements' part of the
    wall time; `peak_mib` the largest peak growth of a worker's resident memory during one
    task (data included)."""

    workers: int
    tasks: int
    task_wall_s: float
    task_cpu_s: float


@dataclass(frozen=True)
class _TaskTimes:
    results: list
    synthesis_s: float
    wall_s: float
    cpu_s: float
    peak_mib: float


def run_catalog_bench_distributed(
    materials: Sequence[str] | None = None,
    models: Sequence[str] = CATALOG_MODELS,
    *,
    client,
    stride: int = 1,
    options=None,
    cache_dir: str | os.PathLike | None = None,
    retries: int = DEFAULT_RETRIES,
) -> ClusterCatalogRecord:
    """Measure `materials` (default: the whole catalog) and fit them all with `models`, one
    task per material on `client`'s cluster (a `distributed.Client`), with `options` (a
    `fitting.FitOptions`, its defaults when None); the workers' caches in `cache_dir`
    (``cache_dir/jax``, ``cache_dir/traced``; None: each worker's ``~/.cache/brdf-fit``)."""
    from scenes import CATALOG

    names = list(materials or CATALOG)
    cache = None if cache_dir is None else str(Path(cache_dir).absolute())
    workers = max(sum(client.nthreads().values()), 1)
    start = time.perf_counter()
    tasks: dict[int, _TaskTimes] = {}
    for index, timed in iter_tasks(_catalog_task, names, list(models), options, stride,
                                   cache, client=client, retries=retries, name="bench"):  # fmt: skip
        tasks[index] = timed
    wall_s = time.perf_counter() - start
    ordered = [tasks[i] for i in range(len(names))]
    results = [r for t in ordered for r in t.results]
    return ClusterCatalogRecord(
        materials=len(names),
        models=tuple(models),
        stride=int(stride),
        synthesis_s=sum(t.synthesis_s for t in ordered),
        wall_s=wall_s,
        fit_time_s=sum(r.time_s for r in results),
        compile_s=sum(r.compile_s for r in results),
        peak_mib=max((t.peak_mib for t in ordered), default=0.0),
        converged=sum(r.status == "converged" for r in results),
        fits=len(results),
        workers=workers,
        tasks=len(ordered),
        task_wall_s=sum(t.wall_s for t in ordered),
        task_cpu_s=sum(t.cpu_s for t in ordered),
    )


def cluster_catalog_markdown(record: ClusterCatalogRecord) -> str:
    r = record
    per_task = r.task_cpu_s / r.tasks if r.tasks else 0.0
    return (
        "| catalog fit on a cluster | materials x models | workers | wall (s) | tasks' wall "
        "(s) | of which synthesis (s) | tasks' CPU (s) | CPU per task (s) | fits' time_s (s) "
        "| compile (s) | peak mem growth per task (MiB) | converged |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
        f"| {', '.join(r.models)} (stride {r.stride}) | {r.materials} x {len(r.models)} | "
        f"{r.workers} | {r.wall_s:.1f} | {r.task_wall_s:.1f} | {r.synthesis_s:.1f} | "
        f"{r.task_cpu_s:.1f} | {per_task:.2f} | {r.fit_time_s:.1f} | {r.compile_s:.1f} | "
        f"{r.peak_mib:.0f} | {r.converged}/{r.fits} |\n"
    )


def _catalog_task(name: str, models: list, options, stride: int, cache_dir) -> _TaskTimes:
    """One material measured and fitted, on a worker, timed there."""
    from fitting import fit_many
    from scenes import load_data
    from studies.bench import measure_peak

    use_caches(cache_dir)
    cpu0, wall0 = time.process_time(), time.perf_counter()

    def run():
        t0 = time.perf_counter()
        data = load_data(name, stride=stride)
        synthesis_s = time.perf_counter() - t0
        return fit_many([data], models, options), synthesis_s

    (results, synthesis_s), peak = measure_peak(run)
    return _TaskTimes(results, synthesis_s, time.perf_counter() - wall0,
                      time.process_time() - cpu0, peak)  # fmt: skip
