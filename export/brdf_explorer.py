"""Disney BRDF Explorer ``.brdf`` files (wdas/brdf ``src/brdfs/*.brdf`` syntax).

``analytic``, a ``::begin parameters`` block (``color name r g b`` for RGB parameters, ``float
name min max default`` for scalars; defaults are the fitted values, they become uniforms) and
a ``::begin shader`` block with ``vec3 BRDF(vec3 L, vec3 V, vec3 N, vec3 X, vec3 Y)`` that maps
L and V into the local frame (X, Y, N) and returns the same ``brdf()`` as the GLSL export.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from brdf import get_model

from .shader_source import PRELUDE, brdf_body, format_float

_SLIDER_SPAN = 10.0  # an unbounded slider ends at this multiple of the fitted value


def _slider(lower: float, upper: float, value: float) -> tuple[float, float]:
    hi = upper if math.isfinite(upper) else max(1.0, value * _SLIDER_SPAN)
    hi = min(hi, max(value * _SLIDER_SPAN, 1.0)) if hi > 1.0 else hi
    return lower, max(hi, value)


def brdf_explorer_source(model_name: str, params: Mapping[str, object], *, title: str = "") -> str:
    """The text of a ``.brdf`` file for the fitted model."""
    model = get_model(model_name)
    checked = model.validate(params)
    lines = [
        "analytic",
        "",
        f"# {title or model.name}: {model.formula}",
        "# exported by brdf-fit; defaults are the fitted values",
        "",
        "::begin parameters",
    ]
    for p in model.parameters:
        value = checked[p.name]
        if p.colour:
            lines.append(f"color {p.name} {' '.join(format_float(v) for v in value)}")
        else:
            lo, hi = _slider(p.lower, p.upper, float(value))
            lines.append(
                f"float {p.name} {format_float(lo)} {format_float(hi)} {format_float(value)}"
            )
    lines += ["::end parameters", "", "::begin shader", ""]
    body = brdf_body(model_name, {p.name: p.name for p in model.parameters})
    shader = (
        f"{PRELUDE}\nvec3 brdf(vec3 wi, vec3 wo) {{\n{body}}}\n\n"
        "vec3 BRDF(vec3 L, vec3 V, vec3 N, vec3 X, vec3 Y)\n{\n"
        "    vec3 wi = vec3(dot(L, X), dot(L, Y), dot(L, N));\n"
        "    vec3 wo = vec3(dot(V, X), dot(V, Y), dot(V, N));\n"
        "    return brdf(wi, wo);\n}\n"
    )
    return "\n".join(lines) + "\n" + shader + "\n::end shader\n"


def shader_block(text: str) -> str:
    """The GLSL between ``::begin shader`` and ``::end shader`` of a ``.brdf`` text."""
    start = text.index("::begin shader") + len("::begin shader")
    return text[start : text.index("::end shader")]


def uniform_declarations(model_name: str) -> str:
    """The uniforms BRDF Explorer declares for the parameters (for compiling the block alone)."""
    model = get_model(model_name)
    return "".join(
        f"uniform {'vec3' if p.colour else 'float'} {p.name};\n" for p in model.parameters
    )


def write_brdf_explorer(record: Mapping, out_dir, stem: str) -> list:
    """Write ``<stem>.brdf``, the record's analytic BRDF Explorer file (`brdf_explorer_source`).

    **Arguments:**

    - `record`: the params.json record to write (its ``model`` and ``params``).
    - `out_dir`: where to write; the folder exists.
    - `stem`: the file's name without its suffix.

    **Returns:**

    ``[path]``, the file written.
    """
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    path = Path(out_dir) / f"{stem}.brdf"
    write_text_atomic(path, brdf_explorer_source(record["model"], record["params"], title=stem))
    return [path]
