"""A camera's view of the unit sphere, evaluated per pixel in numpy: no OpenGL, no Mitsuba.

Used to measure, in a scene, how far a fixed-function approximation is from the fitted
model's own image. Camera: Mitsuba's ``perspective`` (fov on x) with ``look_at``; one ray
through each pixel centre, intersected with the unit sphere at the origin. Radiometry as the
Mitsuba scenes: point I / d^2, directional irradiance E, spot I falloff / d^2 (Mitsuba's
falloff), constant radiance L through the directional albedo. Lights and camera are the plain
records of ``scenes.scene_defs`` (read by attribute; this package does not import scenes).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from brdf import get_model

from .albedo import directional_albedo
from .d3d9_equations import mitsuba_spot_curve


@dataclass(frozen=True)
class SphereView:
    """Visible sphere points: `mask` (H, W) and, for the masked pixels in row-major order,
    world `positions` (N, 3), unit `normals` (N, 3); `camera_position` (3,)."""

    mask: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    camera_position: np.ndarray

    def image(self, values: np.ndarray) -> np.ndarray:
        """(H, W, 3) image with `values` (N, 3) on the sphere and 0 elsewhere."""
        out = np.zeros((*self.mask.shape, 3))
        out[self.mask] = values
        return out


def camera_rays(camera, resolution: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and unit directions (H, W, 3) through pixel centres, row 0 at the top."""
    width, height = resolution
    origin = np.asarray(camera.origin, dtype=np.float64)
    forward = np.asarray(camera.target, dtype=np.float64) - origin
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_x = math.tan(math.radians(camera.fov_x_deg) / 2)
    tan_y = tan_x * height / width
    x = ((np.arange(width) + 0.5) / width * 2 - 1) * tan_x
    y = (1 - (np.arange(height) + 0.5) / height * 2) * tan_y
    d = forward + x[None, :, None] * right + y[:, None, None] * up
    return origin, d / np.linalg.norm(d, axis=-1, keepdims=True)


def sphere_view(camera, resolution: tuple[int, int]) -> SphereView:
    """Where each pixel-centre ray hits the unit sphere at the origin."""
    origin, d = camera_rays(camera, resolution)
    b = d @ origin
    disc = b * b - (origin @ origin - 1.0)
    mask = disc > 0
    t = -b[mask] - np.sqrt(disc[mask])
    points = origin + t[:, None] * d[mask]
    normals = points / np.linalg.norm(points, axis=-1, keepdims=True)
    return SphereView(mask, points, normals, origin)


def _frames(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.where(np.abs(n[:, 2:3]) < 0.999, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    t = np.cross(helper, n)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    return t, np.cross(n, t)


def _local(v: np.ndarray, t, b, n) -> np.ndarray:
    return np.stack([np.sum(v * t, -1), np.sum(v * b, -1), np.sum(v * n, -1)], axis=-1)


def incident(light, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction towards the light (N, 3) and the irradiance scale E (N, 3) at normal
    incidence (I falloff / d^2, or E), for a point, directional or spot light."""
    if light.kind == "directional":
        d = -np.asarray(light.direction, dtype=np.float64)
        d = np.broadcast_to(d / np.linalg.norm(d), points.shape)
        return d, np.broadcast_to(np.asarray(light.irradiance, dtype=np.float64), points.shape)
    origin = np.asarray(light.position if light.kind == "point" else light.origin, dtype=np.float64)
    to_light = origin - points
    dist2 = np.sum(to_light * to_light, axis=-1)
    d = to_light / np.sqrt(dist2)[:, None]
    scale = 1.0 / dist2
    if light.kind == "spot":
        cos_theta = np.clip(-d @ np.asarray(light.axis), -1.0, 1.0)
        scale = scale * mitsuba_spot_curve(
            np.arccos(cos_theta), math.radians(light.beam_width_deg), math.radians(light.cutoff_deg)
        )
    return d, scale[:, None] * np.asarray(light.intensity, dtype=np.float64)


def physical_radiance(
    model_name: str, params: Mapping[str, object], view: SphereView, lights: Sequence
) -> np.ndarray:
    """Radiance (N, 3) towards the camera at the view's points, float64."""
    model = get_model(model_name)
    p = model.validate(params)
    return radiance_of(
        lambda wi, wo: model.evaluate(p, wi, wo),
        lambda cos: directional_albedo(model.name, p, cos),
        view,
        lights,
    )


def radiance_of(
    evaluate: Callable, albedo: Callable, view: SphereView, lights: Sequence
) -> np.ndarray:
    """Radiance (N, 3) towards the camera of any BRDF: ``evaluate(wi, wo) -> f_r (N, 3)`` in
    the local frame, ``albedo(cos_o (K,)) -> (K, 3)`` its directional albedo (for a constant
    environment)."""
    n = view.normals
    t, b = _frames(n)
    v = view.camera_position - view.positions
    wo = _local(v / np.linalg.norm(v, axis=-1, keepdims=True), t, b, n)
    total = np.zeros_like(n)
    for light in lights:
        if light.kind == "constant":
            grid = np.linspace(0, 1, 257)
            a = albedo(grid)
            cos_o = np.clip(wo[:, 2], 0, 1)
            interp = np.stack([np.interp(cos_o, grid, a[:, c]) for c in range(3)], -1)
            total += np.where(wo[:, 2:3] > 0, interp, 0.0) * np.asarray(light.radiance)
            continue
        d, scale = incident(light, view.positions)
        wi = _local(d, t, b, n)
        f = evaluate(wi, wo)
        total += f * scale * np.maximum(wi[:, 2:3], 0.0)
    return total
