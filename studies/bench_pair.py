"""Phong's time against Blinn-Phong's, measured in back-to-back pairs.

The bench's table times each model in its own block (first call, repeats, then the scipy
baseline, which allocates a gigabyte or more), so two rows of it see the machine in
different states. The ratio of two of our own fits is measured here instead on equal
terms: after one call of each (compilation), `pairs` rounds each fit both models to the
same data back to back, the order alternating from round to round, and the ratio of
their `FitResult.time_s` (compilation excluded) is taken per round. The median of those
ratios is the figure; their range shows the machine's noise.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from fitting import FitOptions, fit

PAIR = ("phong", "blinn-phong")
"""(numerator, denominator): the ratio is the first model's time over the second's."""
DEFAULT_PAIRS = 21
"""Rounds: with 7 the median moved by about 0.3 from run to run on a shared 2-core machine,
with 21 by about 0.1."""


@dataclass(frozen=True)
class PairRecord:
    """Per-round times (s) of the two models and their ratios (numerator / denominator)."""

    numerator: str
    denominator: str
    numerator_times_s: tuple[float, ...]
    denominator_times_s: tuple[float, ...]
    ratios: tuple[float, ...]

    @property
    def median(self) -> float:
        return statistics.median(self.ratios)

    def to_record(self) -> dict:
        record = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}
        return {**record, "median": self.median}


def run_pairs(
    data, pairs: int, *, models: Sequence[str] = PAIR, options: FitOptions | None = None
) -> PairRecord:
    """Time `models` (numerator, denominator) on `data` in `pairs` back-to-back rounds."""
    numerator, denominator = models
    for model in models:  # compiled (or loaded) before any round is timed
        fit(model, data, options)
    times: dict[str, list[float]] = {numerator: [], denominator: []}
    for round_ in range(pairs):
        order = models if round_ % 2 == 0 else models[::-1]
        for model in order:
            times[model].append(fit(model, data, options).time_s)
    ratios = tuple(a / b for a, b in zip(times[numerator], times[denominator], strict=True))
    return PairRecord(
        numerator, denominator, tuple(times[numerator]), tuple(times[denominator]), ratios
    )


def pair_line(record: PairRecord) -> str:
    """One line for the bench's output."""
    return (
        f"{record.numerator} / {record.denominator} time, {len(record.ratios)} back-to-back "
        f"pairs on the same table: median {record.median:.2f}x (range "
        f"{min(record.ratios):.2f}x to {max(record.ratios):.2f}x)\n"
    )
