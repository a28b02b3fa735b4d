"""Photographs of a UV-mapped sample -> reflectance samples per texel.

The pixel-to-sample path is `fit-images`' (`scenes.photo.pixels`): per pixel the ray through
its centre and four rays just inside its corners; a pixel is used when all five hit the
object (not the silhouette), it is not saturated, and exactly one point, spot or directional
light is seen from all five with cos(theta_i) > 0 (shadow rays to each light; shadow edges,
several lights and background are dropped with their reasons, `classify`). Here the camera's
hits are traced once per camera and sample (`CameraTrace`: the images of a light stage share
them) and each image adds only its lights' shadow rays; the view is the same `ViewGeometry`
that `classify` reads.

Every used pixel maps to its texel through the hit's UV (``si.uv``, `texel_index`: texel
(i, j) = (floor(v T), floor(u T)), row 0 at v = 0). A pixel whose five rays do not all fall in
one texel straddles a texel edge: it mixes two texels' materials and is dropped as
``texel edge`` (`EDGE_CODE`) unless `keep_edges` (for real photographs of continuous
surfaces). The sample of a used pixel under light l is, per channel,

    y = pixel / (exposure E_l),   the model's  f_r(wi, wo) cos(theta_i),

with E_l the irradiance on a surface facing the light (inverse-square fall-off, spot
profile) and wi, wo in the local shading frame (T = dp/du, N x T, N) at the pixel centre; its
weight a = mean_RGB(E_l), so that a (y - f cos) is the pixel's radiance residual. No pixel-
centre correction is applied: the image's Laplacian is not smooth across texel edges.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError

from ..mitsuba.camera import as_mask, as_rows, camera_hits, load_scene, target_shape
from ..mitsuba.loader import load_mitsuba
from ..mitsuba.plugins import register_plugins
from ..photo.photographs import Photograph, read_photograph
from ..photo.pixels import MASK_COLOURS, REASONS, ViewGeometry, classify
from .plugin import register_svbrdf_plugins

EDGE_CODE = len(REASONS)
"""Mask code of a pixel straddling a texel edge (after `scenes.photo.pixels.REASONS`)."""
CODES = (*REASONS, "texel edge")
CODE_COLOURS = np.vstack([MASK_COLOURS, [[0, 200, 200]]]).astype(np.uint8)
"""Mask colours: `scenes.photo.pixels.MASK_COLOURS`, texel edge cyan."""
_OFFSETS = ((0.5, 0.5), (1e-3, 1e-3), (1 - 1e-3, 1e-3), (1e-3, 1 - 1e-3), (1 - 1e-3, 1 - 1e-3))


class _Pattern:
    """The fixed rays of a pixel for `camera_hits` (its ``random(n)``: x, then y)."""

    def __init__(self) -> None:
        self._axis = 0

    def random(self, n: int) -> np.ndarray:
        column = np.array([o[self._axis % 2] for o in _OFFSETS])
        self._axis += 1
        return np.tile(column, n // len(column))


@dataclass(frozen=True, eq=False)
class CameraTrace:
    """The camera's hits on the sample, per pixel p (row-major) and ray r (centre first):
    hit (P, 5), uv (P, 5, 2), wo (P, 3) at the centre (local frame); the Mitsuba scene and the
    hits (for the lights' shadow rays)."""

    scene: object
    film: tuple[int, int]
    hits: object
    hit: np.ndarray
    uv: np.ndarray
    wo: np.ndarray
    label: str


def _check_uvs(target, loaded, label: str) -> None:
    shapes = [target] if target is not None else list(loaded.shapes())
    for shape in shapes:
        if shape.is_mesh() and not shape.has_vertex_texcoords():
            raise DataFormatError(
                f"{label}: the sample {shape.id() or 'mesh'} has no texture coordinates (UVs): "
                "a spatially varying fit maps every pixel to a texel through them"
            )


def camera_key(scene: str | os.PathLike) -> str:
    """What identifies a camera and sample: a built-in scene's name, or a scene file's XML
    without its emitters (the images of a light stage share it)."""
    text = os.fspath(scene)
    path = Path(text)
    if path.suffix.lower() != ".xml" or not path.is_file():
        return text
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise DataFormatError(f"{path}: not a readable Mitsuba scene ({exc})") from None
    for emitter in root.findall("emitter"):
        root.remove(emitter)
    return ET.tostring(root, encoding="unicode")


def trace_camera(scene: str | os.PathLike, film: tuple[int, int], object_id=None) -> CameraTrace:
    """The `CameraTrace` of `scene` (built-in name or .xml) at `film` (width, height)."""
    mi = load_mitsuba()
    register_plugins()
    register_svbrdf_plugins()
    loaded, label = load_scene(mi, scene, film)
    size = tuple(int(v) for v in loaded.sensors()[0].film().crop_size())
    if size != tuple(film):
        raise DataFormatError(
            f"image is {film[0]}x{film[1]} pixels but the film of scene {label} is "
            f"{size[0]}x{size[1]}: the image must be taken with the scene's camera"
        )
    target = target_shape(loaded, label, object_id)
    _check_uvs(target, loaded, label)
    rays = len(_OFFSETS)
    hits = camera_hits(mi, loaded, target, rays, _Pattern())
    n = film[0] * film[1]
    uv = np.array(hits.si.uv, dtype=np.float64).reshape(2, -1).T.reshape(n, rays, 2)
    wo = hits.wo.reshape(n, rays, 3)[:, 0]
    return CameraTrace(loaded, (int(film[0]), int(film[1])), hits,
                       hits.hit.reshape(n, rays), uv, wo, label)  # fmt: skip


def view_geometry(trace: CameraTrace, scene: str | os.PathLike) -> ViewGeometry:
    """The `ViewGeometry` (`scenes.photo.pixels`) of `scene`'s lights seen through `trace`."""
    mi = load_mitsuba()
    loaded, _ = load_scene(mi, scene, trace.film)
    hits, n_rays = trace.hits, trace.hit.size
    n, rays = trace.hit.shape
    names, kinds, delta, wis, irradiances, lits, partly = [], [], [], [], [], [], []
    for index, emitter in enumerate(loaded.emitters()):
        names.append(emitter.id() or f"emitter{index}")
        kinds.append(str(emitter).split("[")[0].strip() or type(emitter).__name__)
        delta.append(bool(mi.has_flag(emitter.flags(), mi.EmitterFlags.Delta)))
        u = mi.Point2f(np.full(n_rays, 0.5, np.float32), np.full(n_rays, 0.5, np.float32))
        ds, spec = emitter.sample_direction(hits.si, u, hits.active)
        shadow = hits.si.spawn_ray_to(ds.p)
        visible = as_mask(
            hits.active & ~trace.scene.ray_test(shadow, hits.active) & (ds.pdf > 0), n_rays
        )
        local = as_rows(hits.si.to_local(ds.d), n_rays).reshape(n, rays, 3)
        spec = as_rows(spec, n_rays).reshape(n, rays, 3)
        good = np.all(np.isfinite(spec), axis=2) & (spec.max(axis=2) > 0) & (local[..., 2] > 0)
        seen = visible.reshape(n, rays) & good & trace.hit & (trace.wo[:, None, 2] > 0)
        lit = np.all(seen, axis=1) & delta[-1]
        wis.append(local[:, 0])
        irradiances.append(np.where(lit[:, None], spec[:, 0], 0.0))
        lits.append(lit)
        partly.append(np.any(seen, axis=1) & ~lit & delta[-1])
    count = len(names)
    return ViewGeometry(
        os.fspath(scene), trace.film, np.any(trace.hit, axis=1), np.all(trace.hit, axis=1),
        trace.wo, np.array(wis).reshape(count, n, 3), np.array(irradiances).reshape(count, n, 3),
        np.array(lits, dtype=bool).reshape(count, n), np.array(partly, dtype=bool).reshape(count, n),
        tuple(names), tuple(kinds), tuple(delta),
    )  # fmt: skip


def texel_index(uv: np.ndarray, size: int) -> np.ndarray:
    """Flat texel index (row-major, row = floor(v size)) of uv (..., 2), clamped."""
    col = np.clip(np.floor(uv[..., 0] * size), 0, size - 1).astype(np.int64)
    row = np.clip(np.floor(uv[..., 1] * size), 0, size - 1).astype(np.int64)
    return row * size + col


@dataclass(frozen=True, eq=False)
class TexelSamples:
    """Samples of all images, each with its texel: texel (N,) flat index into a
    size x size grid, wi, wo (N, 3) local unit directions, y (N, 3) = pixel / (exposure E),
    a (N,) = mean_RGB(E); image (N,) the image each came from."""

    size: int
    texel: np.ndarray
    wi: np.ndarray
    wo: np.ndarray
    y: np.ndarray
    a: np.ndarray
    image: np.ndarray

    def __len__(self) -> int:
        return int(self.texel.size)

    def counts(self) -> np.ndarray:
        """(size * size,) samples per texel."""
        return np.bincount(self.texel, minlength=self.size * self.size)


@dataclass(frozen=True, eq=False)
class TexelView:
    """One photograph in its scene: the image, the traced view, per-pixel codes (`CODES`)."""

    photo: Photograph
    scene: str
    view: ViewGeometry
    codes: np.ndarray
    texel: np.ndarray

    @property
    def counts(self) -> dict[str, int]:
        flat = np.bincount(self.codes.reshape(-1), minlength=len(CODES))
        return {reason: int(flat[i]) for i, reason in enumerate(CODES)}


def read_views(
    pairs: Sequence[tuple[object, object]],
    size: int,
    *,
    object_id: str | None = None,
    saturation: float | None = None,
    keep_edges: bool = False,
) -> tuple[TexelView, ...]:
    """Read, check and trace every (image, scene) pair (all before any fit); the camera's
    hits are traced once per camera (`camera_key`). `DataFormatError` (one line) when the
    images differ in size, an image is unreadable or holds NaN, inf or negative values, the
    scene's film differs from the image, or the sample has no UVs."""
    if not pairs:
        raise InvalidParameterError("no images given")
    photos = [read_photograph(image, saturation=saturation) for image, _ in pairs]
    sizes = {p.size for p in photos}
    if len(sizes) > 1:
        listed = ", ".join(f"{p.source} {p.size[0]}x{p.size[1]}" for p in photos)
        raise DataFormatError(
            f"the images differ in size ({listed}): photograph every light with the same camera"
        )
    traces: dict[str, CameraTrace] = {}
    views = []
    for photo, (_, scene) in zip(photos, pairs, strict=True):
        key = camera_key(scene)
        if key not in traces:
            traces[key] = trace_camera(scene, photo.size, object_id)
        trace = traces[key]
        view = view_geometry(trace, scene)
        codes = classify(view, photo, mode="samples").reshape(-1).copy()
        texels = texel_index(trace.uv, size)
        edge = np.any(texels != texels[:, :1], axis=1)
        used = codes == REASONS.index("used")
        if not keep_edges:
            codes[used & edge] = EDGE_CODE
        height = photo.size[1]
        views.append(
            TexelView(photo, os.fspath(scene), view, codes.reshape(height, -1), texels[:, 0])
        )
    return tuple(views)


def texel_samples(views: Sequence[TexelView], size: int, exposure: float = 1.0) -> TexelSamples:
    """The samples of the used pixels of every view (see the module docstring)."""
    if not (math.isfinite(exposure) and exposure > 0):
        raise InvalidParameterError(f"exposure must be a finite number > 0, got {exposure}")
    parts = []
    for k, v in enumerate(views):
        used = np.flatnonzero(v.codes.reshape(-1) == REASONS.index("used"))
        light = np.argmax(v.view.lit[:, used], axis=0)
        wi = v.view.wi[light, used]
        irradiance = v.view.irradiance[light, used]
        pixels = v.photo.pixels.reshape(-1, 3)[used] / exposure
        y = pixels / irradiance
        wo = v.view.wo[used]
        parts.append((v.texel[used], wi / np.linalg.norm(wi, axis=1, keepdims=True),
                      wo / np.linalg.norm(wo, axis=1, keepdims=True), y,
                      irradiance.mean(axis=1), np.full(used.size, k)))  # fmt: skip
    joined = [np.concatenate([p[i] for p in parts]) for i in range(6)]
    return TexelSamples(int(size), *joined)


def mask_image(codes: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 colour image of the codes (`CODE_COLOURS`)."""
    return CODE_COLOURS[np.asarray(codes, dtype=np.intp)]
