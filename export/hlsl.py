"""HLSL exports (Direct3D 11, Shader Model 5): ``brdf.hlsl`` and a ``VSMain``/``PSMain`` program.

The model code is the same snippet as the GLSL export (`export.shader_source`), translated
token by token (``vec3`` -> ``float3``, ``mix`` -> ``lerp``, ``inversesqrt`` -> ``rsqrt``,
global ``const`` -> ``static const``). The program lights per pixel with Mitsuba's radiometry
(as `export.glsl`); matrices are column-major and multiply column vectors, ``mul(M, v)``;
light arrays are ``float4`` (xyz used) for the cbuffer's 16-byte packing.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

import numpy as np

from . import glsl
from .albedo import albedo_table
from .glsl import MAX_LIGHTS
from .shader_source import format_float

_TOKENS = {
    "vec2": "float2",
    "vec3": "float3",
    "vec4": "float4",
    "mat3": "float3x3",
    "mat4": "float4x4",
    "mix": "lerp",
    "inversesqrt": "rsqrt",
    "fract": "frac",
}
_TOKEN_RE = re.compile(r"\b(" + "|".join(_TOKENS) + r")\b")


def to_hlsl(glsl: str) -> str:
    """Translate the GLSL subset the snippets use into HLSL."""
    text = _TOKEN_RE.sub(lambda m: _TOKENS[m.group(1)], glsl)
    return re.sub(r"^const ", "static const ", text, flags=re.MULTILINE)


def _float3(values) -> str:
    return f"float3({', '.join(format_float(v) for v in values)})"


def parameter_constants(model_name: str, params: Mapping[str, object]) -> str:
    """``static const`` declarations of the fitted parameters (the GLSL ones, translated)."""
    return to_hlsl(glsl.parameter_constants(model_name, params))


def brdf_function(model_name: str) -> str:
    """``float3 brdf(float3 wi, float3 wo)`` (the GLSL function, translated)."""
    return to_hlsl(glsl.brdf_function(model_name))


def brdf_include(model_name: str, params: Mapping[str, object], *, title: str = "") -> str:
    """``<material>.<model>.brdf.hlsl``: ``float3 brdf(float3 wi, float3 wo)``, same contract
    (the GLSL include, translated)."""
    return to_hlsl(glsl.brdf_include(model_name, params, title=title))


PROGRAM = """\
#define BRDF_MAX_LIGHTS {max_lights}

cbuffer Frame : register(b0) {{
    float4x4 g_model;             // object -> world
    float4x4 g_normal_matrix;     // inverse transpose of g_model (upper 3x3 used)
    float4x4 g_view_projection;   // world -> clip
    float4 g_camera_position;     // xyz world
    float4 g_ambient_radiance;    // rgb, constant environment
    int4 g_counts;                // point, directional, spot light counts
    float4 g_point_position[BRDF_MAX_LIGHTS];
    float4 g_point_intensity[BRDF_MAX_LIGHTS];        // W/sr
    float4 g_directional_direction[BRDF_MAX_LIGHTS];  // direction the light travels
    float4 g_directional_irradiance[BRDF_MAX_LIGHTS]; // W/m^2
    float4 g_spot_position[BRDF_MAX_LIGHTS];
    float4 g_spot_axis[BRDF_MAX_LIGHTS];              // unit, the direction it points
    float4 g_spot_intensity[BRDF_MAX_LIGHTS];         // W/sr on the axis
    float4 g_spot_cones[BRDF_MAX_LIGHTS];             // x beam width, y cutoff (radians)
}};

static const int BRDF_ALBEDO_SIZE = {albedo_size};
static const float3 BRDF_ALBEDO[{albedo_size}] = {{
    {albedo_rows}}};

float3 brdf_ambient_albedo(float cos_o) {{
    float x = clamp(cos_o, 0.0, 1.0) * (BRDF_ALBEDO_SIZE - 1);
    int i = min((int)floor(x), BRDF_ALBEDO_SIZE - 2);
    return lerp(BRDF_ALBEDO[i], BRDF_ALBEDO[i + 1], x - i);
}}

float spot_falloff(float3 light_to_point, float3 axis, float2 cones) {{
    float cos_theta = dot(normalize(light_to_point), axis);
    float inside = cos_theta >= cos(cones.x)
        ? 1.0 : (cones.y - acos(clamp(cos_theta, -1.0, 1.0))) / (cones.y - cones.x);
    return cos_theta > cos(cones.y) ? inside : 0.0;
}}

float3 shade(float3 p, float3 n) {{
    float3 t = normalize(cross(abs(n.z) < 0.999 ? float3(0, 0, 1) : float3(1, 0, 0), n));
    float3 b = cross(n, t);
    float3 v = normalize(g_camera_position.xyz - p);
    float3 wo = float3(dot(v, t), dot(v, b), dot(v, n));
    float3 color = wo.z > 0.0 ? g_ambient_radiance.rgb * brdf_ambient_albedo(wo.z) : 0.0;
    for (int i = 0; i < g_counts.x; ++i) {{
        float3 l = g_point_position[i].xyz - p;
        float d2 = dot(l, l);
        l *= rsqrt(d2);
        float3 wi = float3(dot(l, t), dot(l, b), dot(l, n));
        color += brdf(wi, wo) * g_point_intensity[i].rgb * (max(wi.z, 0.0) / d2);
    }}
    for (int j = 0; j < g_counts.y; ++j) {{
        float3 l = -normalize(g_directional_direction[j].xyz);
        float3 wi = float3(dot(l, t), dot(l, b), dot(l, n));
        color += brdf(wi, wo) * g_directional_irradiance[j].rgb * max(wi.z, 0.0);
    }}
    for (int k = 0; k < g_counts.z; ++k) {{
        float3 l = g_spot_position[k].xyz - p;
        float d2 = dot(l, l);
        float falloff = spot_falloff(-l, g_spot_axis[k].xyz, g_spot_cones[k].xy);
        l *= rsqrt(d2);
        float3 wi = float3(dot(l, t), dot(l, b), dot(l, n));
        color += brdf(wi, wo) * g_spot_intensity[k].rgb * (falloff * max(wi.z, 0.0) / d2);
    }}
    return color;
}}

struct VSInput {{
    float3 position : POSITION;
    float3 normal : NORMAL;
}};

struct PSInput {{
    float4 position : SV_Position;
    float3 world : TEXCOORD0;
    float3 normal : TEXCOORD1;
}};

PSInput VSMain(VSInput input) {{
    PSInput output;
    float4 world = mul(g_model, float4(input.position, 1.0));
    output.world = world.xyz;
    output.normal = mul((float3x3)g_normal_matrix, input.normal);
    output.position = mul(g_view_projection, world);
    return output;
}}

float4 PSMain(PSInput input) : SV_Target {{
    return float4(shade(input.world, normalize(input.normal)), 1.0);
}}
"""


def program_source(
    model_name: str, params: Mapping[str, object], *, albedo: np.ndarray | None = None
) -> str:
    """``<material>.<model>.hlsl``: brdf() + cbuffer + ``VSMain`` / ``PSMain`` (per pixel)."""
    table = albedo_table(model_name, params) if albedo is None else np.asarray(albedo)
    rows = ",\n    ".join(_float3(row) for row in table)
    return (
        brdf_include(model_name, params)
        + "\n"
        + PROGRAM.format(max_lights=MAX_LIGHTS, albedo_size=len(table), albedo_rows=rows)
    )


def write_hlsl(record: Mapping, out_dir, stem: str) -> list:
    """Write one record's HLSL files: the ``<stem>.brdf.hlsl`` include and the Shader Model 5
    program ``<stem>.hlsl`` (``VSMain``/``PSMain``).

    **Arguments:**

    - `record`: a params.json record; its ``model`` and ``params`` are used.
    - `out_dir`: the folder (it exists).
    - `stem`: ``<material>.<model>``, the name both files start with.

    **Returns:**

    The two paths written.
    """
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    model, params = record["model"], record["params"]
    out = Path(out_dir)
    files = {
        f"{stem}.brdf.hlsl": brdf_include(model, params, title=stem),
        f"{stem}.hlsl": program_source(model, params),
    }
    for name, text in files.items():
        write_text_atomic(out / name, text)
    return [out / name for name in files]
