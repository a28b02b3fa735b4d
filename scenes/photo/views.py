"""Scenes of photographs with a chosen BSDF on the object, for renders and for fits by rendering.

`load_with_bsdf` loads a built-in scene (`scenes.scene_defs`, at a given film size) or a
Mitsuba .xml file with a BSDF dict on the object to fit and the ``prb`` integrator (its
``max_depth`` bounces: interreflection, area and environment lights as they are). For a file,
the XML is rewritten in memory: the object's ``<bsdf>``/``<ref>`` children are replaced by
the dict (written as XML: numbers, booleans, strings, RGB triples, nested plugins; a model
plugin's triples as ``<vector>``, a built-in's as ``<rgb>``), the integrator is replaced, and
relative ``filename`` paths are made absolute (resolved beside the file). `render_view`
renders such a scene, e.g. a fit in a scene that was not used for fitting.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError

from ..mitsuba.loader import load_mitsuba
from ..mitsuba.plugins import register_plugins


def integrator_dict(max_depth: int) -> dict:
    return {"type": "prb", "max_depth": int(max_depth), "hide_emitters": True}


def load_with_bsdf(
    scene: str | os.PathLike,
    bsdf: Mapping,
    film: tuple[int, int],
    *,
    object_id: str | None = None,
    max_depth: int = 3,
):
    """A loaded Mitsuba scene: `scene` (built-in name or .xml file) with `bsdf` on its object
    and the prb integrator. A built-in scene gets the film `film`; an .xml file keeps its own
    film (`DataFormatError` when it differs from `film`)."""
    from ..scene_defs import SCENES

    mi = load_mitsuba()
    register_plugins()
    text = os.fspath(scene)
    if text in SCENES:
        built = SCENES[text].build(dict(bsdf), tuple(film), 1)
        built["integrator"] = integrator_dict(max_depth)
        return mi.load_dict(built)
    path = Path(text)
    if path.suffix.lower() != ".xml" or not path.is_file():
        raise DataFormatError(f"{path}: no such scene (a built-in name or a Mitsuba .xml file)")
    loaded = mi.load_string(_xml_with_bsdf(path, bsdf, object_id, integrator_dict(max_depth)))
    size = tuple(int(v) for v in loaded.sensors()[0].film().crop_size())
    if size != tuple(film):
        raise DataFormatError(
            f"film of {path} is {size[0]}x{size[1]}, expected {film[0]}x{film[1]}"
        )
    return loaded


def _xml_with_bsdf(path: Path, bsdf: Mapping, object_id: str | None, integrator: dict) -> str:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise DataFormatError(f"{path}: not a readable Mitsuba scene ({exc})") from None
    shapes = root.findall("shape")
    chosen = [s for s in shapes if s.get("id") == object_id] if object_id else shapes
    if len(chosen) != 1:
        ids = ", ".join(str(s.get("id")) for s in shapes)
        what = f"no shape with id {object_id!r}" if object_id else f"{len(shapes)} shapes"
        raise InvalidParameterError(f"{path}: {what}; name the object to fit (ids: {ids})")
    for child in list(chosen[0]):
        if child.tag in ("bsdf", "ref"):
            chosen[0].remove(child)
    chosen[0].append(_element("bsdf", None, bsdf))
    for old in root.findall("integrator"):
        root.remove(old)
    root.insert(0, _element("integrator", None, integrator))
    for item in root.iter("string"):  # meshes and textures: paths relative to the file
        if item.get("name") == "filename" and not Path(item.get("value", "")).is_absolute():
            item.set("value", str((path.parent / item.get("value", "")).resolve()))
    return ET.tostring(root, encoding="unicode")


def _element(tag: str, name: str | None, spec: Mapping) -> ET.Element:
    """An XML element of a Mitsuba plugin dict (numbers, booleans, strings, RGB triples and
    nested plugins; a model plugin's triples as <vector>, a built-in's as <rgb>)."""
    node = ET.Element(tag, {"type": str(spec["type"])})
    if name:
        node.set("name", name)
    triple = "vector" if str(spec["type"]).startswith("brdf_") else "rgb"
    for key, value in spec.items():
        if key == "type":
            continue
        if isinstance(value, bool):
            ET.SubElement(node, "boolean", name=key, value=str(value).lower())
        elif isinstance(value, int):
            ET.SubElement(node, "integer", name=key, value=str(value))
        elif isinstance(value, float):
            ET.SubElement(node, "float", name=key, value=repr(value))
        elif isinstance(value, str):
            ET.SubElement(node, "string", name=key, value=value)
        elif isinstance(value, list | tuple) and len(value) == 3:
            x, y, z = (repr(float(v)) for v in value)
            attrs = {"x": x, "y": y, "z": z} if triple == "vector" else {"value": f"{x}, {y}, {z}"}
            ET.SubElement(node, triple, name=key, **attrs)
        elif isinstance(value, Mapping) and value.get("type") == "rgb":
            r, g, b = (repr(float(v)) for v in value["value"])
            ET.SubElement(node, "rgb", name=key, value=f"{r}, {g}, {b}")
        elif isinstance(value, Mapping) and "type" in value:
            node.append(_element("bsdf" if key.startswith("bsdf") else "texture", key, value))
        else:
            raise InvalidParameterError(
                f"BSDF entry {key!r} cannot be written into a scene file (render tabulated "
                "materials in a built-in scene)"
            )
    return node


def render_view(
    scene: str | os.PathLike,
    bsdf: Mapping,
    film: tuple[int, int],
    *,
    spp: int = 64,
    seed: int = 0,
    object_id: str | None = None,
    max_depth: int = 3,
) -> np.ndarray:
    """(H, W, 3) float32 linear render of `bsdf` on the object of `scene` (prb integrator)."""
    mi = load_mitsuba()
    loaded = load_with_bsdf(scene, bsdf, film, object_id=object_id, max_depth=max_depth)
    return np.array(mi.render(loaded, spp=int(spp), seed=int(seed)), dtype=np.float32)[..., :3]


__all__ = ["integrator_dict", "load_with_bsdf", "render_view"]
