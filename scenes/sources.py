"""Where reflectance data comes from: MERL files, sample files, or catalog/JSON materials.

A spec is a path to a `.binary` (MERL) or `.npz` (samples) file, a catalog material name,
or a Mitsuba BSDF dict (JSON text or a `.json` file). Materials are measured on the fly with
the virtual gonioreflectometer on the MERL grid.
"""

from __future__ import annotations

import numpy as np

from brdf.errors import InvalidParameterError
from brdf.merl import MERLTable, read_merl
from brdf.samples import Samples, read_samples

from .mitsuba.gonio import measure_merl, measure_samples
from .specs import data_path


def load_table(
    spec: object,
    *,
    bin_position: str | None = None,
    noise: float = 0.0,
    missing_fraction: float = 0.0,
    clamp: float | None = None,
    seed: int = 0,
) -> MERLTable:
    """A MERL table from a `.binary` file, or measured from a material (catalog name or JSON).

    The measurement options apply to materials only (measured at `bin_position`, "centre"
    when None); a file is read as it is, with the bin position its sidecar records.
    """
    path = data_path(spec)
    if path is not None:
        if path.suffix.lower() != ".binary":
            raise InvalidParameterError(f"{path}: a MERL table needs a .binary file")
        return read_merl(path)
    return measure_merl(
        spec, bin_position=bin_position or "centre", noise=noise,
        missing_fraction=missing_fraction, clamp=clamp, seed=seed,
    )  # fmt: skip


def load_reflectance(
    spec: object, *, bin_position: str | None = None, stride: int = 1, seed: int = 0
) -> tuple[str, Samples]:
    """(material name, samples) from a spec (see the module docstring).

    `.binary` and materials: one sample per MERL cell (every `stride`-th per axis). A file's
    cells are placed at the bin position its sidecar records ("centre" without one) unless
    `bin_position` names another, which is then used with a `brdf.InputWarning`; a material
    is measured and placed at `bin_position` ("centre" when None). The samples' metadata
    ``bin_position`` is the one used. `.npz`: every `stride`-th sample, weights scaled so
    their total is kept. Missing samples stay NaN.
    """
    name, data = load_data(spec, bin_position=bin_position, stride=stride, seed=seed)
    return name, data.to_samples() if isinstance(data, MERLTable) else data


def load_data(
    spec: object, *, bin_position: str | None = None, stride: int = 1, seed: int = 0
) -> tuple[str, MERLTable | Samples]:
    """(material name, data) as a fit takes it (`fitting.fit`, `fitting.fit_many`): a MERL
    table itself where it is read whole (stride 1) at its own bin position, so that no array
    of its cells' directions is formed; otherwise `load_reflectance`'s samples."""
    if not isinstance(stride, int | np.integer) or isinstance(stride, bool) or stride < 1:
        raise InvalidParameterError(f"stride: {stride!r}, expected an integer >= 1")
    path = data_path(spec)
    if path is not None and path.suffix.lower() == ".npz":
        samples = read_samples(path)
        if stride > 1:
            kept = samples.subset(slice(None, None, stride))
            scale = samples.weights.sum() / kept.weights.sum() if kept.weights.sum() > 0 else 1
            samples = Samples(kept.wi, kept.wo, kept.values, kept.weights * scale,
                              {**kept.metadata, "stride": int(stride)})  # fmt: skip
        return str(samples.metadata.get("material", "unknown")), samples
    table = load_table(spec, bin_position=bin_position, seed=seed)
    return str(table.metadata.get("material", "unknown")), fit_data(table, bin_position, stride)


def fit_data(table: MERLTable, bin_position: str | None, stride: int) -> MERLTable | Samples:
    """What a fit of `table` takes: the table itself at stride 1 and its own bin position
    (no array of its cells' directions is formed), else `MERLTable.to_samples`."""
    if stride == 1 and bin_position in (None, table.bin_position):
        return table
    return table.to_samples(bin_position=bin_position, stride=stride)


def synthesize(
    spec: object,
    *,
    n_samples: int | None = None,
    strategy: str = "uniform",
    bin_position: str | None = None,
    noise: float = 0.0,
    missing_fraction: float = 0.0,
    clamp: float | None = None,
    seed: int = 0,
) -> MERLTable | Samples:
    """Measure a material: a MERL table, or `n_samples` scattered samples when given."""
    if n_samples is None:
        return measure_merl(
            spec, bin_position=bin_position or "centre", noise=noise,
            missing_fraction=missing_fraction, clamp=clamp, seed=seed,
        )  # fmt: skip
    return measure_samples(
        spec, n_samples, strategy=strategy, noise=noise, missing_fraction=missing_fraction,
        clamp=clamp, seed=seed,
    )  # fmt: skip
