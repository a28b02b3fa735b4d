"""GLSL and HLSL of spatially varying fits: the model's ``brdf()`` reading its parameters from
texture maps, and programs that light a UV-mapped, tangent-framed mesh with them.

The body of every model is the one snippet of `export.shader_source`, with each
``${parameter}`` a local read from its map at the fragment's uv. A map is fetched at its
nearest texel (``texelFetch`` / ``Texture2D.Load`` at floor(uv * size), clamped): a fitted
texel is constant over its square, as in the fit's renders (use ``texture()`` / ``Sample``
for filtered lookups). Row 0 of a map is v = 0, which is OpenGL's first row of texture
data as uploaded and Direct3D's top row, so no map is flipped. Colour maps use .rgb, grey
ones .r. Maps are linear (a base colour map uploaded from an sRGB PNG must be an sRGB
texture, or decoded first).

- ``vec3 brdf_at(vec2 uv, vec3 wi, vec3 wo)`` (GLSL) / ``float3 brdf_at(...)`` (HLSL): f_r in
  1/sr without the cosine, local frame, as ``brdf()`` of the uniform exports;
- ``vec3 shaded_normal(vec2 uv, vec3 n, vec4 tangent)``: with a normal map, the tangent-space
  normal (0.5 + 0.5 n, OpenGL convention, B = tangent.w N x T) in the mesh's frame;
- programs (GLSL 330 core ``.vert``/``.frag``, HLSL ``VSMain``/``PSMain``) lighting per
  pixel under point and directional lights with Mitsuba's radiometry (I cos / d^2, E cos).

Uniforms: ``u_map_<parameter>`` (``sampler2D``; HLSL ``t0..``), ``u_map_normal`` when a normal
map is fitted, and the light and matrix uniforms below.
"""

from __future__ import annotations

from brdf import get_model

from .hlsl import to_hlsl
from .shader_source import PRELUDE, brdf_body

MAX_LIGHTS = 4


def map_names(model_name: str, normals: bool = False) -> list[str]:
    """The maps a program reads, in binding order (texture units / registers 0, 1, ...)."""
    names = [p.name for p in get_model(model_name).parameters]
    return names + ["normal"] if normals else names


def _fetch_glsl(name: str) -> str:
    return (
        f"texelFetch(u_map_{name}, clamp(ivec2(uv * vec2(textureSize(u_map_{name}, 0))), "
        f"ivec2(0), textureSize(u_map_{name}, 0) - ivec2(1)), 0)"
    )


def _locals(model_name: str, fetch) -> tuple[str, dict]:
    model = get_model(model_name)
    lines, names = [], {}
    for p in model.parameters:
        local = "p_" + p.name
        names[p.name] = local
        if p.colour:
            lines.append(f"    vec3 {local} = {fetch(p.name)}.rgb;\n")
        else:
            lines.append(f"    float {local} = {fetch(p.name)}.r;\n")
    return "".join(lines), names


def glsl_maps(model_name: str, normals: bool = False) -> str:
    """The ``uniform sampler2D u_map_<name>;`` declarations."""
    return "".join(f"uniform sampler2D u_map_{n};\n" for n in map_names(model_name, normals))


def glsl_brdf(model_name: str, normals: bool = False) -> str:
    """The GLSL include: the map uniforms, the prelude, ``brdf_at`` (and ``shaded_normal``)."""
    model = get_model(model_name)
    reads, names = _locals(model_name, _fetch_glsl)
    body = brdf_body(model_name, names).replace("\n    ", "\n    ")
    text = (
        f"// {model.name} with texture maps: {model.formula}\n"
        "// brdf_at(uv, wi, wo): local frame (z = normal), wi towards the light, wo towards the\n"
        "// viewer, both unit; f_r in 1/sr without the cosine; maps at their nearest texel.\n"
        + glsl_maps(model_name, normals)
        + PRELUDE
        + f"\nvec3 brdf_at(vec2 uv, vec3 wi, vec3 wo) {{\n{reads}{body}}}\n"
    )
    if normals:
        text += (
            "\n// The normal map's tangent-space normal in the mesh frame (n, t.xyz, t.w).\n"
            "vec3 shaded_normal(vec2 uv, vec3 n, vec4 tangent) {\n"
            f"    vec3 m = 2.0 * {_fetch_glsl('normal')}.rgb - vec3(1.0);\n"
            "    vec3 t = normalize(tangent.xyz - n * dot(n, tangent.xyz));\n"
            "    vec3 b = tangent.w * cross(n, t);\n"
            "    return normalize(m.x * t + m.y * b + m.z * n);\n"
            "}\n"
        )
    return text


VERTEX = """\
#version 330 core
uniform mat4 u_model;
uniform mat3 u_normal_matrix;
uniform mat4 u_view_projection;
in vec3 a_position;
in vec3 a_normal;
in vec4 a_tangent;
in vec2 a_uv;
out vec3 v_position;
out vec3 v_normal;
out vec4 v_tangent;
out vec2 v_uv;

void main() {
    vec4 world = u_model * vec4(a_position, 1.0);
    v_position = world.xyz;
    v_normal = u_normal_matrix * a_normal;
    v_tangent = vec4(mat3(u_model) * a_tangent.xyz, a_tangent.w);
    v_uv = a_uv;
    gl_Position = u_view_projection * world;
}
"""

FRAGMENT_MAIN = """\
uniform vec3 u_camera_position;
uniform int u_point_count;
uniform vec3 u_point_position[BRDF_MAX_LIGHTS];
uniform vec3 u_point_intensity[BRDF_MAX_LIGHTS];        // W/sr
uniform int u_directional_count;
uniform vec3 u_directional_direction[BRDF_MAX_LIGHTS];  // direction the light travels
uniform vec3 u_directional_irradiance[BRDF_MAX_LIGHTS]; // W/m^2
in vec3 v_position;
in vec3 v_normal;
in vec4 v_tangent;
in vec2 v_uv;
out vec4 frag_color;

vec3 to_local(vec3 d, vec3 t, vec3 b, vec3 n) {
    return vec3(dot(d, t), dot(d, b), dot(d, n));
}

void main() {
    vec3 n = normalize(v_normal);
    NORMAL_LINE
    vec3 t = normalize(cross(abs(n.z) < 0.999 ? vec3(0.0, 0.0, 1.0) : vec3(1.0, 0.0, 0.0), n));
    vec3 b = cross(n, t);
    vec3 wo = to_local(normalize(u_camera_position - v_position), t, b, n);
    vec3 color = vec3(0.0);
    for (int i = 0; i < u_point_count; ++i) {
        vec3 l = u_point_position[i] - v_position;
        float d2 = dot(l, l);
        vec3 wi = to_local(l * inversesqrt(d2), t, b, n);
        color += brdf_at(v_uv, wi, wo) * u_point_intensity[i] * (max(wi.z, 0.0) / d2);
    }
    for (int i = 0; i < u_directional_count; ++i) {
        vec3 wi = to_local(-normalize(u_directional_direction[i]), t, b, n);
        color += brdf_at(v_uv, wi, wo) * u_directional_irradiance[i] * max(wi.z, 0.0);
    }
    frag_color = vec4(color, 1.0);
}
"""


def glsl_program(model_name: str, normals: bool = False) -> tuple[str, str]:
    """(vertex, fragment) GLSL 330 core: per-pixel lighting with the maps."""
    line = "n = shaded_normal(v_uv, n, v_tangent);" if normals else "// no normal map"
    fragment = (
        "#version 330 core\n"
        f"#define BRDF_MAX_LIGHTS {MAX_LIGHTS}\n"
        + glsl_brdf(model_name, normals)
        + "\n"
        + FRAGMENT_MAIN.replace("NORMAL_LINE", line)
    )
    return VERTEX, fragment


def _fetch_hlsl(name: str) -> str:
    return f"fetch_map(u_map_{name}, uv)"


HLSL_HEAD = """\
// Texture2D.Load at the nearest texel of uv, clamped (no sampler state needed).
float4 fetch_map(Texture2D<float4> map, float2 uv) {
    uint width, height;
    map.GetDimensions(width, height);
    int2 size = int2(width, height);
    return map.Load(int3(clamp(int2(uv * float2(size)), int2(0, 0), size - int2(1, 1)), 0));
}
"""


def hlsl_brdf(model_name: str, normals: bool = False) -> str:
    """The HLSL include: ``Texture2D`` maps (registers t0..), ``brdf_at`` (and
    ``shaded_normal``), translated from the GLSL snippet."""
    model = get_model(model_name)
    reads, names = _locals(model_name, _fetch_hlsl)
    maps = "".join(
        f"Texture2D<float4> u_map_{n} : register(t{k});\n"
        for k, n in enumerate(map_names(model_name, normals))
    )
    text = (
        f"// {model.name} with texture maps (see the GLSL include)\n"
        + maps
        + HLSL_HEAD
        + to_hlsl(
            PRELUDE
            + f"\nvec3 brdf_at(vec2 uv, vec3 wi, vec3 wo) {{\n{reads}"
            + brdf_body(model_name, names)
            + "}\n"
        )  # fmt: skip
    )
    if normals:
        text += to_hlsl(
            "\nvec3 shaded_normal(vec2 uv, vec3 n, vec4 tangent) {\n"
            f"    vec3 m = 2.0 * {_fetch_hlsl('normal')}.rgb - vec3(1.0, 1.0, 1.0);\n"
            "    vec3 t = normalize(tangent.xyz - n * dot(n, tangent.xyz));\n"
            "    vec3 b = tangent.w * cross(n, t);\n"
            "    return normalize(m.x * t + m.y * b + m.z * n);\n"
            "}\n"
        )
    return text


HLSL_PROGRAM = """\
cbuffer Frame : register(b0) {
    float4x4 g_model;
    float4x4 g_normal_matrix;
    float4x4 g_view_projection;
    float4 g_camera_position;
    int4 g_counts;                                   // point, directional light counts
    float4 g_point_position[BRDF_MAX_LIGHTS];
    float4 g_point_intensity[BRDF_MAX_LIGHTS];       // W/sr
    float4 g_directional_direction[BRDF_MAX_LIGHTS];
    float4 g_directional_irradiance[BRDF_MAX_LIGHTS];
};

struct VSInput {
    float3 position : POSITION;
    float3 normal : NORMAL;
    float4 tangent : TANGENT;
    float2 uv : TEXCOORD0;
};

struct PSInput {
    float4 position : SV_Position;
    float3 world : TEXCOORD0;
    float3 normal : TEXCOORD1;
    float4 tangent : TEXCOORD2;
    float2 uv : TEXCOORD3;
};

PSInput VSMain(VSInput input) {
    PSInput output;
    float4 world = mul(g_model, float4(input.position, 1.0));
    output.world = world.xyz;
    output.normal = mul((float3x3)g_normal_matrix, input.normal);
    output.tangent = float4(mul((float3x3)g_model, input.tangent.xyz), input.tangent.w);
    output.uv = input.uv;
    output.position = mul(g_view_projection, world);
    return output;
}

float3 to_local(float3 d, float3 t, float3 b, float3 n) {
    return float3(dot(d, t), dot(d, b), dot(d, n));
}

float4 PSMain(PSInput input) : SV_Target {
    float3 n = normalize(input.normal);
    NORMAL_LINE
    float3 t = normalize(cross(abs(n.z) < 0.999 ? float3(0, 0, 1) : float3(1, 0, 0), n));
    float3 b = cross(n, t);
    float3 wo = to_local(normalize(g_camera_position.xyz - input.world), t, b, n);
    float3 color = 0.0;
    for (int i = 0; i < g_counts.x; ++i) {
        float3 l = g_point_position[i].xyz - input.world;
        float d2 = dot(l, l);
        float3 wi = to_local(l * rsqrt(d2), t, b, n);
        color += brdf_at(input.uv, wi, wo) * g_point_intensity[i].rgb * (max(wi.z, 0.0) / d2);
    }
    for (int j = 0; j < g_counts.y; ++j) {
        float3 wi = to_local(-normalize(g_directional_direction[j].xyz), t, b, n);
        color += brdf_at(input.uv, wi, wo) * g_directional_irradiance[j].rgb * max(wi.z, 0.0);
    }
    return float4(color, 1.0);
}
"""


def hlsl_program(model_name: str, normals: bool = False) -> str:
    """The Shader Model 5 program (``VSMain`` / ``PSMain``) lighting per pixel with the maps."""
    line = "n = shaded_normal(input.uv, n, input.tangent);" if normals else "// no normal map"
    return (
        f"#define BRDF_MAX_LIGHTS {MAX_LIGHTS}\n"
        + hlsl_brdf(model_name, normals)
        + "\n"
        + HLSL_PROGRAM.replace("NORMAL_LINE", line)
    )


def write_texture_shaders(out_dir, stem: str, model_name: str, normals: bool = False) -> list:
    """Write ``<stem>.svbrdf.glsl`` (include), ``<stem>.svbrdf.vert``/``.frag`` and
    ``<stem>.svbrdf.hlsl`` into `out_dir` (it exists); the paths."""
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    out = Path(out_dir)
    vert, frag = glsl_program(model_name, normals)
    files = {
        f"{stem}.svbrdf.glsl": glsl_brdf(model_name, normals),
        f"{stem}.svbrdf.vert": vert,
        f"{stem}.svbrdf.frag": frag,
        f"{stem}.svbrdf.hlsl": hlsl_program(model_name, normals),
    }
    for name, text in files.items():
        write_text_atomic(out / name, text)
    return [out / name for name in files]
