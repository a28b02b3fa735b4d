"""Lighting for the OpenGL rasteriser: the Direct3D 9 fixed-function pipeline in GLSL, and
the uniform values of both lighting modes (physical and d3d9) from the scene's light records.

The d3d9 program draws as the hardware does (`export.fixed_function`, the numpy reference the
tests compare it with): ``ffp_colours()`` evaluates `export.d3d9_equations` (global +
per-light ambient, diffuse and specular, Attenuation 1 / (att0 + att1 d + att2 d^2) and 0
beyond Range, the spot factor with Theta, Phi and Falloff, Emissive, LOCALVIEWER half
vectors); per vertex (``gouraud``, ``flat``) the diffuse and the specular colour (oD0, oD1)
are each saturated to [0, 1] and interpolated as two varyings (flat: the first vertex's, as
D3D9), and the fragment adds them, saturates the sum and stores it in the 8-bit sRGB back buffer;
``pixel`` evaluates the same per fragment. ``u_clamp = 0`` skips the saturations and the
rounding.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

MAX_D3D_LIGHTS = 8
_TYPES = {"D3DLIGHT_POINT": 1, "D3DLIGHT_SPOT": 2, "D3DLIGHT_DIRECTIONAL": 3}

D3D9_SHADE = f"#define D3D_MAX_LIGHTS {MAX_D3D_LIGHTS}\n" + (
    """\
uniform vec3 u_mat_diffuse;
uniform vec3 u_mat_ambient;
uniform vec3 u_mat_specular;
uniform vec3 u_mat_emissive;
uniform float u_mat_power;
uniform vec3 u_global_ambient;
uniform int u_clamp;
uniform int u_specular_enable;
uniform int u_d3d_count;
uniform int u_d3d_type[D3D_MAX_LIGHTS];           // 1 point, 2 spot, 3 directional
uniform vec3 u_d3d_diffuse[D3D_MAX_LIGHTS];
uniform vec3 u_d3d_specular[D3D_MAX_LIGHTS];
uniform vec3 u_d3d_ambient[D3D_MAX_LIGHTS];
uniform vec3 u_d3d_position[D3D_MAX_LIGHTS];
uniform vec3 u_d3d_direction[D3D_MAX_LIGHTS];
uniform vec3 u_d3d_attenuation[D3D_MAX_LIGHTS];   // att0, att1, att2
uniform vec4 u_d3d_cone[D3D_MAX_LIGHTS];          // Range, Falloff, Theta, Phi

// The two fixed-function colours at world point p with unit normal n, before saturation:
// colour (oD0: ambient + diffuse + emissive) and spec (oD1).
void ffp_colours(vec3 p, vec3 n, out vec3 colour, out vec3 spec) {
    vec3 ambient = u_global_ambient;
    vec3 diffuse = vec3(0.0);
    vec3 specular = vec3(0.0);
    vec3 v = normalize(u_camera_position - p);
    for (int i = 0; i < u_d3d_count; ++i) {
        vec3 ldir;
        float att = 1.0;
        if (u_d3d_type[i] == 3) {
            ldir = -normalize(u_d3d_direction[i]);
        } else {
            vec3 to_light = u_d3d_position[i] - p;
            float d = length(to_light);
            ldir = to_light / d;
            vec3 k = u_d3d_attenuation[i];
            att = d <= u_d3d_cone[i].x ? 1.0 / (k.x + k.y * d + k.z * d * d) : 0.0;
            if (u_d3d_type[i] == 2) {
                float rho = dot(ldir, -normalize(u_d3d_direction[i]));
                float inner = cos(0.5 * u_d3d_cone[i].z);
                float outer = cos(0.5 * u_d3d_cone[i].w);
                float base = clamp((rho - outer) / (inner - outer), 0.0, 1.0);
                att *= rho > inner ? 1.0 : (rho <= outer ? 0.0 : pow(base, u_d3d_cone[i].y));
            }
        }
        ambient += att * u_d3d_ambient[i];
        float n_l = dot(n, ldir);
        diffuse += max(n_l, 0.0) * att * u_d3d_diffuse[i];
        float n_h = dot(n, normalize(v + ldir));
        if (n_l > 0.0 && n_h > 0.0) {
            specular += pow(n_h, u_mat_power) * att * u_d3d_specular[i];
        }
    }
    colour = u_mat_ambient * ambient + u_mat_diffuse * diffuse + u_mat_emissive;
    spec = u_specular_enable != 0 ? u_mat_specular * specular : vec3(0.0);
}

vec3 ffp_saturate(vec3 c) {
    return u_clamp != 0 ? clamp(c, 0.0, 1.0) : c;
}
"""
)

FRAMEBUFFER_SOURCE = """\
uniform int u_clamp;
uniform float u_framebuffer_levels;  // 2^bits - 1 of the back buffer; 0: a float buffer

vec3 srgb_encode(vec3 x) {
    return mix(12.92 * x, 1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), x));
}

vec3 srgb_decode(vec3 c) {
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(vec3(0.04045), c));
}

// The pixel pipeline: the two colours added, saturated and stored in an sRGB back buffer
// (D3DRS_SRGBWRITEENABLE): encoded, rounded to the buffer's levels, decoded.
vec3 ffp_pixel(vec3 colour, vec3 spec) {
    vec3 c = colour + spec;
    if (u_clamp == 0) {
        return c;
    }
    c = clamp(c, 0.0, 1.0);
    if (u_framebuffer_levels <= 0.0) {
        return c;
    }
    return srgb_decode(floor(srgb_encode(c) * u_framebuffer_levels + 0.5) / u_framebuffer_levels);
}
"""

_D3D9_VERTEX = """\
in vec3 a_position;
in vec3 a_normal;
{qualifier}out vec3 v_diffuse;
{qualifier}out vec3 v_specular;

void main() {{
    vec4 world = u_model * vec4(a_position, 1.0);
    vec3 colour, spec;
    ffp_colours(world.xyz, normalize(u_normal_matrix * a_normal), colour, spec);
    v_diffuse = ffp_saturate(colour);
    v_specular = ffp_saturate(spec);
    gl_Position = u_view_projection * world;
}}
"""

_D3D9_FRAGMENT = """\
{qualifier}in vec3 v_diffuse;
{qualifier}in vec3 v_specular;
out vec4 frag_color;

void main() {{
    frag_color = vec4(ffp_pixel(v_diffuse, v_specular), 1.0);
}}
"""

_D3D9_PIXEL_FRAGMENT = """\
in vec3 v_position;
in vec3 v_normal;
out vec4 frag_color;

void main() {
    vec3 colour, spec;
    ffp_colours(v_position, normalize(v_normal), colour, spec);
    frag_color = vec4(ffp_pixel(ffp_saturate(colour), ffp_saturate(spec)), 1.0);
}
"""


def d3d9_program(shading: str) -> tuple[str, str]:
    """(vertex, fragment) GLSL 330 of the fixed-function pipeline for `shading`: ``gouraud``
    and ``flat`` light the vertices, ``pixel`` the fragments (see the module docstring)."""
    from export import check_shading
    from export.glsl import MAX_LIGHTS, UNIFORMS, version_header

    check_shading(shading)
    common = version_header() + f"#define BRDF_MAX_LIGHTS {MAX_LIGHTS}\n" + UNIFORMS + "\n"
    framebuffer = FRAMEBUFFER_SOURCE.replace("uniform int u_clamp;\n", "")
    if shading == "pixel":
        from export.glsl import pixel_vertex_main

        fragment = common + D3D9_SHADE + "\n" + framebuffer + "\n" + _D3D9_PIXEL_FRAGMENT
        return common + pixel_vertex_main(), fragment
    qualifier = "flat " if shading == "flat" else ""
    vertex = common + D3D9_SHADE + "\n" + _D3D9_VERTEX.format(qualifier=qualifier)
    fragment = version_header() + FRAMEBUFFER_SOURCE + "\n"
    return vertex, fragment + _D3D9_FRAGMENT.format(qualifier=qualifier)


def _rgb(c: Mapping) -> tuple[float, float, float]:
    return (float(c["r"]), float(c["g"]), float(c["b"]))


def _xyz(v: Mapping) -> tuple[float, float, float]:
    return (float(v["x"]), float(v["y"]), float(v["z"]))


def _padded(rows: list, length: int, width: int) -> list:
    zero = tuple(0.0 for _ in range(width)) if width > 1 else 0
    return rows + [zero] * (length - len(rows))


def d3d9_uniforms(
    material: Mapping,
    lights: Sequence[Mapping],
    ambient_rgb=(0.0, 0.0, 0.0),
    *,
    clamp: bool = True,
    specular_enable: bool = True,
    framebuffer_bits: int | None = 8,
) -> dict:
    """Uniform name -> value for `d3d9_program` (D3DMATERIAL9 / D3DLIGHT9 dict records;
    `ambient_rgb` the colour D3DRS_AMBIENT stands for; `framebuffer_bits` per channel of the
    back buffer, None for a float one)."""
    if len(lights) > MAX_D3D_LIGHTS:
        raise ValueError(f"at most {MAX_D3D_LIGHTS} D3D9 lights, got {len(lights)}")
    n = MAX_D3D_LIGHTS
    return {
        "u_mat_diffuse": _rgb(material["Diffuse"]),
        "u_mat_ambient": _rgb(material["Ambient"]),
        "u_mat_specular": _rgb(material["Specular"]),
        "u_mat_emissive": _rgb(material["Emissive"]),
        "u_mat_power": float(material["Power"]),
        "u_global_ambient": tuple(float(x) for x in ambient_rgb),
        "u_clamp": int(clamp),
        "u_framebuffer_levels": 0.0 if framebuffer_bits is None else float(2**framebuffer_bits - 1),
        "u_specular_enable": int(specular_enable),
        "u_d3d_count": len(lights),
        "u_d3d_type": _padded([_TYPES[light["Type"]] for light in lights], n, 1),
        "u_d3d_diffuse": _padded([_rgb(light["Diffuse"]) for light in lights], n, 3),
        "u_d3d_specular": _padded([_rgb(light["Specular"]) for light in lights], n, 3),
        "u_d3d_ambient": _padded([_rgb(light["Ambient"]) for light in lights], n, 3),
        "u_d3d_position": _padded([_xyz(light["Position"]) for light in lights], n, 3),
        "u_d3d_direction": _padded([_xyz(light["Direction"]) for light in lights], n, 3),
        "u_d3d_attenuation": _padded(
            [tuple(float(light[f"Attenuation{k}"]) for k in range(3)) for light in lights], n, 3
        ),
        "u_d3d_cone": _padded(
            [
                (float(light["Range"]), float(light["Falloff"]), light["Theta"], light["Phi"])
                for light in lights
            ],
            n,
            4,
        ),
    }


def physical_uniforms(lights: Sequence, max_lights: int) -> dict:
    """Uniform name -> value for the exported programs' Mitsuba-radiometry light arrays."""
    by_kind: dict[str, list] = {"point": [], "directional": [], "spot": [], "constant": []}
    for light in lights:
        by_kind[light.kind].append(light)
    for kind in ("point", "directional", "spot"):
        if len(by_kind[kind]) > max_lights:
            raise ValueError(f"at most {max_lights} {kind} lights, got {len(by_kind[kind])}")
    ambient = np.zeros(3)
    for light in by_kind["constant"]:
        ambient += np.asarray(light.radiance, dtype=np.float64)
    point, directional, spot = by_kind["point"], by_kind["directional"], by_kind["spot"]
    m = max_lights
    return {
        "u_ambient_radiance": tuple(float(x) for x in ambient),
        "u_point_count": len(point),
        "u_point_position": _padded([tuple(x.position) for x in point], m, 3),
        "u_point_intensity": _padded([tuple(x.intensity) for x in point], m, 3),
        "u_directional_count": len(directional),
        "u_directional_direction": _padded([tuple(x.direction) for x in directional], m, 3),
        "u_directional_irradiance": _padded([tuple(x.irradiance) for x in directional], m, 3),
        "u_spot_count": len(spot),
        "u_spot_position": _padded([tuple(x.origin) for x in spot], m, 3),
        "u_spot_axis": _padded([tuple(x.axis) for x in spot], m, 3),
        "u_spot_intensity": _padded([tuple(x.intensity) for x in spot], m, 3),
        "u_spot_cones": _padded(
            [(math.radians(x.beam_width_deg), math.radians(x.cutoff_deg)) for x in spot], m, 2
        ),
    }


_INT_ARRAYS = frozenset({"u_d3d_type"})


def set_uniforms(program, values: Mapping) -> None:
    """Write `values` into the moderngl `program`, skipping uniforms the compiler removed."""
    for name, value in values.items():
        if name not in program:
            continue
        if isinstance(value, list):
            dtype = np.int32 if name in _INT_ARRAYS else np.float32
            program[name].write(np.asarray(value, dtype=dtype).tobytes())
        else:
            program[name].value = value
