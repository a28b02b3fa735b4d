"""Which pixels of a photograph can be fitted, and the reflectance samples they give.

`trace_view` casts, per pixel of the scene's film, the ray through the pixel centre and four
rays just inside its corners (Mitsuba, ``llvm_ad_rgb``, through `scenes.mitsuba.camera`'s
camera hits), and at each of the five hits samples every emitter with a shadow ray
(``emitter.sample_direction``: for a delta light ``spec`` is the irradiance E_l on a surface
facing the light, including the inverse-square fall-off and the spot profile); wi and E_l
are taken at the centre hit. A pixel whose
five rays all hit the object is *covered* (for a convex object: the pixel lies inside its
silhouette); a light *lights* a pixel when it is visible with cos(theta_i) > 0 from all five.

`classify` gives each pixel one reason (`REASONS`, in order of precedence): ``background``
(no ray hits the object), ``silhouette`` (some do), ``shadow`` (no light, or a light seen
from only part of the pixel), ``saturated``, ``several lights`` (the samples method wants one
light per pixel, as in Marschner et al. 1999), ``used``.

`photo_samples` turns the used pixels into `brdf.Samples` of the image model
``pixel = exposure * f_r(wi_l, wo) E_l cos(theta_l)`` at the pixel centre:
``f_r = pixel / (exposure E_l cos(theta_l))`` per channel. The weight of a sample is
``mean_RGB(E_l)^2`` (normalised to total (2 pi)^2 sr^2), so that the ``ngan`` metric's residual
``sqrt(w) (f_r - f_fit) cos(theta_i)`` is the pixel's radiance residual: the fit is least
squares on the image itself (every covered pixel counts the same, whatever its solid angle).

A pixel is the mean of the radiance over its area (a box filter), not its value at the centre:
to second order ``pixel = g(c) + h^2 Laplacian(g) / 24``. With ``centre_correction`` (the
default) the centre value is estimated as ``pixel - L / 24``, L the 4-neighbour discrete
Laplacian of the image, at pixels whose four neighbours are covered too (the others are
kept as they are); it removes the bias of sharp highlights at low resolution and adds about
17 % to the pixel noise.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError
from brdf.samples import HEMISPHERE_PAIR_MEASURE, Samples

from ..mitsuba.camera import as_mask, as_rows, camera_hits, load_scene, target_shape
from ..mitsuba.loader import load_mitsuba
from .photographs import MAX_SATURATED_FRACTION, Photograph

REASONS = ("used", "background", "silhouette", "shadow", "saturated", "several lights")
"""Mask codes 0..5, in this order."""
MASK_COLOURS = np.array(
    [[255, 255, 255], [0, 0, 0], [255, 200, 0], [40, 60, 160], [220, 30, 30], [200, 0, 200]],
    dtype=np.uint8,
)
"""RGB of each reason in mask images: used white, background black, silhouette yellow,
shadow blue, saturated red, several lights magenta."""
_OFFSETS = np.array(
    [[0.5, 0.5], [1e-3, 1e-3], [1 - 1e-3, 1e-3], [1e-3, 1 - 1e-3], [1 - 1e-3, 1 - 1e-3]]
)


class _PixelPattern:
    """Stands in for `numpy.random.Generator` in `scenes.mitsuba.camera.camera_hits`: its two calls
    ``random(n)`` (x, then y) return the fixed offsets of `_OFFSETS` for every pixel."""

    def __init__(self) -> None:
        self._axis = 0

    def random(self, n: int) -> np.ndarray:
        column = _OFFSETS[:, self._axis % 2]
        self._axis += 1
        return np.tile(column, n // len(column))


@dataclass(frozen=True, eq=False)
class ViewGeometry:
    """What the camera of a scene sees, per pixel p (row-major, P = W * H) and light l.

    touched / covered: (P,) some / all of the pixel's rays hit the object. wo: (P, 3) local
    view direction at the pixel centre. wi: (L, P, 3) local direction to each light.
    irradiance: (L, P, 3) E_l (W/m^2 on a surface facing the light, RGB, 0 where unlit).
    lit / partly_lit: (L, P) the light is seen from all / only some of the pixel's rays
    (always False for an area or environment light, which these tests do not model).
    light_names, light_kinds: per emitter; delta: per emitter, a point, spot or directional
    light. scene: the label; film: (width, height).
    """

    scene: str
    film: tuple[int, int]
    touched: np.ndarray
    covered: np.ndarray
    wo: np.ndarray
    wi: np.ndarray
    irradiance: np.ndarray
    lit: np.ndarray
    partly_lit: np.ndarray
    light_names: tuple[str, ...]
    light_kinds: tuple[str, ...]
    delta: tuple[bool, ...]

    @property
    def all_delta(self) -> bool:
        return all(self.delta)


def scene_film(scene: str | os.PathLike) -> tuple[int, int] | None:
    """The (width, height) an image of `scene` must have: None for a built-in scene (any
    size, the film follows the image), a Mitsuba .xml file's own film otherwise."""
    from ..scene_defs import SCENES

    if os.fspath(scene) in SCENES:
        return None
    loaded, _ = load_scene(load_mitsuba(), scene, (1, 1))
    return tuple(int(v) for v in loaded.sensors()[0].film().crop_size())


def load_view_scene(scene: str | os.PathLike, film: tuple[int, int]):
    """(Mitsuba scene, label) of a built-in scene at `film` (width, height), or of a Mitsuba
    .xml file, whose own film must be `film` (`DataFormatError` otherwise)."""
    mi = load_mitsuba()
    loaded, label = load_scene(mi, scene, film)
    size = tuple(int(v) for v in loaded.sensors()[0].film().crop_size())
    if size != tuple(film):
        raise DataFormatError(
            f"image is {film[0]}x{film[1]} pixels but the film of scene {label} is "
            f"{size[0]}x{size[1]}: the image must be taken with the scene's camera"
        )
    return loaded, label


def trace_view(
    scene: str | os.PathLike, film: tuple[int, int], *, object_id: str | None = None
) -> ViewGeometry:
    """The `ViewGeometry` of `scene` (a built-in name or a .xml file) for a film of
    (width, height) pixels; `object_id` names the object when the scene has several shapes."""
    mi = load_mitsuba()
    loaded, label = load_view_scene(scene, film)
    target = target_shape(loaded, label, object_id)
    rays = len(_OFFSETS)
    hits = camera_hits(mi, loaded, target, rays, _PixelPattern())
    n_pixels = film[0] * film[1]
    hit = hits.hit.reshape(n_pixels, rays)
    wo = hits.wo.reshape(n_pixels, rays, 3)[:, 0]
    names, kinds, delta, wis, irradiances, lits, partly = [], [], [], [], [], [], []
    for index, emitter in enumerate(loaded.emitters()):
        names.append(emitter.id() or f"emitter{index}")
        kinds.append(str(emitter).split("[")[0].strip() or type(emitter).__name__)
        delta.append(bool(mi.has_flag(emitter.flags(), mi.EmitterFlags.Delta)))
        wi, spec, visible = _delta_light(mi, loaded, hits, emitter)
        wi, spec = wi.reshape(n_pixels, rays, 3), spec.reshape(n_pixels, rays, 3)
        seen = visible.reshape(n_pixels, rays) & hit & (hits.wo[:, 2].reshape(n_pixels, rays) > 0)
        lit = np.all(seen, axis=1) & delta[-1]
        wis.append(wi[:, 0])
        irradiances.append(np.where(lit[:, None], spec[:, 0], 0.0))
        lits.append(lit)
        partly.append(np.any(seen, axis=1) & ~lit & delta[-1])
    n_lights = len(names)
    return ViewGeometry(
        label, (int(film[0]), int(film[1])), np.any(hit, axis=1), np.all(hit, axis=1), wo,
        np.array(wis).reshape(n_lights, n_pixels, 3),
        np.array(irradiances).reshape(n_lights, n_pixels, 3),
        np.array(lits, dtype=bool).reshape(n_lights, n_pixels),
        np.array(partly, dtype=bool).reshape(n_lights, n_pixels),
        tuple(names), tuple(kinds), tuple(delta),
    )  # fmt: skip


def _delta_light(mi, loaded, hits, emitter):
    """(wi (n, 3), spec (n, 3), visible (n,)) of one emitter at every camera ray's hit, one
    direction sample each (exact for a delta light; a stand-in for others)."""
    n = len(hits.wo)
    u = mi.Point2f(np.full(n, 0.5, dtype=np.float32), np.full(n, 0.5, dtype=np.float32))
    ds, spec = emitter.sample_direction(hits.si, u, hits.active)
    shadow = hits.si.spawn_ray_to(ds.p)
    visible = hits.active & ~loaded.ray_test(shadow, hits.active) & (ds.pdf > 0)
    wi = as_rows(hits.si.to_local(ds.d), n)
    spec = as_rows(spec, n)
    good = np.all(np.isfinite(spec), axis=1) & (np.max(spec, axis=1) > 0) & (wi[:, 2] > 0)
    seen = as_mask(visible, n) & good
    return wi, np.where(good[:, None], spec, 0.0), seen


CLASSIFY_MODES = ("samples", "calibration", "render")


def classify(view: ViewGeometry, photo: Photograph, *, mode: str = "samples") -> np.ndarray:
    """(H, W) uint8 reason codes (`REASONS`) of every pixel of `photo` in `view`.

    mode "samples": every rule. "calibration" (the white reference): pixels lit by several
    lights are used (their sum is predicted). "render": only background and saturated
    pixels are left out (a render models the silhouette, shadows and every light).
    `DataFormatError` when the image does not match the film or is over-exposed,
    `InvalidParameterError` when the object covers no pixel.
    """
    if mode not in CLASSIFY_MODES:
        raise InvalidParameterError(f"mode must be one of {CLASSIFY_MODES}, got {mode!r}")
    width, height = view.film
    if photo.size != view.film:
        raise DataFormatError(
            f"{photo.source}: image is {photo.size[0]}x{photo.size[1]} pixels, the film of "
            f"scene {view.scene} is {width}x{height}"
        )
    if not np.any(view.covered):
        raise InvalidParameterError(
            f"scene {view.scene}: the camera sees no pixel fully covered by the object"
        )
    n_lit = view.lit.sum(axis=0)
    saturated = photo.saturated().reshape(-1)
    codes = np.full(width * height, REASONS.index("used"), dtype=np.uint8)
    rules = [(~view.touched, "background")]
    if mode != "render":
        rules += [
            (view.touched & ~view.covered, "silhouette"),
            ((n_lit == 0) | np.any(view.partly_lit, axis=0), "shadow"),
        ]
    rules.append((saturated, "saturated"))
    if mode == "samples":
        rules.append((n_lit > 1, "several lights"))
    decided = np.zeros(width * height, dtype=bool)
    for condition, reason in rules:
        chosen = condition & ~decided
        codes[chosen] = REASONS.index(reason)
        decided |= chosen
    _check_exposure(photo, view.covered, saturated)
    return codes.reshape(height, width)


def _check_exposure(photo: Photograph, covered: np.ndarray, saturated: np.ndarray) -> None:
    fraction = float(np.count_nonzero(saturated & covered)) / float(np.count_nonzero(covered))
    if fraction > MAX_SATURATED_FRACTION:
        raise DataFormatError(
            f"{photo.source}: {100 * fraction:.0f} % of the object's pixels are saturated "
            f"(at or above {photo.saturation:.4g}): over-exposed, take the image with a shorter "
            "exposure"
        )


def reason_counts(codes: np.ndarray) -> dict[str, int]:
    """Pixels per reason (every reason listed, zeros included)."""
    flat = np.bincount(np.asarray(codes).reshape(-1), minlength=len(REASONS))
    return {reason: int(flat[i]) for i, reason in enumerate(REASONS)}


def mask_image(codes: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 colour image of reason codes (`MASK_COLOURS`)."""
    return MASK_COLOURS[np.asarray(codes, dtype=np.intp)]


def photo_samples(
    view: ViewGeometry,
    photo: Photograph,
    codes: np.ndarray,
    *,
    exposure: float = 1.0,
    centre_correction: bool = True,
    metadata: dict | None = None,
) -> Samples:
    """The reflectance samples of the used pixels (see the module docstring)."""
    if not (math.isfinite(exposure) and exposure > 0):
        raise InvalidParameterError(f"exposure must be a finite number > 0, got {exposure}")
    if not view.all_delta:
        others = [n for n, d in zip(view.light_names, view.delta, strict=True) if not d]
        raise InvalidParameterError(
            f"scene {view.scene}: light(s) {', '.join(others)} are area or environment lights; "
            "the samples method needs point, spot or directional lights (use --method render)"
        )
    used = np.asarray(codes).reshape(-1) == REASONS.index("used")
    image = centre_values(photo.pixels, view) if centre_correction else photo.pixels
    pixels = image.reshape(-1, 3)[used] / exposure
    light = np.argmax(view.lit[:, used], axis=0)
    columns = np.flatnonzero(used)
    wi = view.wi[light, columns]
    irradiance = view.irradiance[light, columns]
    with np.errstate(divide="ignore", invalid="ignore"):
        f_r = pixels / (irradiance * wi[:, 2:3])
    f_r = np.where(irradiance > 0, f_r, np.nan)
    weight = np.mean(irradiance, axis=1) ** 2
    if weight.size:
        weight = weight * (HEMISPHERE_PAIR_MEASURE / weight.sum())
    wi = wi / np.linalg.norm(wi, axis=1, keepdims=True)
    wo = view.wo[used] / np.linalg.norm(view.wo[used], axis=1, keepdims=True)
    info = {"source": photo.source, "scene": view.scene, "exposure": float(exposure)}
    return Samples(wi, wo, f_r, weight, {**info, **(metadata or {})})


def centre_values(pixels: np.ndarray, view: ViewGeometry) -> np.ndarray:
    """(H, W, 3) estimate of the radiance at pixel centres, ``pixel - L / 24`` where the four
    neighbours are covered by the object (see the module docstring), ``pixel`` elsewhere."""
    width, height = view.film
    covered = view.covered.reshape(height, width)
    padded = np.pad(pixels, ((1, 1), (1, 1), (0, 0)), mode="edge")
    laplacian = (
        padded[:-2, 1:-1] + padded[2:, 1:-1] + padded[1:-1, :-2] + padded[1:-1, 2:] - 4 * pixels
    )
    c = np.pad(covered, 1, constant_values=False)
    inner = covered & c[:-2, 1:-1] & c[2:, 1:-1] & c[1:-1, :-2] & c[1:-1, 2:]
    return np.where(inner[..., None], pixels - laplacian / 24.0, pixels)


def predicted_lambert(view: ViewGeometry, albedo: float) -> np.ndarray:
    """(P, 3) radiance of a Lambertian object of `albedo`: sum_l albedo / pi E_l cos(theta_l)."""
    cos = np.clip(view.wi[..., 2], 0.0, None)
    return np.sum(albedo / math.pi * view.irradiance * cos[..., None], axis=0)


__all__ = [
    "MASK_COLOURS",
    "CLASSIFY_MODES",
    "REASONS",
    "ViewGeometry",
    "centre_values",
    "classify",
    "load_view_scene",
    "mask_image",
    "scene_film",
    "photo_samples",
    "predicted_lambert",
    "reason_counts",
    "trace_view",
]
