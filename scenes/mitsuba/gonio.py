"""A virtual gonioreflectometer: Mitsuba BSDFs evaluated over direction pairs (llvm_ad_rgb).

Mitsuba's ``bsdf.eval(ctx, si, wo_mitsuba)`` takes ``si.wi`` as the direction towards the
viewer (the previous path vertex) and its ``wo`` argument as the direction towards the light,
and returns f_r * cos(theta of that argument). With the toolkit's convention (`wi` towards
the light, `wo` towards the viewer) we set ``si.wi = wo``, pass ``wi`` and divide by
cos(theta_i) (as rounded to float32, the cosine Mitsuba used). The shading frame is the
identity (z-up). Pairs with either direction at or below the horizon are missing (NaN).

Measurement realism, all seeded and recorded in the metadata: multiplicative log-normal
noise ``f * exp(noise * z - noise^2 / 2)`` with z ~ N(0, 1) per value (mean-preserving,
relative spread about `noise`); a random fraction of the valid cells/samples made missing;
and a clamp of f_r (1/sr) to what a sensor could store.
"""

from __future__ import annotations

import math

import numpy as np

from brdf.errors import InvalidParameterError
from brdf.merl import (
    BIN_POSITIONS,
    MERL_SHAPE,
    N_CELLS,
    MERLTable,
    cell_directions,
    representable,
    representable_ceiling,
)
from brdf.samples import HEMISPHERE_PAIR_MEASURE, MAX_REFLECTANCE, Samples

from ..specs import bsdf_spec, check_bsdf_dict
from .loader import load_mitsuba

STRATEGIES = ("uniform", "stratified")
MEASURE_CHUNK = 1 << 16  # cells measured, given noise and rounded at once (~12 MB of temporaries)


def resolve_bsdf(bsdf: object) -> tuple[str, dict | None, object]:
    """(name, plain BSDF dict or None, loaded mi.BSDF) for any accepted BSDF spec.

    Accepted: a catalog name, a Mitsuba BSDF dict, JSON text of one, a path to a `.json`
    file holding one, or an already loaded `mi.BSDF`. JSON is parsed strictly and every
    dict is checked by `check_bsdf_dict` before Mitsuba sees it; every problem is one
    `InvalidParameterError` (or `UnknownNameError`) line.
    """
    mi = load_mitsuba()
    if isinstance(bsdf, mi.BSDF):
        return "custom", None, bsdf
    name, spec = bsdf_spec(bsdf)
    check_bsdf_dict(spec)
    if name == "custom":
        name = f"custom-{spec['type']}"
    try:
        loaded = mi.load_dict(spec)
    except Exception as exc:  # Mitsuba raises plain RuntimeError/TypeError for bad dicts
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InvalidParameterError(f"Mitsuba cannot load the BSDF dict: {first}") from None
    if not isinstance(loaded, mi.BSDF):
        raise InvalidParameterError(
            f"BSDF dict of type {spec['type']!r} loads a {type(loaded).__name__}, not a BSDF"
        )
    return name, spec, loaded


def _eval_loaded(loaded: object, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """f_r (N, 3) float64 of a loaded mi.BSDF at pairs (N, 3); NaN at or below the horizon."""
    mi = load_mitsuba()
    import drjit as dr

    wi32 = np.asarray(wi, dtype=np.float32)
    wo32 = np.asarray(wo, dtype=np.float32)
    above = (wi32[:, 2] > 0) & (wo32[:, 2] > 0)
    out = np.full((wi.shape[0], 3), np.nan)
    if not above.any():
        return out
    a, b = _jit_columns(wi32, above), _jit_columns(wo32, above)
    del wi32, wo32
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(*b)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    si.n = mi.Normal3f(0.0, 0.0, 1.0)
    value = loaded.eval(mi.BSDFContext(), si, mi.Vector3f(*a))
    dr.eval(value)  # the three channels as they are: no kernel that packs them by the size
    f = np.empty((len(a[2]), 3))
    for channel in range(3):
        f[:, channel] = value[channel].numpy()
    del value, si
    f /= a[2][:, None]
    bad = ~np.isfinite(f) | (f > MAX_REFLECTANCE)
    if bad.any():
        raise InvalidParameterError(
            f"the BSDF gives {int(bad.any(axis=1).sum())} non-finite or implausible f_r "
            f"value(s) (NaN, inf or above {MAX_REFLECTANCE:g} 1/sr) above the horizon"
        )
    out[above] = f
    return out


def _jit_columns(directions: np.ndarray, rows: np.ndarray) -> list[np.ndarray]:
    """x, y, z of `directions[rows]` (float32) as contiguous arrays aligned to 64 bytes.

    Dr.Jit reads such arrays in place and compiles its kernel for their alignment, so
    arrays at whatever address numpy gives would make a new kernel (~30 ms) for most calls.
    """
    count = int(np.count_nonzero(rows))
    stride = -(-count // 16) * 16  # whole 64-byte lines per column
    buffer = np.empty(3 * stride + 16, dtype=np.float32)
    start = (-buffer.ctypes.data % 64) // 4
    columns = [buffer[start + k * stride : start + k * stride + count] for k in range(3)]
    for k, column in enumerate(columns):
        np.compress(rows, directions[:, k], out=column)
    return columns


def eval_bsdf(bsdf: object, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """f_r (N, 3), 1/sr, of a BSDF (see `resolve_bsdf`) at direction pairs (N, 3).

    f_r = Mitsuba eval / cos(theta_i) (see the module docstring); NaN where either direction
    is at or below the horizon.
    """
    wi, wo = _check_pairs(wi, wo)
    _, _, loaded = resolve_bsdf(bsdf)
    return _eval_loaded(loaded, wi, wo)


def _check_pairs(wi: object, wo: object) -> tuple[np.ndarray, np.ndarray]:
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    if wi.ndim != 2 or wi.shape[1] != 3 or wi.shape != wo.shape:
        raise InvalidParameterError(f"wi, wo: shapes {wi.shape}, {wo.shape}, expected (N, 3)")
    return wi, wo


def _check_realism(noise: float, missing_fraction: float, clamp: float | None) -> None:
    if not (math.isfinite(noise) and noise >= 0):
        raise InvalidParameterError(f"noise: {noise!r}, expected a finite value >= 0")
    if not (0.0 <= missing_fraction < 1.0):
        raise InvalidParameterError(f"missing fraction: {missing_fraction!r}, expected [0, 1)")
    if clamp is not None and not (math.isfinite(clamp) and clamp > 0):
        raise InvalidParameterError(f"clamp: {clamp!r}, expected a finite value > 0 (1/sr)")


def _realism_generators(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The (noise, missing) generators of a measurement's seed."""
    noise_rng, missing_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)
    )
    return noise_rng, missing_rng


def _noisy(values: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """`values` times log-normal noise (a new array); rows drawn in order, so the noise of
    consecutive chunks is that of the whole."""
    if noise <= 0:
        return values.copy()
    z = rng.standard_normal(values.shape)
    return values * np.exp(noise * z - 0.5 * noise * noise)


def _drop_missing(values: np.ndarray, missing_fraction: float, rng: np.random.Generator) -> None:
    """Make a random `missing_fraction` of the valid rows of `values` missing, in place."""
    if missing_fraction > 0:
        valid = np.flatnonzero(np.all(np.isfinite(values), axis=1))
        count = int(round(missing_fraction * valid.size))
        values[rng.choice(valid, size=count, replace=False)] = np.nan


def _apply_realism(
    values: np.ndarray, noise: float, missing_fraction: float, clamp: float | None, seed: int
) -> np.ndarray:
    """Noise, random missing values and clamp on (N, 3) f_r; returns a new array."""
    noise_rng, missing_rng = _realism_generators(seed)
    out = _noisy(values, noise, noise_rng)
    _drop_missing(out, missing_fraction, missing_rng)
    if clamp is not None:
        out = np.minimum(out, clamp)  # NaN stays NaN
    return out


def _metadata(name: str, spec: dict | None, **settings: object) -> dict:
    mi = load_mitsuba()
    return {
        "material": name,
        "bsdf": spec,
        "generator": f"brdf-fit virtual gonioreflectometer (Mitsuba {mi.__version__}, "
        f"{mi.variant()})",
        **settings,
    }


def measure_merl(
    bsdf: object,
    *,
    bin_position: str = "centre",
    noise: float = 0.0,
    missing_fraction: float = 0.0,
    clamp: float | None = None,
    seed: int = 0,
) -> MERLTable:
    """Measure a BSDF over every cell of the MERL grid, at the cells' `bin_position` pairs.

    Values are rounded to what a MERL file stores (so write/read is exact). Cells with
    either direction at or below the horizon are missing (NaN).
    """
    if bin_position not in BIN_POSITIONS:
        raise InvalidParameterError(
            f"bin position: {bin_position!r}, expected one of {', '.join(BIN_POSITIONS)}"
        )
    _check_realism(noise, missing_fraction, clamp)
    name, spec, loaded = resolve_bsdf(bsdf)
    noise_rng, missing_rng = _realism_generators(seed)
    ceiling = None if clamp is None else representable_ceiling(clamp)
    values = np.empty((N_CELLS, 3))
    for start in range(0, N_CELLS, MEASURE_CHUNK):  # in order, so the noise is the whole's
        cells = slice(start, start + MEASURE_CHUNK)
        chunk = _eval_loaded(loaded, *cell_directions(bin_position, cells))
        chunk = _noisy(chunk, noise, noise_rng)
        if clamp is not None:
            chunk = np.minimum(chunk, clamp)
        chunk = representable(chunk)
        if ceiling is not None:  # rounding to storable values must not exceed the clamp
            chunk = np.minimum(chunk, ceiling)
        values[cells] = chunk
    _drop_missing(values, missing_fraction, missing_rng)  # the valid cells of the whole grid
    import drjit as dr

    dr.flush_malloc_cache()  # Dr.Jit keeps the measurement's freed buffers (~17 MB) otherwise
    metadata = _metadata(
        name, spec, bin_position=bin_position, noise=noise, missing_fraction=missing_fraction,
        clamp=clamp, seed=seed,
    )  # fmt: skip
    values.setflags(write=False)  # the table keeps it, not a copy
    return MERLTable(values.reshape(*MERL_SHAPE, 3), metadata)


def _hemisphere(u_cos: np.ndarray, u_phi: np.ndarray) -> np.ndarray:
    """Uniform-solid-angle map of [0,1)^2 to the upper hemisphere (cos theta in (0, 1])."""
    cos_t = 1.0 - u_cos
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * math.pi * u_phi
    return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=-1)


def sample_pairs(n: int, *, strategy: str = "uniform", seed: int = 0) -> tuple[np.ndarray, ...]:
    """`n` direction pairs (wi, wo), each uniform in solid angle over the upper hemisphere.

    "uniform": independent uniform points of [0,1)^4. "stratified": a Latin hypercube of
    [0,1)^4 (each coordinate stratified into n strata, independently permuted, jittered).
    Both have density 1 / (2 pi)^2 over hemisphere x hemisphere.
    """
    if not isinstance(n, int | np.integer) or n < 1:
        raise InvalidParameterError(f"sample count: {n!r}, expected an integer >= 1")
    if strategy not in STRATEGIES:
        raise InvalidParameterError(
            f"strategy: {strategy!r}, expected one of {', '.join(STRATEGIES)}"
        )
    rng = np.random.default_rng(seed)
    if strategy == "uniform":
        u = rng.random((n, 4))
    else:
        strata = np.stack([rng.permutation(n) for _ in range(4)], axis=1)
        u = (strata + rng.random((n, 4))) / n
    return _hemisphere(u[:, 0], u[:, 1]), _hemisphere(u[:, 2], u[:, 3])


def measure_samples(
    bsdf: object,
    n: int,
    *,
    strategy: str = "uniform",
    noise: float = 0.0,
    missing_fraction: float = 0.0,
    clamp: float | None = None,
    seed: int = 0,
) -> Samples:
    """Measure a BSDF at `n` scattered pairs (see `sample_pairs`); equal weights (2 pi)^2 / n."""
    _check_realism(noise, missing_fraction, clamp)
    wi, wo = sample_pairs(n, strategy=strategy, seed=seed)
    name, spec, loaded = resolve_bsdf(bsdf)
    values = _eval_loaded(loaded, wi, wo)
    values = _apply_realism(values, noise, missing_fraction, clamp, seed)
    metadata = _metadata(
        name, spec, strategy=strategy, n_samples=int(n), noise=noise,
        missing_fraction=missing_fraction, clamp=clamp, seed=seed, grid="scattered",
    )  # fmt: skip
    weights = np.full(int(n), HEMISPHERE_PAIR_MEASURE / n)
    return Samples(wi, wo, values, weights, metadata)
