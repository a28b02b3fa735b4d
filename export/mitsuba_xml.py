"""Mitsuba 3 BSDF elements a user pastes into a scene file.

The toolkit's plugin ``brdf_<model>`` (``-`` -> ``_``; registered by
``scenes.register_plugins()``) with its parameters as the plugin takes them (``rgb`` for RGB
parameters, ``float`` for scalars), or a built-in Mitsuba BSDF where one is exact: Lambert is
``diffuse`` with ``reflectance`` = kd (for kd <= 1, which ``diffuse`` requires to stay
energy conserving; kd > 1 falls back to the plugin).
"""

from __future__ import annotations

from collections.abc import Mapping
from xml.sax.saxutils import quoteattr

import numpy as np

from brdf import get_model


def plugin_name(model_name: str) -> str:
    """``brdf_<model>`` with ``-`` replaced by ``_``."""
    return "brdf_" + get_model(model_name).name.replace("-", "_")


def _value(values) -> str:
    return ", ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def bsdf_xml(model_name: str, params: Mapping[str, object], *, bsdf_id: str = "") -> str:
    """A ``<bsdf>`` element (Mitsuba 3 XML, version 3.0.0 scene syntax)."""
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


def write_mitsuba(record: Mapping, out_dir, stem: str) -> list:
    """Write ``<stem>.xml``."""
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    path = Path(out_dir) / f"{stem}.xml"
    comment = (
        f"<!-- {stem}: paste into a Mitsuba 3 scene; brdf_* plugins need "
        "scenes.register_plugins() -->\n"
    )
    write_text_atomic(path, comment + bsdf_xml(record["model"], record["params"], bsdf_id=stem))
    return [path]
