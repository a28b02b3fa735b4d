"""The one place an OpenGL context is created: headless EGL through moderngl (Mesa llvmpipe
on machines without a GPU). A missing piece is one line naming what to install."""

from __future__ import annotations

import functools

from brdf.errors import BRDFError

MESA_PACKAGES = "libegl1 libgl1-mesa-dri libegl-mesa0"
MODERNGL_REQUIREMENT = "moderngl>=5.12,<6"


class OpenGLUnavailableError(BRDFError, RuntimeError):
    """No headless OpenGL 3.3 context could be created (moderngl, EGL or Mesa missing)."""


@functools.cache
def gl_context():
    """A standalone OpenGL >= 3.3 core context (EGL); created once per process."""
    try:
        import moderngl
    except ImportError:
        raise OpenGLUnavailableError(
            f"moderngl is not installed: .venv/bin/pip install '{MODERNGL_REQUIREMENT}'"
        ) from None
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as exc:  # moderngl/glcontext raise bare Exceptions for a missing libEGL
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise OpenGLUnavailableError(
            f"no headless OpenGL 3.3 context through EGL ({reason}): install the Debian "
            f"packages {MESA_PACKAGES}"
        ) from None


def renderer_name() -> str:
    """GL_RENDERER of the context, e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)'."""
    return str(gl_context().info["GL_RENDERER"])


def transform_feedback(vertex_source: str, attributes: dict, varying: str, *, prepare=None):
    """Run `vertex_source` once per row of the `attributes` arrays (name -> (N, k) float) and
    return the `varying` output (N, m) float32, captured by transform feedback.

    Attributes the compiler removed are skipped; `prepare(program)`, when given, sets the
    uniforms first.
    """
    import moderngl
    import numpy as np

    ctx = gl_context()
    program = ctx.program(vertex_shader=vertex_source, varyings=[varying])
    if prepare is not None:
        prepare(program)
    arrays = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in attributes.items()}
    count = len(next(iter(arrays.values())))
    buffers = [
        (ctx.buffer(a.tobytes()), f"{a.shape[1]}f", name)
        for name, a in arrays.items()
        if name in program
    ]
    width = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}
    size = width[_varying_type(vertex_source, varying)]
    out = ctx.buffer(reserve=max(count, 1) * size * 4)
    target = ctx.simple_framebuffer((1, 1))  # a surfaceless context has no default framebuffer
    target.use()
    vao = ctx.vertex_array(program, buffers) if buffers else ctx.vertex_array(program, [])
    vao.transform(out, mode=moderngl.POINTS, vertices=count)
    result = np.frombuffer(out.read(), dtype=np.float32).reshape(count, size).copy()
    for obj in [vao, out, target, program] + [b[0] for b in buffers]:
        obj.release()
    return result


def _varying_type(source: str, varying: str) -> str:
    import re

    match = re.search(r"out\s+(float|vec2|vec3|vec4)\s+" + re.escape(varying) + r"\s*;", source)
    if match is None:
        raise ValueError(f"no 'out <type> {varying};' in the vertex shader")
    return match.group(1)
