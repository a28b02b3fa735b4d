"""`Problem`: the static description of one solve (it keys the compiled-solver cache)."""

from __future__ import annotations

from dataclasses import dataclass

from brdf import BRDFModel

from .separable import SEPARABLE_FORMS, SeparableForm
from .solvers import SolverConfig


@dataclass(frozen=True)
class Problem:
    """One solve: model, metric, solver, step budget, projection; hashable.

    `projection`: kd and ks are solved in closed form for each trial shape (variable
    projection) and only the shape is searched. `fixed`: parameters held at the values in the
    data's "fixed" mapping (active bounds).
    """

    model: BRDFModel
    metric: str
    solver: SolverConfig
    max_steps: int
    projection: bool
    fixed: tuple[str, ...] = ()

    @property
    def form(self) -> SeparableForm | None:
        return SEPARABLE_FORMS.get(self.model.name)

    @property
    def search_names(self) -> tuple[str, ...]:
        """Names of the parameters the nonlinear solver searches."""
        names = self.form.shape_names if self.projection else self.model.parameter_names
        return tuple(k for k in names if k not in self.fixed)
