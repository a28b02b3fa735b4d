"""The active-set step: bound optima of bounded shape parameters, or of one channel of a
colour parameter (f0's red channel = 1 for a metal).

Through the sine transforms a bound optimum has a vanishing Jacobian column, so
Gauss-Newton-type searches creep towards it; `search` holds such parameters or channels at
their bounds and re-solves the others, accepting the held solution only when it satisfies
the KKT condition of the bounded problem. It also ends a start early that is far behind an
earlier one.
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
ABANDON_FACTOR = 10.0
"""A start still unconverged after its probe, at a loss above this multiple of an earlier
start's, ends there, before any hold (on the two-lobe recovery table a start stuck at 570
times the best loss took 32 s of the fit's 49 s)."""
CHANNELS = "RGB"


def _succeeded(out: Mapping) -> bool:
    return solve_outcome(out["result"])[0] == "successful"


def _near_bounds(
    problem: Problem, out: Mapping, transforms: Mapping, channels: bool
) -> dict[tuple, tuple]:
    """Searched bounded parameters near (within BOUND_WINDOW of) an end of their range, and
    with `channels` the channels of colour parameters so near (f0's red): (name, channel
    index or None) -> (bound value, +1 for the upper end or -1 for the lower end, distance
    in s)."""
    found = {}
    for name in problem.search_names:
        t = transforms[name]
        u = np.asarray(out["u"][name], dtype=np.float64)
        if t.kind == "softplus" or (u.ndim and not channels):
            continue
        for channel in range(u.size) if u.ndim else (None,):
            s = 0.5 * (1.0 + math.sin(float(u.flat[channel or 0])))
            if s >= 1.0 - BOUND_WINDOW:
                found[name, channel] = (t.upper, 1, 1.0 - s)
            elif s <= BOUND_WINDOW:
                found[name, channel] = (t.lower, -1, s)
    return found


def search(
    problem: Problem,
    u0: dict,
    arrays: dict,
    transforms: Mapping,
    dtype,
    run,
    floor: float,
    best_loss: float = math.inf,
) -> dict:
    """One start's search for `problem`, with an active-set step for bound optima.

    The search runs at most PROBE_STEPS steps, then (unless converged) the rest of
    max_steps. (Through the sine transforms a bound optimum has a vanishing Jacobian
    column, so Gauss-Newton-type searches creep towards it.) Whenever a phase ends
    unconverged with bounded parameters near their bounds (after the probe also channels
    of a colour parameter near theirs), those are held at the bounds and the others
    re-solved (at most PROBE_STEPS steps: near the bounded optimum that solve
    converges in a few); the held solution is accepted when that solve converges, the loss
    gradient at each held bound points out of the range (the KKT condition of the bounded
    problem) and the loss is no higher than the free search's. It is then a converged
    optimum of the bounded problem, reported with the held names; otherwise the free
    search goes on. A held solution whose loss is at most `floor` (rounding level: an exact
    fit on the bound) passes the KKT check whatever the sign of its rounding-level gradient.
    The sets held are the closest one, then the two closest, and so on; the first whose
    solve converges and is rejected ends them (every larger set keeps that wrong hold).
    `best_loss`: the lowest loss an earlier start reached. A phase that ends unconverged
    ends the search, before any hold, at an exact fit (loss at most `floor`), at a loss
    above ABANDON_FACTOR times `best_loss`, or when `best_loss` is at most `floor` (an
    exact fit, which no start can better).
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
        loss = float(out["loss"])
        if _succeeded(out) or loss <= floor:  # converged, or an exact fit (rounding level)
            break
        if best_loss <= floor or loss > ABANDON_FACTOR * best_loss:
            break
        near = _near_bounds(problem, out, transforms, channels=phase is phases[0])
        order = sorted(near, key=lambda k: near[k][2])  # closest to its bound first
        for count in range(1, len(order) + 1):
            bounds = {k: near[k][:2] for k in order[:count]}
            held = _held_search(phases[0], bounds, u, arrays, dtype, run)
            if held is None:
                continue
            gradient = _bound_gradients(held["bound_gradient"], bounds)
            exact = float(held["loss"]) <= floor
            outward = exact or all(side * -gradient[k] >= 0 for k, (_, side) in bounds.items())
            no_worse = float(held["loss"]) <= loss * (1 + 1e-6) + 1e-300
            if _succeeded(held) and outward and no_worse:
                notes = _held_notes(bounds, None if exact else gradient)
                return {**held, "steps": steps + int(held["steps"]), "held": notes}
            if _succeeded(held):  # a wrong hold, which every larger set keeps
                break
    return {**out, "steps": steps}


def _bound_gradients(bound_gradient: Mapping, bounds: Mapping) -> dict[tuple, float]:
    """d loss / d (each held value), keyed as `bounds`: (name, channel or None)."""
    return {
        (name, channel): float(
            bound_gradient["fixed"][name]
            if channel is None
            else bound_gradient["held_channels"][name][channel]
        )
        for name, channel in bounds
    }


def _held_notes(bounds: Mapping, gradient: Mapping | None) -> dict[str, str]:
    """name -> the status note of its held bound or channels (gradient None: an exact fit)."""
    notes: dict[str, str] = {}
    for (name, channel), (value, side) in sorted(
        bounds.items(), key=lambda item: (item[0][0], -1 if item[0][1] is None else item[0][1])
    ):
        label = name if channel is None else f"{name}[{CHANNELS[channel]}]"
        why = (
            "an exact fit on the bound"
            if gradient is None
            else f"active bound: d loss / d {label} = {gradient[name, channel]:.3g} points out "
            "of the range"
        )
        note = f"{label} held at its {'upper' if side > 0 else 'lower'} bound {value:g} ({why})"
        notes[name] = f"{notes[name]}; {note}" if name in notes else note
    return notes


def _held_search(problem, bounds, u, arrays, dtype, run) -> dict | None:
    """Search the parameters of `problem` with `bounds` ((name, channel or None) -> (value,
    side)) held at their bound values: a whole parameter leaves the search, a channel of
    one is replaced by its bound through the data's "held_channels" and "held_mask" (its
    column of the Jacobian is then zero); None if nothing would be left to search."""
    whole = {name: value for (name, channel), (value, _) in bounds.items() if channel is None}
    held_problem = replace(problem, fixed=tuple(sorted(whole)))
    if not held_problem.search_names:
        return None
    held_arrays = dict(arrays)
    if whole:
        held_arrays["fixed"] = {k: np.asarray(v, dtype=dtype) for k, v in sorted(whole.items())}
    values, masks = {}, {}
    for (name, channel), (value, _) in bounds.items():
        if channel is not None:
            shape = np.shape(u[name])
            values.setdefault(name, np.zeros(shape, dtype=dtype))[channel] = value
            masks.setdefault(name, np.zeros(shape, dtype=bool))[channel] = True
    if values:
        held_arrays["held_channels"], held_arrays["held_mask"] = values, masks
    return run(held_problem, {k: u[k] for k in held_problem.search_names}, held_arrays)
