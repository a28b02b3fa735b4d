"""What an image file declares before a pixel is decoded: its size and channels, checked
against the bounds and the scene's film, so that no reader allocates for a file that will be
refused (a 0.5 MB PNG may declare 12000 x 12000 pixels, or 20000 x 20000: a decompression
bomb).

- PNG / JPEG: `PIL.Image.open` reads the header only (decoding waits for ``load``); only the
  PNG and JPEG decoders are allowed, whatever the suffix says. Pillow's own bomb check
  (`PIL.Image.DecompressionBombError`, above twice its ``MAX_IMAGE_PIXELS``) is one
  `DataFormatError` line like the others.
- OpenEXR: ``OpenEXR.File(path, header_only=True)`` reads the header (data window, channels).

Bounds: each side at most `scenes.settings.MAX_RESOLUTION` (8192, the largest film the
toolkit renders), at most `MAX_IMAGE_PIXELS` pixels, and at most `MAX_DECODED_BYTES` of
decoded samples (an EXR's every channel). numpy is not imported here, so the CLI refuses
such a file in a fraction of a second.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

from brdf.errors import DataFormatError

from ..settings import MAX_RESOLUTION

LINEAR_SUFFIXES = (".exr",)
SRGB_SUFFIXES = (".png", ".jpg", ".jpeg")
MAX_IMAGE_PIXELS = 4096 * 4096
"""The most pixels an image may have (16.8 million: a float64 RGB photograph of 400 MB)."""
MAX_DECODED_BYTES = 1 << 30
"""The most bytes of samples a reader may decode (an EXR's channels, 4 bytes each at most)."""
MAX_EXR_CHANNELS = 64
MAX_FILE_BYTES = 1 << 30
"""The largest image file read, in bytes."""
PIL_FORMATS = ("PNG", "JPEG")
"""Decoders allowed for .png / .jpg files (Pillow's JPEG decoder also opens a camera's
multi-picture MPO files)."""


@dataclass(frozen=True)
class ImageHeader:
    """What a file declares: (width, height) in pixels, its channel names (EXR) or PIL mode,
    and the bytes its decoder allocates for the samples."""

    width: int
    height: int
    channels: tuple[str, ...]
    decoded_bytes: int

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height


def _pil_header(path: Path) -> ImageHeader:
    from PIL import Image, UnidentifiedImageError

    try:
        with warnings.catch_warnings():
            # the size is checked below, before any decoding: Pillow's warning is ours to give
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path, formats=PIL_FORMATS) as image:
                width, height = image.size
                mode = image.mode
                bands = len(image.getbands())
    except Image.DecompressionBombError as exc:
        raise DataFormatError(
            f"{path}: declares too many pixels to decode ({exc}); at most {MAX_IMAGE_PIXELS} "
            "allowed"
        ) from None
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError, EOFError) as exc:
        raise DataFormatError(f"{path}: not a readable PNG/JPEG image ({exc})") from None
    return ImageHeader(int(width), int(height), (mode,), int(width) * int(height) * 8 * bands)


def _exr_header(path: Path) -> ImageHeader:
    import OpenEXR

    from brdf.inputs import captured_native_output, native_reason

    try:
        with captured_native_output() as printed, OpenEXR.File(str(path), header_only=True) as exr:
            parts = len(exr.parts)
            header = exr.header()
            low, high = header["dataWindow"]
            names = tuple(str(c.name) for c in header["channels"])
    except (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError) as exc:
        why = native_reason(printed, exc)
        raise DataFormatError(f"{path}: not a readable RGB OpenEXR image ({why})") from None
    if parts != 1:
        raise DataFormatError(f"{path}: an OpenEXR file of {parts} parts (one is read)")
    width, height = int(high[0]) - int(low[0]) + 1, int(high[1]) - int(low[1]) + 1
    if len(names) > MAX_EXR_CHANNELS:
        raise DataFormatError(
            f"{path}: {len(names)} channels, more than the {MAX_EXR_CHANNELS} allowed"
        )
    if not {"R", "G", "B"} <= set(names):
        raise DataFormatError(
            f"{path}: not an RGB OpenEXR image (channels {', '.join(names) or 'none'})"
        )
    return ImageHeader(width, height, names, max(width, 0) * max(height, 0) * 4 * len(names))


def read_header(path: str | os.PathLike) -> ImageHeader:
    """The `ImageHeader` of an .exr, .png or .jpg file, no pixel decoded; `DataFormatError`
    (one line) when it is not one."""
    from brdf.inputs import check_input_file

    path = Path(path)
    if not path.exists():
        raise DataFormatError(f"{path}: no such image file")
    check_input_file(path, max_bytes=MAX_FILE_BYTES)  # no FIFO, device or directory
    suffix = path.suffix.lower()
    if suffix in LINEAR_SUFFIXES:
        return _exr_header(path)
    if suffix in SRGB_SUFFIXES:
        return _pil_header(path)
    raise DataFormatError(
        f"{path}: unknown image type {suffix or '(none)'} (use .exr for linear RGB, .png or "
        ".jpg for sRGB)"
    )


def check_size(header: ImageHeader, source: str, film: tuple[int, int] | None = None) -> None:
    """`DataFormatError` unless the declared size is within the bounds and, when `film`
    (width, height) is given, is the film's."""
    width, height = header.size
    if width < 1 or height < 1:
        raise DataFormatError(f"{source}: declares {width}x{height} pixels")
    if width > MAX_RESOLUTION or height > MAX_RESOLUTION:
        raise DataFormatError(
            f"{source}: declares {width}x{height} pixels, more than {MAX_RESOLUTION} on a side "
            "(refused before decoding)"
        )
    if width * height > MAX_IMAGE_PIXELS:
        raise DataFormatError(
            f"{source}: declares {width}x{height} pixels, more than the {MAX_IMAGE_PIXELS} "
            "allowed (refused before decoding)"
        )
    if header.decoded_bytes > MAX_DECODED_BYTES:
        raise DataFormatError(
            f"{source}: {width}x{height} pixels of {len(header.channels)} channels would decode "
            f"to {header.decoded_bytes} bytes, more than the {MAX_DECODED_BYTES} allowed"
        )
    if film is not None and (width, height) != tuple(film):
        raise DataFormatError(
            f"image is {width}x{height} pixels but the film of the scene is {film[0]}x{film[1]}: "
            "the image must be taken with the scene's camera"
        )


def check_image_file(path: str | os.PathLike, film: tuple[int, int] | None = None) -> ImageHeader:
    """`read_header` and `check_size` of an image file: what it declares, checked."""
    header = read_header(path)
    check_size(header, str(path), film)
    return header
