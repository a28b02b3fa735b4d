"""The built-in spatially varying materials: their names, models and descriptions.

Each material is a registry model whose parameters are textures (maps) generated
procedurally in code (`scenes.svbrdf.textures`, nothing downloaded), optionally with a
tangent-space normal map. This module imports no numpy: `brdf-fit materials --spatial`
lists the materials without numerics.

Texture convention, the same for every map the toolkit reads or writes (EXR, PNG, glTF and
Mitsuba's ``bitmap``): a map is an (H, W, C) array whose **row 0 (the first row in the
file, the top of the image) is v = 0** and column 0 is u = 0; texel (i, j) covers
u in [j / W, (j + 1) / W), v in [i / H, (i + 1) / H). Mitsuba's ``bitmap`` texture looks up
row 0 at v = 0, as glTF does, so no map is ever flipped. A Mitsuba ``rectangle`` maps its
local [-1, 1]^2 to uv [0, 1]^2 (u along +x, v along +y).

Normal maps are tangent space in the OpenGL convention: (x, y, z) along (T, B, N) with
T = dp/du, N the surface normal and B = N x T (right-handed, +Y along increasing v on a
`rectangle`), encoded as 0.5 + 0.5 n. Mitsuba's ``normalmap`` reads the same frame
(its shading frame is (dp/du, N x dp/du, N)).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from brdf.errors import UnknownNameError


@dataclass(frozen=True)
class SVMaterial:
    """A built-in spatially varying material: the registry model whose parameters its maps
    hold, whether it has a normal map, and one line of description."""

    name: str
    model: str
    description: str
    normal_map: bool = False


SV_MATERIALS: Mapping[str, SVMaterial] = MappingProxyType(
    {
        m.name: m
        for m in (
            SVMaterial(
                "tile-mosaic",
                "gltf",
                "4 x 4 tiles of catalog families: metal (gold, copper, chrome, aluminium), "
                "plastic (red, blue, green, white) and metallic paint (gold, blue), grout lines",
            ),
            SVMaterial(
                "wood-grain",
                "gltf",
                "wood-like rings: base colour and roughness vary together (dark late wood "
                "rougher), dielectric",
            ),
            SVMaterial(
                "streaked-metal",
                "gltf",
                "brushed-looking steel whose roughness varies in streaks along u (isotropic "
                "lobes), metallic 1",
            ),
            SVMaterial(
                "logo-paint",
                "gltf-clearcoat",
                "red paint with a white clear-coated ring logo on part of it (clearcoat 1, "
                "clearcoat roughness 0.3 inside, 0 outside)",
            ),
            SVMaterial(
                "bumpy-plaster",
                "gltf",
                "pale plaster with a bump pattern in a tangent-space normal map (tilts up to "
                "about 20 degrees), dielectric",
                normal_map=True,
            ),
        )
    }
)
"""The built-in spatially varying materials, by name."""


def get_sv_material(name: str) -> SVMaterial:
    """The built-in spatially varying material called `name`."""
    try:
        return SV_MATERIALS[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown spatially varying material {name!r} (choose from "
            f"{', '.join(SV_MATERIALS)}; see `brdf-fit materials --spatial`)"
        ) from None
