"""MaterialX's own GLSL of the exported documents, run on Mesa and compared with the JAX model.

For each case, `export.materialx_doc` builds the record's document, MaterialX's
``GlslShaderGenerator`` writes its shaders (one directional light, no environment), the pixel
shader compiles with ``glslangValidator`` (and, with its vertex shader, as a Mesa program), and
its body runs on Mesa llvmpipe as a vertex shader (the ``VertexData`` inputs as attributes,
``out1`` captured by transform feedback) once per direction pair: the light fixed at +z, each
pair's shading frame rotated so that wi is +z, the view position at the origin and the
surface point at -wo. The output is f_r cos theta_i of MaterialX's BSDF; divided by cos
theta_i it is compared with the float64 JAX model over the shader tests' direction pairs
(those above the horizon).

Two numbers per case: ``raw``, MaterialX against the model as it is, and ``compensated``,
MaterialX against the model times MaterialX's GGX energy compensation
1 + F (1 - E(mu_o)) / E(mu_o) (E from MaterialX's analytic fit, `ggx_energy_compensation`),
which is the only difference of OpenPBR's metal lobe from ``ggx`` / ``ggx-f82`` and of glTF's
metal from ``gltf``; for a dielectric no such single factor exists, and the raw difference is
the difference of the lobes (exact Fresnel, the layered diffuse's darkening).

Run ``.venv/bin/python -m studies.materialx_check`` to print the table.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from brdf import get_model

CASES: tuple[tuple[str, str, dict], ...] = (
    ("diffuse", "lambert", {"kd": [0.8, 0.4, 0.1]}),
    ("chrome", "ggx-f82", {"kd": [0.0] * 3, "ks": [1.0] * 3, "roughness": 0.09,
                           "f0": [0.55, 0.55, 0.57], "f82": [0.6, 0.6, 0.65]}),
    ("rough-metal", "ggx-f82", {"kd": [0.0] * 3, "ks": [0.8] * 3, "roughness": 0.5,
                                "f0": [0.95, 0.64, 0.54], "f82": [0.9, 0.8, 0.7]}),
    ("gold", "ggx", {"kd": [0.0] * 3, "ks": [1.0] * 3, "roughness": 0.1,
                     "f0": [1.0, 0.71, 0.29]}),
    ("plastic", "ggx", {"kd": [0.5, 0.1, 0.1], "ks": [1.0] * 3, "roughness": 0.2,
                        "f0": [0.04] * 3}),
    ("plastic", "ggx-f82", {"kd": [0.5, 0.1, 0.1], "ks": [1.0] * 3, "roughness": 0.2,
                            "f0": [0.04] * 3, "f82": [1.0] * 3}),
    ("gold", "gltf", {"base_color": [1.0, 0.71, 0.29], "metallic": 1.0, "roughness": 0.3}),
    ("plastic", "gltf", {"base_color": [0.5, 0.1, 0.1], "metallic": 0.0, "roughness": 0.45}),
)  # fmt: skip
"""(material, model, parameters) of the check: metals where OpenPBR's metal lobe is the
model's up to the energy compensation, dielectrics where the lobes differ."""


@dataclass(frozen=True)
class Agreement:
    """One material of one case: MaterialX's GLSL on Mesa against the float64 JAX model."""

    material: str
    model: str
    shader: str
    """The MaterialX material (``M_<stem>`` OpenPBR, ``..._gltf_pbr`` glTF's own)."""
    lobe: str
    raw: float
    """Largest relative difference over the pairs (values above 1e-3 of the largest)."""
    raw_median: float
    raw_within_60: float
    """Largest relative difference over the pairs with both directions within 60 degrees of
    the normal."""
    compensated: float
    """The same against the model times MaterialX's energy compensation."""
    compensation_max: float
    """Largest factor of that compensation over the pairs."""


def ggx_directional_albedo(cos_o, alpha, f0, f90):
    """MaterialX's ``mx_ggx_dir_albedo_analytic`` (its rational fit), in numpy."""
    x, y = np.asarray(cos_o, dtype=np.float64), np.asarray(alpha, dtype=np.float64)
    x2, y2 = x * x, y * y
    c = np.array([
        [0.1003, 0.9345, 1.0, 1.0], [-0.6303, -2.323, -1.765, 0.2281],
        [9.748, 2.229, 8.263, 15.94], [-2.038, -3.748, 11.53, -55.83],
        [29.34, 1.424, 28.96, 13.08], [-8.245, -0.7684, -7.507, 41.26],
        [-26.44, 1.436, -36.11, 54.9], [19.99, 0.2913, 15.86, 300.2],
        [-5.448, 0.6286, 33.37, -285.1],
    ])  # fmt: skip
    terms = np.stack(np.broadcast_arrays(1.0, x, y, x * y, x2, y2, x2 * y, x * y2, x2 * y2), -1)
    r = terms @ c
    a = np.clip(r[..., 0] / r[..., 2], 0.0, 1.0)
    b = np.clip(r[..., 1] / r[..., 3], 0.0, 1.0)
    return np.asarray(f0) * a[..., None] + np.asarray(f90) * b[..., None]


def ggx_energy_compensation(cos_o, alpha, fresnel):
    """MaterialX's ``mx_ggx_energy_compensation``: 1 + F (1 - E) / E, E the lobe's albedo."""
    e = ggx_directional_albedo(np.clip(cos_o, 1e-8, 1.0), alpha, 1.0, 1.0)
    return 1.0 + fresnel * (1.0 - e) / e


def vertex_program(pixel_source: str) -> str:
    """The generated pixel shader as a vertex shader: ``VertexData`` from attributes
    ``a_normal``, ``a_tangent``, ``a_position``, ``out1`` a transform-feedback output, and
    ``fwidth`` 0 (used only by the subsurface lobe, of weight 0 in these documents)."""
    block = re.search(r"in VertexData\s*\{(.*?)\}\s*vd;", pixel_source, re.S)
    if block is None:
        raise ValueError("no 'in VertexData { ... } vd;' block in the generated pixel shader")
    fields = re.findall(r"(vec[234]|float)\s+(\w+);", block.group(1))
    names = {"normalWorld": "a_normal", "tangentWorld": "a_tangent", "positionWorld": "a_position"}
    attributes = "".join(f"in {t} {names.get(n, 'a_' + n)};\n" for t, n in fields)
    struct = (
        "struct VertexDataT {\n" + "".join(f"    {t} {n};\n" for t, n in fields) + "};\n"
        "VertexDataT vd;\n"
    )
    source = pixel_source.replace(block.group(0), attributes + struct)
    # only the subsurface lobe (weight 0 here) reads derivatives, which a vertex shader lacks
    source = re.sub(r"(#version[^\n]*\n)", r"\1#define fwidth(x) ((x) * 0.0)\n", source, count=1)
    fill = ", ".join(names.get(n, "a_" + n) for _, n in fields)
    return source.replace(
        "void main()\n{\n",
        f"void main()\n{{\n    vd = VertexDataT({fill});\n    gl_Position = vec4(0.0, 0.0, 0.0, 1.0);\n",
        1,
    )


def rotated_frames(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    """Per pair, the frame rotated so that wi is +z: world normal, tangent and the point at
    -wo (the view position at the origin, the light's direction -z)."""
    helper = np.where(np.abs(wi[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    b1 = np.cross(helper, wi)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(wi, b1)
    basis = np.stack([b1, b2, wi], axis=1)  # rows: the new x, y, z in local coordinates
    return {
        "a_normal": basis[:, :, 2],
        "a_tangent": basis[:, :, 0],
        "a_position": -np.einsum("nij,nj->ni", basis, wo),
    }


def run_on_mesa(pixel_source: str, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """MaterialX's f_r cos theta_i at each pair (N, 3) float32, through transform feedback."""
    from scenes.raster.gl import transform_feedback

    def prepare(program):
        for name, value in (
            ("u_numActiveLightSources", 1), ("u_lightData[0].type", 1),
            ("u_lightData[0].direction", (0.0, 0.0, -1.0)), ("u_lightData[0].color", (1.0, 1.0, 1.0)),
            ("u_lightData[0].intensity", 1.0), ("u_viewPosition", (0.0, 0.0, 0.0)),
        ):  # fmt: skip
            if name in program:
                program[name].value = value

    out = transform_feedback(
        vertex_program(pixel_source), rotated_frames(wi, wo), "out1", prepare=prepare
    )
    return out[:, :3].astype(np.float64)


def compile_pixel_shader(pixel_source: str) -> None:
    """glslangValidator on the generated pixel shader (`ShaderCompileError` when it fails)."""
    from export.compile import compile_glsl

    compile_glsl(pixel_source, "frag")


def check_case(material: str, model_name: str, params: Mapping, wi, wo) -> list[Agreement]:
    """Every material of one record's document: compiled, run on Mesa, compared."""
    from export.materialx_doc import (
        generate_glsl,
        material_names,
        materialx_document,
        openpbr_mapping,
        validate_document,
    )
    from scenes.raster.gl import gl_context

    model = get_model(model_name)
    p = model.validate(params)
    stem = f"{material}.{model.name}"
    doc = materialx_document({"material": material, "model": model.name, "params": p}, stem)
    validate_document(doc)
    _, _, lobe = openpbr_mapping(model.name, p)
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    wi, wo = wi[up], wo[up]
    exact = model.evaluate(p, wi, wo)
    expected, comp = exact, np.ones_like(exact)
    if lobe == "metal":  # f_r = ks F V D (+ 0 diffuse): the compensation of F at wo
        alpha = float(p["roughness"]) ** (2 if model.name.startswith("gltf") else 1)
        lobe_value = _ggx_lobe(alpha, wi, wo)[:, None]
        fresnel = exact / np.maximum(lobe_value, 1e-300) / _weight(model.name, p)
        comp = ggx_energy_compensation(wo[:, 2], alpha, np.clip(fresnel, 0.0, 1.0))
        expected = exact * comp
    results = []
    for name in material_names(stem, model.name):
        vertex, pixel = generate_glsl(doc, name)
        compile_pixel_shader(pixel)
        gl_context().program(vertex_shader=vertex, fragment_shader=pixel).release()
        value = run_on_mesa(pixel, wi, wo) / wi[:, 2:3]
        raw = _relative(value, exact)
        near = (wi[:, 2] > 0.5) & (wo[:, 2] > 0.5)
        raw_near = _relative(value[near], exact[near])
        compensated = _relative(value, expected) if lobe == "metal" else np.array([np.nan])
        results.append(Agreement(
            material, model.name, name, lobe, float(np.max(raw)), float(np.median(raw)),
            float(np.max(raw_near)), float(np.max(compensated)), float(np.max(comp)),
        ))  # fmt: skip
    return results


def _weight(model_name: str, p: Mapping) -> np.ndarray:
    """The scale of the metal lobe's Fresnel: ks (ggx models; specular_weight = mean(ks))."""
    return np.mean(p["ks"]) if "ks" in p else 1.0


def _ggx_lobe(alpha: float, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """D G2 / (4 cos_i cos_o) of GGX at alpha (the model's own, float64)."""
    ggx = get_model("ggx")
    params = {"kd": np.zeros(3), "ks": np.ones(3), "roughness": alpha, "f0": np.ones(3)}
    return ggx.evaluate(ggx.validate(params), wi, wo)[:, 0]


def _relative(value: np.ndarray, reference: np.ndarray) -> np.ndarray:
    keep = np.abs(reference) > 1e-3 * np.abs(reference).max()
    return np.abs(value - reference)[keep] / np.abs(reference)[keep]


def run_checks(cases=CASES) -> list[Agreement]:
    """Every case of `cases` over the shader tests' direction pairs."""
    wi, wo = check_pairs()
    rows = []
    for material, model_name, params in cases:
        rows += check_case(material, model_name, params, wi, wo)
    return rows


def check_pairs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mirror pairs from normal incidence to 1e-2 rad above the horizon, offsets from them,
    and seeded random pairs on the upper hemisphere, float64 (N, 3)."""
    rng = np.random.default_rng(seed)

    def sph(theta, phi):
        return np.stack(
            [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1
        )

    pairs_i, pairs_o = [], []
    for theta in (0.0, 0.3, 0.8, 1.2, 1.5, np.pi / 2 - 1e-2):
        for delta in (0.0, 1e-3, 1e-2, 3e-2, 0.1, 0.3):
            if theta + delta < np.pi / 2:
                pairs_i.append(sph(theta + delta, 0.4 + np.pi))
                pairs_o.append(sph(theta, 0.4))
    theta = np.arccos(rng.uniform(0.05, 1.0, (2, 300)))
    phi = rng.uniform(0.0, 2 * np.pi, (2, 300))
    wi = np.concatenate([np.array(pairs_i), sph(theta[0], phi[0])])
    wo = np.concatenate([np.array(pairs_o), sph(theta[1], phi[1])])
    return wi, wo


def main() -> int:
    from scenes.raster.gl import renderer_name

    print(f"MaterialX GLSL on {renderer_name()} against the float64 JAX model")
    print(f"{'material':<12} {'model':<8} {'shader':<32} {'lobe':<10} "
          f"{'raw max':>9} {'median':>9} {'<=60 deg':>9} {'comp. max':>10} {'E-comp max':>10}")  # fmt: skip
    for r in run_checks():
        print(f"{r.material:<12} {r.model:<8} {r.shader:<32} {r.lobe:<10} {r.raw:>9.2e} "
              f"{r.raw_median:>9.2e} {r.raw_within_60:>9.2e} {r.compensated:>10.2e} "
              f"{r.compensation_max:>10.4f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
