"""How to rasterise (`RasterOptions`), and the lightings the raster draws (`LIGHTINGS`):
checked without numerics, so that `brdf-fit raster` lists and refuses them at once."""

from __future__ import annotations

from dataclasses import dataclass

from brdf.checks import check_integer
from brdf.errors import InvalidParameterError
from export import check_shading

from ..settings import check_resolution

LIGHTINGS = ("physical", "d3d9")


@dataclass(frozen=True)
class RasterOptions:
    """How to rasterise: (width, height), shading, lighting, samples per pixel side, and for
    d3d9 lighting whether colours are clamped to [0, 1] as the fixed-function pipeline does."""

    resolution: tuple[int, int] = (256, 256)
    shading: str = "pixel"
    lighting: str = "physical"
    supersample: int = 1
    clamp: bool = True

    def __post_init__(self):
        check_shading(self.shading)
        if self.lighting not in LIGHTINGS:
            raise InvalidParameterError(
                f"lighting must be one of {', '.join(LIGHTINGS)}, got {self.lighting!r}"
            )
        object.__setattr__(self, "resolution", check_resolution(self.resolution))
        object.__setattr__(
            self, "supersample", check_integer("supersample", self.supersample, 1, 8)
        )
