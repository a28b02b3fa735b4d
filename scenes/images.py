"""Image files and image errors: EXR/PNG I/O, tone mapping, error metrics, side-by-side figures.

Images are (H, W, 3) float32 linear RGB. Error metrics are computed on the linear images over
all pixels and channels (background included, it is black in both):

- ``rmse = sqrt(mean((test - ref)^2))``
- ``psnr = 20 log10(peak / rmse)`` dB with ``peak = max(ref)`` (the reference's brightest
  linear value; +inf when the images are equal)
- ``relative_l2 = ||test - ref||_2 / ||ref||_2``

PNGs are tone-mapped by a fixed exposure (``value * 2**exposure``, default exposure 0, so
linear 1.0 is white), clipped to [0, 1] and encoded with the sRGB transfer curve; the scenes
are lit so that a white diffuse sphere peaks near 1.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError
from brdf.outputs import atomic_output, write_figure_png, write_image_png

REFERENCE_LABEL = "reference"


def _check_image(image: np.ndarray) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3:
        raise InvalidParameterError(f"image must have shape (H, W, 3), got {array.shape}")
    return np.ascontiguousarray(array, dtype=np.float32)


def write_exr(path: str | os.PathLike, image: np.ndarray, *, force: bool = True) -> None:
    """Write an (H, W, 3) float32 linear RGB image as OpenEXR (ZIP, lossless), atomically."""
    import OpenEXR

    pixels = _check_image(image)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_output(path, force=force) as tmp:
        with OpenEXR.File(header, {"RGB": pixels}) as exr:
            exr.write(str(tmp))


def read_exr(path: str | os.PathLike) -> np.ndarray:
    """Read an RGB OpenEXR file as (H, W, 3) float32; `DataFormatError` when unreadable."""
    import OpenEXR

    from brdf.inputs import captured_native_output, native_reason

    try:
        with captured_native_output() as printed, OpenEXR.File(str(path)) as exr:
            channels = exr.channels()
            if "RGB" in channels or "RGBA" in channels:
                pixels = channels["RGB" if "RGB" in channels else "RGBA"].pixels[..., :3]
            else:
                pixels = np.stack([channels[c].pixels for c in "RGB"], axis=-1)
            pixels = np.asarray(pixels, dtype=np.float32)
    except (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError) as exc:
        why = native_reason(printed, exc)
        raise DataFormatError(f"{path}: not a readable RGB OpenEXR image ({why})") from None
    if pixels.ndim != 3 or pixels.shape[2] != 3:
        raise DataFormatError(f"{path}: not an RGB OpenEXR image (shape {pixels.shape})")
    return pixels


def tone_map(image: np.ndarray, *, exposure: float = 0.0) -> np.ndarray:
    """8-bit sRGB of a linear image: scale by 2**exposure, clip to [0, 1], sRGB curve."""
    x = np.clip(np.nan_to_num(_check_image(image), nan=0.0) * 2.0**exposure, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def write_png(
    path: str | os.PathLike, image: np.ndarray, *, exposure: float = 0.0, force: bool = True
) -> None:
    """Write the tone-mapped PNG of a linear image, atomically."""
    write_image_png(path, tone_map(image, exposure=exposure), force=force)


# --- Error metrics ----------------------------------------------------------------------------


def _pair(reference: np.ndarray, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.asarray(reference, dtype=np.float64)
    img = np.asarray(image, dtype=np.float64)
    if ref.shape != img.shape:
        raise InvalidParameterError(f"image shapes differ: {ref.shape} vs {img.shape}")
    return ref, img


def rmse(reference: np.ndarray, image: np.ndarray) -> float:
    """Root-mean-square difference over all pixels and channels (linear units)."""
    ref, img = _pair(reference, image)
    return float(np.sqrt(np.mean((img - ref) ** 2)))


def psnr(reference: np.ndarray, image: np.ndarray, *, peak: float | None = None) -> float:
    """20 log10(peak / rmse) in dB; peak defaults to max(reference); +inf for equal images."""
    ref, _ = _pair(reference, image)
    peak = float(np.max(ref)) if peak is None else float(peak)
    error = rmse(reference, image)
    if error == 0.0:
        return math.inf
    if peak <= 0.0:
        raise InvalidParameterError(f"psnr needs a positive peak, got {peak}")
    return float(20.0 * math.log10(peak / error))


def relative_l2(reference: np.ndarray, image: np.ndarray) -> float:
    """||image - reference||_2 / ||reference||_2 (inf for a black reference and a non-black image)."""
    ref, img = _pair(reference, image)
    diff = float(np.linalg.norm(img - ref))
    norm = float(np.linalg.norm(ref))
    if norm == 0.0:
        return 0.0 if diff == 0.0 else math.inf
    return diff / norm


def image_errors(reference: np.ndarray, image: np.ndarray) -> dict[str, float]:
    """rmse, psnr, relative_l2 and the peak used by psnr."""
    return {
        "rmse": rmse(reference, image),
        "psnr": psnr(reference, image),
        "relative_l2": relative_l2(reference, image),
        "peak": float(np.max(reference)),
    }


# --- Side-by-side figure ----------------------------------------------------------------------


def error_map(reference: np.ndarray, image: np.ndarray) -> np.ndarray:
    """Per-pixel |image - reference| averaged over RGB, (H, W) float64, linear units."""
    ref, img = _pair(reference, image)
    return np.mean(np.abs(img - ref), axis=-1)


def side_by_side_figure(
    reference: np.ndarray,
    images: Mapping[str, np.ndarray],
    errors: Mapping[str, Mapping[str, float]],
    *,
    title: str = "",
    exposure: float = 0.0,
):
    """Matplotlib figure: top row reference | each model, bottom row each model's error map,
    every image at its own pixels (`scenes.image_grid`).

    The error maps share one colour scale (0 to the largest 99.5th percentile over the models)
    and one colour bar; each model's RMSE / PSNR / relative L2 is printed above its image.
    """
    from matplotlib.colors import Normalize

    from .image_grid import ColourBar, Panel, heat_pixels, image_grid_figure

    labels = list(images)
    maps = {label: error_map(reference, images[label]) for label in labels}
    norm = Normalize(0.0, max([float(np.percentile(m, 99.5)) for m in maps.values()] + [1e-6]))
    top = [Panel(tone_map(reference, exposure=exposure),
                 f"{REFERENCE_LABEL}\npeak {float(np.max(reference)):.3g}")]  # fmt: skip
    bottom = [Panel(text="bottom row:\n|model - reference|\nmean over RGB,\nlinear radiance"
                         "\n\nPSNR peak =\nreference max")]  # fmt: skip
    for label in labels:
        e = errors[label]
        top.append(Panel(
            tone_map(images[label], exposure=exposure),
            f"{label}\nRMSE {e['rmse']:.3g}  PSNR {e['psnr']:.1f} dB\nrel. L2 {e['relative_l2']:.3f}",
        ))  # fmt: skip
        bottom.append(Panel(heat_pixels(maps[label], "inferno", norm), f"error: {label}"))
    bar = ColourBar("inferno", norm, "|error| (linear)", row=1) if labels else None
    return image_grid_figure([top, bottom], title=title, colour_bar=bar, dpi=110)


def write_side_by_side(path: str | os.PathLike, *args, force: bool = True, **kwargs) -> None:
    """`side_by_side_figure(*args, **kwargs)` saved as PNG at `path`, atomically."""
    write_figure_png(side_by_side_figure(*args, **kwargs), path, force=force)


# --- Reference and fits -----------------------------------------------------------------------
