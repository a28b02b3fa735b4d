"""The baseline a user would otherwise write: scipy.optimize.least_squares on a numpy residual.

`scipy_fit` solves the same problem as ``fit(..., metric="ngan", projection=False)``:
the same fitted samples (the engine's mask: missing values, below-horizon and beyond the
grazing cut-off removed, zero weights removed), the same weights, the same unconstrained
parameterisation (`fitting.transforms`, evaluated through the engine's own maps) and the same data-driven start (`fitting.init`).
The residual is  r = sqrt(w / (3 sum w)) (y - f) cos(theta_i)  per sample and channel, so
``sum r^2`` is the engine's "ngan" loss. scipy runs "trf" with its default finite-difference
('2-point') Jacobian. Every registry model's f_r is written in numpy from the geometric terms
of `fitting.separable` (computed once per data set, as a careful user would).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from brdf import BRDFModel, get_model
from brdf.errors import InvalidParameterError
from fitting.metrics import DEFAULT_GRAZING_CUTOFF_DEG
from fitting.separable import SEPARABLE_FORMS
from fitting.starts import initial_params
from fitting.transforms import Transform, model_transforms

BASELINE_MODELS = tuple(SEPARABLE_FORMS)
"""Every registry model has a numpy twin here (`_fitted_values`)."""


@dataclass(frozen=True)
class FittedSamples:
    """The samples a fit uses (float64): directions, values (N, 3), weights (N,)."""

    wi: np.ndarray
    wo: np.ndarray
    values: np.ndarray
    weights: np.ndarray


def fitted_samples(samples, grazing_cutoff_deg: float = DEFAULT_GRAZING_CUTOFF_DEG):
    """The subset of `samples` that the engine fits (same rules as `fitting.engine.fit`)."""
    wi = np.asarray(samples.wi, dtype=np.float64)
    wo = np.asarray(samples.wo, dtype=np.float64)
    values = np.asarray(samples.values, dtype=np.float64)
    weights = np.asarray(samples.weights, dtype=np.float64)
    cos_cut = math.cos(math.radians(grazing_cutoff_deg))
    mask = np.all(np.isfinite(values), axis=1) & (wi[:, 2] > 0) & (wo[:, 2] > 0)
    mask &= (wi[:, 2] >= cos_cut) & (wo[:, 2] >= cos_cut)
    mask &= np.isfinite(weights) & (weights > 0)
    return FittedSamples(wi[mask], wo[mask], values[mask], weights[mask])


# ----------------------------------------------------------------------------- numpy model


def _to_physical(t: Transform, u: np.ndarray) -> np.ndarray:
    """`Transform.to_physical` itself, evaluated in float64 (on at most 3 numbers, so the
    cost is negligible next to the residual; using the engine's own map keeps the
    parameterisation identical whatever transform it uses)."""
    import jax
    import jax.numpy as jnp

    with jax.enable_x64(True):
        return np.asarray(t.to_physical(jnp.asarray(u, dtype=jnp.float64)), dtype=np.float64)


def _ggx(alpha: float, f: Mapping) -> np.ndarray:
    """V(alpha) = D G2 / (4 cos_i cos_o), GGX D and height-correlated Smith (`brdf.microfacet`)."""
    a2 = alpha * alpha
    up = np.isfinite(f["tan2"])
    tan2 = np.where(up, f["tan2"], 0.0)
    d = a2 * ((1.0 + tan2) / (a2 + tan2)) ** 2 / math.pi
    ci, co = f["cos_i"], f["cos_o"]
    v = 0.5 / (co * np.sqrt(ci * ci * (1.0 - a2) + a2) + ci * np.sqrt(co * co * (1.0 - a2) + a2))
    return np.where(up, d * v, 0.0)


def _gltf_base(p: Mapping, f: Mapping) -> np.ndarray:
    """glTF's metallic-roughness f_r (3, N) (`brdf.gltf`)."""
    c, m, w = p["base_color"][:, None], float(p["metallic"]), f["schlick"]
    v = _ggx(max(float(p["roughness"]) ** 2, 1e-4), f)
    fresnel_d = 0.04 + 0.96 * w
    dielectric = (1.0 - fresnel_d) * c / math.pi + fresnel_d * v
    return (1.0 - m) * dielectric + m * (c + (1.0 - c) * w) * v


def _fitted_values(model_name: str, p: Mapping[str, np.ndarray], f: Mapping) -> np.ndarray:
    """numpy twin of `model_name`'s f_r (3, N) from the separable form's features."""
    if model_name in ("gltf", "gltf-clearcoat"):
        value = _gltf_base(p, f)
        if model_name == "gltf":
            return value
        weight = float(p["clearcoat"]) * (0.04 + 0.96 * np.clip(1.0 - f["cos_o"], 0.0, 1.0) ** 5)
        coat = _ggx(max(float(p["clearcoat_roughness"]) ** 2, 1e-4), f)
        return (1.0 - weight) * value + weight * coat
    value = np.repeat((p["kd"] / math.pi)[:, None], len(next(iter(f.values()), [0.0])), axis=1)
    if model_name == "lambert":
        return value
    if model_name in ("ggx", "ggx-two-lobe"):
        fresnel = p["f0"][:, None] + (1.0 - p["f0"][:, None]) * f["schlick"]
        value = value + p["ks"][:, None] * fresnel * _ggx(float(p["roughness"]), f)
        if model_name == "ggx-two-lobe":
            coat_fresnel = 0.04 + 0.96 * f["schlick"]
            value = value + float(p["coat"]) * coat_fresnel * _ggx(float(p["coat_roughness"]), f)
        return value
    if model_name == "ggx-f82":  # MaterialX's F82 tint, F = S(mu) - (1 - f82) S(1/7) k(mu) >= 0
        f0, f82 = p["f0"][:, None], p["f82"][:, None]
        at_mu_bar = f0 + (1.0 - f0) * (6.0 / 7.0) ** 5
        fresnel = f0 + (1.0 - f0) * f["schlick"] - (1.0 - f82) * at_mu_bar * f["f82"]
        return value + p["ks"][:, None] * np.maximum(fresnel, 0.0) * _ggx(float(p["roughness"]), f)
    return value + p["ks"][:, None] * _lobe(model_name, p, f)[None, :]


def _lobe(model_name: str, shape: Mapping[str, np.ndarray], f: Mapping) -> np.ndarray:
    """numpy twin of the separable lobe of `model_name` (N,)."""
    if model_name in ("phong", "blinn-phong"):
        n = float(shape["exponent"])
        norm = (n + 2.0) / (2.0 * math.pi) if model_name == "phong" else (n + 8.0) / (8.0 * math.pi)
        return norm * np.where(f["positive"], np.exp(n * f["log_x"]), 0.0)
    m, f0 = float(shape["roughness"]), float(shape["f0"])
    finite = np.isfinite(f["log_geometry"])
    log_geometry = np.where(finite, f["log_geometry"], 0.0)
    log_d = log_geometry - f["tan2"] / (m * m) - 2.0 * math.log(m)
    return np.where(finite, np.exp(log_d), 0.0) * (f0 + (1.0 - f0) * f["schlick"])


@dataclass(frozen=True)
class BaselineProblem:
    """Everything the numpy residual needs, precomputed once per data set."""

    model: BRDFModel
    names: tuple[str, ...]
    sizes: tuple[int, ...]
    transforms: Mapping[str, Transform]
    features: Mapping[str, np.ndarray]
    values_t: np.ndarray  # (3, N) measured f_r
    a: np.ndarray  # (N,) sqrt(w / (3 sum w)) cos(theta_i)
    u0: np.ndarray  # flat unconstrained start

    def unflatten(self, u: np.ndarray) -> dict[str, np.ndarray]:
        out, i = {}, 0
        for name, size in zip(self.names, self.sizes, strict=True):
            out[name] = u[i : i + size] if size == 3 else u[i]
            i += size
        return out

    def physical(self, u: np.ndarray) -> dict[str, np.ndarray]:
        return {k: _to_physical(self.transforms[k], v) for k, v in self.unflatten(u).items()}

    def residual(self, u: np.ndarray) -> np.ndarray:
        """Flat residual (3 N,), channel-major, of the flat unconstrained parameters `u`."""
        p = self.physical(np.asarray(u, dtype=np.float64))
        fitted = _fitted_values(self.model.name, p, self.features)
        return ((self.values_t - fitted) * self.a).reshape(-1)


def baseline_problem(model, samples, *, grazing_cutoff_deg=DEFAULT_GRAZING_CUTOFF_DEG):
    """The numpy least-squares problem of `model` on `samples` (a `Samples` value)."""
    model = get_model(model)
    if model.name not in BASELINE_MODELS:
        raise InvalidParameterError(
            f"baseline model must be one of {', '.join(BASELINE_MODELS)}, got {model.name!r}"
        )
    data = fitted_samples(samples, grazing_cutoff_deg)
    if len(data.weights) == 0:
        raise InvalidParameterError("baseline: no samples left to fit after masking")
    transforms = model_transforms(model)
    start = initial_params(model, data.wi, data.wo, data.values, data.weights)
    names = model.parameter_names
    u0 = np.concatenate(
        [np.atleast_1d(transforms[k].to_unconstrained(start[k])) for k in names]
    ).astype(np.float64)
    sizes = tuple(3 if model.parameter(k).colour else 1 for k in names)
    total = float(data.weights.sum())
    a = np.sqrt(data.weights / (3.0 * total)) * data.wi[:, 2]
    features = SEPARABLE_FORMS[model.name].features(data.wi, data.wo)
    return BaselineProblem(
        model, names, sizes, transforms, features, np.ascontiguousarray(data.values.T), a, u0
    )


@dataclass(frozen=True)
class BaselineResult:
    """scipy's fit: physical params, loss (sum r^2, the engine's "ngan" loss), wall time."""

    model: str
    params: Mapping[str, float | tuple[float, ...]]
    loss: float
    time_s: float
    setup_s: float
    nfev: int
    status: int
    message: str
    extra: Mapping[str, object] = field(default_factory=dict)


def scipy_fit(model, samples, *, grazing_cutoff_deg=DEFAULT_GRAZING_CUTOFF_DEG) -> BaselineResult:
    """Fit with scipy.optimize.least_squares(method="trf", jac="2-point").

    `time_s` is the wall time of the least_squares call; `setup_s` that of masking, the
    start and the geometric terms (the engine's `time_s` includes its own equivalent).
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    problem = baseline_problem(model, samples, grazing_cutoff_deg=grazing_cutoff_deg)
    t1 = time.perf_counter()
    sol = least_squares(problem.residual, problem.u0, method="trf", jac="2-point")
    t2 = time.perf_counter()
    physical = problem.physical(sol.x)
    params = {
        k: tuple(float(x) for x in v) if np.ndim(v) else float(v) for k, v in physical.items()
    }
    r = problem.residual(sol.x)
    return BaselineResult(
        model=problem.model.name,
        params=params,
        loss=float(r @ r),
        time_s=t2 - t1,
        setup_s=t1 - t0,
        nfev=int(sol.nfev),
        status=int(sol.status),
        message=str(sol.message),
        extra={"n_samples": int(problem.a.size)},
    )
