"""`FitOptions`: every setting of a fit, checked once into one frozen value.

The engine, the scene-aware fits, model selection and the report all take the same value,
so every option reaches every path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from brdf.checks import check_integer, check_seed
from brdf.errors import InvalidParameterError

from .metrics import DEFAULT_GRAZING_CUTOFF_DEG, check_metric
from .solvers import DEFAULT_SOLVER, SolverConfig, check_solver

PRECISIONS = ("float64", "float32")
DEFAULT_MAX_STEPS = 256
DEFAULT_RESTARTS = 2
_DEFAULT_TOLERANCES = {"float64": (1e-8, 1e-12), "float32": (1e-5, 1e-9)}


@dataclass(frozen=True)
class FitOptions:
    """How to fit (see `fitting.fit`).

    metric: "ngan" | "log" | "cbrt" (`fitting.metrics`). solver: "levenberg-marquardt" |
    "gauss-newton" | "dogleg" | "bfgs". grazing_cutoff_deg: samples with theta_i or theta_o
    above it are excluded (90 keeps all). max_steps: solver steps per start. restarts: seeded
    random starts besides the data-driven one (best kept). seed: the restarts' seed.
    precision: "float64" or "float32" for the solve. standard_errors: add Gauss-Newton
    standard errors. projection: solve kd, ks in closed form (variable projection) where the
    model and metric allow it. compress: under projection, merge samples that share the
    lobe's features exactly. rtol / atol: solver tolerances (None: by precision).
    """

    metric: str = "ngan"
    solver: str = DEFAULT_SOLVER
    grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG
    max_steps: int = DEFAULT_MAX_STEPS
    restarts: int = DEFAULT_RESTARTS
    seed: int = 0
    precision: str = "float64"
    standard_errors: bool = False
    projection: bool = True
    compress: bool = True
    rtol: float | None = None
    atol: float | None = None

    def __post_init__(self) -> None:
        check_metric(self.metric)
        check_solver(self.solver)
        if self.precision not in PRECISIONS:
            raise InvalidParameterError(
                f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"
            )
        cutoff = self.grazing_cutoff_deg
        if not isinstance(cutoff, int | float) or not 0.0 < cutoff <= 90.0:
            raise InvalidParameterError(f"grazing cut-off must be in (0, 90] degrees, got {cutoff}")
        object.__setattr__(self, "max_steps", check_integer("max_steps", self.max_steps, 1, 10**6))
        object.__setattr__(self, "restarts", check_integer("restarts", self.restarts, 0, 1000))
        object.__setattr__(self, "seed", check_seed(self.seed))
        for name in ("rtol", "atol"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"{name} must be a finite number > 0, got {value}")

    @classmethod
    def of(cls, options: FitOptions | None = None, **settings) -> FitOptions:
        """`options` (default: all defaults) with `settings` replaced; unknown names refused."""
        unknown = sorted(set(settings) - {f.name for f in fields(cls)})
        if unknown:
            raise InvalidParameterError(f"unknown fit option(s): {', '.join(unknown)}")
        return replace(options or cls(), **settings)

    @property
    def x64(self) -> bool:
        return self.precision == "float64"

    def solver_config(self) -> SolverConfig:
        default_rtol, default_atol = _DEFAULT_TOLERANCES[self.precision]
        return SolverConfig(
            self.solver,
            default_rtol if self.rtol is None else self.rtol,
            default_atol if self.atol is None else self.atol,
        )
