"""Starting parameters for a fit: the deterministic data-driven start, and seeded ones.

From the fitted samples alone (no randomness):
1. diffuse level: per channel, the weighted median of f_r over the samples with large
   theta_h (50 to 90 degrees; the farthest 20 % of samples from the peak if there are
   none), times pi -> kd;
2. peak: the excess e = f_r - kd/pi (luminance) averaged over the samples nearest the
   specular peak (smallest theta_h) -> peak height P;
3. width: a weighted straight-line fit of log e against the lobe's own coordinate, over
   the samples where e > P/20 -- log(n.h) (Blinn-Phong) or log(r.wo) (Phong), slope =
   exponent; -tan^2(theta_h) (Torrance-Sparrow, GGX), slope = 1/roughness^2 (GGX:
   2/alpha^2);
4. ks from P and the lobe's peak value at that shape.
gltf-clearcoat starts with that lobe as the coat (clearcoat 0.5, clearcoat_roughness
sqrt(alpha)) over a base three times as wide (roughness sqrt(min(3 alpha, 0.9))).
Values are clipped into safe ranges; a flat (lobe-free) data set gets a broad lobe and a
small ks. Data sets larger than INIT_SAMPLES are read through a regular subsample (every
k-th sample), which leaves the start's quality unchanged and its cost bounded.
`initial_params` is one long function on purpose: it reads top to bottom as the four steps.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from brdf import BRDFModel

_SMALL_ALBEDO = 1e-3
GGX_MODELS = ("ggx", "ggx-f82", "gltf", "gltf-clearcoat", "ggx-two-lobe")
ALPHA_SQUARED = ("gltf", "gltf-clearcoat")
"""Models whose `roughness` is sqrt(alpha) (glTF's perceptual roughness)."""
INIT_SAMPLES = 65536
"""At most about this many samples (a regular subsample) enter the start."""


def init_step(n: int) -> int:
    """The step of the regular subsample of `n` samples that enters the start."""
    return max(1, -(-n // INIT_SAMPLES))


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    if cw[-1] <= 0:
        return float(np.median(x))
    return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])


def initial_params(
    model: BRDFModel, wi: np.ndarray, wo: np.ndarray, values: np.ndarray, weights: np.ndarray
) -> dict[str, np.ndarray]:
    """Starting physical parameters (float64 numpy) for `model` on the fitted samples."""
    names = set(model.parameter_names)
    step = init_step(len(values))
    if step > 1:
        every = slice(None, None, step)
        wi, wo, values, weights = wi[every], wo[every], values[every], weights[every]
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    cos_h = np.clip(h[:, 2], 1e-12, 1.0)
    theta_h = np.arccos(cos_h)
    w = np.where(weights > 0, weights, 0.0)

    far = theta_h >= np.deg2rad(50.0)
    if far.sum() < max(10, len(theta_h) // 100):
        far = theta_h >= np.quantile(theta_h, 0.8)
    diffuse = np.array([_weighted_median(values[far, c], w[far]) for c in range(3)])
    diffuse = np.maximum(diffuse, 0.0)
    params: dict[str, np.ndarray] = {}
    if "kd" in names:
        params["kd"] = np.maximum(np.pi * diffuse, _SMALL_ALBEDO)
    if names <= {"kd"}:
        return params

    excess_rgb = values - diffuse
    excess = excess_rgb.mean(axis=1)
    near = theta_h <= np.quantile(theta_h, 0.002)
    peak_rgb = np.maximum(excess_rgb[near].mean(axis=0), 0.0)
    peak = float(peak_rgb.mean())

    slope = np.nan
    if peak > 0:
        lobe = (excess > peak / 20.0) & (theta_h < np.deg2rad(75.0))
        if "exponent" in names:
            if model.name == "phong":
                r_wo = -wi[:, 0] * wo[:, 0] - wi[:, 1] * wo[:, 1] + wi[:, 2] * wo[:, 2]
                coord = np.log(np.clip(r_wo, 1e-12, 1.0))
            else:
                coord = np.log(cos_h)
        else:
            coord = -(np.tan(theta_h) ** 2)
        lobe &= np.isfinite(coord)
        if lobe.sum() >= 3 and np.ptp(coord[lobe]) > 0:
            x, y, ww = coord[lobe], np.log(excess[lobe]), w[lobe] + 1e-300
            xm, ym = np.average(x, weights=ww), np.average(y, weights=ww)
            var = np.average((x - xm) ** 2, weights=ww)
            if var > 0:
                slope = np.average((x - xm) * (y - ym), weights=ww) / var

    if "exponent" in names:
        n = float(np.clip(slope, 1.0, 1e6)) if np.isfinite(slope) and slope > 0 else 10.0
        params["exponent"] = np.asarray(n)
        norm = (n + 2.0) / (2.0 * np.pi) if model.name == "phong" else (n + 8.0) / (8.0 * np.pi)
    if "roughness" in names:
        # Near its peak log D falls as -tan^2 / m^2 (Beckmann) or -2 tan^2 / alpha^2 (GGX).
        width = 2.0 if model.name in GGX_MODELS else 1.0
        m = (
            float(np.clip(np.sqrt(width / slope), 0.005, 0.95))
            if np.isfinite(slope) and slope > 0
            else 0.3
        )
        params["roughness"] = np.asarray(np.sqrt(m) if model.name in ALPHA_SQUARED else m)
        norm = 1.0 / (4.0 * np.pi * m * m)
    if "f0" in names:
        params["f0"] = np.full(model.parameter("f0").shape, 0.5)
    if "ks" in names:
        ks = peak_rgb / norm if peak > 0 else np.zeros(3)
        params["ks"] = np.maximum(ks, _SMALL_ALBEDO)
    if "base_color" in names:  # glTF: a dielectric start, base colour from the diffuse level
        params["base_color"] = np.clip(np.pi * diffuse / (1.0 - 0.04), 0.02, 1.0)
        params["metallic"] = np.asarray(0.5)
    if "clearcoat" in names:  # the measured peak lobe as the coat, over a wider base
        params["clearcoat"] = np.asarray(0.5)
        params["clearcoat_roughness"] = np.asarray(np.sqrt(m))
        params["roughness"] = np.asarray(np.sqrt(min(3.0 * m, 0.9)))
    for p in model.parameters:  # any other parameter: its documented default
        params.setdefault(p.name, np.full(p.shape, p.default))
    return params


def two_lobe_starts(one_lobe: Mapping) -> list[dict[str, np.ndarray]]:
    """Starts of `ggx-two-lobe` from a one-lobe `ggx` fit: a sharp coat over that lobe, and
    that lobe as the coat over a wider base."""
    p = {k: np.asarray(v, dtype=np.float64) for k, v in one_lobe.items()}
    ks, alpha = np.maximum(p["ks"], _SMALL_ALBEDO), float(p["roughness"])
    sharp_coat = {**p, "ks": ks, "coat": np.asarray(0.05 * float(np.mean(ks)) + _SMALL_ALBEDO),
                  "coat_roughness": np.asarray(max(alpha / 4.0, 1e-3))}  # fmt: skip
    wide_base = {**p, "ks": 0.5 * ks, "roughness": np.asarray(min(3.0 * alpha, 0.9)),
                 "coat": np.asarray(0.5 * float(np.mean(ks))),
                 "coat_roughness": np.asarray(alpha)}  # fmt: skip
    return [sharp_coat, wide_base]


def thin_coat_start(start: Mapping) -> dict[str, np.ndarray]:
    """A gltf-clearcoat start with the measured lobe as the base (the data-driven start's
    coat roughness) under a thin coat half as wide in alpha (a clear coat over a glossy
    paint: the data-driven start takes the measured lobe as the coat instead)."""
    alpha = float(start["clearcoat_roughness"]) ** 2
    return {**start, "roughness": np.asarray(np.sqrt(alpha)), "clearcoat": np.asarray(0.05),
            "clearcoat_roughness": np.asarray(np.sqrt(alpha / 2.0))}  # fmt: skip


def random_start(
    model: BRDFModel, names: tuple[str, ...], base: Mapping, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """A seeded start: shape parameters drawn over their plausible ranges, albedos scaled."""
    start = {}
    for name in names:
        p = model.parameter(name)
        if name == "exponent":
            start[name] = np.asarray(10 ** rng.uniform(0.0, 5.0))
        elif name in ("roughness", "clearcoat_roughness"):
            alpha = 10 ** rng.uniform(-2.3, 0.0)  # glTF's perceptual roughness is sqrt(alpha)
            start[name] = np.asarray(np.sqrt(alpha) if model.name in ALPHA_SQUARED else alpha)
        elif name == "f0":
            start[name] = np.asarray(rng.uniform(0.02, 0.98, size=p.shape))
        elif p.colour:
            start[name] = np.asarray(base[name]) * np.exp(rng.normal(0.0, 0.5, size=3))
        else:
            start[name] = np.asarray(base[name]) * np.exp(rng.normal(0.0, 0.5))
    return start
