"""Many materials measured with the virtual gonioreflectometer, one task per material, on
a Dask cluster or in this process; each measurement written here as it arrives.

The material's name or BSDF dict travels to the worker, which measures it (Mitsuba) and
sends the table or samples back as arrays (35 MB for a full MERL table); this process
writes each file atomically (`brdf.merl.write_merl`, `brdf.samples.write_samples`), so the
output folder need not be one the workers can see.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path

from brdf.errors import InvalidParameterError

from .tasks import DEFAULT_RETRIES, iter_tasks


def output_paths(materials: Sequence, out_dir: str | os.PathLike, suffix: str) -> list[Path]:
    """``out_dir/<name><suffix>`` per material (its catalog name, or its BSDF file's name;
    "custom" for inline JSON); `InvalidParameterError` when two materials share a name."""
    from scenes.specs import bsdf_spec

    paths, seen = [], {}
    for material in materials:
        name = bsdf_spec(material)[0]
        if name in seen:
            raise InvalidParameterError(
                f"materials {seen[name]!r} and {material!r} would both be written to "
                f"{name}{suffix} (name them in separate runs)"
            )
        seen[name] = material
        paths.append(Path(out_dir) / f"{name}{suffix}")
    return paths


def synthesize_many(
    materials: Iterable,
    paths: Sequence[str | os.PathLike],
    measurement: Mapping | None = None,
    *,
    client=None,
    force: bool = False,
    retries: int = DEFAULT_RETRIES,
) -> Iterator[tuple[Path, str]]:
    """Measure each material and write it to its path; ``(path, material name)`` of each
    file, as it is written.

    **Arguments:**

    - `materials`: catalog names, BSDF dicts, JSON text or ``.json`` files.
    - `paths`: one output per material: a ``.binary`` MERL table, or an ``.npz`` of samples
      (the table's cells, or scattered pairs with ``n_samples``).
    - `measurement`: `scenes.synthesize`'s options (``n_samples``, ``strategy``,
      ``bin_position``, ``noise``, ``missing_fraction``, ``clamp``, ``seed``), the same for
      every material.
    - `client`: a `distributed.Client` (`studies.cluster.open_client`), or None to measure
      here, one material after another.
    - `force`: replace existing files.
    - `retries`: re-runs of a task that failed with something other than a `BRDFError`.
    """
    measurement = dict(measurement or {})
    paths = [Path(p) for p in paths]
    for index, data in iter_tasks(_measure_task, materials, measurement, client=client,
                                  retries=retries, name="synth"):  # fmt: skip
        path = paths[index]
        write_measurement(data, path, bin_position=measurement.get("bin_position"), force=force)
        yield path, str(data.metadata.get("material", "unknown"))


def write_measurement(data, path: str | os.PathLike, *, bin_position=None, force=False) -> None:
    """Write a measured `MERLTable` (``.binary``, or its cells' samples as ``.npz``) or
    `Samples` (``.npz``) atomically."""
    from brdf.merl import MERLTable, write_merl
    from brdf.samples import write_samples

    path = Path(path)
    if isinstance(data, MERLTable):
        if path.suffix.lower() == ".binary":
            write_merl(data, path, force=force)
        else:
            write_samples(data.to_samples(bin_position=bin_position), path, force=force)
    elif path.suffix.lower() == ".binary":
        raise InvalidParameterError(f"{path}: scattered samples need an .npz output")
    else:
        write_samples(data, path, force=force)


def _measure_task(material, measurement: Mapping):
    """One material's measurement, on a worker (or here)."""
    from scenes.sources import synthesize

    return synthesize(material, **measurement)
