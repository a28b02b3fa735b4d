"""Exported shaders: every one compiles with glslangValidator, and the GLSL and HLSL brdf()
agree with the JAX model (float64) to float32 rounding, run on Mesa through OpenGL."""

from __future__ import annotations

import re

import numpy as np
import pytest
from fitted_examples import FITTED, fitted

from brdf import MODELS
from export import FORMATS, SHADINGS, export_records
from export.brdf_explorer import brdf_explorer_source, shader_block, uniform_declarations
from export.compile import (
    ShaderCompileError,
    ShaderToolMissingError,
    compile_glsl,
    compile_hlsl,
    include_test_shader,
    spirv_to_glsl,
    tool_path,
)
from export.glsl import brdf_include, program_sources
from export.hlsl import brdf_include as hlsl_include
from export.hlsl import program_source as hlsl_program
from scenes.raster.gl import transform_feedback

HORIZON = np.pi / 2


def extreme_cases(model):
    """Default parameters, then each parameter at the two ends of its range (others default);
    an unbounded albedo's upper end is 1, an open lower end 1e-4 (the README's extremes)."""
    base = model.default_params()
    cases = [base]
    for p in model.parameters:
        lower = 1e-4 if p.lower_open else p.lower
        upper = p.upper if np.isfinite(p.upper) else 1.0
        for value in (lower, upper):
            cases.append({**base, p.name: np.full(p.shape, value)})
    # float32 parameters, so that the reference and the shader see the same numbers
    return [{k: np.float32(v).astype(np.float64) for k, v in c.items()} for c in cases]


def _sph(theta, phi):
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def direction_pairs(seed: int = 0):
    """Mirror pairs (the highlight) from normal to 1e-4 rad above the horizon, offsets from
    them of 1e-4 to 0.3 rad, pairs with either direction within 1e-3 rad of the horizon,
    random pairs and pairs below the horizon; float32 (N, 3) wi and wo."""
    rng = np.random.default_rng(seed)
    pairs = []
    for theta in (0.0, 0.3, 0.8, 1.2, 1.5, HORIZON - 1e-2, HORIZON - 1e-3, HORIZON - 1e-4):
        wo = _sph(theta, 0.4)
        pairs.append((wo * np.array([-1.0, -1.0, 1.0]), wo))
        for delta in (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3):
            for d_theta, d_phi in ((delta, 0.0), (-delta, 0.0), (0.0, delta)):
                if theta + d_theta < HORIZON:
                    pairs.append((_sph(abs(theta + d_theta), 0.4 + np.pi + d_phi), wo))
    for theta in (HORIZON - 1e-3, HORIZON - 5e-4):
        pairs += [(_sph(theta, 0.0), _sph(0.5, 2.0)), (_sph(0.5, 2.0), _sph(theta, 1.0))]
        pairs.append((_sph(theta, 0.0), _sph(theta, np.pi)))
    for _ in range(200):
        pairs.append(
            (
                _sph(rng.uniform(0, HORIZON), rng.uniform(0, 2 * np.pi)),
                _sph(rng.uniform(0, HORIZON), rng.uniform(0, 2 * np.pi)),
            )
        )
    pairs += [(_sph(HORIZON + 0.1, 0.0), _sph(0.3, 1.0)), (_sph(0.3, 1.0), _sph(2.0, 0.0))]
    wi = np.array([p[0] for p in pairs], dtype=np.float32)
    wo = np.array([p[1] for p in pairs], dtype=np.float32)
    return wi, wo


def reference(model, params, wi, wo):
    import jax
    import jax.numpy as jnp

    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}
        value = model.eval(
            p, jnp.asarray(wi, dtype=jnp.float64), jnp.asarray(wo, dtype=jnp.float64)
        )
        return np.asarray(value, dtype=np.float64)


def rounding_envelope(model, params, wi, wo, seed: int = 1, draws: int = 4):
    """How much the exact (float64) model moves when its float32 inputs move by one float32
    rounding (relative 2^-23 per component): the part of any float32 evaluation's error that
    comes from the inputs alone (large only where the model is ill-conditioned, e.g. Phong
    with n = 1e6 near its peak)."""
    rng = np.random.default_rng(seed)
    base = reference(model, params, wi, wo)
    spread = np.zeros_like(base)
    for _ in range(draws):
        a = wi * (1 + rng.uniform(-1, 1, wi.shape) * 2.0**-23)
        b = wo * (1 + rng.uniform(-1, 1, wo.shape) * 2.0**-23)
        spread = np.maximum(spread, np.abs(reference(model, params, a, b) - base))
    return base, spread


def assert_agrees(name, params, value, wi, wo):
    model = MODELS[name]
    ref, spread = rounding_envelope(model, params, wi, wo)
    tolerance = 1e-4 * np.abs(ref) + 8.0 * spread + 1e-7 * np.abs(ref).max()
    bad = np.abs(value - ref) > tolerance
    assert not bad.any(), (
        f"{name} {params}: {int(bad.sum())} values differ, e.g. wi={wi[bad.any(1)][0]} "
        f"wo={wo[bad.any(1)][0]}: shader {value[bad.any(1)][0]} vs JAX {ref[bad.any(1)][0]}"
    )
    below = (wi[:, 2] <= 0) | (wo[:, 2] <= 0)
    assert np.all(value[below] == 0.0)
    return np.abs(value - ref) / np.maximum(np.abs(ref), 1e-30)


GLSL_HARNESS = """#version 330 core
{include}
in vec3 a_wi;
in vec3 a_wo;
out vec3 v_value;
void main() {{
    v_value = brdf(a_wi, a_wo);
    gl_Position = vec4(0.0);
}}
"""

HLSL_HARNESS = """{include}
struct VSOut {{ float4 position : SV_Position; float3 value : TEXCOORD0; }};
VSOut VSMain(float3 wi : TEXCOORD0, float3 wo : TEXCOORD1) {{
    VSOut o;
    o.position = float4(0, 0, 0, 1);
    o.value = brdf(wi, wo);
    return o;
}}
"""


@pytest.mark.parametrize("name", list(MODELS))
def test_glsl_brdf_matches_jax_at_extremes(name):
    wi, wo = direction_pairs()
    worst = 0.0
    for params in extreme_cases(MODELS[name]):
        source = GLSL_HARNESS.format(include=brdf_include(name, params))
        value = transform_feedback(source, {"a_wi": wi, "a_wo": wo}, "v_value")
        rel = assert_agrees(name, params, value.astype(np.float64), wi, wo)
        worst = max(worst, float(np.median(rel)))
    assert worst < 1e-5  # typical agreement is float32 rounding, not the tolerance


@pytest.mark.parametrize("name", list(MODELS))
def test_hlsl_brdf_matches_jax_through_spirv(name):
    wi, wo = direction_pairs(seed=3)
    for params in extreme_cases(MODELS[name]):
        spirv = compile_hlsl(
            HLSL_HARNESS.format(include=hlsl_include(name, params)), "VSMain", "vert"
        )
        glsl = spirv_to_glsl(spirv)
        varying = re.search(r"out vec3 (\w+);", glsl).group(1)
        value = transform_feedback(glsl, {"wi": wi, "wo": wo}, varying)
        assert_agrees(name, params, value.astype(np.float64), wi, wo)


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("es", [False, True])
def test_glsl_programs_compile(name, es):
    compile_glsl(include_test_shader(brdf_include(name, fitted(name)), es=es), "frag")
    for shading in SHADINGS:
        vert, frag = program_sources(name, fitted(name), shading=shading, es=es)
        compile_glsl(vert, "vert", name=f"{name}-{shading}")
        compile_glsl(frag, "frag", name=f"{name}-{shading}")


@pytest.mark.parametrize("name", list(MODELS))
def test_hlsl_program_compiles_both_entry_points(name):
    source = hlsl_program(name, fitted(name))
    assert compile_hlsl(source, "VSMain", "vert")[:4] == b"\x03\x02\x23\x07"  # SPIR-V magic
    assert compile_hlsl(source, "PSMain", "frag")[:4] == b"\x03\x02\x23\x07"


@pytest.mark.parametrize("name", list(MODELS))
def test_brdf_explorer_shader_compiles_as_glsl_410_and_es(name):
    text = brdf_explorer_source(name, fitted(name))
    main = (
        "out vec4 c;\nvoid main() {\n    c = vec4(BRDF(vec3(0, 0.6, 0.8), vec3(0, -0.6, 0.8), "
        "vec3(0, 0, 1), vec3(1, 0, 0), vec3(0, 1, 0)), 1.0);\n}\n"
    )
    body = uniform_declarations(name) + shader_block(text) + main
    compile_glsl("#version 410\n" + body, "frag")
    compile_glsl("#version 300 es\nprecision highp float;\n" + body, "frag")


def test_every_exported_shader_file_compiles(tmp_path):
    records = [{"material": "m", "model": n, "params": fitted(n)} for n in MODELS]
    compiled = 0
    for fmt in ("glsl", "hlsl", "brdf-explorer"):
        export_records(records, fmt, tmp_path)
    for path in sorted(tmp_path.iterdir()):
        text = path.read_text()
        if path.name.endswith(".brdf.glsl"):
            compile_glsl(include_test_shader(text), "frag")
        elif path.suffix in (".vert", ".frag"):
            compile_glsl(text, path.suffix[1:])
        elif path.name.endswith(".brdf.hlsl"):
            compile_hlsl(HLSL_HARNESS.format(include=text), "VSMain", "vert")
        elif path.suffix == ".hlsl":
            compile_hlsl(text, "VSMain", "vert")
            compile_hlsl(text, "PSMain", "frag")
        else:
            model = path.name.split(".")[1]
            compile_glsl(
                "#version 410\n" + uniform_declarations(model) + shader_block(text)
                + "out vec4 c;\nvoid main() { c = vec4(0.0); }\n",
                "frag",
            )  # fmt: skip
        compiled += 1
    per_model = len(FORMATS["glsl"].suffixes) + len(FORMATS["hlsl"].suffixes) + 1
    assert compiled == per_model * len(MODELS)


def test_compile_reports_errors_and_missing_entry_points():
    with pytest.raises(ShaderCompileError, match="ERROR"):
        compile_glsl("#version 330 core\nvoid main() { undefined_call(); }\n", "frag")
    source = hlsl_program("lambert", FITTED["lambert"])
    with pytest.raises(ShaderCompileError):
        compile_hlsl(source, "NoSuchEntry", "vert")


def test_missing_tool_is_one_line_naming_the_package(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(ShaderToolMissingError, match="glslang-tools") as info:
        tool_path("glslangValidator")
    assert "\n" not in str(info.value)
