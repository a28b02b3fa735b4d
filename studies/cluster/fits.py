"""Fits of many data sets, one task per data set, on a Dask cluster or in this process.

A data set travels to its worker in one of two ways:

- **as a spec** (a MERL ``.binary`` or ``.npz`` path, a catalog material name, a BSDF
  dict): the worker reads the file or measures the material itself, so only the name
  crosses the network. Paths are made absolute first; the worker must see the same file
  there (the same machine, or a shared file system).
- **as arrays** (a ``(name, data)`` pair of a `MERLTable` or `Samples`): the data go with
  the task, through the scheduler, which keeps them until the task ends (so that it can
  run the task again if its worker dies). A full MERL table is 35 MB.

Either way a worker holds one data set at a time (one thread each), fits it with every
model (`fitting.fit_many` on that data set alone, the same call an in-process run makes
per data set) and sends back its `FitResult`s; they are put in the order of the data sets,
and within each in the order of the models, as the in-process run orders them.
"""

from __future__ import annotations

import functools
import glob
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from brdf.errors import InvalidParameterError

from .tasks import DEFAULT_RETRIES, iter_tasks, use_caches


@dataclass(frozen=True)
class Loading:
    """How a spec becomes a data set (`scenes.load_data`'s options): `bin_position` of a
    MERL table's cells (None: its sidecar's, else centre), every `stride`-th cell per axis,
    `seed` of a material's measurement."""

    bin_position: str | None = None
    stride: int = 1
    seed: int = 0


def fit_many_distributed(
    datasets: Iterable,
    models: Sequence,
    options=None,
    *,
    client=None,
    loading: Loading | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: Callable | None = None,
    retries: int = DEFAULT_RETRIES,
) -> list:
    """Fit every model to every data set, one task per data set; one `FitResult` per (data
    set, model), in that order, as `fitting.fit_many` gives them.

    **Arguments:**

    - `datasets`: specs (a data file path, a catalog material name, a BSDF dict: loaded
      where the task runs, with `loading`) or ``(name, data)`` pairs (`MERLTable` or
      `Samples`, sent with the task), mixed freely; read lazily.
    - `models`: model names (or registry models).
    - `options`: a `fitting.FitOptions` (default options when None).
    - `client`: a `distributed.Client` (`studies.cluster.open_client`), or None to fit here,
      one data set after another (`fitting.fit_many`), with no Dask at all.
    - `loading`: how specs are loaded (`Loading`; its defaults when None).
    - `cache_dir`: the workers' compilation and traced-solver caches (``cache_dir/jax``,
      ``cache_dir/traced``); None: each worker's own ``~/.cache/brdf-fit``. Without a
      client, the caches of this process are turned on there only when it is given.
    - `progress`: called with each `FitResult` as it arrives (in completion order).
    - `retries`: re-runs of a task that failed with something other than a `BRDFError`.

    **Returns:**

    The `FitResult`s. A data set that fails (a `BRDFError`: a bad file, an unknown
    material) fails the whole run with that error, after cancelling the other tasks; no
    result is returned then.
    """
    loading = loading or Loading()
    if client is None:
        from fitting import fit_many

        if cache_dir is not None:
            use_caches(cache_dir)
        data = map(functools.partial(_loaded, loading=loading), datasets)
        return fit_many(data, models, options, progress=progress)
    cache = None if cache_dir is None else str(Path(cache_dir).absolute())
    per_dataset: dict[int, list] = {}
    items = map(_portable, datasets)
    for index, results in iter_tasks(
        _fit_task, items, [_by_name(m) for m in models], options, loading, cache,
        client=client, retries=retries, name="fit",
    ):  # fmt: skip
        per_dataset[index] = results
        for result in results if progress is not None else ():
            progress(result)
    return [result for index in sorted(per_dataset) for result in per_dataset[index]]


def data_specs(specs: Iterable[str]) -> list[str]:
    """Data specs as a command line gives them, with folders and patterns expanded: a folder
    stands for its ``*.binary`` files, a pattern with ``*``, ``?`` or ``[`` (quoted, so the
    shell left it) for the files it matches, each sorted by name; any other spec is kept.
    `InvalidParameterError` for a folder or pattern that gives no file."""
    expanded = []
    for spec in specs:
        text = os.fspath(spec)
        if os.path.isdir(text):
            found = sorted(glob.glob(os.path.join(glob.escape(text), "*.binary")))
            if not found:
                raise InvalidParameterError(f"{text}: a folder with no .binary file in it")
        elif (
            glob.has_magic(text) and not text.lstrip().startswith("{") and not os.path.exists(text)
        ):
            found = sorted(path for path in glob.glob(text) if not os.path.isdir(path))
            if not found:
                raise InvalidParameterError(f"{text}: no file matches this pattern")
        else:
            found = [text]
        expanded += found
    return expanded


def _fit_task(item, models, options, loading: Loading, cache_dir: str | None) -> list:
    """One data set's fits, on a worker: its results, in the order of the models."""
    from fitting import fit_many

    use_caches(cache_dir)
    return fit_many([_loaded(item, loading=loading)], models, options)


def _by_name(model):
    """A registry model as its name, so that the worker fits its own registry's model: an
    unpickled copy is not the registry's, and the traced-solver cache serves only those
    (`fitting.trace_cache`), so every worker would trace and compile each solver again."""
    from brdf import MODELS

    name = getattr(model, "name", None)
    return name if name is not None and MODELS.get(name) is model else model


def _loaded(item, *, loading: Loading) -> tuple:
    """(name, data) of an item of `fit_many_distributed`: a pair as it is, a spec loaded."""
    if isinstance(item, tuple):
        return item
    from scenes.sources import load_data

    return load_data(item, **asdict(loading))


def _portable(item):
    """An item as a worker in another folder can load it: a data or BSDF file's path made
    absolute (names, JSON text, mappings and pairs as they are)."""
    if isinstance(item, tuple | Mapping):
        return item
    from scenes.catalog import CATALOG

    text = os.fspath(item)
    if text in CATALOG or text.lstrip().startswith("{") or not os.path.exists(text):
        return item
    return os.path.abspath(text)
