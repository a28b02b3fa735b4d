"""`FitResult`, the immutable outcome of one fit, and how its status is decided."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from brdf import BRDFModel
from brdf.outputs import json_number

STATUSES = ("converged", "max_steps", "failed")
UNDETERMINED_KS = 1e-9
"""A lobe whose largest ks is below this fraction of the data's f_r scale carries no energy:
its shape parameters are not determined by the data."""


@dataclass(frozen=True)
class FitResult:
    """One fitted (material, model) pair. Parameters are physical; RGB ones as (r, g, b).

    `loss` is the metric's value at the optimum (see `fitting.metrics`); `rmse` and
    `relative_error` measure f_r cos(theta_i) over the fitted samples. `time_s` is the
    wall time of the fit without compilation, `compile_s` the compile time this call paid
    (0 when the solver was already compiled); ``extra["prepare_s"]`` is the part of `time_s`
    spent preparing the data (selecting the rows, the solver's arrays, merging). `status` is "converged", "max_steps" or
    "failed", with the reason in `message`. `restarts` is the number of starts run (the
    data-driven one plus the seeded ones), `restarts_agreed` how many reached the best loss
    within a relative 1e-4.
    """

    material: str
    model: str
    params: Mapping[str, float | tuple[float, float, float]]
    metric: str
    loss: float
    rmse: float
    relative_error: float
    iterations: int
    time_s: float
    compile_s: float
    status: str
    message: str
    restarts: int
    restarts_agreed: int
    standard_errors: Mapping[str, float | tuple[float, float, float]] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "converged"

    def to_record(self) -> dict:
        """The params.json record: plain JSON types, non-finite numbers as None."""
        record = {
            "material": self.material,
            "model": self.model,
            "params": {k: json_value(v) for k, v in self.params.items()},
            "metric": self.metric,
            "loss": json_number(self.loss),
            "rmse": json_number(self.rmse),
            "relative_error": json_number(self.relative_error),
            "iterations": int(self.iterations),
            "time_s": json_number(self.time_s),
            "compile_s": json_number(self.compile_s),
            "status": self.status,
            "message": self.message,
            "restarts": int(self.restarts),
            "restarts_agreed": int(self.restarts_agreed),
            "standard_errors": None
            if self.standard_errors is None
            else {k: json_value(v) for k, v in self.standard_errors.items()},
        }
        for key, value in self.extra.items():
            record.setdefault(key, value)
        return record


def json_value(v: float | tuple) -> float | list | None:
    if isinstance(v, tuple | list | np.ndarray):
        return [json_number(x) for x in v]
    return json_number(v)


def public_value(model: BRDFModel, name: str, value) -> float | tuple[float, float, float]:
    """A parameter as the public API reports it: a float, or an (r, g, b) tuple."""
    v = np.asarray(value, dtype=np.float64)
    if model.parameter(name).colour:
        return tuple(float(x) for x in np.broadcast_to(v, (3,)))
    return float(v)


@dataclass(frozen=True)
class SolveOutcome:
    """What the solver said: `outcome` is "successful", "max_steps" or "failed" (with the
    solver's `reason`), after `steps` steps; `exact` when the loss is at rounding level."""

    outcome: str
    reason: str = ""
    exact: bool = False


def fit_status(
    solved: SolveOutcome,
    params: Mapping,
    loss: float,
    model: BRDFModel,
    max_steps: int,
    held: Mapping[str, str],
    value_scale: float,
) -> tuple[str, str]:
    """(status, message) of a fit. A fit whose loss is at rounding level reached the exact
    optimum and is converged whatever the solver's step count said."""
    finite = math.isfinite(loss) and all(np.all(np.isfinite(v)) for v in params.values())
    if not finite:
        return "failed", "non-finite parameters or loss"
    if solved.outcome == "successful":
        status, message = "converged", "converged"
    elif solved.exact:
        status, message = "converged", "converged (exact fit: the loss is at rounding level)"
    elif solved.outcome == "max_steps":
        status, message = "max_steps", f"stopped at max_steps={max_steps} before converging"
    else:
        return "failed", solved.reason or "solver failure"
    notes = list(held.values()) + _parameter_notes(params, model, held, value_scale)
    if notes:
        message += "; " + "; ".join(notes)
    return status, message


def _parameter_notes(params: Mapping, model: BRDFModel, held: Mapping, value_scale: float):
    notes = []
    for p in model.parameters:
        v = np.asarray(params[p.name])
        if p.name in held:
            continue
        if not p.colour and not math.isinf(p.upper) and v >= p.upper * (1 - 1e-3):
            notes.append(f"{p.name} at its upper limit {p.upper:g} (the optimum is on the bound)")
        if p.name in ("roughness",) and v <= 1e-3:
            notes.append(f"{p.name}={float(v):.3g} at the narrow end (the data do not resolve it)")
    if "f0" in params and np.shape(params["f0"]) == (3,) and "ks" in params:
        zero = [c for c, k in zip("RGB", np.asarray(params["ks"]), strict=True) if k <= 0]
        if zero:
            notes.append(
                f"f0 reported as 0.5 in channel(s) {''.join(zero)} where ks = 0 (undetermined)"
            )
    if "ks" in params and np.max(np.asarray(params["ks"])) <= UNDETERMINED_KS * value_scale:
        shape = [n for n in model.parameter_names if n not in ("kd", "ks")]
        notes.append(
            f"undetermined shape: ks = 0, the data show no lobe, so its shape "
            f"({', '.join(shape)}) is not determined"
        )
    return notes
