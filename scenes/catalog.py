"""Named stand-in materials: Mitsuba 3 BSDF dictionaries that play MERL's measured materials.

Names follow MERL's where the look matches. Families: near-mirror, metal, plastic, paint,
fabric, diffuse, black. Colours are linear RGB; roughness values are Mitsuba's `alpha`
(microfacet slope RMS for Beckmann, GGX width). The dictionaries are frozen (read-only
mappings and tuples); `Material.to_dict()` returns a plain copy for `mitsuba.load_dict`.
Importing this module does not load Mitsuba.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from brdf.errors import UnknownNameError

FAMILIES = ("near-mirror", "metal", "plastic", "paint", "fabric", "diffuse", "black")


def _freeze(value: object) -> object:
    if isinstance(value, Mapping):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def thaw(value: object) -> object:
    """A plain (mutable) copy of a frozen BSDF dictionary: dicts and lists."""
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [thaw(v) for v in value]
    return value


@dataclass(frozen=True)
class Material:
    """A named stand-in material: its family, a one-line description and a Mitsuba BSDF dict."""

    name: str
    family: str
    description: str
    bsdf: Mapping

    def to_dict(self) -> dict:
        """A plain copy of the BSDF dictionary, for `mitsuba.load_dict` or JSON."""
        return thaw(self.bsdf)


def _rgb(r: float, g: float, b: float) -> dict:
    return {"type": "rgb", "value": [r, g, b]}


def _conductor(material: str, alpha: float, distribution: str = "ggx") -> dict:
    return {"type": "roughconductor", "material": material, "alpha": alpha,
            "distribution": distribution}  # fmt: skip


def _plastic(colour: tuple[float, float, float], alpha: float) -> dict:
    """Rough dielectric coating (IOR 1.49, acrylic) over a Lambertian base."""
    return {"type": "roughplastic", "distribution": "beckmann", "alpha": alpha,
            "int_ior": 1.49, "diffuse_reflectance": _rgb(*colour)}  # fmt: skip


def _coated_metal(tint: tuple[float, float, float], alpha: float, coat: float) -> dict:
    """Two lobes: a broad tinted metal-flake lobe and a sharp white clear-coat lobe."""
    return {
        "type": "blendbsdf",
        "weight": coat,
        "bsdf_0": {"type": "roughconductor", "material": "Al", "alpha": alpha,
                   "distribution": "ggx", "specular_reflectance": _rgb(*tint)},
        "bsdf_1": {"type": "roughconductor", "material": "none", "alpha": 0.02,
                   "distribution": "ggx"},
    }  # fmt: skip


def _principled_paint(colour: tuple[float, float, float], roughness: float) -> dict:
    """Principled metal base with a glossy clear coat (a second, GTR1 lobe)."""
    return {"type": "principled", "base_color": _rgb(*colour), "metallic": 1.0,
            "roughness": roughness, "clearcoat": 1.0, "clearcoat_gloss": 0.9}  # fmt: skip


def _fabric(colour: tuple[float, float, float]) -> dict:
    """Principled rough dielectric with full sheen (grazing-angle highlight of fibres)."""
    return {"type": "principled", "base_color": _rgb(*colour), "roughness": 0.9,
            "specular": 0.2, "sheen": 1.0, "sheen_tint": 0.5}  # fmt: skip


_MATERIALS = (
    Material("chrome", "near-mirror", "chromium, GGX alpha 0.005: a near-mirror metal",
             _conductor("Cr", 0.005)),
    Material("silver", "metal", "polished silver, GGX alpha 0.02", _conductor("Ag", 0.02)),
    Material("gold", "metal", "smooth gold, GGX alpha 0.05", _conductor("Au", 0.05)),
    Material("copper", "metal", "brushed-looking copper, Beckmann alpha 0.15",
             _conductor("Cu", 0.15, "beckmann")),
    Material("nickel", "metal", "nickel, GGX alpha 0.1", _conductor("Ni_palik", 0.1)),
    Material("aluminium", "metal", "rough aluminium, Beckmann alpha 0.3",
             _conductor("Al", 0.3, "beckmann")),
    Material("blue-acrylic", "plastic", "glossy blue acrylic, alpha 0.03",
             _plastic((0.05, 0.12, 0.6), 0.03)),
    Material("white-acrylic", "plastic", "glossy white acrylic, alpha 0.03",
             _plastic((0.8, 0.8, 0.8), 0.03)),
    Material("red-plastic", "plastic", "semi-gloss red plastic, alpha 0.15",
             _plastic((0.6, 0.05, 0.04), 0.15)),
    Material("green-plastic", "plastic", "satin green plastic, alpha 0.3",
             _plastic((0.06, 0.4, 0.08), 0.3)),
    Material("gold-metallic-paint", "paint",
             "gold metallic paint: principled metal (roughness 0.4) under a clear coat",
             _principled_paint((0.9, 0.6, 0.2), 0.4)),
    Material("blue-metallic-paint", "paint",
             "blue metallic paint: blend of a blue metal lobe (alpha 0.3) and a clear coat "
             "(alpha 0.02, weight 0.15)",
             _coated_metal((0.15, 0.25, 0.8), 0.3, 0.15)),
    Material("red-fabric", "fabric", "red fabric: principled, roughness 0.9, full sheen",
             _fabric((0.6, 0.06, 0.05))),
    Material("white-fabric", "fabric", "white fabric: principled, roughness 0.9, full sheen",
             _fabric((0.75, 0.75, 0.72))),
    Material("white-diffuse", "diffuse", "ideal Lambertian, reflectance 0.8",
             {"type": "diffuse", "reflectance": _rgb(0.8, 0.8, 0.8)}),
    Material("black-obsidian", "black", "near-black glass-like: base 0.01 under a sharp coat",
             _plastic((0.01, 0.01, 0.01), 0.01)),
)  # fmt: skip

CATALOG: Mapping[str, Material] = MappingProxyType(
    {m.name: Material(m.name, m.family, m.description, _freeze(m.bsdf)) for m in _MATERIALS}
)
"""Name -> stand-in material, in listing order."""


def get_material(name: str) -> Material:
    """The catalog material called `name`; `UnknownNameError` listing the names."""
    try:
        return CATALOG[name]
    except (KeyError, TypeError):
        raise UnknownNameError(f"unknown material {name!r} (known: {', '.join(CATALOG)})") from None
