"""The report on a Dask cluster: one task per material (its synthesis, fits, figures, renders
and real-time figure), the page written here once every task has ended.

A task runs the material's stages exactly as `studies.report.build_report` runs them in
this process (`studies.report.report_material`, with its drawing thread), into a
temporary folder of its worker; it sends back the `MaterialReport` and the bytes of every
file it wrote (figures, renders), and this process writes them atomically under
``out_dir``, so the report folder need not be one the workers can see. A catalog name
travels as it is; a MERL ``.binary`` file as its absolute path, which the workers must see
(the same machine, or a shared file system); the report records that path. The pages,
``params.json/.csv/.md``, ``metric_losses.json`` and ``renders/errors.json`` are written
once every task has ended, in the order of the materials, as `build_report` writes them.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from .tasks import DEFAULT_RETRIES, iter_tasks, use_caches


def build_report_distributed(
    materials: Sequence[str] | None = None,
    *,
    client=None,
    out_dir: str | os.PathLike,
    progress: bool = True,
    cache_dir: str | os.PathLike | None = None,
    retries: int = DEFAULT_RETRIES,
    **settings,
):
    """`studies.report.build_report` with one task per material on `client`'s cluster.

    **Arguments:**

    - `materials`, `out_dir`, `progress` and `settings` (``models``, ``options``,
      ``scenes``, ``settings``, ``stride``, ``bin_position``, ``lobe_scale``,
      ``slice_scale``): as `build_report`'s, checked before any task starts.
    - `client`: a `distributed.Client` (`studies.cluster.open_client`), or None to build
      the report in this process (`build_report` itself, with no Dask).
    - `cache_dir`: the workers' compilation and traced-solver caches (``cache_dir/jax``,
      ``cache_dir/traced``); None: each worker's own ``~/.cache/brdf-fit``.
    - `retries`: re-runs of a task that failed with something other than a `BRDFError`.

    **Returns:**

    The `studies.Report`, equal to `build_report`'s but for the measured times (and a MERL
    file's path, recorded as absolute).
    """
    from studies.report import build_report

    if client is None:
        return build_report(materials, out_dir=out_dir, progress=progress, **settings)
    from tqdm import tqdm

    from brdf.outputs import prepare_output_dir
    from studies.report import plan_report, write_report

    t_start = time.perf_counter()
    specs, plan = plan_report(materials, **settings)
    cache = None if cache_dir is None else str(Path(cache_dir).absolute())
    out = prepare_output_dir(out_dir)
    reports: dict[int, object] = {}
    show = progress and sys.stderr.isatty()
    with tqdm(total=len(specs), desc="report", unit="material", disable=not show,
              leave=False) as bar:  # fmt: skip
        for index, (report, files) in iter_tasks(
            _report_task, [_portable(spec) for spec in specs], plan, cache, client=client,
            retries=retries, name="report",
        ):  # fmt: skip
            _write_files(out, files)
            reports[index] = report
            bar.set_postfix_str(report.material, refresh=False)
            bar.update(1)
        ordered = [reports[i] for i in range(len(specs))]
        return write_report(out, ordered, plan.describe(specs), t_start)


def _portable(spec: str) -> str:
    """A catalog name as it is, a MERL file's path made absolute."""
    return os.path.abspath(spec) if spec.lower().endswith(".binary") else spec


def _report_task(spec: str, plan, cache_dir: str | None) -> tuple:
    """One material's stages, on a worker: its `MaterialReport` and ``{relative path: bytes}``
    of the files its stages wrote."""
    from studies.report import report_material

    use_caches(cache_dir)
    folder = Path(tempfile.mkdtemp(prefix="brdf-report-"))
    try:
        report = report_material(spec, plan, folder)
        files = {
            path.relative_to(folder).as_posix(): path.read_bytes()
            for path in sorted(folder.rglob("*"))
            if path.is_file()
        }
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return report, files


def _write_files(out: Path, files: dict[str, bytes]) -> None:
    """A task's files under `out`, each atomically, their folders made as needed."""
    from brdf.outputs import atomic_output

    for name, data in files.items():
        target = out / name
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(target) as tmp:
            tmp.write_bytes(data)
