"""The catalog benchmark: `fit --catalog` as a user runs it, timed end to end.

Every catalog material is measured on the full MERL grid and fitted with each model by
`fitting.fit_many` in one process, one material at a time, as `brdf-fit fit --catalog`
does: the wall time of the run (the synthesis timed apart), the compile time the fits paid
(none when the persistent cache is warm), and the peak growth of resident memory over the
run (data included).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from brdf import MODELS
from fitting import FitOptions, fit_many

from .bench import measure_peak

CATALOG_MODELS = tuple(MODELS)
"""Every registry model, as `fit --catalog --models` with all of them."""


@dataclass(frozen=True)
class CatalogRecord:
    """`fit --catalog` figures: `wall_s` the whole run (synthesis, of which `synthesis_s`,
    and fits), `fit_time_s` the fits' own `time_s` summed, `compile_s` what they paid."""

    materials: int
    models: tuple[str, ...]
    stride: int
    synthesis_s: float
    wall_s: float
    fit_time_s: float
    compile_s: float
    peak_mib: float
    converged: int
    fits: int

    def to_record(self) -> dict:
        return {**asdict(self), "models": list(self.models)}


def run_catalog_bench(
    materials: Sequence[str] | None = None,
    models: Sequence[str] = CATALOG_MODELS,
    *,
    stride: int = 1,
    options: FitOptions | None = None,
) -> CatalogRecord:
    """Synthesise `materials` (default: the whole catalog) and fit them all with `models`."""
    from scenes import CATALOG, load_data

    names = list(materials or CATALOG)

    synthesis = []

    def datasets():  # one at a time, as `brdf-fit fit --catalog` streams them
        for name in names:
            t0 = time.perf_counter()
            data = load_data(name, stride=stride)
            synthesis.append(time.perf_counter() - t0)
            yield data
            del data  # not held while the next one is synthesised

    def run():
        start = time.perf_counter()
        results = fit_many(datasets(), models, options)
        return results, time.perf_counter() - start

    (results, wall_s), peak = measure_peak(run)
    synthesis_s = sum(synthesis)
    return CatalogRecord(
        materials=len(names),
        models=tuple(models),
        stride=int(stride),
        synthesis_s=synthesis_s,
        wall_s=wall_s,
        fit_time_s=sum(r.time_s for r in results),
        compile_s=sum(r.compile_s for r in results),
        peak_mib=peak,
        converged=sum(r.status == "converged" for r in results),
        fits=len(results),
    )


def catalog_markdown(record: CatalogRecord) -> str:
    r = record
    return (
        "| catalog fit | materials x models | wall (s) | of which synthesis (s) | fits' time_s "
        "(s) | compile (s) | peak mem growth (MiB) | converged |\n"
        "|---|---|---|---|---|---|---|---|\n"
        f"| {', '.join(r.models)} (stride {r.stride}) | {r.materials} x {len(r.models)} | "
        f"{r.wall_s:.1f} | {r.synthesis_s:.1f} | {r.fit_time_s:.1f} | {r.compile_s:.1f} | "
        f"{r.peak_mib:.0f} | {r.converged}/{r.fits} |\n"
    )
