"""Mitsuba 3 XML of spatially varying fits: BSDF elements whose parameters are bitmap textures.

- `textured_plugin_xml`: the toolkit's textured plugin ``brdf_sv_<model>`` (registered by
  ``scenes.svbrdf.register_svbrdf_plugins()``), one ``bitmap`` per parameter;
- `textured_builtin_xml`: the closest built-in BSDF that stock Mitsuba loads: ``diffuse``
  for `lambert` (reflectance = the kd map), ``principled`` for `gltf` (base_color, metallic
  and roughness maps; specular 0.5, i.e. F0 0.04) and for `gltf-clearcoat` without its coat
  (``principled``'s coat is not KHR_materials_clearcoat's); None for the other models.

Every bitmap is linear (``raw``), looked up at the nearest texel (``filter_type`` nearest:
a fitted texel is constant over its square) with ``wrap_mode`` clamp; row 0 of every map is
v = 0, as in Mitsuba's ``bitmap``. A normal map wraps the element in Mitsuba's
``normalmap`` (tangent space, 0.5 + 0.5 n, OpenGL convention) with its shadowing term and
normal flipping off, as the fits assume. Paths are written as given (relative paths resolve
beside the scene file).
"""

from __future__ import annotations

from collections.abc import Mapping
from xml.sax.saxutils import quoteattr

from brdf import get_model

BUILTIN = {"lambert": "diffuse", "gltf": "principled", "gltf-clearcoat": "principled"}
"""Registry model -> the built-in Mitsuba BSDF of `textured_builtin_xml`."""


def textured_plugin_name(model_name: str) -> str:
    """``brdf_sv_<model>`` (``-`` -> ``_``)."""
    return "brdf_sv_" + get_model(model_name).name.replace("-", "_")


def bitmap_xml(name: str, path: str, pad: str) -> str:
    """A ``<texture type="bitmap">`` element: linear, nearest texel, clamped."""
    return (
        f'{pad}<texture type="bitmap" name={quoteattr(name)}>\n'
        f'{pad}    <string name="filename" value={quoteattr(str(path))}/>\n'
        f'{pad}    <boolean name="raw" value="true"/>\n'
        f'{pad}    <string name="filter_type" value="nearest"/>\n'
        f'{pad}    <string name="wrap_mode" value="clamp"/>\n'
        f"{pad}</texture>\n"
    )


def _wrap(inner: str, normal, bsdf_id: str, pad: str) -> str:
    ident = f" id={quoteattr(bsdf_id)}" if bsdf_id else ""
    if normal is None:
        return inner.replace("<bsdf ", f"<bsdf{ident} ", 1) if ident else inner
    return (
        f'{pad}<bsdf type="normalmap"{ident}>\n'
        + bitmap_xml("normalmap", normal, pad + "    ")
        + f'{pad}    <boolean name="use_shadowing_function" value="false"/>\n'
        + f'{pad}    <boolean name="flip_invalid_normals" value="false"/>\n'
        + inner
        + f"{pad}</bsdf>\n"
    )


def textured_plugin_xml(
    model_name: str,
    maps: Mapping[str, str],
    normal: str | None = None,
    *,
    bsdf_id: str = "",
    indent: int = 0,
) -> str:
    """The ``<bsdf>`` of the textured plugin: `maps` parameter name -> bitmap file (every
    parameter of the model), `normal` the encoded normal map's file or None."""
    model = get_model(model_name)
    pad = " " * indent
    inner_pad = pad + ("    " if normal is not None else "")
    lines = [f'{inner_pad}<bsdf type="{textured_plugin_name(model.name)}">\n']
    for p in model.parameters:
        lines.append(bitmap_xml(p.name, maps[p.name], inner_pad + "    "))
    lines.append(f"{inner_pad}</bsdf>\n")
    return _wrap("".join(lines), normal, bsdf_id, pad)


def textured_builtin_xml(
    model_name: str,
    maps: Mapping[str, str],
    normal: str | None = None,
    *,
    bsdf_id: str = "",
    indent: int = 0,
) -> str | None:
    """The closest built-in ``<bsdf>`` with the same bitmaps (see the module docstring), or
    None when the model has none."""
    model = get_model(model_name)
    if model.name not in BUILTIN:
        return None
    pad = " " * indent
    inner_pad = pad + ("    " if normal is not None else "")
    body = inner_pad + "    "
    if model.name == "lambert":
        lines = [f'{inner_pad}<bsdf type="diffuse">\n', bitmap_xml("reflectance", maps["kd"], body)]
    else:
        lines = [f'{inner_pad}<bsdf type="principled">\n']
        lines += [
            bitmap_xml(name, maps[name], body) for name in ("base_color", "metallic", "roughness")
        ]
        lines.append(f'{body}<float name="specular" value="0.5"/>\n')
    lines.append(f"{inner_pad}</bsdf>\n")
    return _wrap("".join(lines), normal, bsdf_id, pad)


def builtin_note(model_name: str) -> str:
    """What the built-in element of `model_name` leaves out (one line)."""
    name = get_model(model_name).name
    notes = {
        "lambert": "exact for kd <= 1",
        "gltf": "Burley's diffuse weighted by 1 - metallic and the exact dielectric Fresnel "
        "instead of glTF's (1 - F) base / pi and Schlick's",
        "gltf-clearcoat": "as gltf, and without the clear coat (principled's coat is GTR1, "
        "not KHR_materials_clearcoat's GGX)",
    }
    return notes.get(name, f"none: stock Mitsuba has no textured counterpart of {name}")


def textured_file_text(
    model_name: str, maps: Mapping[str, str], normal: str | None, stem: str
) -> str:
    """A file of the textured plugin element (active) and the closest built-in one (inside a
    comment, same id: uncomment it and delete the plugin element for stock Mitsuba)."""
    model = get_model(model_name)
    plugin = textured_plugin_xml(model.name, maps, normal, bsdf_id=stem)
    builtin = textured_builtin_xml(model.name, maps, normal, bsdf_id=stem)
    head = (
        f"<!-- {stem.replace('--', '- -')}: spatially varying {model.name} fit, bitmap maps "
        "(linear, nearest texel, row 0 at v = 0), paths relative to this file.\n"
        f"     Active: the toolkit's {textured_plugin_name(model.name)} (call "
        "scenes.svbrdf.register_svbrdf_plugins() first).\n"
    )
    if builtin is None:
        return head + f"     Built-in: {builtin_note(model.name)}. -->\n" + plugin
    name = BUILTIN[model.name]
    return (
        head
        + f"     For stock Mitsuba: the closest built-in BSDF, {name}, is commented out below with "
        f"the same id ({builtin_note(model.name)}). -->\n"
        + plugin
        + f"<!-- built-in {name}:\n{builtin.replace('--', '-&#45;')}-->\n"
    )


def write_textured_mitsuba(
    out_dir, stem: str, model_name: str, maps: Mapping[str, str], normal: str | None = None
) -> list:
    """Write ``<stem>.xml`` (`textured_file_text`) into `out_dir`, which exists; ``[path]``."""
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    path = Path(out_dir) / f"{stem}.xml"
    write_text_atomic(path, textured_file_text(model_name, maps, normal, stem))
    return [path]
