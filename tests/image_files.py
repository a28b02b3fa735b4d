"""Image files for the reader tests: PNGs and EXRs whose headers declare what their data do
not hold (huge sizes, decompression bombs), written in microseconds."""

from __future__ import annotations

import struct
import zlib

import numpy as np


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def declared_png(width: int, height: int, *, colour_type: int = 2, rows: int = 4) -> bytes:
    """A PNG whose IHDR declares `width` x `height` 8-bit pixels (colour type 2: RGB, 0: grey,
    4: grey + alpha, 6: RGBA) of zeros, with the data of only its first `rows` rows (at most
    1 MiB of them): the header is what matters (a full 12000 x 12000 file is 0.5 MB but takes
    seconds to compress)."""
    channels = {0: 1, 2: 3, 4: 2, 6: 4}[colour_type]
    data = zlib.compress(b"\x00" * min((1 + width * channels) * rows, 1 << 20), 9)
    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + png_chunk(b"IHDR", header)
        + png_chunk(b"IDAT", data)
        + png_chunk(b"IEND", b"")
    )


def exr_bytes(image: np.ndarray, channels: str = "RGB") -> bytes:
    """An OpenEXR file of (H, W, len(channels)) float32 `image`, one channel per letter."""
    import tempfile
    from pathlib import Path

    import OpenEXR

    image = np.asarray(image, dtype=np.float32)
    named = {c: np.ascontiguousarray(image[..., i]) for i, c in enumerate(channels)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "image.exr"
        with OpenEXR.File(header, named) as exr:
            exr.write(str(path))
        return path.read_bytes()


def with_data_window(exr: bytes, width: int, height: int) -> bytes:
    """`exr` with its header's dataWindow (and displayWindow) declaring `width` x `height`."""
    data = bytearray(exr)
    for name in (b"dataWindow\x00box2i\x00", b"displayWindow\x00box2i\x00"):
        at = data.index(name) + len(name) + 4  # after the attribute's size
        data[at : at + 16] = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    return bytes(data)
