"""The camera's view of a Mitsuba scene: the scene loaded (a built-in name or a Mitsuba .xml
file), the object to fit, and where the camera's rays meet it (``llvm_ad_rgb``).

Shared by the scene usage (`scenes.mitsuba.usage`: jittered rays per pixel) and the pixels
of photographs (`scenes.photo.pixels`: a fixed pattern of rays per pixel).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError

from ..specs import unknown_scene


def load_scene(mi, scene: str | os.PathLike, resolution: tuple[int, int]):
    """(mitsuba scene, label): a built-in scene name (SCENES) or a Mitsuba XML file."""
    from ..scene_defs import SCENES

    text = os.fspath(scene)
    if text in SCENES:
        built = SCENES[text].build({"type": "diffuse"}, tuple(resolution), 1)
        return mi.load_dict(built), text
    path = Path(text)
    if path.suffix.lower() == ".xml":
        if not path.is_file():
            raise DataFormatError(f"{path}: no such scene file")
        try:
            return mi.load_file(str(path)), str(path)
        except Exception as exc:  # Mitsuba raises RuntimeError with its parser message
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise DataFormatError(f"{path}: Mitsuba cannot load the scene ({first})") from None
    raise unknown_scene(text)


def as_rows(value, n: int) -> np.ndarray:
    """(n, 3) float64 of a Dr.Jit 3-vector (literal widths broadcast)."""
    a = np.array(value, dtype=np.float64).reshape(3, -1)
    return np.ascontiguousarray(np.broadcast_to(a, (3, n)).T)


def as_mask(value, n: int) -> np.ndarray:
    """(n,) bool of a Dr.Jit mask (a literal broadcast)."""
    return np.broadcast_to(np.array(value, dtype=bool).reshape(-1), (n,))


def target_shape(loaded, label: str, object_id: str | None):
    """The shape named `object_id`, or None when the scene has exactly one shape."""
    shapes = list(loaded.shapes())
    ids = ", ".join(s.id() for s in shapes)
    if object_id is not None:
        matches = [s for s in shapes if s.id() == object_id]
        if not matches:
            raise InvalidParameterError(f"{label}: no shape with id {object_id!r} (ids: {ids})")
        return matches[0]
    if len(shapes) != 1:
        raise InvalidParameterError(
            f"{label}: {len(shapes)} shapes; name the object to fit with object_id (ids: {ids})"
        )
    return None


@dataclass(frozen=True, eq=False)
class CameraHits:
    """Where the camera's rays meet the object: the surface interactions, the view direction
    in the local frame (n, 3), which rays hit it (n,), and each ray's share of its pixel."""

    si: object
    wo: np.ndarray
    active: object
    hit: np.ndarray
    coverage: np.ndarray
    film: tuple[int, int]


def camera_hits(mi, loaded, target, rays_per_pixel: int, rng) -> CameraHits:
    """The hits of ``rays_per_pixel`` rays per pixel of the scene's first sensor on `target`
    (None: any shape); `rng` gives the ray positions in each pixel (its ``random(n)``, for x
    then y)."""
    import drjit as dr

    sensor = loaded.sensors()[0]
    width, height = (int(v) for v in sensor.film().crop_size())
    n_rays = width * height * rays_per_pixel
    pixel = np.repeat(np.arange(width * height), rays_per_pixel)
    px = (pixel % width + rng.random(n_rays)) / width
    py = (pixel // width + rng.random(n_rays)) / height
    ray, ray_weight = sensor.sample_ray(
        0.0, 0.5, mi.Point2f(px.astype(np.float32), py.astype(np.float32)), mi.Point2f(0.5, 0.5)
    )
    si = loaded.ray_intersect(ray)
    active = si.is_valid()
    if target is not None:
        active &= dr.eq(si.shape, mi.ShapePtr(target)) if hasattr(dr, "eq") else si.shape == target
    coverage = as_rows(ray_weight, n_rays).mean(axis=1) / rays_per_pixel
    wo = as_rows(si.to_local(-ray.d), n_rays)
    return CameraHits(si, wo, active, as_mask(active, n_rays), coverage, (width, height))
