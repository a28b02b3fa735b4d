"""Render settings: samples per pixel, resolution and seed, checked in one place.

Every Mitsuba render, scene-usage trace and raster image takes its settings through these
checks, so the limits are the same everywhere.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from brdf.checks import check_integer, check_seed
from brdf.errors import InvalidParameterError

MAX_SPP = 65536
MAX_RESOLUTION = 8192


def check_spp(spp: object) -> int:
    return check_integer("spp", spp, 1, MAX_SPP)


def check_resolution(resolution: object) -> tuple[int, int]:
    """(width, height) in pixels from a pair or a 'WxH' string, each in [1, 8192]."""
    if isinstance(resolution, str):
        match = re.fullmatch(r"\s*(\d{1,9})\s*[xX]\s*(\d{1,9})\s*", resolution)
        if not match:
            raise InvalidParameterError(f"resolution must look like 128x128, got {resolution!r}")
        resolution = (int(match.group(1)), int(match.group(2)))
    try:
        width, height = resolution
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"resolution must be (width, height), got {resolution!r}"
        ) from None
    return (
        check_integer("resolution width", width, 1, MAX_RESOLUTION),
        check_integer("resolution height", height, 1, MAX_RESOLUTION),
    )


@dataclass(frozen=True)
class RenderSettings:
    """Samples per pixel, (width, height) in pixels and the sampler's seed, checked."""

    spp: int = 64
    resolution: tuple[int, int] = (256, 256)
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "spp", check_spp(self.spp))
        object.__setattr__(self, "resolution", check_resolution(self.resolution))
        object.__setattr__(self, "seed", check_seed(self.seed))
