"""The shading modes of the exported GLSL programs (`export.glsl`) and of the raster that
draws them: checked without numerics, so that a command lists and refuses them at once."""

from __future__ import annotations

from brdf import InvalidParameterError

SHADINGS = ("pixel", "gouraud", "flat")


def check_shading(shading: str) -> str:
    if shading not in SHADINGS:
        raise InvalidParameterError(
            f"shading must be one of {', '.join(SHADINGS)}, got {shading!r}"
        )
    return shading
