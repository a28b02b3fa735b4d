"""Exact bounded least squares of a few linear coefficients: variable projection's linear step.

For given shape parameters a model's linear coefficients (kd, ks f0, base_color, coat ...)
minimise the loss of its columns E_j (and offset O) against each channel's targets. From the
columns' Gram matrix G and their products h_c with the targets (`fitting.column_sums`), the
loss, up to the targets' own energy, is

    sum_c [ y_c^T A y_c + 2 t y_c.g - 2 y_c.beta_c ] + 3 t^2 G_tt - 2 t sum_c gamma_c + const,

with y_c (k <= 3) the coefficients of channel c (one value per RGB channel), t the one grey
coefficient where the form has it (the coat of `ggx-two-lobe`), A, g, G_tt the blocks of G,
beta_c = h_c - G_{.,O} and gamma_c the grey column's, all bounded by 0 <= x <= upper (upper
may be inf). The solution is exact. Its pattern (each coefficient at 0, free, or at a finite
upper bound) decides it: the free ones are the unconstrained optimum with the others held.
Every candidate pattern whose solution is feasible has a loss at least the optimum's, and
the optimum's own pattern is feasible, so the best feasible candidate is the solution:

- without t the channels are independent: every pattern of a channel's k coefficients is
  tried (2^k or 3^k);
- with t: for each pattern of a channel its solution is affine in t, y_c(t) = r_c - t s,
  and its loss quadratic in t; every combination of the three channels' patterns gives t in
  closed form, and t = 0 leaves the channels independent again.

The pattern search is not differentiated (`jax.lax.stop_gradient`); `solution` solves the
chosen pattern again, differentiably, so that the loss has the exact gradient and Hessian of
the bounded problem wherever its pattern is locally constant. Every system is at most 3 x 3
and solved by Cholesky written out (`spd_solve`), batched over channels and patterns.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

WELL_CONDITIONED = 1e-12
"""A pattern is solved only when its free block has det(A_FF) > this * prod(diag A_FF)."""
CHANNELS = 3


@dataclass(frozen=True)
class Layout:
    """The linear coefficients of a form, in order: per coefficient, whether it is one
    value per RGB channel (`colour`) or one grey value, and its upper bound (lower: 0).
    At most one grey coefficient, unbounded above."""

    colour: tuple[bool, ...]
    upper: tuple[float, ...]
    rows: tuple[tuple[float, ...], ...] = ()
    """Further constraints row . y_c >= 0 on each channel's coefficients (a polyhedral cone:
    `ggx-f82`'s F82 <= 1 couples three of them); only without a grey coefficient."""

    def __post_init__(self) -> None:
        grey = [j for j, c in enumerate(self.colour) if not c]
        if len(grey) > 1 or any(math.isfinite(self.upper[j]) for j in grey):
            raise ValueError("at most one grey linear coefficient, unbounded above")
        if self.rows and grey:
            raise ValueError("constraint rows only without a grey coefficient")

    def constraints(self) -> tuple[np.ndarray, np.ndarray]:
        """(C (R, k'), d (R,)): every constraint C y_c >= d of a channel's coefficients: the
        lower bounds, the finite upper bounds, the rows."""
        k = len(self.colour_index)
        rows, bounds = [np.eye(k)[j] for j in range(k)], [0.0] * k
        for j, index in enumerate(self.colour_index):
            if math.isfinite(self.upper[index]):
                rows.append(-np.eye(k)[j])
                bounds.append(-self.upper[index])
        rows += [np.asarray(r, dtype=np.float64) for r in self.rows]
        bounds += [0.0] * len(self.rows)
        return np.stack(rows), np.asarray(bounds)

    def active_sets(self) -> np.ndarray:
        """(P, R) candidate sets of active constraints (`constraints`), at most k' each,
        smallest first (the empty set first)."""
        r, k = len(self.constraints()[1]), len(self.colour_index)
        sets = [s for size in range(k + 1) for s in itertools.combinations(range(r), size)]
        return np.array([[i in s for i in range(r)] for s in sets], dtype=bool)

    @property
    def k(self) -> int:
        return len(self.colour)

    @property
    def colour_index(self) -> tuple[int, ...]:
        return tuple(j for j, c in enumerate(self.colour) if c)

    @property
    def grey_index(self) -> int | None:
        grey = [j for j, c in enumerate(self.colour) if not c]
        return grey[0] if grey else None

    def patterns(self) -> np.ndarray:
        """(P, k') states of the colour coefficients: 0 at zero, 1 free, 2 at the upper
        bound (only where finite); the all-zero pattern first."""
        states = [(0, 1, 2) if math.isfinite(self.upper[j]) else (0, 1) for j in self.colour_index]
        return np.array(list(itertools.product(*states)), dtype=np.int8).reshape(-1, len(states))

    def coefficients(self, y, t) -> tuple:
        """Per coefficient its (3,) values, from the colour ones y (3, k') and the grey t."""
        out, colour = [], iter(range(len(self.colour_index)))
        for c in self.colour:
            out.append(y[:, next(colour)] if c else jnp.broadcast_to(t, (CHANNELS,)))
        return tuple(out)


class Blocks(NamedTuple):
    """The loss in block form (see the module docstring): A (k', k'), g (k',), tt (),
    beta (3, k'), gamma (3,), const ()."""

    a: jnp.ndarray
    g: jnp.ndarray
    tt: jnp.ndarray
    beta: jnp.ndarray
    gamma: jnp.ndarray
    const: jnp.ndarray


def blocks(layout: Layout, gram, h, has_offset: bool) -> Blocks:
    """The blocks of the loss of columns with Gram matrix `gram` (m, m) (the offset last
    when `has_offset`) and target products `h` (3, m)."""
    ci = np.array(layout.colour_index, dtype=int)
    gi = layout.grey_index
    zero = jnp.zeros((), gram.dtype)
    offset = gram[:, -1] if has_offset else jnp.zeros(gram.shape[0], gram.dtype)
    a = gram[np.ix_(ci, ci)]
    beta = h[:, ci] - offset[ci][None, :]
    if gi is None:
        g, tt, gamma = jnp.zeros(len(ci), gram.dtype), zero, jnp.zeros(CHANNELS, gram.dtype)
    else:
        g, tt, gamma = gram[ci, gi], gram[gi, gi], h[:, gi] - offset[gi]
    const = CHANNELS * gram[-1, -1] - 2.0 * jnp.sum(h[:, -1]) if has_offset else zero
    return Blocks(a, g, tt, beta, gamma, const)


def spd_solve(a, b):
    """(x, well) with a x = b for small symmetric positive definite a (..., n, n) and
    b (..., n): Cholesky written out for the static n (plain arithmetic, batched over
    leading axes). `well` is false where a is not positive definite or det(a) <=
    WELL_CONDITIONED * prod(diag a); x is then finite but meaningless."""
    n = a.shape[-1]
    lower = [[None] * n for _ in range(n)]
    ratio = jnp.ones(a.shape[:-2], a.dtype)
    for j in range(n):
        pivot = a[..., j, j] - sum((lower[j][k] ** 2 for k in range(j)), 0.0)
        diagonal = a[..., j, j]
        ratio = ratio * jnp.where(diagonal > 0, pivot / jnp.where(diagonal > 0, diagonal, 1.0), 0.0)
        root = jnp.sqrt(jnp.where(pivot > 0, pivot, 1.0))
        lower[j][j] = root
        for i in range(j + 1, n):
            lower[i][j] = (
                a[..., i, j] - sum((lower[i][k] * lower[j][k] for k in range(j)), 0.0)
            ) / root
    y = []
    for i in range(n):
        y.append((b[..., i] - sum((lower[i][k] * y[k] for k in range(i)), 0.0)) / lower[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((lower[k][i] * x[k] for k in range(i + 1, n)), 0.0)) / lower[i][i]
    return jnp.stack(x, axis=-1), ratio > WELL_CONDITIONED


def _held_solve(a, rhs, free, held):
    """(y, well): y_F solves A_FF y_F = rhs_F - A_FH y_H, y elsewhere `held` (0 or the
    upper bound); batched over the leading axes of `free`, `held` and `rhs` (..., k')."""
    both = free[..., :, None] & free[..., None, :]
    system = jnp.where(both, a, jnp.eye(a.shape[-1], dtype=a.dtype))
    right = jnp.where(free, rhs - held @ a, 0.0)
    y, well = spd_solve(system, right)
    return jnp.where(free, y, held), well


def _objective(bl: Blocks, y, t):
    """The loss (up to the targets' energy) at y (..., 3, k') and t (...)."""
    quadratic = jnp.einsum("...ci,ij,...cj->...", y, bl.a, y)
    linear = 2.0 * t * jnp.sum(y @ bl.g, axis=-1) - 2.0 * jnp.sum(y * bl.beta, axis=(-2, -1))
    return quadratic + linear + CHANNELS * t * t * bl.tt - 2.0 * t * jnp.sum(bl.gamma) + bl.const


def _pattern_arrays(layout: Layout, dtype):
    states = layout.patterns()
    upper = np.array([layout.upper[j] for j in layout.colour_index])
    held = np.where(states == 2, np.where(np.isfinite(upper), upper, 0.0), 0.0)
    return jnp.asarray(states == 1), jnp.asarray(held, dtype), upper


def _kkt_solve(layout: Layout, a, beta, active):
    """y minimising y^T A y - 2 beta.y with the constraints `active` (..., R) held as
    equalities (`Layout.constraints`), batched over the leading axes of `beta` and `active`
    (inactive ones carry a zero multiplier)."""
    c_np, d_np = layout.constraints()
    c, d = jnp.asarray(c_np, a.dtype), jnp.asarray(d_np, a.dtype)
    k, r = c.shape[1], c.shape[0]
    shape = jnp.broadcast_shapes(beta.shape[:-1], active.shape[:-1])
    active = jnp.broadcast_to(active, (*shape, r))
    on = active.astype(a.dtype)
    top = jnp.concatenate([jnp.broadcast_to(2.0 * a, (*shape, k, k)),
                           c.T * on[..., None, :]], -1)  # fmt: skip
    bottom = jnp.concatenate(
        [c * on[..., :, None], jnp.eye(r, dtype=a.dtype) * (1.0 - on)[..., None, :]], -1
    )
    system = jnp.concatenate([top, bottom], -2)
    rhs = jnp.concatenate([jnp.broadcast_to(2.0 * beta, (*shape, k)), d * on], -1)
    return jnp.linalg.solve(system, rhs[..., None])[..., :k, 0]


def _search_active(layout: Layout, bl: Blocks):
    """`search_pattern` of a layout with constraint rows: each channel's best feasible
    candidate over its active sets."""
    c, d = (jnp.asarray(x, bl.a.dtype) for x in layout.constraints())
    sets = jnp.asarray(layout.active_sets())
    y = _kkt_solve(layout, bl.a, bl.beta[:, None, :], sets[None])  # (3, P, k')
    tolerance = 1e-12 * (1.0 + jnp.max(jnp.abs(bl.beta)))
    feasible = jnp.all(y @ c.T >= d - tolerance, axis=-1) & jnp.all(jnp.isfinite(y), axis=-1)
    loss = jnp.einsum("cpi,ij,cpj->cp", y, bl.a, y) - 2.0 * jnp.einsum("cpi,ci->cp", y, bl.beta)
    return jnp.argmin(jnp.where(feasible, loss, jnp.inf), axis=1), jnp.asarray(False)


def search_pattern(layout: Layout, bl: Blocks):
    """The exact solution's pattern: (index of each channel's colour pattern (3,) into
    `Layout.patterns` (with constraint rows: into `Layout.active_sets`), whether t is
    free); not differentiated."""
    bl = jax.tree_util.tree_map(jax.lax.stop_gradient, bl)
    if layout.rows:
        return _search_active(layout, bl)
    free, held, upper = _pattern_arrays(layout, bl.a.dtype)  # (P, k')
    bound = jnp.asarray(np.where(np.isfinite(upper), upper, np.inf), bl.a.dtype)
    tolerance = 1e-12 * (1.0 + jnp.max(jnp.abs(bl.beta)))

    def feasible(y):
        return jnp.all((y >= -tolerance) & (y <= bound + tolerance), axis=-1)

    r, well = _held_solve(bl.a, bl.beta[:, None, :], free[None], held[None])  # (3, P, k')
    base = jnp.einsum("cpi,ij,cpj->cp", r, bl.a, r) - 2.0 * jnp.einsum("cpi,ci->cp", r, bl.beta)
    loss0 = jnp.where(well & feasible(r), base, jnp.inf)  # each channel's own loss at t = 0
    best0 = jnp.argmin(loss0, axis=1)
    if layout.grey_index is None:
        return best0, jnp.asarray(False)
    # With t: y_c(t) = r_c - t s for each pattern (A_FF s_F = g_F, s zero elsewhere).
    s, _ = _held_solve(bl.a, bl.g, free, jnp.zeros_like(held))  # (P, k')
    lin = jnp.einsum("cpi,i->cp", r, bl.g) - jnp.einsum("pi,ij,cpj->cp", s, bl.a, r)
    lin = lin + jnp.einsum("pi,ci->cp", s, bl.beta)  # half d(loss_c)/dt at t = 0
    quad = jnp.einsum("pi,ij,pj->p", s, bl.a, s) - 2.0 * (s @ bl.g)
    expand = ((slice(None), None, None), (None, slice(None), None), (None, None, slice(None)))

    def total(per_channel):  # (3, P) -> (P, P, P): one pattern per channel
        return sum(per_channel[c][expand[c]] for c in range(CHANNELS))

    lin_t = total(lin) - jnp.sum(bl.gamma)
    quad_t = total(jnp.broadcast_to(quad, lin.shape)) + CHANNELS * bl.tt
    positive = quad_t > WELL_CONDITIONED * jnp.abs(CHANNELS * bl.tt)
    t = jnp.where(positive, -lin_t / jnp.where(positive, quad_t, 1.0), 0.0)
    loss_t = total(jnp.where(well, base, 0.0)) + 2.0 * t * lin_t + t * t * quad_t
    ok = positive & (t > 0)
    for c in range(CHANNELS):
        y = r[c][expand[c]] - t[..., None] * s[expand[c]]
        ok = ok & well[c][expand[c]] & feasible(y)
    loss_t = jnp.where(ok, loss_t, jnp.inf)
    flat = jnp.argmin(loss_t.reshape(-1))
    use_t = loss_t.reshape(-1)[flat] < jnp.sum(loss0[jnp.arange(CHANNELS), best0])
    combo = jnp.stack(jnp.unravel_index(flat, loss_t.shape))
    return jnp.where(use_t, combo, best0), use_t


def solution(layout: Layout, bl: Blocks, pattern):
    """(y (3, k'), t) of `pattern` (`search_pattern`): differentiable in the blocks."""
    choice, t_free = pattern
    if layout.rows:
        return _kkt_solve(layout, bl.a, bl.beta, jnp.asarray(layout.active_sets())[choice]), (
            jnp.zeros((), bl.a.dtype)
        )
    free_all, held_all, _ = _pattern_arrays(layout, bl.a.dtype)
    free, held = free_all[choice], held_all[choice]  # (3, k')
    r, _ = _held_solve(bl.a, bl.beta, free, held)
    if layout.grey_index is None:
        return r, jnp.zeros((), bl.a.dtype)
    s, _ = _held_solve(bl.a, jnp.broadcast_to(bl.g, r.shape), free, jnp.zeros_like(held))
    lin = jnp.sum(r @ bl.g) - jnp.einsum("ci,ij,cj->", s, bl.a, r) + jnp.sum(s * bl.beta)
    lin = lin - jnp.sum(bl.gamma)
    quad = jnp.einsum("ci,ij,cj->", s, bl.a, s) - 2.0 * jnp.sum(s @ bl.g) + CHANNELS * bl.tt
    t = jnp.where(t_free, -lin / jnp.where(t_free, quad, 1.0), 0.0)
    return r - t * s, t


def profile(layout: Layout, bl: Blocks, pattern=None):
    """(loss up to the targets' energy, y, t) at the exact solution (its pattern searched
    when not given)."""
    if pattern is None:
        pattern = search_pattern(layout, bl)
    y, t = solution(layout, bl, pattern)
    return _objective(bl, y, t), y, t


def loss_derivatives(layout: Layout, blocks_of, s):
    """(loss up to the targets' energy, its gradient (K,) and Hessian (K, K) in s, and the
    solution (y, t)) of the bounded problem whose blocks `blocks_of(s)` depend linearly on
    the K sums s, at the exact solution's pattern.

    With v the free unknowns (the pattern held), stationarity is grad_v L(v, s) = 0. By the
    envelope theorem dL/ds = dL/ds at fixed v, and differentiating stationarity gives
    dv/ds = -(d2L/dv2)^-1 d2L/dv ds, so the Hessian is -J^T (d2L/dv2)^-1 J with
    J = d2L/dv ds: one small solve, no derivative through the solution itself."""
    k_colour = len(layout.colour_index)
    pattern = search_pattern(layout, blocks_of(s))
    y, t = solution(layout, blocks_of(s), pattern)
    choice, t_free = pattern

    def loss(v, s):
        y = v[: CHANNELS * k_colour].reshape(CHANNELS, k_colour)
        return _objective(blocks_of(s), y, v[-1])

    v = jnp.concatenate([y.reshape(-1), t[None]])
    value, gradient = jax.value_and_grad(loss, argnums=1)(v, s)
    curvature = jax.hessian(loss, argnums=0)(v, s)
    cross = jax.jacfwd(jax.grad(loss, argnums=0), argnums=1)(v, s)
    if layout.rows:  # the active constraints held: the Hessian on their null space (KKT)
        c = jnp.asarray(layout.constraints()[0], s.dtype)
        active = jnp.asarray(layout.active_sets())[choice].astype(s.dtype)  # (3, R)
        n, r = len(v), c.shape[0]
        rows = jnp.zeros((CHANNELS * r, n), s.dtype)
        for channel in range(CHANNELS):  # channel c's constraints on its coefficients
            block = c * active[channel][:, None]
            rows = rows.at[channel * r : (channel + 1) * r,
                           channel * k_colour : (channel + 1) * k_colour].set(block)  # fmt: skip
        inactive = jnp.diag(1.0 - active.reshape(-1))
        grey = jnp.zeros((n,), s.dtype).at[-1].set(1.0)  # t (absent): held at 0
        system = jnp.block([[curvature + jnp.diag(grey), rows.T], [rows, inactive]])
        right = jnp.concatenate([cross.at[-1].set(0.0), jnp.zeros((CHANNELS * r, len(s)), s.dtype)])
        hessian = -right.T @ jnp.linalg.solve(system, right)
        return value, gradient, hessian, (y, t)
    free_all, _, _ = _pattern_arrays(layout, s.dtype)
    free = jnp.concatenate([free_all[choice].reshape(-1), t_free[None]])
    cross = jnp.where(free[:, None], cross, 0.0)
    system = jnp.where(free[:, None] & free[None, :], curvature, jnp.eye(len(v), dtype=s.dtype))
    hessian = -cross.T @ jnp.linalg.solve(system, cross)
    return value, gradient, hessian, (y, t)
