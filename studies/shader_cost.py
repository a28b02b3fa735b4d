"""What a model costs where the material is drawn: the instructions of its exported shader.

A model's cost is the number of SPIR-V instructions of a fragment shader that evaluates its
exported GLSL ``brdf()`` once (`export.glsl.brdf_function`, the parameters as uniforms so
that no fitted value is folded away), compiled by ``glslangValidator -G`` and optimised by
``spirv-opt -O`` (inlined, constants folded, dead code removed): every instruction in the
functions of the module, counted once. It is a static count, not a timing, so an order by it
never depends on timing noise, and it is what every pixel of every light pays in an engine
(the JAX evaluation time of the fitting engine is not: it put Blinn-Phong's pow behind the
Beckmann lobe's exp).

`SHADER_INSTRUCTIONS` holds the counts measured once (glslang 12.0.0, SPIRV-Tools v2023.1);
regenerate them with::

    .venv/bin/python -m studies.shader_cost

which prints the table to paste here (and checks it against the one in the file).
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from brdf.registry import MODELS, get_model

SHADER_INSTRUCTIONS: Mapping[str, int] = {
    "lambert": 37,
    "phong": 82,
    "blinn-phong": 72,
    "torrance-sparrow": 83,
    "ggx": 92,
    "ggx-f82": 103,
    "gltf": 101,
    "gltf-clearcoat": 154,
    "ggx-two-lobe": 133,
}
"""Registry model -> SPIR-V instructions of one ``brdf()`` evaluation (see the module
docstring; `measure_shader_instructions` regenerates it)."""

_MAIN = """\
layout(location = 0) in vec3 v_wi;
layout(location = 1) in vec3 v_wo;
layout(location = 0) out vec4 frag_color;

void main() {
    frag_color = vec4(brdf(normalize(v_wi), normalize(v_wo)), 1.0);
}
"""


def cost_shader(model_name: str) -> str:
    """The GLSL 450 fragment shader whose instructions are the model's cost."""
    from export.glsl import brdf_function
    from export.shader_source import const_name

    model = get_model(model_name)
    uniforms = "".join(
        f"uniform {'vec3' if p.colour else 'float'} {const_name(p.name)};\n"
        for p in model.parameters
    )
    return "#version 450\n" + uniforms + brdf_function(model.name) + "\n" + _MAIN


def count_instructions(disassembly: str) -> int:
    """Instructions between ``OpFunction`` and ``OpFunctionEnd`` (both counted)."""
    count, inside = 0, False
    for line in disassembly.splitlines():
        words = line.split("=")[-1].split()
        op = words[0] if words else ""
        inside = inside or op == "OpFunction"
        count += bool(inside and op)
        inside = inside and op != "OpFunctionEnd"
    return count


def measure_shader_instructions(models: Iterable[str] | None = None) -> dict[str, int]:
    """Model -> instructions, measured now (needs glslangValidator, spirv-opt, spirv-dis)."""
    from export.compile import ShaderCompileError, tool_path

    glslang = tool_path("glslangValidator")
    counts = {}
    with tempfile.TemporaryDirectory(prefix="brdf-cost-") as tmp:
        for name in models or MODELS:
            source = Path(tmp) / f"{name}.frag"
            raw, optimised = Path(tmp) / f"{name}.spv", Path(tmp) / f"{name}.opt.spv"
            source.write_text(cost_shader(name), encoding="utf-8")
            steps = [
                [glslang, "-G", "--auto-map-locations", "-o", str(raw), str(source)],
                ["spirv-opt", "-O", str(raw), "-o", str(optimised)],
                ["spirv-dis", "--no-header", str(optimised)],
            ]
            for step in steps:
                done = subprocess.run(step, capture_output=True, text=True, check=False)
                if done.returncode != 0:
                    first = (done.stdout + done.stderr).strip().splitlines()[:1]
                    raise ShaderCompileError(f"{name}: {step[0]} failed ({' '.join(first)})")
            counts[get_model(name).name] = count_instructions(done.stdout)
    return counts


def model_cost(model_name: str) -> int:
    """The stated cost of a registry model (`SHADER_INSTRUCTIONS`)."""
    return SHADER_INSTRUCTIONS[get_model(model_name).name]


def main() -> int:
    measured = measure_shader_instructions()
    print("SHADER_INSTRUCTIONS: Mapping[str, int] = {")
    for name, count in measured.items():
        print(f'    "{name}": {count},')
    print("}")
    stale = {k: v for k, v in measured.items() if SHADER_INSTRUCTIONS.get(k) != v}
    print("the table in studies/shader_cost.py is " + ("stale" if stale else "up to date"))
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
