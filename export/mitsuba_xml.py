"""Mitsuba 3 BSDF elements a user pastes into a scene file.

The exact element is the toolkit's plugin ``brdf_<model>`` (``-`` -> ``_``; registered by
``scenes.register_plugins()``) with its parameters as the plugin takes them (``rgb`` for RGB
parameters, ``float`` for scalars), or a built-in Mitsuba BSDF where one is exact: Lambert is
``diffuse`` with ``reflectance`` = kd (for kd <= 1, which ``diffuse`` requires to stay
energy conserving; kd > 1 falls back to the plugin).

The closest built-in Mitsuba BSDF of ggx, ggx-f82, gltf, gltf-clearcoat and ggx-two-lobe records
(`export.mitsuba_builtin`) goes beside it.

**The file** (`write_mitsuba`): a comment saying what is what; the exact element, active, with
``id`` = the stem; then the built-in element **inside a comment**, with the same ``id``, to
swap in (uncomment it and delete the plugin element) where the toolkit's plugins are not
registered. Both cannot be active at once: stock Mitsuba refuses a scene naming an unknown
plugin. The comment records the measured substitution error when the caller measured it
(`MeasuredSubstitution`, as ``brdf-fit export --format mitsuba`` does), and says "not
measured" otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from brdf import InvalidParameterError, get_model

from .mitsuba_builtin import builtin_candidates


def plugin_name(model_name: str) -> str:
    """``brdf_<model>`` with ``-`` replaced by ``_``."""
    return "brdf_" + get_model(model_name).name.replace("-", "_")


def _value(values) -> str:
    return ", ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def bsdf_xml(model_name: str, params: Mapping[str, object], *, bsdf_id: str = "") -> str:
    """The exact ``<bsdf>`` element (Mitsuba 3 XML, version 3.0.0 scene syntax)."""
    model = get_model(model_name)
    checked = model.validate(params)
    ident = f" id={quoteattr(bsdf_id)}" if bsdf_id else ""
    if model.name == "lambert" and np.all(checked["kd"] <= 1.0):
        return (
            f'<bsdf type="diffuse"{ident}>\n'
            f'    <rgb name="reflectance" value="{_value(checked["kd"])}"/>\n'
            "</bsdf>\n"
        )
    lines = [f'<bsdf type="{plugin_name(model.name)}"{ident}>']
    for p in model.parameters:
        tag = "rgb" if p.colour else "float"
        lines.append(f'    <{tag} name="{p.name}" value="{_value(checked[p.name])}"/>')
    return "\n".join(lines) + "\n</bsdf>\n"


# --- Dict -> XML -----------------------------------------------------------------------------


def dict_xml(bsdf: Mapping, *, bsdf_id: str = "", indent: int = 0, name: str = "") -> str:
    """The ``<bsdf>`` element of a Mitsuba BSDF dict (the subset the candidates use: nested
    BSDFs, ``rgb`` dicts, floats, bools and strings)."""
    pad = " " * indent
    attrs = f' type="{bsdf["type"]}"'
    attrs += f" name={quoteattr(name)}" if name else ""
    attrs += f" id={quoteattr(bsdf_id)}" if bsdf_id else ""
    lines = [f"{pad}<bsdf{attrs}>"]
    for key, value in bsdf.items():
        if key == "type":
            continue
        inner = pad + "    "
        if isinstance(value, Mapping) and value.get("type") == "rgb":
            lines.append(f'{inner}<rgb name="{key}" value="{_value(value["value"])}"/>')
        elif isinstance(value, Mapping) and value.get("type") == "srgb":
            lines += [
                f'{inner}<texture type="srgb" name="{key}">',
                f'{inner}    <rgb name="color" value="{_value(value["color"])}"/>',
                f'{inner}    <boolean name="unbounded" value="{str(value["unbounded"]).lower()}"/>',
                f"{inner}</texture>",
            ]
        elif isinstance(value, Mapping):
            lines.append(dict_xml(value, indent=indent + 4, name=key).rstrip("\n"))
        elif isinstance(value, bool):
            lines.append(f'{inner}<boolean name="{key}" value="{str(value).lower()}"/>')
        elif isinstance(value, str):
            lines.append(f"{inner}<string name={quoteattr(key)} value={quoteattr(value)}/>")
        else:
            lines.append(f'{inner}<float name="{key}" value="{float(value):.9g}"/>')
    return "\n".join(lines) + f"\n{pad}</bsdf>\n"


# --- The file --------------------------------------------------------------------------------


def _comment_safe(text: str) -> str:
    """`text` without ``--``, which an XML comment may not contain."""
    while "--" in text:
        text = text.replace("--", "- -")
    return text


@dataclass(frozen=True)
class MeasuredSubstitution:
    """What `scenes.mitsuba.substitution` measured, for the file's comment: the chosen candidate's
    label, one (scene, relative L2, PSNR in dB or None for inf) per scene, and the render
    settings in words (e.g. ``64x64, 16 spp, seed 0``)."""

    label: str
    errors: tuple[tuple[str, float, float | None], ...]
    settings: str


def _measured_text(m: MeasuredSubstitution) -> str:
    parts = []
    for scene, rel, psnr in m.errors:
        p = "inf" if psnr is None else f"{psnr:.1f}"
        parts.append(f"{scene}: rel. L2 {rel:.4f}, PSNR {p} dB")
    return "; ".join(parts) + f" ({m.settings}, built-in vs plugin)"


def mitsuba_file_text(
    model_name: str,
    params: Mapping[str, object],
    stem: str,
    *,
    measured: MeasuredSubstitution | None = None,
) -> str:
    """The text `write_mitsuba` writes (see the module docstring for the layout)."""
    exact = bsdf_xml(model_name, params, bsdf_id=stem)
    candidates, reason = builtin_candidates(model_name, params)
    head = f"<!-- {_comment_safe(stem)}: paste into a Mitsuba 3 scene"
    if not candidates and not reason:
        note = "; brdf_* plugins need scenes.register_plugins()" if "brdf_" in exact else ""
        return f"{head}{note} -->\n{exact}"
    plugin = plugin_name(model_name)
    if not candidates:
        return (
            f"{head}. Exact: the toolkit's {plugin} (call scenes.register_plugins() first).\n"
            f"     No built-in Mitsuba BSDF: {_comment_safe(reason)}. -->\n{exact}"
        )
    chosen = candidates[0]
    if measured is not None:
        by_label = {c.label: c for c in candidates}
        if measured.label not in by_label:
            raise InvalidParameterError(
                f"measured candidate {measured.label!r} is not one of {', '.join(by_label)}"
            )
        chosen = by_label[measured.label]
    error = (
        _measured_text(measured)
        if measured is not None
        else "not measured (brdf-fit export, format mitsuba, measures it; or call "
        "scenes.mitsuba.substitution.measure_substitution)"
    )
    # an id with "--" (safe_name keeps hyphens) cannot sit in a comment: its second hyphen
    # becomes the character reference &#45;, which is a hyphen again once uncommented
    builtin = dict_xml(chosen.bsdf, bsdf_id=stem).replace("--", "-&#45;")
    return (
        f"{head}.\n"
        f"     Active: the exact element, the toolkit's {plugin} (call scenes.register_plugins()"
        " first).\n"
        f"     For stock Mitsuba: the closest built-in BSDF, {chosen.name} (candidate "
        f"{chosen.label}: {chosen.mapping}),\n"
        "     is commented out below with the same id: uncomment it and delete the plugin "
        "element.\n"
        f"     Substitution error: {error}. -->\n"
        f"{exact}"
        f"<!-- built-in {chosen.name}, candidate {chosen.label}:\n{builtin}-->\n"
    )


def write_mitsuba(
    record: Mapping, out_dir, stem: str, *, measured: MeasuredSubstitution | None = None
) -> list:
    """Write ``<stem>.xml`` atomically (`mitsuba_file_text`): the exact ``brdf_<model>``
    element, and the closest built-in BSDF in a comment.

    **Arguments:**

    - `record`: a params.json record, read for ``model`` and ``params``.
    - `out_dir`: an existing folder.
    - `stem`: the file's name before ``.xml``.
    - `measured`: the substitution's in-scene error as `scenes.mitsuba.substitution`
      measured it, put in the comment (None: the file says it was not measured).

    **Returns:**

    ``[path]`` of the file.
    """
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    path = Path(out_dir) / f"{stem}.xml"
    text = mitsuba_file_text(record["model"], record["params"], stem, measured=measured)
    write_text_atomic(path, text)
    return [path]
