"""Tasks on Dask.distributed: a client for a cluster, and items mapped onto it as tasks.

The studies that run on a cluster (`studies.cluster.fits`, `studies.cluster.measure`) are a
task function over their items (one data set, one material, one tile): `iter_tasks` runs
it on every item, on a cluster's workers when given a client and in this process when not,
and gives back each item's value as it completes. What it takes from Dask
(`distributed.Client`, `LocalCluster`, `Client.submit`, `as_completed`, the scheduler's
re-runs and ``retries=``) is documented there; nothing here schedules, pickles or sends
anything itself.

- **Faults.** A worker that dies (killed, out of memory) takes its running task with it:
  the scheduler runs the task again on another worker, up to
  ``distributed.scheduler.allowed-failures`` deaths (3), then the run fails with one
  `ClusterError` line. A task that raises a `BRDFError` (bad data) is not re-run: the error
  comes back as a value and is raised here as it was, so the command prints its one line.
  Any other exception is re-run ``retries`` times (`Client.submit`'s ``retries=``).
- **Bounded work.** At most `IN_FLIGHT_PER_THREAD` tasks per worker thread are submitted at
  a time, the next item taken from `items` only when one has completed: a lazy iterable of
  arrays is not read ahead, and the scheduler holds no more than those tasks' data.
- **Interrupts.** When the caller stops (Ctrl-C, an error, leaving the loop) the pending
  futures are cancelled; `open_client` then closes the cluster it started.

Dask is imported only when a client is opened or given: without one nothing here loads it.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import logging
import os
import signal
import threading
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from brdf.errors import BRDFError

CONNECT_TIMEOUT_S = 5.0
"""How long `open_client` tries to reach a scheduler before giving up."""
DEFAULT_RETRIES = 2
"""Re-runs of a task that raised something other than a `BRDFError`."""
IN_FLIGHT_PER_THREAD = 2
"""Tasks submitted at a time per worker thread: one running, one waiting to start."""
CLOSE_TIMEOUT_S = 10.0
"""How long closing a client or the cluster `open_client` started may take."""
WORKER_ENV = {
    "MALLOC_ARENA_MAX": "1",
    "MALLOC_TRIM_THRESHOLD_": None,
    "OMP_NUM_THREADS": None,
    "MKL_NUM_THREADS": None,
    "OPENBLAS_NUM_THREADS": None,
}
"""The environment the workers `open_client` starts get before they start
(``distributed.nanny.pre-spawn-environ``; None: not set). One glibc arena per process, as
the CLI sets for itself (`brdf.heap.use_one_arena`), so that a worker's memory goes back
between data sets. Not Dask's defaults: ``MALLOC_TRIM_THRESHOLD_=65536`` turns glibc's
adaptive threshold off and makes measuring a table 2x slower (0.67 s to 1.6 s for
red-plastic at stride 6), and ``OMP_NUM_THREADS=1`` (with MKL's and OpenBLAS's) changes
the last digits of a full table's loss, rmse and relative error (numpy's BLAS sums in
another order), so the records would no longer equal the in-process run's."""
LOCAL_SCHEDULER = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
"""The scheduler `open_client` starts: no dashboard, and its HTTP routes (health, metrics)
on a free port of this machine, not on 8787, which another cluster may hold."""
COMPILATION_SUBDIR = "jax"
"""The compilation cache's folder inside a cache directory (`fitting.enable_compilation_cache`'s
default is ``~/.cache/brdf-fit/jax``; the traced solvers go beside it, in ``traced``)."""


class ClusterError(BRDFError, RuntimeError):
    """The cluster failed the run: its scheduler cannot be reached or went away, or a task's
    workers kept dying."""


@contextlib.contextmanager
def open_client(
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    connect_timeout_s: float | None = None,
    silence_logs: int | bool = logging.ERROR,
) -> Iterator[object | None]:
    """A `distributed.Client` for the length of a ``with`` block, or None (in this process).

    **Arguments:**

    - `workers`: start a `LocalCluster` of that many worker processes, one thread each
      (``processes=True``, on 127.0.0.1, no dashboard); it is closed, with its processes,
      when the block ends, however it ends.
    - `scheduler`: the address of a running scheduler (``tcp://host:8786``, as
      ``dask scheduler`` prints it); the client is closed at the end, the cluster is left
      running. At most one of `workers` and `scheduler`; with neither, yields None and
      imports nothing of Dask.
    - `connect_timeout_s`: how long to try to reach `scheduler` (default
      `CONNECT_TIMEOUT_S`); a `ClusterError` (one line) after that.
    - `silence_logs`: the level below which Dask's own log lines are not shown
      (`LocalCluster`'s ``silence_logs``; False leaves logging alone). The default shows
      only errors, so that a command prints its own lines.
    """
    if workers is not None and scheduler is not None:
        raise ClusterError("give a number of workers or a scheduler address, not both")
    if workers is None and scheduler is None:
        yield None
        return
    import dask
    from distributed import Client, LocalCluster

    if silence_logs is not False:
        logging.getLogger("distributed").setLevel(silence_logs)
    with contextlib.ExitStack() as stack:
        if workers is not None:
            stack.enter_context(_environ_kept(tuple(WORKER_ENV) + NANNY_SETS))
            environ = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in WORKER_ENV.items()}
            # read as the nannies are made, and kept for their restarts
            with _interrupt_deferred(), dask.config.set(environ):
                cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                    silence_logs=silence_logs, scheduler_kwargs=LOCAL_SCHEDULER,
                )  # fmt: skip
                stack.callback(_quietly, cluster.close, timeout=CLOSE_TIMEOUT_S)
            client = Client(cluster)
        else:
            connect_timeout_s = connect_timeout_s or CONNECT_TIMEOUT_S
            try:
                client = Client(scheduler, timeout=connect_timeout_s)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise ClusterError(
                    f"--scheduler {scheduler}: cannot reach a Dask scheduler there within "
                    f"{connect_timeout_s:g} s ({_one_line(exc)})"
                ) from None
        stack.callback(_quietly, client.close, timeout=CLOSE_TIMEOUT_S)
        yield client


NANNY_SETS = ("PYTHONHASHSEED",)
"""What Dask's nannies put into this process's environment besides `WORKER_ENV`."""


@contextlib.contextmanager
def _environ_kept(names: tuple[str, ...]):
    """Give back `names` in ``os.environ`` as they were: Dask's nannies apply their
    pre-spawn environment to the process that starts them (``os.environ.update`` before
    each worker starts, restarts included), which would leave ``MALLOC_ARENA_MAX=1`` and a
    fixed ``PYTHONHASHSEED`` in a notebook's environment and its later subprocesses."""
    before = {name: os.environ.get(name) for name in names}
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def iter_tasks(
    function: Callable,
    items: Iterable,
    *args,
    client=None,
    retries: int = DEFAULT_RETRIES,
    name: str | None = None,
) -> Iterator[tuple[int, object]]:
    """``(index, function(item, *args))`` for every item of `items`, as each completes.

    **Arguments:**

    - `function`: a module-level function (workers import it by name, so its package must
      be installed on them); its value comes back to this process.
    - `items`: what each task works on; read lazily, at most `IN_FLIGHT_PER_THREAD` ahead
      per worker thread. An item travels to its worker with the task (arrays as they are,
      or a path or name the worker resolves itself).
    - `args`: arguments shared by every task (options, model names).
    - `client`: a `distributed.Client` (`open_client`); None runs every item here, in
      order, with no Dask at all.
    - `retries`: re-runs of a task that raised something other than a `BRDFError`.
    - `name`: the tasks' key prefix, as Dask's dashboard shows it (default: the
      function's name).

    **Returns:**

    An iterator of ``(index in items, value)``, in completion order (in order without a
    client). A task's `BRDFError` and warnings are raised and re-issued here, as if it had
    run in this process. Leaving the loop early cancels the tasks still pending.
    """
    if client is None:
        for index, item in enumerate(items):
            yield index, function(item, *args)
        return
    from distributed import as_completed

    prefix = f"{name or function.__name__.strip('_')}-{uuid.uuid4().hex[:8]}"
    pending = enumerate(items)
    running: dict[str, tuple[int, object]] = {}
    completed = as_completed()

    def submit_more() -> None:
        room = IN_FLIGHT_PER_THREAD * max(sum(client.nthreads().values()), 1) - len(running)
        for index, item in itertools.islice(pending, max(room, 0)):
            future = client.submit(
                _run_task, function, item, *args, key=f"{prefix}-{index}", retries=retries,
                pure=False,
            )  # fmt: skip
            running[future.key] = (index, future)
            completed.add(future)

    try:
        with _large_tasks_allowed():
            submit_more()
        for future in completed:
            index, _ = running.pop(future.key)
            outcome = _result(future)
            future.release()
            with _large_tasks_allowed():
                submit_more()
            yield index, outcome.unwrap()
    finally:
        if running:
            _quietly(client.cancel, [future for _, future in running.values()])


def map_tasks(function: Callable, items: Iterable, *args, **kwargs) -> list:
    """`iter_tasks`'s values in the order of `items` (the same arguments)."""
    values: dict[int, object] = {}
    for index, value in iter_tasks(function, items, *args, **kwargs):
        values[index] = value
    return [values[i] for i in range(len(values))]


def use_caches(cache_dir: str | os.PathLike | None = None) -> None:
    """Turn on the persistent compilation and traced-solver caches in this process, once
    per directory: in ``cache_dir/jax`` and ``cache_dir/traced``, or by default the
    process's own ``~/.cache/brdf-fit`` (``$XDG_CACHE_HOME/brdf-fit``). A task function
    calls it first, so that a worker does not pay a compile this machine (or, with a
    shared `cache_dir`, this cluster) has already paid."""
    _warm(None if cache_dir is None else str(Path(cache_dir).absolute()))


@functools.cache
def _warm(cache_dir: str | None) -> None:
    from fitting import enable_compilation_cache

    enable_compilation_cache(None if cache_dir is None else Path(cache_dir) / COMPILATION_SUBDIR)


@dataclass(frozen=True)
class _Outcome:
    """What a task sends back: its value, or the `BRDFError` it raised, and its warnings."""

    value: object = None
    error: BRDFError | None = None
    warnings: tuple[tuple[str, type], ...] = field(default=())

    def unwrap(self):
        for message, category in self.warnings:
            warnings.warn(message, category, stacklevel=3)
        if self.error is not None:
            raise self.error
        return self.value


def _run_task(function: Callable, item, *args) -> _Outcome:
    """A task on a worker: `function`, its `BRDFError` and warnings kept for the caller."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            value, error = function(item, *args), None
        except BRDFError as exc:
            value, error = None, exc
    shown = tuple(dict.fromkeys((str(w.message), w.category) for w in caught))
    return _Outcome(value, error, shown)


def _result(future) -> _Outcome:
    """A completed future's outcome; a dead worker's or a lost scheduler's as `ClusterError`."""
    from distributed import KilledWorker
    from distributed.client import FutureCancelledError

    try:
        return future.result()
    except KilledWorker as exc:
        raise ClusterError(
            f"task {future.key}: its workers died {exc.allowed_failures + 1} times while "
            "running it (out of memory, or killed)"
        ) from None
    except FutureCancelledError as exc:
        raise ClusterError(
            f"task {future.key}: cancelled by the cluster ({_one_line(exc)})"
        ) from None


@contextlib.contextmanager
def _large_tasks_allowed():
    """Submit arrays inside their tasks without Dask's "large graph" warning: they are sent
    there on purpose, so that the scheduler can run a dead worker's task again (scattered
    data would die with the worker)."""
    import dask

    with dask.config.set({"distributed.admin.large-graph-warning-threshold": "64GiB"}):
        yield


@contextlib.contextmanager
def _interrupt_deferred():
    """Ctrl-C held while a cluster starts, and raised once it has started (so that it is
    closed): Dask cannot close a cluster whose workers are half-started."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda *_: caught.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
    if caught:
        raise KeyboardInterrupt


def _quietly(close: Callable, *args, **kwargs) -> None:
    """Close a client or cluster, or cancel futures, whatever state the connection is in
    (a scheduler that went away, an interrupt during shutdown)."""
    with contextlib.suppress(Exception):
        close(*args, **kwargs)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
