"""Compile exported shaders with the Khronos reference compiler (glslangValidator).

GLSL is checked as is (the ``#version`` line picks 330 core or ES 3.00); a bare ``brdf()``
include is checked inside a minimal fragment shader. HLSL goes through glslang's HLSL front
end, ``-D -V -e ENTRY -S STAGE``, to SPIR-V (glslang 12 only warns, exit 0, about a missing
entry point even with ``-e``: that warning is treated as an error here), which
``spirv-cross`` can turn into GLSL 330 that Mesa runs.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from brdf import BRDFError

GLSLANG = "glslangValidator"
SPIRV_CROSS = "spirv-cross"
_PACKAGES = {GLSLANG: "glslang-tools", SPIRV_CROSS: "spirv-cross"}


class ShaderToolMissingError(BRDFError, RuntimeError):
    """glslangValidator or spirv-cross is not installed."""


class ShaderCompileError(BRDFError, RuntimeError):
    """A shader failed to compile; the message holds the compiler's first error line."""


def tool_path(name: str) -> str:
    """Path of `name` on PATH; `ShaderToolMissingError` naming the Debian package otherwise."""
    path = shutil.which(name)
    if path is None:
        raise ShaderToolMissingError(
            f"{name} not found: install the Debian package {_PACKAGES[name]} "
            f"(apt-get install -y {_PACKAGES[name]})"
        )
    return path


_FATAL_WARNINGS = ("Entry point not found",)  # glslang 12 exits 0 on these


def _run(args: list[str], what: str) -> None:
    result = subprocess.run(args, capture_output=True, text=True, check=False)
    output = result.stdout + result.stderr
    if result.returncode != 0 or any(w in output for w in _FATAL_WARNINGS):
        lines = [
            ln
            for ln in output.splitlines()
            if "ERROR" in ln or any(w in ln for w in _FATAL_WARNINGS)
        ]
        first = lines[0] if lines else output.strip()[:300]
        raise ShaderCompileError(f"{what}: {first}")


def compile_glsl(source: str, stage: str, *, name: str = "shader") -> None:
    """Compile GLSL `source` for `stage` (``vert`` or ``frag``); `ShaderCompileError` if bad."""
    with tempfile.TemporaryDirectory(prefix="brdf-glsl-") as tmp:
        path = Path(tmp) / f"{name}.{stage}"
        path.write_text(source, encoding="utf-8")
        _run([tool_path(GLSLANG), "-S", stage, str(path)], f"{name} ({stage})")


def include_test_shader(include: str, *, es: bool = False) -> str:
    """A fragment shader that compiles a ``brdf()`` include and calls it."""
    head = "#version 300 es\nprecision highp float;\n" if es else "#version 330 core\n"
    return (
        head
        + include
        + "\nout vec4 frag_color;\nvoid main() {\n"
        + "    frag_color = vec4(brdf(vec3(0.0, 0.6, 0.8), vec3(0.0, -0.6, 0.8)), 1.0);\n}\n"
    )


def compile_hlsl(source: str, entry: str, stage: str, *, name: str = "shader") -> bytes:
    """SPIR-V (bytes) of HLSL `source`'s `entry` for `stage`, by glslang's HLSL front end."""
    with tempfile.TemporaryDirectory(prefix="brdf-hlsl-") as tmp:
        src = Path(tmp) / f"{name}.hlsl"
        spv = Path(tmp) / f"{name}.{stage}.spv"
        src.write_text(source, encoding="utf-8")
        _run(
            [tool_path(GLSLANG), "-D", "-V", "-e", entry, "-S", stage, "-o", str(spv), str(src)],
            f"{name} ({entry}, {stage})",
        )
        return spv.read_bytes()


def spirv_to_glsl(spirv: bytes, *, version: int = 330) -> str:
    """GLSL (desktop, `version`) of a SPIR-V module, through spirv-cross."""
    with tempfile.TemporaryDirectory(prefix="brdf-spv-") as tmp:
        spv = Path(tmp) / "module.spv"
        out = Path(tmp) / "module.glsl"
        spv.write_bytes(spirv)
        _run(
            [
                tool_path(SPIRV_CROSS),
                "--version",
                str(version),
                "--no-es",
                str(spv),
                "--output",
                str(out),
            ],
            "spirv-cross",
        )
        return out.read_text(encoding="utf-8")
