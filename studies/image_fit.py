"""Fit from photographs: images of a sample in known scenes -> fitted parameters.

Two methods (`METHODS`):

- ``samples`` (default): every usable pixel (`scenes.photo.pixels`: covered by the object,
  not saturated, not in shadow, lit by exactly one point, spot or directional light, as in
  Marschner et al. 1999) gives a reflectance sample ``f_r = pixel / (exposure E cos)`` at
  its (wi, wo); the samples of all images are fitted jointly by `fitting.fit` (variable
  projection applies; the weights make the ``ngan`` metric the image's squared error).
- ``render``: differentiable rendering (`scenes.photo.diff_render`): the model's plugin on the
  object, prb, Adam on the masked image MSE; for area and environment lights and
  interreflection, which the samples method cannot model.

Exposure: ``pixel = exposure * radiance``. It is given (`exposure`, default 1: the images are
radiance) or calibrated from a white reference, an image of a white diffuse sphere of albedo
`white_albedo` (0.99) taken with the same set-up: ``exposure = median over its usable pixels
of observed / (albedo / pi * sum_l E_l cos(theta_l))`` (`calibrate_exposure`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf.errors import FitError, InvalidParameterError
from brdf.registry import get_model
from brdf.samples import Samples
from fitting import FitOptions, FitResult, fit
from scenes.photo.diff_render import RenderFitSettings, RenderView, fit_by_rendering
from scenes.photo.photographs import Photograph, encoding_note, read_photograph
from scenes.photo.pixels import (
    REASONS,
    ViewGeometry,
    classify,
    mask_image,
    photo_samples,
    predicted_lambert,
    reason_counts,
    scene_film,
    trace_view,
)

METHODS = ("samples", "render")
SHADOW_LEVEL_WARNING = 0.02
"""Report a view whose fully shadowed pixels are brighter than this fraction of its used
pixels (mean RGB): the image and the scene's lights may not match."""
DEFAULT_WHITE_ALBEDO = 0.99
IMAGE_GRAZING_CUTOFF_DEG = 90.0
"""Image samples keep grazing pairs: their weights already are the image's error."""


@dataclass(frozen=True)
class ImageFitSettings:
    """How images are read and fitted besides the fit options."""

    object_id: str | None = None
    """The ``id`` of the object to fit in scenes with several shapes."""
    saturation: float | None = None
    """The clip level, in linear units (None: per image type, `scenes.photo.photographs`)."""
    centre_correction: bool = True
    """The samples method's pixel-centre correction (`scenes.photo.pixels`)."""
    render: RenderFitSettings = field(default_factory=RenderFitSettings)
    """The render method's settings (steps, spp, learning rate, ...)."""


@dataclass(frozen=True, eq=False)
class PhotoView:
    """One photograph in its scene: the checked image, the traced view and the pixel codes."""

    photo: Photograph
    scene: str
    view: ViewGeometry
    codes: np.ndarray

    @property
    def counts(self) -> dict[str, int]:
        return reason_counts(self.codes)

    def shadow_level(self) -> float:
        """Mean brightness of the pixels that no light reaches, relative to the used pixels'
        (0 when either set is empty, or the scene has area or environment lights): near 0
        when the image matches the scene's lights."""
        if not self.view.all_delta:
            return 0.0
        flat = self.photo.pixels.reshape(-1, 3).mean(axis=1)
        dark = self.view.covered & (self.view.lit.sum(axis=0) == 0)
        dark &= ~np.any(self.view.partly_lit, axis=0)
        used = self.codes.reshape(-1) == REASONS.index("used")
        if not (np.any(dark) and np.any(used)) or float(flat[used].mean()) <= 0:
            return 0.0
        return float(flat[dark].mean() / flat[used].mean())


@dataclass(frozen=True, eq=False)
class ImageFit:
    """What `fit_images` gives: the fits, the views with their pixel codes and the exposure."""

    results: tuple[FitResult, ...]
    """One `FitResult` per model, in the order asked for."""
    views: tuple[PhotoView, ...]
    """The photographs in their scenes, with each pixel's code (`scenes.photo.pixels`)."""
    method: str
    """``"samples"`` or ``"render"``."""
    exposure: float
    """``pixel = exposure * radiance``, as used."""
    exposure_source: str
    """Where the exposure came from: given, the default, or ``white reference FILE``."""

    def mask(self) -> np.ndarray:
        """(H, max W..., 3) uint8: the mask images of all views side by side (4 px gaps)."""
        images = [mask_image(v.codes) for v in self.views]
        height = max(m.shape[0] for m in images)
        gap = np.full((height, 4, 3), 128, dtype=np.uint8)
        padded = []
        for m in images:
            pad = np.zeros((height, m.shape[1], 3), dtype=np.uint8)
            pad[: m.shape[0]] = m
            padded += [pad, gap]
        return np.concatenate(padded[:-1], axis=1)

    def report_lines(self) -> list[str]:
        """Per image: the pixels used and dropped per reason; the exposure."""
        lines = [f"exposure {self.exposure:.6g} ({self.exposure_source}); method {self.method}"]
        for v in self.views:
            counts = ", ".join(f"{k} {n}" for k, n in v.counts.items())
            lines.append(f"{v.photo.source} @ {v.scene}: {counts}")
            level = v.shadow_level()
            if level > SHADOW_LEVEL_WARNING:
                lines.append(
                    f"  note: pixels that no light of the scene reaches are {100 * level:.0f} % as "
                    "bright as the used ones: is this the image's scene (or is there light the "
                    "scene does not have)?"
                )
        return lines


def _view(image, scene, settings: ImageFitSettings, mode: str) -> PhotoView:
    # the image's declared size is checked against the scene's film before it is decoded
    photo = read_photograph(image, saturation=settings.saturation, film=scene_film(scene))
    label = os.fspath(scene)
    view = trace_view(label, photo.size, object_id=settings.object_id)
    return PhotoView(photo, label, view, classify(view, photo, mode=mode))


def calibrate_exposure(
    image, scene, *, albedo: float = DEFAULT_WHITE_ALBEDO, settings: ImageFitSettings | None = None
) -> tuple[float, PhotoView]:
    """(exposure, view) from an image of a white diffuse sphere of `albedo` in `scene`."""
    if not (isinstance(albedo, int | float) and math.isfinite(albedo) and 0 < albedo <= 1):
        raise InvalidParameterError(f"white albedo must be in (0, 1], got {albedo}")
    settings = settings or ImageFitSettings()
    white = _view(image, scene, settings, "calibration")
    if not white.view.all_delta:
        raise InvalidParameterError(
            f"white reference: scene {white.scene} has area or environment lights; the "
            "calibration predicts point, spot and directional lights only (give --exposure)"
        )
    used = white.codes.reshape(-1) == REASONS.index("used")
    predicted = predicted_lambert(white.view, float(albedo))[used]
    observed = white.photo.pixels.reshape(-1, 3)[used]
    ok = predicted > 1e-6 * float(np.max(predicted, initial=0.0))
    if not np.any(ok):
        raise InvalidParameterError(f"white reference {white.photo.source}: no usable pixel")
    return float(np.median(observed[ok] / predicted[ok])), white


def _exposure(exposure, white_reference, white_albedo, first_scene, settings):
    if exposure is not None and white_reference is not None:
        raise InvalidParameterError("give an exposure or a white reference, not both")
    if white_reference is not None:
        image, scene = (
            white_reference if isinstance(white_reference, tuple) else (white_reference, None)
        )
        value, white = calibrate_exposure(
            image, scene or first_scene, albedo=white_albedo, settings=settings
        )
        return value, f"white reference {white.photo.source} (albedo {white_albedo:g})"
    if exposure is None:
        return 1.0, "default: the images are radiance"
    if not (isinstance(exposure, int | float) and math.isfinite(exposure) and exposure > 0):
        raise InvalidParameterError(f"exposure must be a finite number > 0, got {exposure}")
    return float(exposure), "given"


def fit_images(
    images: Sequence[tuple[object, object]],
    models: Sequence[str],
    options: FitOptions | None = None,
    *,
    method: str = "samples",
    exposure: float | None = None,
    white_reference=None,
    white_albedo: float = DEFAULT_WHITE_ALBEDO,
    settings: ImageFitSettings | None = None,
    material: str = "photographed",
) -> ImageFit:
    """Fit models to photographs of one sample in known scenes, all images jointly.

    Every image is read and checked before any fit starts.

    **Arguments:**

    - `images`: (image, scene) pairs; an image is an array (linear RGB) or a file (EXR
      linear, PNG/JPEG sRGB), a scene a built-in name or a Mitsuba .xml file.
    - `models`: registry names (or `BRDFModel`s) to fit, each on its own.
    - `options`: the fit options of the samples method (None: the defaults with a grazing
      cut-off of 90 degrees); the render method takes `settings.render` instead.
    - `method`: ``"samples"`` (one light per pixel, `fitting.fit`) or ``"render"``
      (differentiable rendering).
    - `exposure`: ``pixel = exposure * radiance`` (None: 1, or the white reference's).
    - `white_reference`: an image, or an (image, scene) pair, of a white diffuse sphere of
      albedo `white_albedo` taken with the same set-up, to calibrate the exposure (its
      default scene: the first image's); not together with `exposure`.
    - `white_albedo`: the white reference's albedo.
    - `settings`: how images are read and fitted (`ImageFitSettings`).
    - `material`: the material name of the results (their tables and plugins).

    **Returns:**

    An `ImageFit`: one `FitResult` per model, the views with their pixel codes, and the
    exposure with where it came from.
    """
    if method not in METHODS:
        raise InvalidParameterError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not images:
        raise InvalidParameterError("no images given")
    settings = settings or ImageFitSettings()
    models = [get_model(m) for m in models]
    mode = "samples" if method == "samples" else "render"
    views = tuple(_view(image, scene, settings, mode) for image, scene in images)
    value, source = _exposure(exposure, white_reference, white_albedo, views[0].scene, settings)
    common = {
        "method": method,
        "images": [v.photo.source for v in views],
        "scenes": [v.scene for v in views],
        "image_encodings": [encoding_note(v.photo) for v in views],
        "exposure": value,
        "exposure_source": source,
        "pixels_used": int(sum(v.counts["used"] for v in views)),
    }
    if method == "samples":
        results = _fit_samples(views, models, options, value, settings, material, common)
    else:
        results = _fit_render(views, models, value, settings, material, common)
    return ImageFit(tuple(results), views, method, value, source)


def _joined(views: Sequence[PhotoView], exposure: float, settings, material: str) -> Samples:
    parts = [
        photo_samples(v.view, v.photo, v.codes, exposure=exposure,
                      centre_correction=settings.centre_correction)
        for v in views
    ]  # fmt: skip
    if sum(len(p) for p in parts) == 0:
        raise FitError(
            "no usable pixel in any image (see the mask: each pixel must be covered by the "
            "object, unsaturated and lit by exactly one light)"
        )
    arrays = [np.concatenate([getattr(p, k) for p in parts]) for k in ("wi", "wo", "values")]
    weights = np.concatenate([p.weights for p in parts]) / len(parts)
    return Samples(*arrays, weights, {"material": material, "source": "photographs"})


def _fit_samples(views, models, options, exposure, settings, material, common):
    options = options or FitOptions(grazing_cutoff_deg=IMAGE_GRAZING_CUTOFF_DEG)
    samples = _joined(views, exposure, settings, material)
    extra = {**common, "centre_correction": settings.centre_correction}
    results = []
    for model in models:
        result = fit(model, samples, options, material=material)
        results.append(dataclasses.replace(result, extra={**result.extra, **extra}))
    return results


def _fit_render(views, models, exposure, settings, material, common):
    render_views = [
        RenderView(v.scene, v.photo.pixels / exposure,
                   v.codes == REASONS.index("used"), settings.object_id)
        for v in views
    ]  # fmt: skip
    results = []
    for model in models:
        outcome = fit_by_rendering(model.name, render_views, settings.render)
        results.append(
            FitResult(
                material=material,
                model=model.name,
                params=dict(outcome.params),
                metric="image-mse",
                loss=outcome.loss,
                rmse=math.sqrt(outcome.loss) if math.isfinite(outcome.loss) else math.nan,
                relative_error=outcome.relative_error,
                iterations=outcome.steps,
                time_s=outcome.time_s,
                compile_s=outcome.compile_s,
                status=outcome.status,
                message=outcome.message,
                restarts=1,
                restarts_agreed=1,
                extra={
                    **common,
                    **outcome.extra,
                    "steps": settings.render.steps,
                    "seed": settings.render.seed,
                },
            )
        )
    return results


__all__ = [
    "DEFAULT_WHITE_ALBEDO",
    "IMAGE_GRAZING_CUTOFF_DEG",
    "METHODS",
    "ImageFit",
    "ImageFitSettings",
    "PhotoView",
    "calibrate_exposure",
    "fit_images",
]
