"""Solver configurations: the solvers a fit can use, by name.

Least-squares solvers (Levenberg-Marquardt, Gauss-Newton, dogleg) act on the residual
vector; BFGS minimises half the sum of squares of the same residual. "auto" (the default)
searches the lobe's shape under variable projection (kd, ks in closed form) by the exact
Newton search of `fitting.newton`, and joint searches of every parameter (the "log" and
"cbrt" metrics, or projection off) by Levenberg-Marquardt.
"""

from __future__ import annotations

from dataclasses import dataclass

from brdf.errors import InvalidParameterError, UnknownNameError

SOLVERS: tuple[str, ...] = ("auto", "levenberg-marquardt", "gauss-newton", "dogleg", "bfgs")
DEFAULT_SOLVER = "auto"
NEWTON_MAX_SEARCHED = 4


@dataclass(frozen=True)
class SolverConfig:
    """A solver by name with its relative and absolute tolerances (on steps and on the loss)."""

    name: str = DEFAULT_SOLVER
    rtol: float = 1e-8
    atol: float = 1e-12

    def __post_init__(self) -> None:
        check_solver(self.name)
        if not (self.rtol > 0 and self.atol > 0):
            raise InvalidParameterError(
                f"solver tolerances must be > 0, got rtol={self.rtol}, atol={self.atol}"
            )

    @property
    def least_squares(self) -> bool:
        return self.name != "bfgs"

    def search_method(self, n_searched: int, projection: bool) -> str:
        """The method that searches `n_searched` parameters: "newton" for "auto" under
        variable projection (at most NEWTON_MAX_SEARCHED parameters), else the solver's own
        name ("auto": Levenberg-Marquardt)."""
        if self.name == "auto":
            if projection and 0 < n_searched <= NEWTON_MAX_SEARCHED:
                return "newton"
            return "levenberg-marquardt"
        return self.name

    def build(self, *, normal_equations: bool = False):
        """The optimistix solver object.

        normal_equations: Levenberg-Marquardt solves its damped step through the normal
        equations (Cholesky of J^T J + lambda I, one pass over the residual's Jacobian)
        instead of a QR factorisation of the tall Jacobian. Meant for searches over a
        few well-scaled unknowns (the shape parameters under variable projection), where
        squaring the condition number costs no accuracy; the damping keeps the matrix
        positive definite.
        """
        import lineax as lx
        import optimistix as optx

        if self.name in ("auto", "levenberg-marquardt"):
            linear_solver = lx.Normal(lx.Cholesky()) if normal_equations else lx.QR()
            return optx.LevenbergMarquardt(
                rtol=self.rtol, atol=self.atol, linear_solver=linear_solver
            )
        if self.name == "gauss-newton":
            return optx.GaussNewton(rtol=self.rtol, atol=self.atol)
        if self.name == "dogleg":
            return optx.Dogleg(rtol=self.rtol, atol=self.atol)
        return optx.BFGS(rtol=self.rtol, atol=self.atol)


def check_solver(name: str) -> str:
    if name not in SOLVERS:
        raise UnknownNameError(f"unknown solver {name!r} (choose from {', '.join(SOLVERS)})")
    return name
