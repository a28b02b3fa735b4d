"""The ground-truth maps of the built-in spatially varying materials, generated in code.

`material_maps(name, size)` evaluates a material's procedural definition at the centres of a
size x size texel grid (u = (j + 0.5) / size along columns, v = (i + 0.5) / size along rows;
row 0 is v = 0, `scenes.svbrdf.catalog`). Every map is deterministic (no random numbers) and
holds physical parameters of the material's model, in its documented ranges; colours are
linear RGB. The normal map, where the material has one, is unit vectors in the tangent
frame (T, B, N).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from brdf.checks import check_integer
from brdf.registry import get_model

from .catalog import get_sv_material

MIN_TEXTURE_SIZE = 4
MAX_TEXTURE_SIZE = 4096


@dataclass(frozen=True, eq=False)
class SVMaps:
    """Per-texel parameters of a model: `params` maps each parameter of `model` to a
    (H, W, C) float64 array (C = 3 for colours, 1 otherwise); `normal` is (H, W, 3) unit
    tangent-space normals or None (the surface's own normal)."""

    model: str
    params: Mapping[str, np.ndarray]
    normal: np.ndarray | None = None

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in texels."""
        first = next(iter(self.params.values()))
        return int(first.shape[1]), int(first.shape[0])

    def texel_params(self) -> dict[str, np.ndarray]:
        """name -> (H * W, C) arrays, texels in row-major order."""
        return {k: v.reshape(-1, v.shape[-1]) for k, v in self.params.items()}


def texel_grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) (size, size) at the texel centres; row i is v = (i + 0.5) / size."""
    centres = (np.arange(size) + 0.5) / size
    v, u = np.meshgrid(centres, centres, indexing="ij")
    return u, v


def _constant(size: int, value) -> np.ndarray:
    value = np.atleast_1d(np.asarray(value, dtype=np.float64))
    return np.broadcast_to(value, (size, size, len(value))).copy()


def _mix(a, b, t: np.ndarray) -> np.ndarray:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a + (b - a) * t[..., None]


TILES = (
    ("gold", (1.0, 0.71, 0.29), 1.0, 0.35),
    ("red-plastic", (0.6, 0.05, 0.04), 0.0, 0.35),
    ("gold-metallic-paint", (0.75, 0.55, 0.2), 0.6, 0.5),
    ("copper", (0.95, 0.64, 0.54), 1.0, 0.45),
    ("blue-acrylic", (0.05, 0.12, 0.55), 0.0, 0.4),
    ("chrome", (0.55, 0.56, 0.55), 1.0, 0.3),
    ("blue-metallic-paint", (0.1, 0.2, 0.6), 0.5, 0.55),
    ("green-plastic", (0.08, 0.45, 0.1), 0.0, 0.5),
    ("aluminium", (0.91, 0.92, 0.92), 1.0, 0.55),
    ("white-acrylic", (0.8, 0.8, 0.78), 0.0, 0.6),
)
"""The mosaic's tiles: (catalog material, base colour, metallic, roughness) in glTF terms."""
GROUT = ((0.45, 0.44, 0.42), 0.0, 0.8)


def _tile_mosaic(size: int) -> dict[str, np.ndarray]:
    u, v = texel_grid(size)
    index = (np.floor(4 * v) * 4 + np.floor(4 * u)).astype(int) % len(TILES)
    base = np.array([t[1] for t in TILES])[index]
    metallic = np.array([t[2] for t in TILES])[index]
    roughness = np.array([t[3] for t in TILES])[index]
    edge = 0.5 / size + 0.004
    grout = (np.abs(4 * u - np.round(4 * u)) < 4 * edge) | (
        np.abs(4 * v - np.round(4 * v)) < 4 * edge
    )
    base[grout], metallic[grout], roughness[grout] = GROUT
    return {"base_color": base, "metallic": metallic[..., None], "roughness": roughness[..., None]}


def _wood_grain(size: int) -> dict[str, np.ndarray]:
    u, v = texel_grid(size)
    warp = 0.03 * np.sin(2 * math.pi * (1.3 * u + 0.4 * np.sin(2 * math.pi * 0.7 * v)))
    radius = np.hypot(u - 0.35, 0.3 * (v + 0.8)) + warp
    late = (0.5 + 0.5 * np.sin(2 * math.pi * 9.0 * radius)) ** 3
    return {
        "base_color": _mix((0.62, 0.40, 0.20), (0.30, 0.15, 0.06), late),
        "metallic": _constant(size, 0.0),
        "roughness": (0.45 + 0.3 * late)[..., None],
    }


def _streaked_metal(size: int) -> dict[str, np.ndarray]:
    u, v = texel_grid(size)
    streak = (
        0.5
        + 0.25 * np.sin(2 * math.pi * 7 * v)
        + 0.15 * np.sin(2 * math.pi * 19 * v + 1.0)
        + 0.1 * np.sin(2 * math.pi * 43 * v + 2.0 + 0.5 * u)
    )
    return {
        "base_color": _constant(size, (0.62, 0.63, 0.65)),
        "metallic": _constant(size, 1.0),
        "roughness": (0.3 + 0.3 * np.clip(streak, 0.0, 1.0))[..., None],
    }


def logo_mask(size: int) -> np.ndarray:
    """(size, size) bool: the ring-and-bar logo of `logo-paint`."""
    u, v = texel_grid(size)
    r = np.hypot(u - 0.62, v - 0.4)
    ring = np.abs(r - 0.2) < 0.05
    bar = (np.abs(v - 0.4) < 0.04) & (np.abs(u - 0.62) < 0.2)
    return ring | bar


def _logo_paint(size: int) -> dict[str, np.ndarray]:
    logo = logo_mask(size).astype(np.float64)
    return {
        "base_color": _mix((0.55, 0.06, 0.05), (0.8, 0.8, 0.78), logo),
        "metallic": _constant(size, 0.0),
        "roughness": _constant(size, 0.5),
        "clearcoat": logo[..., None],
        "clearcoat_roughness": _constant(size, 0.3),
    }


BUMP_SLOPE = 0.36
"""Largest slope of the plaster's bumps (tan of about 20 degrees)."""


def bump_normals(size: int) -> np.ndarray:
    """(size, size, 3) unit tangent-space normals of `bumpy-plaster`: an egg-crate height
    field plus a diagonal ridge, n = normalize(-dh/du, -dh/dv, 1) in texture units."""
    u, v = texel_grid(size)
    k = 2 * math.pi * 3
    a = BUMP_SLOPE / (2 * k)
    dh_du = a * k * np.cos(k * u) * np.sin(k * v)
    dh_dv = a * k * np.sin(k * u) * np.cos(k * v)
    ridge = (u - v) / math.sqrt(2)
    width = 0.08
    bump = -ridge / width**2 * np.exp(-(ridge**2) / (2 * width**2)) * 0.25 * BUMP_SLOPE * width
    dh_du = dh_du + bump / math.sqrt(2)
    dh_dv = dh_dv - bump / math.sqrt(2)
    n = np.stack([-dh_du, -dh_dv, np.ones_like(u)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _bumpy_plaster(size: int) -> dict[str, np.ndarray]:
    return {
        "base_color": _constant(size, (0.72, 0.7, 0.64)),
        "metallic": _constant(size, 0.0),
        "roughness": _constant(size, 0.45),
    }


_GENERATORS = {
    "tile-mosaic": _tile_mosaic,
    "wood-grain": _wood_grain,
    "streaked-metal": _streaked_metal,
    "logo-paint": _logo_paint,
    "bumpy-plaster": _bumpy_plaster,
}


def check_texture_size(size: object, name: str = "texture size") -> int:
    """`size` as an int in [MIN_TEXTURE_SIZE, MAX_TEXTURE_SIZE]."""
    return check_integer(name, size, MIN_TEXTURE_SIZE, MAX_TEXTURE_SIZE)


def material_maps(name: str, size: int) -> SVMaps:
    """The ground-truth maps of the built-in material `name` at size x size texels."""
    material = get_sv_material(name)
    size = check_texture_size(size)
    params = _GENERATORS[material.name](size)
    model = get_model(material.model)
    missing = {p.name for p in model.parameters} - set(params)
    if missing:  # a definition that forgot a parameter is a bug, not bad input
        raise AssertionError(f"{name}: no map for {sorted(missing)}")
    normal = bump_normals(size) if material.normal_map else None
    return SVMaps(model.name, {p.name: params[p.name] for p in model.parameters}, normal)
