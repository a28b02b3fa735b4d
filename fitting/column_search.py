"""The exact Newton search of a column form's shape (the GGX models), driven from the host.

Each point of the search is one pass over the rows (`fitting.column_sums`: the sums S with
their first and second derivatives in the shape) and one small kernel that turns S into the
projected loss with its exact gradient and Hessian in the shape (`loss_kernel`). The pass
runs over chunks of CHUNK_ROWS rows, summed on the host, so that one compiled pass serves
every data size of more than half that: a full-grid fit's thinned search and its polish on
all rows compile it once. The steps are trust-region Newton steps (`_search`): the shapes
of layered models (glTF's clear coat: metallic, two roughnesses and the coat weight) meet
regions where the loss is not convex, and a step that does not lower the loss is retried
within a smaller radius, closer to steepest descent, instead of along the same direction.

The kernels run through the caller's `run(kind, problem, a, b)` (`fitting.engine`), which
compiles and memoises them (`fitting.compiled`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from . import column_sums
from ._padding import FEATURE_FILLS, pad_to
from .newton import EXACT_SUM_RTOL, MAX_STEP
from .problem import Problem
from .transforms import model_transforms, physical

CHUNK_ROWS = 32768
"""Rows per pass kernel call (data sets above half this size are padded to a multiple)."""
ROW_KEYS = ("s2", "ya", "features")


def pass_kernel(u, chunk: dict, problem: Problem):
    """(S, S_u, S_uu) of one chunk of rows at the shape u (`column_sums.column_sums`)."""
    transforms = model_transforms(problem.model)
    return column_sums.column_sums(problem, transforms, chunk, 2)(u)


def sums_kernel(u, chunk: dict, problem: Problem):
    """S of one chunk of rows at the shape u, without derivatives (the grid starts)."""
    transforms = model_transforms(problem.model)
    return column_sums.column_sums(problem, transforms, chunk, 0)(u)[0]


def loss_kernel(point: dict, data: dict, problem: Problem):
    """The projected loss at the sums `point` (S, S_u, S_uu at u), its gradient and Hessian
    in u, the linear solution (y, t) and the physical parameters."""
    s, s_u, s_uu, u = point["s"], point["s_u"], point["s_uu"], point["u"]
    value, f_s, f_ss, linear = column_sums.sums_loss_derivatives(problem, s)
    value = value + data["energy"]
    gradient = f_s @ s_u
    hessian = s_u.T @ f_ss @ s_u + jnp.einsum("a,ajk->jk", f_s, s_uu)
    transforms = model_transforms(problem.model)
    shape = physical(transforms, dict(zip(problem.search_names, u, strict=True)), data)
    coefficients = column_sums.coefficient_tuple(problem, linear)
    return {
        "value": value, "gradient": gradient, "hessian": hessian, "linear": linear,
        "params": {**shape, **column_sums.linear_params(problem, coefficients)},
    }  # fmt: skip


def residual_kernel(point: dict, chunk: dict, problem: Problem):
    """Sum of the squared projected residual of one chunk at the shape u and the linear
    solution (y, t) (the exact loss of a near-exact fit, where the sums lose digits)."""
    transforms = model_transforms(problem.model)
    shape = physical(transforms, dict(zip(problem.search_names, point["u"], strict=True)), chunk)
    coefficients = column_sums.coefficient_tuple(problem, point["linear"])
    a = chunk["s2"]
    r = chunk["ya"]
    for c, e in zip(coefficients, column_sums.column_values(problem, shape, chunk), strict=True):
        r = r - c[:, None] * (a * e)[None, :]
    return jnp.sum(r * r)


def chunks(arrays: Mapping) -> list[dict]:
    """The per-row arrays in chunks of CHUNK_ROWS rows (padded to a multiple of it), or as
    one chunk when there are at most half as many rows (a thinned search's subsample, of
    more rows than that, shares the kernel of the full set's chunks)."""
    rows = {k: arrays[k] for k in ROW_KEYS}
    n = len(arrays["s2"])
    if n <= CHUNK_ROWS // 2:
        return [rows]
    if n % CHUNK_ROWS:
        rows = pad_to(rows, n, -(-n // CHUNK_ROWS) * CHUNK_ROWS, FEATURE_FILLS)
    total = len(rows["s2"])
    return [
        jax.tree_util.tree_map(lambda x, s=s: x[..., s : s + CHUNK_ROWS], rows)
        for s in range(0, total, CHUNK_ROWS)
    ]


GRID_ALPHA = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.35, 0.6, 1.0)
"""GGX alpha of the grid starts' lobes (glTF's perceptual roughness: their square roots)."""
GRID_STARTS = 3


def grid_starts(problem: Problem, start: Mapping, arrays: Mapping, run: Callable) -> list[dict]:
    """Up to GRID_STARTS starts from a grid over the searched roughnesses (GRID_ALPHA each;
    the other searched parameters as in `start`): the grid's local minima of the projected
    loss on `arrays` (no neighbour along an axis lower), lowest first: starts in the other
    basins of a loss with several minima (two lobes, a base under a coat)."""
    names = problem.search_names
    rough = [n for n in names if "roughness" in n]
    if not rough:
        return []
    gltf = problem.model.name.startswith("gltf")
    values = [math.sqrt(a) if gltf else a for a in GRID_ALPHA]
    transforms = model_transforms(problem.model)
    energy = {"energy": np.asarray(arrays["energy"])}
    pieces = chunks(arrays)
    grid = np.full((len(values),) * len(rough), np.inf)
    for index in itertools.product(range(len(values)), repeat=len(rough)):
        point = tuple(values[i] for i in index)
        params = {**{n: np.asarray(start[n], dtype=np.float64) for n in names},
                  **dict(zip(rough, (np.asarray(v) for v in point), strict=True))}  # fmt: skip
        u = np.array([transforms[n].to_unconstrained(params[n]) for n in names],
                     dtype=np.asarray(arrays["s2"]).dtype)  # fmt: skip
        s = sum(run("column-sums", problem, u, chunk) for chunk in pieces)
        k = len(u)
        point = {"s": s, "s_u": np.zeros((len(s), k)), "s_uu": np.zeros((len(s), k, k)), "u": u}
        grid[index] = float(run("column-loss", problem, point, energy)["value"])
    minima = []
    for index in itertools.product(range(len(values)), repeat=len(rough)):
        neighbours = [grid[index[:a] + (index[a] + d,) + index[a + 1 :]]
                      for a in range(len(rough)) for d in (-1, 1)
                      if 0 <= index[a] + d < len(values)]  # fmt: skip
        if np.isfinite(grid[index]) and all(grid[index] <= v for v in neighbours):
            minima.append((grid[index], tuple(values[i] for i in index)))
    minima.sort(key=lambda item: item[0])
    return [{**start, **dict(zip(rough, (np.asarray(v) for v in point), strict=True))}
            for _, point in minima[:GRID_STARTS]]  # fmt: skip


def column_newton(problem: Problem, u0: Mapping, arrays: Mapping, run: Callable) -> dict:
    """The search from `u0` (unconstrained shape), with the outputs of `fitting.newton`'s
    compiled search (u, params, loss, rmse, relative_error, steps, result)."""
    names = problem.search_names
    dtype = np.asarray(arrays["s2"]).dtype
    pieces = chunks(arrays)
    energy = np.asarray(arrays["energy"], dtype)
    constant = float(np.asarray(arrays.get("constant", 0.0)))
    small = {"energy": energy}

    def derivatives(u: np.ndarray) -> dict:
        parts = [run("column-pass", problem, u, chunk) for chunk in pieces]
        s, s_u, s_uu = (sum(p[i] for p in parts) for i in range(3))
        point = {"s": s, "s_u": s_u, "s_uu": s_uu, "u": u}
        return {**run("column-loss", problem, point, small), "point": point}

    u_start = np.array([np.asarray(u0[n], dtype) for n in names], dtype)
    u, steps, done, last = _search(derivatives, u_start, problem.solver, problem.max_steps)
    # The loss and coefficients at u from the sums' expansion at the last point evaluated
    # (u differs from it by 0 or by a last step below the tolerance): no pass.
    point = last["point"]
    delta = u - point["u"]
    s = point["s"] + point["s_u"] @ delta
    s = s + 0.5 * np.einsum("ajk,j,k->a", point["s_uu"], delta, delta)
    at_u = {"s": s, "s_u": np.zeros_like(point["s_u"]), "s_uu": np.zeros_like(point["s_uu"]),
            "u": u}  # fmt: skip
    out = run("column-loss", problem, at_u, small)
    loss = float(out["value"])
    if loss <= EXACT_SUM_RTOL * float(energy):  # near an exact fit: sum the residual
        exact = {"u": u, "linear": out["linear"]}
        loss = sum(float(run("column-residual", problem, exact, c)) for c in pieces) + constant
    params = {k: np.asarray(v) for k, v in out["params"].items()}
    e = float(energy)
    relative = math.sqrt(loss / e) if e > 0 else (0.0 if loss == 0 else math.inf)
    result = optx.RESULTS.successful if done else optx.RESULTS.max_steps_reached
    return {
        "u": dict(zip(names, u, strict=True)), "params": params, "loss": loss,
        "rmse": math.sqrt(max(loss, 0.0)), "relative_error": relative, "steps": steps,
        "result": result, "bound_gradient": {},
    }  # fmt: skip


def trust_step(gradient: np.ndarray, hessian: np.ndarray, radius: float):
    """(step, interior): the Newton step of the quadratic model g.s + s.H.s / 2 where H is
    positive definite and that step is within the radius; where H is not, the step of
    H + sigma I with sigma twice the most negative eigenvalue's size (its curvature taken as
    positive, as large) when that is within the radius; else the step of H + sigma I with
    the larger sigma found by bisection so that |s| = radius (the nearly flat directions a
    shape on its bound leaves take at most the radius). Where the gradient has no part
    along a negative curvature (a parameter at a bound through its sine transform, whose
    slope is 0 there, where the loss falls inwards), the step goes on along it to the
    radius (More and Sorensen's hard case). numpy, p <= 4."""
    eigenvalues, vectors = np.linalg.eigh(hessian)
    projected = vectors.T @ gradient
    scale = float(np.max(np.abs(eigenvalues))) or 1.0

    def step(sigma):
        return -vectors @ (projected / np.maximum(eigenvalues + sigma, 1e-14 * scale))

    smallest = float(np.min(eigenvalues))
    if smallest > 1e-12 * scale:
        newton = step(0.0)
        if np.linalg.norm(newton) <= radius:
            return newton, True
        low = 0.0
    else:  # not positive definite: curvature -smallest taken as +smallest's size
        low = -2.0 * smallest
        damped = step(low)
        length = float(np.linalg.norm(damped))
        direction = vectors[:, int(np.argmin(eigenvalues))]
        if length <= radius and abs(float(gradient @ direction)) <= 1e-12 * scale * radius:
            # The gradient has no part along the most negative curvature (a parameter at a
            # bound through its sine transform, where the loss falls inwards): go on along it.
            if gradient @ direction > 0:
                direction = -direction
            return damped + math.sqrt(max(radius**2 - length**2, 0.0)) * direction, False
        if length <= radius:
            return damped, False
    high = low + float(np.linalg.norm(gradient)) / radius + scale
    for _ in range(60):  # |s(sigma)| falls as sigma grows
        middle = 0.5 * (low + high)
        low, high = (middle, high) if np.linalg.norm(step(middle)) > radius else (low, middle)
    return step(high), False


def _search(derivatives, u: np.ndarray, solver, max_steps: int):
    """The trust-region Newton search from `u`: (u, steps, converged, the derivatives at
    the last point evaluated).

    Each step minimises the exact quadratic model within the radius (`trust_step`); a
    trial that lowers the loss is taken; the radius shrinks to a quarter of the step where
    the loss fell by less than a quarter of what the model predicted, and doubles (up to
    pi) where it fell by more than three quarters at the radius. Converged when a Newton
    step inside the radius is below atol + rtol |u| (taken), when a taken step is, when the
    best step within the radius would lower the loss by at most rtol times the loss (as
    Levenberg-Marquardt's relative tolerance on the loss: a shape on a bound through its
    sine transform, or one the data hardly determine, leaves a nearly flat direction), when
    the radius falls below the tolerance, or when the gradient vanishes."""
    half_pi = math.pi / 2

    def tolerance(x):
        return solver.atol + solver.rtol * float(np.max(np.abs(x)))

    current = derivatives(u)
    steps, radius = 0, MAX_STEP
    while steps < max_steps:
        gradient = np.asarray(current["gradient"], dtype=np.float64)
        hessian = np.asarray(current["hessian"], dtype=np.float64)
        value = float(current["value"])
        if not np.any(gradient):
            return u, steps, True, current
        step, interior = trust_step(gradient, hessian, radius)
        trial = np.clip(u + step, -half_pi, half_pi).astype(u.dtype)
        taken = trial - u
        predicted = -(gradient @ taken + 0.5 * taken @ hessian @ taken)
        if predicted <= solver.rtol * abs(value):
            return u, steps, True, current
        small = float(np.max(np.abs(taken))) <= tolerance(u)
        if small and interior:  # a Newton step below the tolerance: taken
            return trial, steps + 1, True, current
        candidate = derivatives(trial)
        gain = value - float(candidate["value"])
        if gain > 0:
            u, current, steps = trial, candidate, steps + 1
            if small:
                return u, steps, True, current
        ratio = gain / predicted
        length = float(np.linalg.norm(taken))
        if ratio < 0.25:
            radius = 0.25 * length
        elif ratio > 0.75 and not interior:
            radius = min(2.0 * radius, math.pi)
        if radius <= tolerance(u):
            return u, steps + (0 if gain > 0 else 1), True, current
    return u, steps, False, current
