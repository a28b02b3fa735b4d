"""GLSL exports: the ``brdf()`` include and complete 330-core programs that light a mesh.

``brdf_include`` defines ``vec3 brdf(vec3 wi, vec3 wo)`` (local frame, z = normal, f_r in 1/sr
without the cosine) with the fitted parameters as ``const`` values: no ``#version``, no
``main``. ``program_sources`` returns a vertex + fragment shader pair:

- ``pixel`` (default): the fragment shader lights each pixel with the interpolated normal;
- ``gouraud``: the vertex shader lights each vertex and the colour is interpolated;
- ``flat``: the vertex shader lights each vertex and the colour of the triangle's provoking
  vertex (its last) fills the triangle (``flat`` qualifier), as ``glShadeModel(GL_FLAT)``.

Radiometry is Mitsuba's: point lights I / d^2, directional lights give irradiance E, spot
lights I falloff / d^2 with Mitsuba's falloff (1 inside the beam width, linear in angle to 0
at the cutoff), a constant environment of radiance L gives L a(wo) with a(wo) the directional
albedo, tabulated at export time over cos(theta_o). World units; uniforms are listed in
`UNIFORMS`. With ``es=True`` the same program is GLSL ES 3.00 (WebGL 2): only the first lines
differ (``#version 300 es`` and ``precision highp float; precision highp int;``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from brdf import get_model

from .albedo import albedo_table
from .shader_source import PRELUDE, brdf_body, const_name, format_float
from .shadings import check_shading

MAX_LIGHTS = 4
"""Lights of each kind a program takes (uniform array length)."""

UNIFORMS = """\
uniform mat4 u_model;              // object -> world
uniform mat3 u_normal_matrix;      // inverse transpose of u_model's upper 3x3
uniform mat4 u_view_projection;    // world -> clip
uniform vec3 u_camera_position;    // world
uniform vec3 u_ambient_radiance;   // constant environment radiance, RGB
uniform int u_point_count;
uniform vec3 u_point_position[BRDF_MAX_LIGHTS];
uniform vec3 u_point_intensity[BRDF_MAX_LIGHTS];        // W/sr
uniform int u_directional_count;
uniform vec3 u_directional_direction[BRDF_MAX_LIGHTS];  // direction the light travels
uniform vec3 u_directional_irradiance[BRDF_MAX_LIGHTS]; // W/m^2
uniform int u_spot_count;
uniform vec3 u_spot_position[BRDF_MAX_LIGHTS];
uniform vec3 u_spot_axis[BRDF_MAX_LIGHTS];              // unit, the direction it points
uniform vec3 u_spot_intensity[BRDF_MAX_LIGHTS];         // W/sr on the axis
uniform vec2 u_spot_cones[BRDF_MAX_LIGHTS];             // (beam width, cutoff), radians
"""

PHYSICAL_SHADE = """\
vec3 brdf_ambient_albedo(float cos_o) {
    float x = clamp(cos_o, 0.0, 1.0) * float(BRDF_ALBEDO_SIZE - 1);
    int i = min(int(floor(x)), BRDF_ALBEDO_SIZE - 2);
    return mix(BRDF_ALBEDO[i], BRDF_ALBEDO[i + 1], x - float(i));
}

float spot_falloff(vec3 light_to_point, vec3 axis, vec2 cones) {
    float cos_theta = dot(normalize(light_to_point), axis);
    float inside = cos_theta >= cos(cones.x)
        ? 1.0 : (cones.y - acos(clamp(cos_theta, -1.0, 1.0))) / (cones.y - cones.x);
    return cos_theta > cos(cones.y) ? inside : 0.0;
}

// Outgoing radiance at world point p with unit normal n, towards the camera.
vec3 shade(vec3 p, vec3 n) {
    vec3 t = normalize(cross(abs(n.z) < 0.999 ? vec3(0.0, 0.0, 1.0) : vec3(1.0, 0.0, 0.0), n));
    vec3 b = cross(n, t);
    vec3 v = normalize(u_camera_position - p);
    vec3 wo = vec3(dot(v, t), dot(v, b), dot(v, n));
    vec3 color = wo.z > 0.0 ? u_ambient_radiance * brdf_ambient_albedo(wo.z) : vec3(0.0);
    for (int i = 0; i < u_point_count; ++i) {
        vec3 l = u_point_position[i] - p;
        float d2 = dot(l, l);
        l *= inversesqrt(d2);
        vec3 wi = vec3(dot(l, t), dot(l, b), dot(l, n));
        color += brdf(wi, wo) * u_point_intensity[i] * (max(wi.z, 0.0) / d2);
    }
    for (int i = 0; i < u_directional_count; ++i) {
        vec3 l = -normalize(u_directional_direction[i]);
        vec3 wi = vec3(dot(l, t), dot(l, b), dot(l, n));
        color += brdf(wi, wo) * u_directional_irradiance[i] * max(wi.z, 0.0);
    }
    for (int i = 0; i < u_spot_count; ++i) {
        vec3 l = u_spot_position[i] - p;
        float d2 = dot(l, l);
        float falloff = spot_falloff(-l, u_spot_axis[i], u_spot_cones[i]);
        l *= inversesqrt(d2);
        vec3 wi = vec3(dot(l, t), dot(l, b), dot(l, n));
        color += brdf(wi, wo) * u_spot_intensity[i] * (falloff * max(wi.z, 0.0) / d2);
    }
    return color;
}
"""

_VERTEX_MAIN = {
    "pixel": """\
in vec3 a_position;
in vec3 a_normal;
out vec3 v_position;
out vec3 v_normal;

void main() {
    vec4 world = u_model * vec4(a_position, 1.0);
    v_position = world.xyz;
    v_normal = u_normal_matrix * a_normal;
    gl_Position = u_view_projection * world;
}
""",
    "gouraud": """\
in vec3 a_position;
in vec3 a_normal;
out vec3 v_color;

void main() {
    vec4 world = u_model * vec4(a_position, 1.0);
    v_color = shade(world.xyz, normalize(u_normal_matrix * a_normal));
    gl_Position = u_view_projection * world;
}
""",
}
_VERTEX_MAIN["flat"] = _VERTEX_MAIN["gouraud"].replace("out vec3 v_color", "flat out vec3 v_color")

_FRAGMENT_MAIN = {
    "pixel": """\
in vec3 v_position;
in vec3 v_normal;
out vec4 frag_color;

void main() {
    frag_color = vec4(shade(v_position, normalize(v_normal)), 1.0);
}
""",
    "gouraud": """\
in vec3 v_color;
out vec4 frag_color;

void main() {
    frag_color = vec4(v_color, 1.0);
}
""",
}
_FRAGMENT_MAIN["flat"] = _FRAGMENT_MAIN["gouraud"].replace(
    "in vec3 v_color", "flat in vec3 v_color"
)


def pixel_vertex_main() -> str:
    """The vertex stage of per-pixel programs: world position and normal as varyings
    (``v_position``, ``v_normal``), after `UNIFORMS`."""
    return _VERTEX_MAIN["pixel"]


def version_header(es: bool = False) -> str:
    """``#version 330 core``, or the GLSL ES 3.00 header with its precision statements."""
    if es:
        return "#version 300 es\nprecision highp float;\nprecision highp int;\n"
    return "#version 330 core\n"


def _vec3(values) -> str:
    return f"vec3({', '.join(format_float(v) for v in values)})"


def parameter_constants(model_name: str, params: Mapping[str, object]) -> str:
    """``const`` declarations of the fitted parameters (``BRDF_KD``, ``BRDF_EXPONENT``...)."""
    model = get_model(model_name)
    checked = model.validate(params)
    lines = []
    for p in model.parameters:
        value = checked[p.name]
        if p.colour:
            lines.append(f"const vec3 {const_name(p.name)} = {_vec3(value)};")
        else:
            lines.append(f"const float {const_name(p.name)} = {format_float(value)};")
    return "\n".join(lines) + "\n"


def brdf_function(model_name: str) -> str:
    """``vec3 brdf(vec3 wi, vec3 wo)`` reading the parameter constants (helpers included)."""
    names = {p.name: const_name(p.name) for p in get_model(model_name).parameters}
    body = brdf_body(model_name, names)
    return f"{PRELUDE}\nvec3 brdf(vec3 wi, vec3 wo) {{\n{body}}}\n"


def brdf_include(model_name: str, params: Mapping[str, object], *, title: str = "") -> str:
    """The ``<material>.<model>.brdf.glsl`` include: constants + ``brdf()``; no version line."""
    model = get_model(model_name)
    head = (
        f"// {title or model.name}: {model.formula}\n"
        "// brdf(wi, wo): local frame (z = normal), wi towards the light, wo towards the viewer,\n"
        "// both unit; returns f_r in 1/sr without the cosine, 0 at or below the horizon.\n"
    )
    return head + parameter_constants(model_name, params) + "\n" + brdf_function(model_name)


def albedo_constants(table: np.ndarray) -> str:
    """``BRDF_ALBEDO``: the directional albedo table over cos(theta_o) in [0, 1]."""
    rows = ",\n    ".join(_vec3(row) for row in np.asarray(table))
    return (
        f"const int BRDF_ALBEDO_SIZE = {len(table)};\n"
        f"const vec3 BRDF_ALBEDO[{len(table)}] = vec3[](\n    {rows});\n"
    )


def assemble_program(shade_source: str, shading: str, *, es: bool = False) -> tuple[str, str]:
    """(vertex, fragment) sources around `shade_source`, which defines ``vec3 shade(p, n)``.

    The stage that lights (fragment for ``pixel``, vertex otherwise) gets the lighting code.
    """
    check_shading(shading)
    common = version_header(es) + f"#define BRDF_MAX_LIGHTS {MAX_LIGHTS}\n" + UNIFORMS + "\n"
    lit = common + shade_source + "\n"
    if shading == "pixel":
        return common + _VERTEX_MAIN["pixel"], lit + _FRAGMENT_MAIN["pixel"]
    return lit + _VERTEX_MAIN[shading], version_header(es) + _FRAGMENT_MAIN[shading]


def physical_shade_source(
    model_name: str, params: Mapping[str, object], albedo: np.ndarray | None = None
) -> str:
    """The ``shade()`` of the fitted model under Mitsuba's light radiometry (GLSL)."""
    table = albedo_table(model_name, params) if albedo is None else albedo
    return (
        parameter_constants(model_name, params)
        + albedo_constants(table)
        + "\n"
        + brdf_function(model_name)
        + "\n"
        + PHYSICAL_SHADE
    )


def program_sources(
    model_name: str,
    params: Mapping[str, object],
    *,
    shading: str = "pixel",
    es: bool = False,
    albedo: np.ndarray | None = None,
) -> tuple[str, str]:
    """(vertex, fragment) GLSL 330 core (or ES 3.00) of the fitted model lighting a mesh."""
    return assemble_program(physical_shade_source(model_name, params, albedo), shading, es=es)


def write_glsl(record: Mapping, out_dir, stem: str) -> list:
    """Write one record's GLSL files: the ``<stem>.brdf.glsl`` include, and the 330-core
    programs ``<stem>.vert``/``.frag`` (per pixel) and ``<stem>.gouraud.vert``/``.frag``.

    **Arguments:**

    - `record`: a params.json record (``model``, ``params``).
    - `out_dir`: the existing folder to write into.
    - `stem`: the files' common name, ``<material>.<model>``.

    **Returns:**

    The five paths written.
    """
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    model, params = record["model"], record["params"]
    out = Path(out_dir)
    table = albedo_table(model, params)
    files = {f"{stem}.brdf.glsl": brdf_include(model, params, title=stem)}
    for shading, infix in (("pixel", ""), ("gouraud", ".gouraud")):
        vert, frag = program_sources(model, params, shading=shading, albedo=table)
        files[f"{stem}{infix}.vert"] = vert
        files[f"{stem}{infix}.frag"] = frag
    for name, text in files.items():
        write_text_atomic(out / name, text)
    return [out / name for name in files]
