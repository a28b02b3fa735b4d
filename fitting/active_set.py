"""The active-set step: bound optima of bounded shape parameters (f0 = 1 for a metal).

Through the sine transforms a bound optimum has a vanishing Jacobian column, so
Gauss-Newton-type searches creep towards it; `search` holds such parameters at their bounds
and re-solves the others, accepting the held solution only when it satisfies the KKT
condition of the bounded problem.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from .problem import Problem
from .solve import solve_outcome

PROBE_STEPS = 32
"""Each search first runs at most this many steps; if it has not converged by then and a
bounded parameter sits at its bound, the active-set step takes over."""
BOUND_WINDOW = 0.25
"""A bounded parameter is a candidate for the active set when its position s in [0, 1]
along the transform's range (see `transforms`) is within this distance of 0 or 1."""


def _succeeded(out: Mapping) -> bool:
    return solve_outcome(out["result"])[0] == "successful"


def _near_bounds(problem: Problem, out: Mapping, transforms: Mapping) -> dict[str, tuple]:
    """Searched bounded parameters near (within BOUND_WINDOW of) an end of their range:
    name -> (bound value, +1 for the upper end or -1 for the lower end, distance in s)."""
    found = {}
    for name in problem.search_names:
        t = transforms[name]
        u = np.asarray(out["u"][name], dtype=np.float64)
        if t.kind == "softplus" or u.ndim:
            continue
        s = 0.5 * (1.0 + math.sin(float(u)))
        if s >= 1.0 - BOUND_WINDOW:
            found[name] = (t.upper, 1, 1.0 - s)
        elif s <= BOUND_WINDOW:
            found[name] = (t.lower, -1, s)
    return found


def search(
    problem: Problem, u0: dict, arrays: dict, transforms: Mapping, dtype, run, floor: float
) -> dict:
    """One start's search for `problem`, with an active-set step for bound optima.

    The search runs at most PROBE_STEPS steps, then (unless converged) the rest of
    max_steps. (Through the sine transforms a bound optimum has a vanishing Jacobian
    column, so Gauss-Newton-type searches creep towards it.) Whenever a phase ends
    unconverged with bounded parameters near their bounds, those are held at the bounds and
    the others re-solved (at most PROBE_STEPS steps: near the bounded optimum that solve
    converges in a few); the held solution is accepted when that solve converges, the loss
    gradient at each held bound points out of the range (the KKT condition of the bounded
    problem) and the loss is no higher than the free search's. It is then a converged
    optimum of the bounded problem, reported with the held names; otherwise the free
    search goes on. A held solution whose loss is at most `floor` (rounding level: an exact
    fit on the bound) passes the KKT check whatever the sign of its rounding-level gradient.
    """
    probe_steps = min(PROBE_STEPS, problem.max_steps)
    phases = [replace(problem, max_steps=probe_steps)]
    if problem.max_steps > probe_steps:
        phases.append(replace(problem, max_steps=problem.max_steps - probe_steps))
    steps, u, out = 0, u0, None
    for phase in phases:
        out = run(phase, u, arrays)
        steps += int(out["steps"])
        u = out["u"]
        if _succeeded(out):
            break
        near = _near_bounds(problem, out, transforms)
        order = sorted(near, key=lambda k: near[k][2])  # closest to its bound first
        for count in range(1, len(order) + 1):
            bounds = {k: near[k][:2] for k in order[:count]}
            held = _held_search(phases[0], bounds, u, arrays, dtype, run)
            if held is None:
                continue
            gradient = {k: float(g) for k, g in held["bound_gradient"].items()}
            exact = float(held["loss"]) <= floor
            outward = exact or all(side * -gradient[k] >= 0 for k, (_, side) in bounds.items())
            no_worse = float(held["loss"]) <= float(out["loss"]) * (1 + 1e-6) + 1e-300
            if _succeeded(held) and outward and no_worse:
                notes = {
                    k: _held_note(k, v, side, None if exact else gradient[k])
                    for k, (v, side) in sorted(bounds.items())
                }
                return {**held, "steps": steps + int(held["steps"]), "held": notes}
    return {**out, "steps": steps}


def _held_note(name: str, value: float, side: int, gradient: float | None) -> str:
    """The status note of a parameter held on its bound (gradient None: an exact fit)."""
    why = (
        "an exact fit on the bound"
        if gradient is None
        else f"active bound: d loss / d {name} = {gradient:.3g} points out of the range"
    )
    return f"{name} held at its {'upper' if side > 0 else 'lower'} bound {value:g} ({why})"


def _held_search(problem, bounds, u, arrays, dtype, run) -> dict | None:
    """Search the parameters of `problem` other than `bounds` (name -> (value, side)),
    which are held at their bound values; None if nothing would be left to search."""
    held_problem = replace(problem, fixed=tuple(sorted(bounds)))
    if not held_problem.search_names:
        return None
    held_arrays = {
        **arrays,
        "fixed": {k: np.asarray(v, dtype=dtype) for k, (v, _) in sorted(bounds.items())},
    }
    return run(held_problem, {k: u[k] for k in held_problem.search_names}, held_arrays)
