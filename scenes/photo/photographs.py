"""Photographs of a sample in a known scene: reading, decoding and checking the images.

A `Photograph` is an (H, W, 3) float64 linear-RGB image with a record of how it was decoded:

- OpenEXR (``.exr``): read as linear RGB (`scenes.images.read_exr`), ``encoding = "linear"``.
- PNG / JPEG (8 or 16 bit): decoded with the standard sRGB transfer function (IEC 61966-2-1:
  ``c / 12.92`` for ``c <= 0.04045``, else ``((c + 0.055) / 1.055) ** 2.4``, c in [0, 1]),
  ``encoding = "srgb"``. The largest code value (255, or 65535) is the sensor's clip level.
- A numpy array (a notebook's render): taken as linear RGB, ``encoding = "linear"``.

Saturation: a pixel is saturated when any channel is at or above ``saturation`` (linear
units). For PNG/JPEG the default level is 1.0 (the largest code value); for linear images
it is found as a clipped plateau: the image's maximum, when at least `PLATEAU_PIXELS` pixels
hold exactly that value (a rendered or unclipped image has no such plateau). Images are
refused, one `DataFormatError` line each, when they hold NaN/inf or negative values, are all
zero, or (once traced, `scenes.photo.pixels`) when more than `MAX_SATURATED_FRACTION` of the
object's pixels are saturated.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError

from .headers import LINEAR_SUFFIXES, PIL_FORMATS, check_image_file

ENCODINGS = ("linear", "srgb")
PLATEAU_PIXELS = 16
"""A linear image whose maximum is held by at least this many pixels is clipped there."""
MAX_SATURATED_FRACTION = 0.25
"""An image with more than this fraction of the object's pixels saturated is refused."""


@dataclass(frozen=True, eq=False)
class Photograph:
    """A linear-RGB image of a scene.

    pixels: (H, W, 3) float64 >= 0, finite, read-only. source: the file or "array".
    encoding: "linear" (EXR or array) or "srgb" (PNG/JPEG decoded by the sRGB curve).
    saturation: the clip level in linear units, or None (no pixel is saturated).
    """

    pixels: np.ndarray
    source: str
    encoding: str
    saturation: float | None

    def __post_init__(self) -> None:
        pixels = np.array(self.pixels, dtype=np.float64)
        if pixels.ndim != 3 or pixels.shape[2] != 3:
            raise DataFormatError(f"{self.source}: image must be (H, W, 3), got {pixels.shape}")
        if self.encoding not in ENCODINGS:
            raise InvalidParameterError(f"encoding must be one of {ENCODINGS}, got {self.encoding}")
        pixels.setflags(write=False)
        object.__setattr__(self, "pixels", pixels)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.pixels.shape[1]), int(self.pixels.shape[0])

    def saturated(self) -> np.ndarray:
        """(H, W) bool: pixels with a channel at or above the clip level."""
        if self.saturation is None:
            return np.zeros(self.pixels.shape[:2], dtype=bool)
        return np.any(self.pixels >= self.saturation, axis=2)

    def scaled(self, factor: float) -> Photograph:
        """The image times `factor` (e.g. 1 / exposure), clip level scaled alike."""
        level = None if self.saturation is None else self.saturation * factor
        return Photograph(self.pixels * factor, self.source, self.encoding, level)


def srgb_to_linear(code: np.ndarray) -> np.ndarray:
    """Linear values of sRGB-encoded values in [0, 1] (the IEC 61966-2-1 transfer curve)."""
    c = np.asarray(code, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _read_srgb(path: Path) -> np.ndarray:
    """Linear RGB of a PNG/JPEG whose header `check_image_file` accepted (one float64 image
    allocated: codes are decoded through a table of the sRGB curve)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path, formats=PIL_FORMATS) as image:
            image.load()
            if image.mode in ("I;16", "I;16B", "I;16L", "I"):
                codes = np.clip(np.asarray(image), 0, 65535).astype(np.uint16)
                linear = srgb_to_linear(np.arange(65536) / 65535.0)[codes]
                return np.repeat(linear[..., None], 3, axis=2)
            codes = np.asarray(image.convert("RGB"), dtype=np.uint8)
    except Image.DecompressionBombError as exc:
        raise DataFormatError(f"{path}: declares too many pixels to decode ({exc})") from None
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError, EOFError) as exc:
        raise DataFormatError(f"{path}: not a readable PNG/JPEG image ({exc})") from None
    return srgb_to_linear(np.arange(256) / 255.0)[codes]


def _plateau_level(pixels: np.ndarray) -> float | None:
    top = float(np.max(pixels))
    if top <= 0.0:
        return None
    count = int(np.count_nonzero(np.any(pixels == top, axis=2)))
    return top if count >= PLATEAU_PIXELS else None


def _check_values(pixels: np.ndarray, source: str) -> None:
    if not np.all(np.isfinite(pixels)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(pixels), axis=2)))
        raise DataFormatError(f"{source}: image holds NaN or inf in {bad} pixel(s)")
    if np.any(pixels < 0):
        raise DataFormatError(f"{source}: image holds negative values (not a linear radiance)")
    if not np.any(pixels > 0):
        raise DataFormatError(f"{source}: image is all zero (black): nothing to fit")


def read_photograph(
    image: str | os.PathLike | np.ndarray,
    *,
    saturation: float | None = None,
    film: tuple[int, int] | None = None,
) -> Photograph:
    """Read and check an image (see the module docstring); `saturation` overrides the clip
    level (linear units, > 0); `film` (width, height), when given, is the size the image must
    have. A file's declared size is checked against the bounds of `scenes.photo.headers` and
    the film before it is decoded. `DataFormatError` (one line) on unreadable or unusable
    data."""
    if saturation is not None and not (math.isfinite(saturation) and saturation > 0):
        raise InvalidParameterError(f"saturation must be a finite number > 0, got {saturation}")
    if isinstance(image, np.ndarray):
        pixels = np.asarray(image, dtype=np.float64)
        source, encoding = "array", "linear"
        if pixels.ndim != 3 or pixels.shape[-1] < 3:
            raise DataFormatError(f"image array must be (H, W, 3), got {pixels.shape}")
        pixels = pixels[..., :3]
    else:
        path = Path(image)
        source = str(path)
        header = check_image_file(path, film)
        if path.suffix.lower() in LINEAR_SUFFIXES:
            from ..images import read_exr

            pixels, encoding = np.asarray(read_exr(path), dtype=np.float64), "linear"
        else:
            pixels, encoding = _read_srgb(path), "srgb"
        if pixels.shape[:2] != (header.height, header.width):
            raise DataFormatError(f"{path}: decoded {pixels.shape[:2]} pixels, not the header's")
    _check_values(pixels, source)
    if saturation is None:
        saturation = 1.0 if encoding == "srgb" else _plateau_level(pixels)
    return Photograph(pixels, source, encoding, saturation)


def encoding_note(photo: Photograph) -> str:
    """What was assumed about the image's values, for the output record."""
    if photo.encoding == "srgb":
        return "sRGB (decoded with the standard sRGB transfer function)"
    return "linear RGB"


__all__ = [
    "ENCODINGS",
    "MAX_SATURATED_FRACTION",
    "Photograph",
    "encoding_note",
    "read_photograph",
    "srgb_to_linear",
]
