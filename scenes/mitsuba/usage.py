"""Scene usage: which (wi, wo) direction pairs a scene exercises, and how much each matters.

`compute_usage` traces the scene with Mitsuba (``llvm_ad_rgb``):

1. Camera rays: ``rays_per_pixel`` jittered rays per pixel of a ``resolution`` film (seeded
   numpy random numbers), each carrying the pixel coverage ``1 / rays_per_pixel`` times the
   sensor's ray weight.
2. At each hit of the object: the local-frame view direction ``wo = si.to_local(-ray.d)``
   (Mitsuba's ``si.wi``) and, for every emitter, sampled directions towards it,
   ``wi = si.to_local(ds.d)`` from ``emitter.sample_direction`` (one sample for delta
   lights: point, spot, directional; ``light_samples`` samples for others, e.g. the constant
   environment), with a shadow ray for visibility.
3. Weight of a pair: its contribution to the image, ``mean_RGB(emitted radiance / pdf) *
   cos(theta_i) * pixel coverage`` (``spec`` of ``sample_direction`` is the radiance divided
   by the sampling density, and includes the inverse-square fall-off and spot profile);
   pairs with either cosine <= 0 or an occluded light carry nothing.
4. The pairs are accumulated into the MERL half/difference grid (90 x 90 x 180) with
   `brdf.merl.merl_indices` (the reference reader's nearest-bin math, phi_diff folded by
   reciprocity) and normalised to sum 1. The scattered pairs can be kept as well.

The total RGB light reaching the viewed surface (``light_rgb``: per channel sum of
radiance/pdf * cos * coverage) tells whether the scene is lit in grey.

File format (``.npz``, numpy ``savez_compressed``, read with ``allow_pickle=False``):
``usage`` (90, 90, 180) float64 summing to 1; ``light_rgb`` (3,) float64; ``metadata`` a
0-d string of JSON (keys sorted: scene, resolution, rays_per_pixel, light_samples, seed,
n_pairs, ...); ``error_weights`` (90, 90, 180) summing to 1 (see `SceneUsage`); optionally
``wi``, ``wo`` (M, 3) and ``pair_weights`` (M,) summing to 1.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from brdf.checks import check_integer, check_seed
from brdf.errors import DataFormatError, InvalidParameterError
from brdf.merl import MERL_SHAPE, N_CELLS, cell_weights, merl_indices
from brdf.outputs import atomic_output
from brdf.samples import metadata_json

from ..settings import check_resolution
from .camera import CameraHits, as_mask, as_rows, camera_hits, load_scene, target_shape
from .loader import load_mitsuba

DEFAULT_RESOLUTION = (128, 128)
DEFAULT_RAYS_PER_PIXEL = 4
DEFAULT_LIGHT_SAMPLES = 16
GREY_LIGHT_TOLERANCE = 1e-3
"""Lights count as grey when (max - min) / max of `light_rgb` is at most this."""


@dataclass(frozen=True, eq=False)
class SceneUsage:
    """How a scene uses the BRDF: contribution-weighted (wi, wo) pairs on the MERL grid.

    usage: (90, 90, 180) float64 >= 0, summing to 1 (theta_half, theta_diff, phi_diff cells).
    light_rgb: (3,) total RGB light reaching the viewed surface (arbitrary units, relative).
    metadata: provenance (scene, resolution, rays_per_pixel, light_samples, seed, n_pairs).
    wi, wo, pair_weights: the scattered pairs ((M, 3), (M, 3), (M,) summing to 1) or None.
    error_weights: (90, 90, 180) summing to 1, or None: per cell the sum over its pairs of
    ``pixel coverage * mean_RGB(radiance / pdf)^2 / samples``, the weight with which an error
    of f_r cos(theta_i) in the cell enters the image's squared error (cross terms between
    lights and samples ignored). Scene-aware fits use it (`studies.scene_fit`).
    Arrays are read-only.
    """

    usage: np.ndarray
    light_rgb: np.ndarray
    metadata: Mapping[str, object] = field(default_factory=dict)
    wi: np.ndarray | None = None
    wo: np.ndarray | None = None
    pair_weights: np.ndarray | None = None
    error_weights: np.ndarray | None = None

    def __post_init__(self) -> None:
        usage = np.array(self.usage, dtype=np.float64)
        if usage.shape != MERL_SHAPE:
            raise InvalidParameterError(
                f"SceneUsage.usage: shape {usage.shape}, expected {MERL_SHAPE}"
            )
        if not np.all(np.isfinite(usage)) or np.any(usage < 0):
            raise InvalidParameterError("SceneUsage.usage: values must be finite and >= 0")
        light = np.array(self.light_rgb, dtype=np.float64).reshape(-1)
        if light.shape != (3,) or not np.all(np.isfinite(light)):
            raise InvalidParameterError("SceneUsage.light_rgb: expected 3 finite numbers")
        arrays = {"usage": usage, "light_rgb": light}
        if self.error_weights is not None:
            error = np.array(self.error_weights, dtype=np.float64)
            if error.shape != MERL_SHAPE or not np.all(np.isfinite(error)) or np.any(error < 0):
                raise InvalidParameterError(
                    f"SceneUsage.error_weights: expected {MERL_SHAPE} finite values >= 0"
                )
            arrays["error_weights"] = error
        pairs = (self.wi, self.wo, self.pair_weights)
        if any(p is not None for p in pairs):
            if any(p is None for p in pairs):
                raise InvalidParameterError("SceneUsage: wi, wo and pair_weights go together")
            wi, wo = (np.array(p, dtype=np.float64) for p in pairs[:2])
            pw = np.array(self.pair_weights, dtype=np.float64).reshape(-1)
            if wi.shape != wo.shape or wi.ndim != 2 or wi.shape[1] != 3 or pw.shape != wi.shape[:1]:
                raise InvalidParameterError(
                    f"SceneUsage pairs: shapes {wi.shape}, {wo.shape}, {pw.shape} do not match"
                )
            arrays.update(wi=wi, wo=wo, pair_weights=pw)
        for name, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    @property
    def scene(self) -> str:
        return str(self.metadata.get("scene", "unknown"))

    @property
    def lights_grey(self) -> bool:
        """True when the light reaching the surface has equal RGB (within 1e-3 relative)."""
        top = float(np.max(self.light_rgb))
        if top <= 0.0:
            return True
        return float(np.ptp(self.light_rgb)) / top <= GREY_LIGHT_TOLERANCE

    def density(self, *, kind: str = "usage") -> np.ndarray:
        """(90, 90, 180) per unit measure (/ `brdf.merl.cell_weights`, 1/sr^2) of ``"usage"``
        or ``"error"`` (`error_weights`, falling back to `usage` when absent)."""
        return self.grid(kind) / cell_weights()

    def grid(self, kind: str = "usage") -> np.ndarray:
        """The ``"usage"`` grid or the ``"error"`` grid (`usage` when none is stored)."""
        if kind not in ("usage", "error"):
            raise InvalidParameterError(f"usage kind must be 'usage' or 'error', got {kind!r}")
        if kind == "error" and self.error_weights is not None:
            return self.error_weights
        return self.usage

    def marginal(self) -> np.ndarray:
        """(90, 90) usage summed over phi_diff: theta_half (rows) x theta_diff (columns)."""
        return self.usage.sum(axis=2)

    def coverage(self) -> float:
        """Fraction of the 1,458,000 cells with non-zero usage."""
        return float(np.count_nonzero(self.usage)) / N_CELLS


def _check(resolution, rays_per_pixel, light_samples, seed) -> None:
    check_resolution(resolution)
    check_seed(seed)
    check_integer("rays_per_pixel", rays_per_pixel, 1, 256)
    check_integer("light_samples", light_samples, 1, 1024)


def compute_usage(
    scene: str | os.PathLike,
    *,
    resolution: tuple[int, int] = DEFAULT_RESOLUTION,
    rays_per_pixel: int = DEFAULT_RAYS_PER_PIXEL,
    light_samples: int = DEFAULT_LIGHT_SAMPLES,
    seed: int = 0,
    object_id: str | None = None,
    keep_pairs: bool = False,
) -> SceneUsage:
    """The usage table of `scene` (a `SCENES` name or a Mitsuba .xml file); see the module doc.

    For an XML scene with several shapes, `object_id` names the one to fit (its ``id``);
    hits on other shapes are ignored (they still occlude). The camera is the scene's first
    sensor; for a built-in scene the film is `resolution` (width, height), for an XML file
    the file's own film size is used. Deterministic for a seed.
    """
    _check(resolution, rays_per_pixel, light_samples, seed)
    mi = load_mitsuba()
    loaded, label = load_scene(mi, scene, resolution)
    target = target_shape(loaded, label, object_id)
    rng = np.random.default_rng(seed)
    hits = camera_hits(mi, loaded, target, rays_per_pixel, rng)
    wi, wo, weight, error, light_rgb = _light_pairs(mi, loaded, hits, light_samples, rng)
    positive = weight > 0
    wi, wo, weight, error = wi[positive], wo[positive], weight[positive], error[positive]
    if weight.size == 0 or not math.isfinite(float(weight.sum())):
        raise InvalidParameterError(
            f"{label}: the camera sees no lit surface of the object (no usable direction pairs)"
        )
    wi = wi / np.linalg.norm(wi, axis=1, keepdims=True)
    wo = wo / np.linalg.norm(wo, axis=1, keepdims=True)
    weight = weight / weight.sum()
    grid = accumulate_pairs(wi, wo, weight)
    error_grid = accumulate_pairs(wi, wo, error)
    metadata = {
        "scene": label,
        "resolution": list(hits.film),
        "rays_per_pixel": int(rays_per_pixel),
        "light_samples": int(light_samples),
        "seed": int(seed),
        "n_pairs": int(weight.size),
        "n_emitters": len(loaded.emitters()),
        "object_id": object_id,
    }
    if keep_pairs:
        return SceneUsage(grid, light_rgb, metadata, wi, wo, weight, error_grid)
    return SceneUsage(grid, light_rgb, metadata, error_weights=error_grid)


def _light_pairs(mi, loaded, hits: CameraHits, light_samples: int, rng):
    """(wi, wo, contribution weight, error weight, light RGB total) over every emitter's
    visible samples at the camera hits."""
    n_rays = len(hits.wo)
    all_wi, all_wo, all_w, all_e = [], [], [], []
    light_rgb = np.zeros(3)
    for emitter in loaded.emitters():
        delta = mi.has_flag(emitter.flags(), mi.EmitterFlags.Delta)
        count = 1 if delta else int(light_samples)
        for _ in range(count):
            u = rng.random((2, n_rays)).astype(np.float32)
            ds, spec = emitter.sample_direction(hits.si, mi.Point2f(u[0], u[1]), hits.active)
            shadow = hits.si.spawn_ray_to(ds.p)
            visible = hits.active & ~loaded.ray_test(shadow, hits.active) & (ds.pdf > 0)
            wi_np = as_rows(hits.si.to_local(ds.d), n_rays)
            spec_np = as_rows(spec, n_rays)
            keep = as_mask(visible, n_rays) & hits.hit & (wi_np[:, 2] > 0) & (hits.wo[:, 2] > 0)
            keep &= np.all(np.isfinite(spec_np), axis=1)
            rgb = spec_np[keep] * (wi_np[keep, 2] * hits.coverage[keep] / count)[:, None]
            light_rgb += rgb.sum(axis=0)
            all_wi.append(wi_np[keep])
            all_wo.append(hits.wo[keep])
            all_w.append(rgb.mean(axis=1))
            all_e.append(hits.coverage[keep] * np.mean(spec_np[keep], axis=1) ** 2 / count)
    if not all_wi:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), light_rgb
    return (np.concatenate(all_wi), np.concatenate(all_wo), np.concatenate(all_w),
            np.concatenate(all_e), light_rgb)  # fmt: skip


def accumulate_pairs(wi: np.ndarray, wo: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(90, 90, 180) sum of `weight` per nearest MERL cell of each pair, normalised to sum 1."""
    i_th, i_td, i_pd = merl_indices(wi, wo)
    flat = (i_th * MERL_SHAPE[1] + i_td) * MERL_SHAPE[2] + i_pd
    grid = np.bincount(flat, weights=weight, minlength=N_CELLS).astype(np.float64)
    total = grid.sum()
    if total > 0:
        grid /= total
    return grid.reshape(MERL_SHAPE)


# --- Files ------------------------------------------------------------------------------------


def write_usage(usage: SceneUsage, path: str | os.PathLike, *, force: bool = False) -> None:
    """Write `usage` as ``.npz`` (see the module docstring), atomically."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise InvalidParameterError(f"{path}: a usage file must end in .npz")
    arrays = {
        "usage": usage.usage,
        "light_rgb": usage.light_rgb,
        "metadata": np.array(metadata_json(usage.metadata)),
    }
    if usage.wi is not None:
        arrays.update(wi=usage.wi, wo=usage.wo, pair_weights=usage.pair_weights)
    if usage.error_weights is not None:
        arrays["error_weights"] = usage.error_weights
    with atomic_output(path, force=force) as tmp:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)


def read_usage(path: str | os.PathLike) -> SceneUsage:
    """Read a usage ``.npz``; `DataFormatError` naming the file and the problem."""
    path = Path(path)
    try:
        with open(path, "rb") as handle, np.load(handle, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise DataFormatError(f"{path}: no such file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise DataFormatError(f"{path}: not a readable usage .npz ({exc})") from None
    for key in ("usage", "light_rgb"):
        if key not in arrays:
            raise DataFormatError(f"{path}: missing array {key!r}")
    grid = arrays["usage"]
    if grid.shape != MERL_SHAPE or not np.all(np.isfinite(grid)) or np.any(grid < 0):
        raise DataFormatError(f"{path}: 'usage' must be {MERL_SHAPE} finite values >= 0")
    total = float(grid.sum())
    if not abs(total - 1.0) <= 1e-6:
        raise DataFormatError(f"{path}: 'usage' sums to {total:.6g}, expected 1")
    metadata: dict = {}
    if "metadata" in arrays:
        try:
            metadata = json.loads(str(arrays["metadata"]))
        except json.JSONDecodeError as exc:
            raise DataFormatError(f"{path}: metadata is not valid JSON ({exc})") from None
    metadata["source"] = str(path)
    try:
        return SceneUsage(
            grid, arrays["light_rgb"], metadata, arrays.get("wi"), arrays.get("wo"),
            arrays.get("pair_weights"), arrays.get("error_weights"),
        )  # fmt: skip
    except InvalidParameterError as exc:
        raise DataFormatError(f"{path}: {exc}") from None


def load_usage(scene: str | os.PathLike | SceneUsage, **options) -> SceneUsage:
    """A `SceneUsage` as given, read from a usage ``.npz``, or computed for a scene/XML file."""
    if isinstance(scene, SceneUsage):
        return scene
    text = os.fspath(scene)
    if text.lower().endswith(".npz"):
        return read_usage(text)
    return compute_usage(text, **options)


__all__ = [
    "SceneUsage",
    "accumulate_pairs",
    "compute_usage",
    "load_usage",
    "read_usage",
    "write_usage",
]
