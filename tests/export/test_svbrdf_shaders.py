"""Shaders of spatially varying fits: every program compiles with glslangValidator, and the
GLSL and HLSL brdf_at() sample the maps and agree with the JAX model of each texel, run on
Mesa (the HLSL through SPIR-V and spirv-cross)."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import get_model
from export.compile import compile_glsl, compile_hlsl, spirv_to_glsl
from export.texture_shaders import glsl_brdf, glsl_program, hlsl_brdf, hlsl_program, map_names
from scenes.raster.gl import gl_context, transform_feedback

MODELS = ("lambert", "blinn-phong", "ggx", "gltf", "gltf-clearcoat")
SIZE = 4

GLSL_HARNESS = """#version 330 core
{include}
in vec2 a_uv;
in vec3 a_wi;
in vec3 a_wo;
out vec3 v_value;
void main() {{
    v_value = brdf_at(a_uv, a_wi, a_wo);
    gl_Position = vec4(0.0);
}}
"""

HLSL_HARNESS = """{include}
struct VSOut {{ float4 position : SV_Position; float3 value : TEXCOORD0; }};
VSOut VSMain(float2 uv : TEXCOORD0, float3 wi : TEXCOORD1, float3 wo : TEXCOORD2) {{
    VSOut o;
    o.position = float4(0, 0, 0, 1);
    o.value = brdf_at(uv, wi, wo);
    return o;
}}
"""


def random_maps(model: str, seed: int) -> dict[str, np.ndarray]:
    """(SIZE, SIZE, C) float32 parameters inside each parameter's range (exponents 2 to 200)."""
    rng = np.random.default_rng(seed)
    maps = {}
    for p in get_model(model).parameters:
        low, high = (2.0, 200.0) if p.name == "exponent" else (0.05, 0.95)
        maps[p.name] = rng.uniform(low, high, (SIZE, SIZE, 3 if p.colour else 1)).astype(np.float32)
    return maps


def queries(seed: int):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0.0, 1.0, (200, 2)).astype(np.float32)

    def directions():
        v = rng.normal(size=(200, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.1
        return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)

    return uv, directions(), directions()


def expected(model: str, maps, uv, wi, wo) -> np.ndarray:
    """The JAX model (float64) at each query's nearest texel (row floor(v T): row 0 is v = 0)."""
    row = np.minimum((uv[:, 1] * SIZE).astype(int), SIZE - 1)
    col = np.minimum((uv[:, 0] * SIZE).astype(int), SIZE - 1)
    m = get_model(model)
    with jax.enable_x64(True):
        params = {}
        for p in m.parameters:
            values = maps[p.name][row, col].astype(np.float64)
            params[p.name] = jnp.asarray(values if p.colour else values[:, 0])
        return np.asarray(
            jax.vmap(m.eval)(params, jnp.asarray(wi, jnp.float64), jnp.asarray(wo, jnp.float64))
        )


def bound_maps(model: str, maps):
    """A `transform_feedback` prepare step: one float texture per map on its own unit, bound
    to every sampler uniform whose name contains ``u_map_<name>`` (spirv-cross renames them)."""
    ctx = gl_context()
    textures = []
    for name in map_names(model):
        data = np.ascontiguousarray(np.broadcast_to(maps[name], (SIZE, SIZE, 3)), dtype=np.float32)
        textures.append(ctx.texture((SIZE, SIZE), 3, data.tobytes(), dtype="f4"))

    def prepare(program):
        for unit, (name, texture) in enumerate(zip(map_names(model), textures, strict=True)):
            texture.use(location=unit)
            for member in program:
                if f"u_map_{name}" in member:
                    program[member].value = unit

    return prepare, textures


@pytest.mark.parametrize("model", MODELS)
def test_programs_compile_with_glslang(model):
    for normals in (False, True):
        vert, frag = glsl_program(model, normals)
        compile_glsl(vert, "vert", name=f"{model}-svbrdf")
        compile_glsl(frag, "frag", name=f"{model}-svbrdf")
        source = hlsl_program(model, normals)
        assert compile_hlsl(source, "VSMain", "vert")[:4] == b"\x03\x02\x23\x07"
        assert compile_hlsl(source, "PSMain", "frag")[:4] == b"\x03\x02\x23\x07"


@pytest.mark.parametrize("model", MODELS)
def test_glsl_samples_the_maps_as_the_model(model):
    maps = random_maps(model, 1)
    uv, wi, wo = queries(2)
    prepare, textures = bound_maps(model, maps)
    source = GLSL_HARNESS.format(include=glsl_brdf(model))
    value = transform_feedback(
        source, {"a_uv": uv, "a_wi": wi, "a_wo": wo}, "v_value", prepare=prepare
    )
    reference = expected(model, maps, uv, wi, wo)
    np.testing.assert_allclose(value, reference, rtol=2e-4, atol=1e-6 * np.abs(reference).max())
    for texture in textures:
        texture.release()


@pytest.mark.parametrize("model", ["ggx", "gltf"])
def test_hlsl_samples_the_maps_as_the_model_through_spirv(model):
    maps = random_maps(model, 3)
    uv, wi, wo = queries(4)
    spirv = compile_hlsl(HLSL_HARNESS.format(include=hlsl_brdf(model)), "VSMain", "vert")
    glsl = spirv_to_glsl(spirv)
    varying = re.search(r"out vec3 (\w+);", glsl).group(1)
    inputs = re.findall(r"in vec(\d) (\w+);", glsl)
    by_width = {"2": uv, "3": None}
    attributes, threes = {}, iter([wi, wo])
    for width, name in inputs:  # the inputs keep the HLSL order: uv, wi, wo
        attributes[name] = by_width[width] if width == "2" else next(threes)
    prepare, textures = bound_maps(model, maps)
    value = transform_feedback(glsl, attributes, varying, prepare=prepare)
    reference = expected(model, maps, uv, wi, wo)
    np.testing.assert_allclose(value, reference, rtol=2e-4, atol=1e-6 * np.abs(reference).max())
    for texture in textures:
        texture.release()
