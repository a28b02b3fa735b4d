"""The speed benchmark: our fits against scipy.optimize.least_squares on the same problem.

`run_bench` synthesises a full MERL-resolution table of a Blinn-Phong + Lambert material
(our own model evaluated at every cell's direction pair, with seeded multiplicative noise,
written and read back through the MERL format), then for each model times

- ours: `fitting.fit` with its defaults (variable projection, the "auto" solver: exact
  Newton on the projected loss, the data-driven start plus its seeded restarts). The first
  call compiles; `compile_s` is what it paid and `first_call_s` its whole wall time. The
  steady-state time is the median of `repeats` further calls (``FitResult.time_s``:
  masking, start, geometric terms and the solve, compilation excluded), and `prepare_s` the
  median of its data preparation (selecting the rows, the solver's arrays, merging);
- the baseline: `studies.baseline.scipy_fit` (trf, finite-difference Jacobian, numpy
  residual identical to the "ngan" metric's, same samples, weights, transforms and start).
  Its time includes its own masking, start and geometric terms, like ours.

ratio = baseline time / our steady-state time. Peak memory is the peak resident set size
of this process during a call minus the resident size just before it (sampled every 2 ms
from /proc/self/statm; it counts numpy and XLA buffers alike).
"""

from __future__ import annotations

import gc
import math
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from brdf import MODELS, get_model
from brdf.errors import InvalidParameterError
from brdf.heap import release_free_memory
from brdf.merl import MERL_SHAPE, MERLTable, grid_directions, read_merl, representable, write_merl
from fitting import FitOptions, fit

from .baseline import BASELINE_MODELS, scipy_fit

BENCH_MATERIAL = "bench-blinn-phong"
BENCH_PARAMS: Mapping[str, object] = {
    "kd": (0.25, 0.15, 0.08),
    "ks": (0.30, 0.30, 0.35),
    "exponent": 150.0,
}
"""The synthesised material: Blinn-Phong + Lambert, 7 parameters."""
DEFAULT_NOISE = 0.01
DEFAULT_BENCH_MODELS = tuple(MODELS)
"""Every registry model, in the registry's order."""
QUICK_STRIDE = 8
LOSS_RTOL = 1e-9
"""Our loss counts as no higher than the baseline's within this relative slack (rounding)."""


@dataclass(frozen=True)
class BenchRecord:
    """One model's benchmark figures (times in s, memory in MiB, losses: "ngan" loss)."""

    model: str
    n_samples: int
    stride: int
    time_s: float
    prepare_s: float
    baseline_time_s: float
    ratio: float
    loss: float
    baseline_loss: float
    loss_ok: bool
    compile_s: float
    first_call_s: float
    peak_mib: float
    baseline_peak_mib: float
    iterations: int
    status: str
    restarts: int
    baseline_nfev: int
    baseline_solve_s: float
    times_s: tuple[float, ...]
    params: Mapping[str, object] = field(default_factory=dict)
    baseline_params: Mapping[str, object] = field(default_factory=dict)

    def to_record(self) -> dict:
        record = asdict(self)
        record["times_s"] = list(self.times_s)
        for key in ("params", "baseline_params"):
            record[key] = {
                k: list(v) if isinstance(v, tuple) else v for k, v in record[key].items()
            }
        return record


# ----------------------------------------------------------------------------- data


def synthesize_bench_table(
    params: Mapping[str, object] = BENCH_PARAMS, *, noise: float = DEFAULT_NOISE, seed: int = 0
) -> MERLTable:
    """A full MERL table of Blinn-Phong + Lambert `params`, written and read back as .binary.

    Each cell holds f_r at its centre direction pair times (1 + noise * N(0, 1)) (seeded),
    clipped at 0; cells below the horizon are missing.
    """
    if not (0.0 <= noise < 1.0):
        raise InvalidParameterError(f"noise must be in [0, 1), got {noise}")
    model = get_model("blinn-phong")
    checked = model.validate(params)
    wi, wo = (a.reshape(-1, 3) for a in grid_directions("centre"))
    values = np.array(model.evaluate(checked, wi, wo))  # a copy: written below
    if noise > 0:
        values *= 1.0 + noise * np.random.default_rng(seed).standard_normal(values.shape)
    values = np.maximum(values, 0.0)
    values[(wi[:, 2] <= 0) | (wo[:, 2] <= 0)] = np.nan
    metadata = {
        "material": BENCH_MATERIAL,
        "source": "blinn-phong model",
        "params": {k: v.tolist() for k, v in checked.items()},
        "noise": float(noise),
        "seed": int(seed),
        "bin_position": "centre",
    }
    table = MERLTable(representable(values.reshape(*MERL_SHAPE, 3)), metadata)
    with tempfile.TemporaryDirectory(prefix="brdf-bench-") as tmp:
        path = Path(tmp) / f"{BENCH_MATERIAL}.binary"
        write_merl(table, path)
        return read_merl(path)


# ----------------------------------------------------------------------------- measuring


def _rss_bytes() -> int:
    with open("/proc/self/statm", encoding="ascii") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def measure_peak(fn: Callable[[], object], *, interval_s: float = 0.002) -> tuple[object, float]:
    """(fn(), peak resident memory above the resident size before the call, in MiB).

    Linux: /proc/self/statm sampled every `interval_s` in a thread. Elsewhere: the growth of
    ru_maxrss (a lower bound, 0 when the process peaked before). Garbage is collected and the
    heap's free pages handed back first: what the call allocates from memory that is already
    resident (a free chunk glibc kept) would not show as growth.
    """
    gc.collect()
    release_free_memory()
    if not os.path.exists("/proc/self/statm"):
        import resource

        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        result = fn()
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return result, max(0, after - before) / 1024.0
    start = _rss_bytes()
    peak = [start]
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            peak[0] = max(peak[0], _rss_bytes())
            done.wait(interval_s)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        result = fn()
    finally:
        done.set()
        thread.join()
    peak[0] = max(peak[0], _rss_bytes())
    return result, (peak[0] - start) / 2**20


# ----------------------------------------------------------------------------- the benchmark


def bench_model(
    model: str,
    samples,
    *,
    stride: int,
    repeats: int = 3,
    baseline: bool = True,
    options: FitOptions | None = None,
) -> BenchRecord:
    """Benchmark one model on `samples` (see the module docstring)."""
    t0 = time.perf_counter()
    first = fit(model, samples, options)
    first_call_s = time.perf_counter() - t0
    times, prepares, peaks, result = [], [], [], first
    for _ in range(max(1, int(repeats))):
        result, peak = measure_peak(lambda: fit(model, samples, options))
        times.append(result.time_s)
        prepares.append(result.extra["prepare_s"])
        peaks.append(peak)
    time_s = statistics.median(times)
    if baseline:
        base, base_peak = measure_peak(lambda: scipy_fit(model, samples))
        base_time = base.time_s + base.setup_s
        base_loss, base_nfev, base_solve = base.loss, base.nfev, base.time_s
        base_params = dict(base.params)
    else:
        base_time = base_loss = base_peak = base_solve = math.nan
        base_nfev, base_params = 0, {}
    return BenchRecord(
        model=result.model,
        n_samples=int(result.extra["n_samples"]),
        stride=int(stride),
        time_s=float(time_s),
        prepare_s=float(statistics.median(prepares)),
        baseline_time_s=float(base_time),
        ratio=float(base_time / time_s) if time_s > 0 else math.nan,
        loss=float(result.loss),
        baseline_loss=float(base_loss),
        loss_ok=bool(result.loss <= base_loss * (1.0 + LOSS_RTOL)) if baseline else False,
        compile_s=float(first.compile_s),
        first_call_s=float(first_call_s),
        peak_mib=float(max(peaks)),
        baseline_peak_mib=float(base_peak),
        iterations=int(result.iterations),
        status=result.status,
        restarts=int(result.restarts),
        baseline_nfev=int(base_nfev),
        baseline_solve_s=float(base_solve),
        times_s=tuple(float(t) for t in times),
        params=dict(result.params),
        baseline_params=base_params,
    )


def run_bench(
    models: Sequence[str] = DEFAULT_BENCH_MODELS,
    *,
    stride: int = 1,
    repeats: int = 3,
    noise: float = DEFAULT_NOISE,
    seed: int = 0,
    baseline: bool = True,
    table: MERLTable | None = None,
    progress: Callable[[BenchRecord], None] | None = None,
    options: FitOptions | None = None,
) -> list[BenchRecord]:
    """Benchmark each model on the synthesised Blinn-Phong + Lambert table (or `table`).

    stride: use every `stride`-th MERL cell per axis (1 = full resolution). repeats: timed
    steady-state calls of our fit per model (the median is reported). baseline: also run
    scipy on the identical residual (every registry model has a numpy twin). options: our
    fit's options (`fitting.FitOptions`: solver, precision, restarts, ...; its seed is
    `seed`).
    """
    names = [get_model(m).name for m in models]
    if baseline:
        for name in names:
            if name not in BASELINE_MODELS:
                raise InvalidParameterError(
                    f"bench model {name!r} has no baseline (choose from "
                    f"{', '.join(BASELINE_MODELS)}, or run without the baseline)"
                )
    if int(repeats) < 1:
        raise InvalidParameterError(f"repeats must be >= 1, got {repeats}")
    if baseline:
        import scipy.optimize  # noqa: F401  (imported here, not inside the first timed call)
    if table is None:
        table = synthesize_bench_table(noise=noise, seed=seed)
    samples = table.to_samples(stride=int(stride))
    records = []
    for name in names:
        record = bench_model(
            name, samples, stride=stride, repeats=repeats, baseline=baseline,
            options=FitOptions.of(options, seed=seed),
        )  # fmt: skip
        records.append(record)
        if progress is not None:
            progress(record)
    return records


BENCH_COLUMNS = (
    ("model", "model"),
    ("our time (s)", "time_s"),
    ("of which data prep (s)", "prepare_s"),
    ("first call (s)", "first_call_s"),
    ("baseline time (s)", "baseline_time_s"),
    ("ratio", "ratio"),
    ("our loss", "loss"),
    ("baseline loss", "baseline_loss"),
    ("compile (s)", "compile_s"),
    ("peak mem (MiB)", "peak_mib"),
    ("baseline peak (MiB)", "baseline_peak_mib"),
)


def _cell(key: str, value: object) -> str:
    if isinstance(value, str):
        return value
    v = float(value)
    if not math.isfinite(v):
        return "-"
    if key in ("loss", "baseline_loss"):
        return f"{v:.6e}"
    if key == "ratio":
        return f"{v:.2f}x"
    if key.endswith("_mib"):
        return f"{v:.0f}"
    return f"{v:.3f}"


def bench_markdown(records: Sequence[BenchRecord]) -> str:
    """The benchmark table as Markdown (one row per model)."""
    lines = [
        "| " + " | ".join(h for h, _ in BENCH_COLUMNS) + " |",
        "|" + "|".join("---" for _ in BENCH_COLUMNS) + "|",
    ]
    for r in records:
        row = [_cell(k, getattr(r, k)) for _, k in BENCH_COLUMNS]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"
