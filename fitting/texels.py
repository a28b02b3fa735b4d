"""Per-texel fits: every texel's samples fitted by variable projection, the texels of a tile
in compiled, vmapped calls. Pure JAX (no Mitsuba).

A texel's data are its samples s: local directions wi_s, wo_s, targets y_s (RGB) = pixel /
(exposure E_s), the model's f_r(wi, wo) cos(theta_i), and weights a_s = mean_RGB(E_s), so
that a_s (y_s - f_r cos) is the pixel's radiance residual (`scenes.svbrdf.texel_samples`).
A texel's loss is  L = sum_s a_s^2 |y_s - f_r(wi_s, wo_s) cos theta_i|^2.

For a trial shape u (the model's nonlinear parameters through their sine maps,
`fitting.transforms`) the linear coefficients are exact under their bounds
(`fitting.texel_model`: kd and ks of a classic lobe, a column form's coefficients by
`fitting.box_qp`); the projected loss L(u) is what the shape search sees:

1. start: the best of a grid of `grid` values per shape variable (strictly inside the sine
   maps' range; 4 per variable beyond two);
2. Newton's method on L(u) with its exact gradient and Hessian, a step made positive
   definite by a Gershgorin shift plus a damping mu (x 1/4 on a kept step, x 8 on a rejected
   one: a step is kept only where it lowers L); a texel stops where the step's predicted
   decrease, or a kept step's actual one, is below `tolerance` times its energy (sum a^2 |y|^2),
   where the step is below 1e-9, or at `max_steps`;
3. the texels whose relative loss stays far above the tile's (`RESTART_FACTOR` times its
   median and above 1e-10) search again from their next `restarts` grid values; the lowest
   loss is kept.

A vmapped while loop runs until its slowest member stops, so the Newton iterations run in
bursts of `burst` on the host: after each, the texels still searching are packed into a
smaller tile (power-of-two sizes from 64, each compiled once) and the others wait.

With `normals` the surface normal of each texel is searched too, as two slopes (n =
normalize(-s_x, -s_y, 1), `fitting.texel_features`), starting from photometric stereo on the
diffuse part (y ~ (rho/pi) n . wi, Cauchy-reweighted against highlights); Newton refines the
shape and the slopes together.

Standard errors (`TileFit.stderr`): Gauss-Newton, sigma^2 (J^T J)^-1 with J the Jacobian of
the weighted residuals in the public parameters (and slopes), sigma^2 = L / (3 n - q); a
parameter in a direction J^T J does not see has an infinite standard error.

Status per texel (`STATUSES`): ``converged``; ``max_steps``; ``undetermined`` (no sample: no
light reaches it, or a linear parameter has an infinite standard error); ``too few
samples`` (fewer than the model's unknowns per channel, `fitting.texel_model.min_samples`).

`fit_tile(model, tile, options)` is the unit of work: a pure function from a tile of samples
(`Tile`) to a tile of maps (`TileFit`), which `fitting.texel_tiles` runs chunk by chunk and
over the devices JAX sees, and which a cluster can run as tasks.
"""

from __future__ import annotations

import contextlib
import functools
import math
import threading
from dataclasses import dataclass, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from brdf.checks import check_finite, check_integer
from brdf.errors import InvalidParameterError
from brdf.registry import get_model

from . import trace_cache
from .compiled import LEGACY_EMITTERS, QUICK
from .texel_algebra import damped_step
from .texel_features import normal_of
from .texel_model import (
    derivatives,
    min_samples,
    photometric_stereo,
    prepare,
    standard_errors,
    texel_form,
    value,
)

STATUSES = ("converged", "max_steps", "undetermined", "too few samples")
PRECISIONS = ("float64", "float32")
COMPILES = ("auto", "optimised", "quick")
QUICK_TEXELS = 1024
"""With compile "auto", tiles of at most this many texels compile with XLA's quick options
(about a fifth of the compile time, twice the run time: small fits are mostly compile)."""
MAX_STEP = 0.5
"""Largest Newton step in any variable (u is an angle of the sine maps, slopes are tan)."""
MU_START = 1e-6
MAX_DAMPING = 1e12
MIN_BUCKET = 256
RESTART_FACTOR = 10.0


@dataclass(frozen=True)
class TexelOptions:
    """How each texel is fitted (see the module docstring)."""

    grid: int = 12
    """Start values per shape variable (up to two variables; 4 each beyond)."""
    restarts: int = 2
    """Further grid starts for texels whose loss stays far above the tile's."""
    max_steps: int = 40
    burst: int = 4
    """Newton iterations per compiled call before the searching texels are repacked."""
    tolerance: float = 1e-13
    chunk: int = 4096
    """Texels per tile (`fitting.texel_tiles`)."""
    normals: bool = False
    precision: str = "float64"
    compile: str = "auto"
    """``optimised`` (XLA's default level), ``quick`` or ``auto`` (`QUICK_TEXELS`)."""
    min_samples: int | None = None
    """Fewer samples than this give ``too few samples`` (None: the model's unknowns)."""

    def __post_init__(self) -> None:
        check_integer("grid", self.grid, 2, 256)
        check_integer("restarts", self.restarts, 0, 64)
        check_integer("max_steps", self.max_steps, 0, 10000)
        check_integer("burst", self.burst, 1, 10000)
        check_integer("chunk", self.chunk, 1, 1 << 22)
        check_finite("tolerance", self.tolerance, 0.0, 1.0)
        if self.precision not in PRECISIONS:
            raise InvalidParameterError(
                f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"
            )
        if self.compile not in COMPILES:
            raise InvalidParameterError(
                f"compile must be one of {', '.join(COMPILES)}, got {self.compile!r}"
            )
        if self.min_samples is not None:
            check_integer("min_samples", self.min_samples, 1, 1 << 20)


class Tile(NamedTuple):
    """C texels' samples, padded to S per texel (padding: a = 0): wi, wo, y (C, S, 3) and
    a (C, S)."""

    wi: np.ndarray
    wo: np.ndarray
    y: np.ndarray
    a: np.ndarray


class TileFit(NamedTuple):
    """Per texel (C first): `params` and `stderr` map each public parameter to (C, 3) or
    (C,); normal (C, 3); loss and energy (sum a^2 |y|^2) (C,); count, steps and status (C,)
    (`STATUSES` codes); z (C, q) the search variables (sine-map u of the shape, then the
    slopes)."""

    params: dict
    stderr: dict
    normal: np.ndarray
    loss: np.ndarray
    energy: np.ndarray
    count: np.ndarray
    steps: np.ndarray
    status: np.ndarray
    z: np.ndarray


def _grid(p: int, g: int, dtype) -> jnp.ndarray:
    """(G, p) starts strictly inside [-pi/2, pi/2]^p."""
    per = g if p <= 2 else 4
    axis = -0.5 * math.pi + math.pi * (np.arange(per) + 0.5) / per
    mesh = np.stack(np.meshgrid(*([axis] * p), indexing="ij"), axis=-1).reshape(-1, p)
    return jnp.asarray(mesh, dtype)


def _data(wi, wo, y, a):
    return {"wi": wi, "wo": wo, "y": y, "a": a}


def _starts(tf, options: TexelOptions, d):
    """(1 + restarts, q) grid starts (with the photometric-stereo slopes): the best grid
    value, then each next best at least two grid steps from those taken (other basins)."""
    p = len(tf.shape_names)
    dtype = d["y"].dtype
    slopes = photometric_stereo(d) if options.normals else jnp.zeros(0, dtype)
    count = 1 + options.restarts
    if not p:
        return jnp.broadcast_to(slopes, (count, slopes.shape[0]))
    grid = _grid(p, options.grid, dtype)
    losses = jax.vmap(lambda u: value(tf, options.normals, jnp.concatenate([u, slopes]), d)[0])(
        grid
    )
    spacing = math.pi / (options.grid if p <= 2 else 4)
    picks, far = [], jnp.ones(grid.shape[0], bool)
    for _ in range(count):
        k = jnp.argmin(jnp.where(far, losses, jnp.inf))
        k = jnp.where(jnp.any(far), k, picks[-1] if picks else 0)
        picks.append(k)
        far = far & (jnp.max(jnp.abs(grid - grid[k]), axis=1) > 1.5 * spacing)
    chosen = grid[jnp.stack(picks)]
    return jnp.concatenate([chosen, jnp.broadcast_to(slopes, (count, slopes.shape[0]))], 1)


def _burst(tf, options: TexelOptions, d, state, limit):
    """Up to `limit` Newton iterations of one texel's search (see the module docstring)."""
    normals = options.normals
    energy = d["energy"]

    def cond(state):
        _, _, _, k, done, n = state
        return (~done) & (n < limit) & (k < options.max_steps)

    def body(state):
        z, current, mu, k, _, n = state
        _, g, h = derivatives(tf, normals, z, d)
        step = damped_step(h, g, mu)
        step = step * jnp.minimum(1.0, MAX_STEP / jnp.maximum(jnp.max(jnp.abs(step)), 1e-30))
        predicted = -0.5 * (g @ step)
        trial = value(tf, normals, z + step, d)[0]
        better = trial < current
        tiny = (predicted <= options.tolerance * energy) | (jnp.max(jnp.abs(step)) < 1e-9)
        stalled = better & (current - trial <= options.tolerance * energy)
        return (
            jnp.where(better, z + step, z),
            jnp.where(better, trial, current),
            jnp.where(better, mu / 4.0, mu * 8.0),
            k + 1,
            tiny | stalled | (jnp.max(jnp.abs(g)) == 0) | (mu > MAX_DAMPING),
            n + 1,
        )

    z, current, mu, k, done = state
    z, current, mu, k, done, _ = jax.lax.while_loop(cond, body, (z, current, mu, k, done, 0))
    return z, current, mu, k, done


class _Kernel:
    """jit(vmap(fn)) with XLA's quick options (`fitting.compiled.QUICK`) when `quick`,
    traced once per argument signature and process (under a lock: the device threads of
    `fitting.texel_tiles` share it) and kept across processes beside JAX's compilation cache
    (`fitting.trace_cache`, when that cache is on). It runs on the device its arguments are
    committed to."""

    def __init__(self, fn, name: str, quick: bool) -> None:
        self.fn, self.name = jax.vmap(fn), name
        self.options = dict(QUICK if quick else LEGACY_EMITTERS)
        self.compiled: dict = {}
        self.lock = threading.Lock()

    def __call__(self, *args):
        signature = tuple((np.shape(a), str(a.dtype)) for a in args)
        with self.lock:
            if signature not in self.compiled:
                self.compiled[signature] = self._lower(args, signature)
        return self.compiled[signature](*args)

    def _lower(self, args, signature):
        fn = jax.jit(self.fn, compiler_options=self.options)
        directory = trace_cache.traced_dir()
        if directory is None:
            return fn
        model, kind = self.name.split("/", 1)
        x64 = any("float64" in dtype for _, dtype in signature)
        key = trace_cache.cache_key(kind, texel_form(model).problem, signature, x64)
        exported = trace_cache.load(directory, key) if key else None
        if exported is None:
            exported = trace_cache.export(lambda a, b: self.fn(*a, *b), args[:4], args[4:])
            if exported is None:
                return fn
            trace_cache.store(directory, key, exported)
        call = jax.jit(exported.call, compiler_options=self.options)
        return lambda *a: call(a[:4], a[4:])


@functools.cache
def _kernels(model: str, options: TexelOptions, quick: bool = False):
    """The jitted, vmapped kernels of a tile: start (the grid, or given starts where `use`),
    burst and finish."""
    tf = texel_form(model)
    tag = f"{tf.model}/texels {options!r} quick={quick}"

    def jit(fn):
        return _Kernel(fn, f"{tag} {fn.__name__}", quick)

    def start(wi, wo, y, a, given, use):
        d = prepare(tf, options.normals, _data(wi, wo, y, a))
        zs = jnp.where(use, jnp.broadcast_to(given, (1 + options.restarts, given.shape[0])),
                       _starts(tf, options, d))  # fmt: skip
        return zs, jax.vmap(lambda z: value(tf, options.normals, z, d)[0])(zs)

    def burst(wi, wo, y, a, z, current, mu, k, done):
        d = prepare(tf, options.normals, _data(wi, wo, y, a))
        return _burst(tf, options, d, (z, current, mu, k, done), options.burst)

    def finish(wi, wo, y, a, z, converged):
        d = prepare(tf, options.normals, _data(wi, wo, y, a))
        p = len(tf.shape_names)
        loss, yv, t = value(tf, options.normals, z, d)
        params = {**tf.to_params(yv, t), **tf.shape(z)}
        slopes = z[p:] if options.normals else jnp.zeros(2, z.dtype)
        se = standard_errors(tf, options.normals, params, slopes, d)
        linear = [jnp.max(jnp.atleast_1d(se[k])) for k in params if k not in tf.shape_names]
        count = jnp.sum(d["a"] > 0)
        determined = (count > 0) & jnp.isfinite(jnp.max(jnp.stack(linear)))
        needed = options.min_samples or min_samples(tf.model, options.normals)
        status = jnp.where(count == 0, 2, jnp.where(count < needed, 3,
                           jnp.where(~determined, 2, jnp.where(converged, 0, 1))))  # fmt: skip
        normal = normal_of(slopes) if options.normals else jnp.array([0.0, 0.0, 1.0], z.dtype)
        return params, se, normal, loss, d["energy"], count, status, z

    return jit(start), jit(burst), jit(finish)


def bucket(n: int) -> int:
    """The compiled tile size of n texels: the first of MIN_BUCKET * 4^k >= n, so that few
    sizes compile."""
    size = MIN_BUCKET
    while size < n:
        size *= 4
    return size


def _search(kernel, tile: tuple, z, current, done, options: TexelOptions):
    """Newton from z for the texels not `done`, in bursts; the texels still searching are
    packed into the smallest compiled size that holds them (`bucket`): (z, loss, steps,
    converged)."""
    n = z.shape[0]
    mu = np.full(n, MU_START, z.dtype)
    steps = np.zeros(n, np.int32)
    done = done | (z.shape[1] == 0) | (options.max_steps == 0)
    rounds = math.ceil(options.max_steps / options.burst) if options.max_steps else 0
    for _ in range(rounds):
        active = np.flatnonzero(~done & (steps < options.max_steps))
        if active.size == 0:
            break
        size = min(bucket(active.size), n)
        pick = np.concatenate([active, np.full(size - active.size, active[0])])
        args = [x[pick] for x in tile] + [z[pick], current[pick], mu[pick], steps[pick], done[pick]]
        out = [np.asarray(x) for x in kernel(*args)]
        keep = slice(0, active.size)
        z[active], current[active], mu[active] = out[0][keep], out[1][keep], out[2][keep]
        steps[active], done[active] = out[3][keep], out[4][keep]
    return z, current, steps, done & (mu <= MAX_DAMPING)


def fit_tile(
    model: str,
    tile: Tile,
    options: TexelOptions | None = None,
    *,
    starts: np.ndarray | None = None,
    device=None,
) -> TileFit:
    """Fit every texel of `tile`: a pure function of its arguments, a tile of samples -> a
    tile of maps (see the module docstring).

    **Arguments:**

    - `model`: a registry model name.
    - `tile`: the texels' padded samples (`Tile`).
    - `options`: `TexelOptions` (None: the defaults).
    - `starts`: (C, q) search variables to start from instead of the grid (`TileFit.z` of
      a neighbour's fit, say), no restarts.
    - `device`: the JAX device to run on (None: the default device).

    **Returns:**

    A `TileFit` of numpy arrays, one row per texel.
    """
    options = options or TexelOptions()
    name = get_model(model).name
    x64 = options.precision == "float64"
    dtype = np.float64 if x64 else np.float32
    texels = len(tile.a)
    padded = bucket(texels)
    pick = np.concatenate([np.arange(texels), np.zeros(padded - texels, np.int64)])
    arrays = tuple(np.ascontiguousarray(np.asarray(x, dtype)[pick]) for x in tile)
    quick = options.compile == "quick" or (options.compile == "auto" and padded <= QUICK_TEXELS)
    start, burst, finish = _kernels(name, replace(options, chunk=1, compile="auto"), quick)
    q = len(texel_form(name).shape_names) + (2 if options.normals else 0)
    given = np.zeros((padded, q), dtype) if starts is None else np.asarray(starts, dtype)[pick]
    use = np.full(padded, starts is not None)
    place = jax.default_device(device) if device is not None else contextlib.nullcontext()
    with jax.enable_x64(x64), place:
        starts, losses = (np.array(x) for x in start(*arrays, given, use))
        n = starts.shape[0]
        z, loss, steps, done = _search(burst, arrays, starts[:, 0].copy(), losses[:, 0].copy(),
                                       np.zeros(n, bool), options)  # fmt: skip
        energy = np.sum((arrays[3][..., None] * arrays[2]) ** 2, axis=(1, 2))
        for r in range(1, starts.shape[1]):
            relative = loss / np.maximum(energy, 1e-300)
            poor = relative > max(1e-10, RESTART_FACTOR * float(np.median(relative)))
            if not np.any(poor):
                break
            z2, loss2, steps2, done2 = _search(burst, arrays, np.where(poor[:, None], starts[:, r], z),
                                               np.where(poor, losses[:, r], loss), ~poor, options)  # fmt: skip
            better = poor & (loss2 < loss)
            z[better], loss[better], done[better] = z2[better], loss2[better], done2[better]
            steps += np.where(poor, steps2, 0)
        out = jax.tree_util.tree_map(np.asarray, finish(*arrays, z, done))
    out = jax.tree_util.tree_map(lambda x: x[:texels], out)
    params, se, normal, loss, energy, count, status, z = out
    return TileFit(params, se, normal, loss, energy, count.astype(np.int64),
                   steps[:texels].astype(np.int64), status.astype(np.int8), z)  # fmt: skip
