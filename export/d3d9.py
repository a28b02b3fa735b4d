"""Fitted models as Direct3D 9 fixed-function materials (D3DMATERIAL9 + D3DLIGHT9 + states).

Mapping (derivation in the README). Lights carry radiometric colours, Diffuse = Specular =
I / pi (point, spot) or E / pi (directional), Attenuation = (0, 0, 1) (1 / d^2), spot
Theta = 2 beam width, Phi = 2 cutoff, Falloff fitted to Mitsuba's linear-in-angle curve; a
constant environment L becomes D3DRS_AMBIENT = L. Then Lambert is exact: Cd = kd (and
Ca = kd under ambient light), because kd/pi * I cos / d^2 = Cd Ld (N.L) Atten. The specular
lobes are not expressible: fixed-function specular is Cs Ls (N.H)^P Atten, with no
cos(theta_i), no normalisation, and (N.H)^P is Blinn-Phong's shape only (Phong's mirror lobe
and Beckmann have none). For them the export finds the best approximation in the scene:
Power P by a search over a log grid, and Cd, Cs, Ca >= 0 per channel by least squares, on
the per-pixel image of the unit sphere (`export.scene_eval`), and reports its error against
the fitted model's own image (relative L2 and PSNR, unclamped, per-pixel lighting).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf import get_model

from .d3d9_equations import color, d3d_light, global_ambient, light_terms, rgb_of
from .scene_eval import physical_radiance, sphere_view

FIT_RESOLUTION = (128, 128)
_POWER_GRID = np.geomspace(1.0, 1e5, 121)

RENDER_STATES = {
    "D3DRS_LIGHTING": True,
    "D3DRS_SPECULARENABLE": True,
    "D3DRS_LOCALVIEWER": True,
    "D3DRS_NORMALIZENORMALS": True,
    "D3DRS_COLORVERTEX": False,
    "D3DRS_DIFFUSEMATERIALSOURCE": "D3DMCS_MATERIAL",
    "D3DRS_SPECULARMATERIALSOURCE": "D3DMCS_MATERIAL",
    "D3DRS_AMBIENTMATERIALSOURCE": "D3DMCS_MATERIAL",
    "D3DRS_EMISSIVEMATERIALSOURCE": "D3DMCS_MATERIAL",
    "D3DRS_SHADEMODE": "D3DSHADE_GOURAUD",
}


@dataclass(frozen=True)
class FixedFunctionFit:
    """A D3DMATERIAL9 for a fitted model in a scene, and how well it reproduces it there."""

    material: dict
    lights: tuple[dict, ...]
    ambient: tuple[float, float, float]
    exact: bool
    relative_l2: float
    psnr: float
    resolution: tuple[int, int] = FIT_RESOLUTION
    note: str = field(default="")


def material(diffuse, specular, power: float, ambient=None, emissive=(0.0, 0.0, 0.0)) -> dict:
    """A D3DMATERIAL9 record (colours as {r, g, b, a})."""
    return {
        "Diffuse": color(diffuse),
        "Ambient": color(diffuse if ambient is None else ambient),
        "Specular": color(specular),
        "Emissive": color(emissive),
        "Power": float(power),
    }


def _errors(target: np.ndarray, approx: np.ndarray, pixels: int) -> tuple[float, float]:
    diff = approx - target
    rel = float(np.linalg.norm(diff) / max(np.linalg.norm(target), 1e-30))
    mse = float(np.sum(diff * diff) / (3 * pixels))
    peak = float(np.max(target))
    return rel, (math.inf if mse == 0 else 20 * math.log10(peak / math.sqrt(mse)))


def _nonnegative_lstsq(gram: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """min ||A x - b|| with x >= 0 from A^T A and A^T b, for a few columns (every active set
    tried; the best feasible unconstrained solution on a subset is the optimum)."""
    k = len(rhs)
    best, best_gain = np.zeros(k), 0.0
    for size in range(1, k + 1):
        for subset in itertools.combinations(range(k), size):
            idx = list(subset)
            sub = gram[np.ix_(idx, idx)]
            if abs(np.linalg.det(sub)) <= 1e-300:
                continue
            x = np.linalg.solve(sub, rhs[idx])
            gain = float(2 * x @ rhs[idx] - x @ sub @ x)  # ||b||^2 - ||A x - b||^2
            if np.all(x >= 0) and gain > best_gain:
                best, best_gain = np.zeros(k), gain
                best[idx] = x
    return best


@dataclass(frozen=True)
class _Terms:
    """Per-light pieces of the D3D9 sums at the view's points, independent of Power."""

    diffuse: np.ndarray  # (N, 3): sum Ld max(0, N.L) Atten Spot
    specular: tuple  # per light: (Atten Spot, N.H where lit else 0, Ls)


def _terms(view, d3d_lights) -> _Terms:
    diffuse = np.zeros_like(view.normals)
    specular = []
    for light in d3d_lights:
        atten, n_l, lit_n_h = light_terms(
            view.positions, view.normals, view.camera_position, light, 1.0
        )
        diffuse += (atten * n_l)[:, None] * rgb_of(light["Diffuse"])
        specular.append((atten, lit_n_h, rgb_of(light["Specular"])))
    return _Terms(diffuse, tuple(specular))


def _specular(terms: _Terms, power: float) -> np.ndarray:
    total = np.zeros_like(terms.diffuse)
    for atten, n_h, colour in terms.specular:
        total += (atten * np.power(n_h, power))[:, None] * colour
    return total


def _solve(target, columns: list[np.ndarray]):
    """Per channel, non-negative coefficients of `columns` (each (N, 3)) fitting `target`."""
    coefficients = np.zeros((3, 3))
    for c in range(3):
        a = np.stack([col[:, c] for col in columns], axis=-1)
        coefficients[c, : len(columns)] = _nonnegative_lstsq(a.T @ a, a.T @ target[:, c])
    approx = sum(coefficients[:, i] * col for i, col in enumerate(columns))
    return coefficients, approx


def fit_fixed_function(
    model_name: str,
    params: Mapping[str, object],
    lights: Sequence,
    camera,
    *,
    resolution: tuple[int, int] = FIT_RESOLUTION,
) -> FixedFunctionFit:
    """The best D3DMATERIAL9 for the fitted model in the scene given by `lights` and `camera`."""
    model = get_model(model_name)
    p = model.validate(params)
    d3d_lights = tuple(d3d_light(light) for light in lights if light.kind != "constant")
    ga = global_ambient(lights)
    view = sphere_view(camera, resolution)
    target = physical_radiance(model.name, p, view, lights)
    terms = _terms(view, d3d_lights)
    ambient = np.broadcast_to(ga, terms.diffuse.shape)
    pixels = int(view.mask.size)
    if set(p) == {"kd"}:  # Lambert
        mat = material(p["kd"], (0.0, 0.0, 0.0), 1.0)
        approx = p["kd"] * terms.diffuse + p["kd"] * ambient
        rel, psnr = _errors(target, approx, pixels)
        note = "exact (Cd = kd, Ca = kd); remaining error: D3D9's spot falloff is in cos, not angle"
        return FixedFunctionFit(mat, d3d_lights, tuple(ga), True, rel, psnr, resolution, note)
    use_ambient = bool(np.any(ga > 0))
    best = None
    grid = _POWER_GRID
    for _ in range(2):
        for power in grid:
            columns = [terms.diffuse, _specular(terms, power)] + ([ambient] if use_ambient else [])
            coefficients, approx = _solve(target, columns)
            err = float(np.sum((approx - target) ** 2))
            if best is None or err < best[0]:
                best = (err, float(power), coefficients, approx)
        step = grid[1] / grid[0]
        grid = best[1] * np.geomspace(1 / step, step, 21)
    _, power, coefficients, approx = best
    ca = coefficients[:, 2] if use_ambient else coefficients[:, 0]
    mat = material(coefficients[:, 0], coefficients[:, 1], power, ambient=ca)
    rel, psnr = _errors(target, approx, pixels)
    note = (
        "best approximation: fixed-function specular has no cos(theta_i), no normalisation "
        f"and only the (N.H)^P shape ({model.name} has none)"
    )
    return FixedFunctionFit(mat, d3d_lights, tuple(ga), False, rel, psnr, resolution, note)


def gl_equivalent(fit: FixedFunctionFit) -> dict:
    """The same material and lights for OpenGL's fixed function (glMaterial / glLight)."""
    m = fit.material
    lights = []
    for light in fit.lights:
        entry = {
            "GL_DIFFUSE": light["Diffuse"],
            "GL_SPECULAR": light["Specular"],
            "GL_AMBIENT": light["Ambient"],
            "GL_CONSTANT_ATTENUATION": light["Attenuation0"],
            "GL_LINEAR_ATTENUATION": light["Attenuation1"],
            "GL_QUADRATIC_ATTENUATION": light["Attenuation2"],
        }
        if light["Type"] == "D3DLIGHT_DIRECTIONAL":
            d = light["Direction"]
            entry["GL_POSITION"] = [-d["x"], -d["y"], -d["z"], 0.0]
        else:
            pos = light["Position"]
            entry["GL_POSITION"] = [pos["x"], pos["y"], pos["z"], 1.0]
        if light["Type"] == "D3DLIGHT_SPOT":
            d = light["Direction"]
            entry["GL_SPOT_DIRECTION"] = [d["x"], d["y"], d["z"]]
            entry["GL_SPOT_CUTOFF"] = math.degrees(light["Phi"] / 2)
            entry["GL_SPOT_EXPONENT"] = 0.0
        lights.append({"name": light["Name"], **entry})
    return {
        "glMaterial": {
            "GL_DIFFUSE": m["Diffuse"],
            "GL_AMBIENT": m["Ambient"],
            "GL_SPECULAR": m["Specular"],
            "GL_EMISSION": m["Emissive"],
            "GL_SHININESS": min(m["Power"], 128.0),
        },
        "glLight": lights,
        "GL_LIGHT_MODEL_AMBIENT": color(fit.ambient),
        "GL_LIGHT_MODEL_LOCAL_VIEWER": True,
        "note": "GL_SHININESS is limited to [0, 128]; GL_SPOT_EXPONENT is cos^e, not D3D9's "
        "cone falloff (0 keeps the full cone)",
    }


def d3d9_document(record: Mapping, fit: FixedFunctionFit, scene: str) -> dict:
    """The ``.d3d9.json`` content for a params record and its fixed-function fit."""
    return {
        "material": record.get("material"),
        "model": record["model"],
        "scene": scene,
        "D3DMATERIAL9": fit.material,
        "D3DLIGHT9": list(fit.lights),
        "render_states": {**RENDER_STATES, "D3DRS_AMBIENT": color(fit.ambient)},
        "coordinates": "world space of the scene (right-handed, y up); fixed-function lighting "
        "is invariant under the view transform, so set these with an identity world matrix "
        "and the scene's camera (flip z for a left-handed set-up)",
        "exact": fit.exact,
        "in_scene_error": {
            "relative_l2": fit.relative_l2,
            "psnr": fit.psnr if math.isfinite(fit.psnr) else None,
            "resolution": list(fit.resolution),
            "lighting": "per pixel, unclamped, against the fitted model's own image",
        },
        "note": fit.note,
        "opengl": gl_equivalent(fit),
    }


def write_d3d9(record: Mapping, out_dir, stem: str, *, lights, camera, scene: str):
    """Write ``<stem>.d3d9.json``: the D3DMATERIAL9 fitted to the record in the scene, the
    scene's D3DLIGHT9 and render states, and the in-scene error of the fixed-function fit.

    **Arguments:**

    - `record`: a params.json record (``model``, ``params``; ``material`` is recorded).
    - `out_dir`: the existing folder.
    - `stem`: the file's name before ``.d3d9.json``.
    - `lights`: the scene's light records (read by attribute).
    - `camera`: the scene's camera record.
    - `scene`: the scene's name, recorded in the file.

    **Returns:**

    ``([path], info)``: info holds ``exact`` (whether fixed function reproduces the model)
    and the in-scene error.
    """
    import json
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    fit = fit_fixed_function(record["model"], record["params"], lights, camera)
    document = d3d9_document(record, fit, scene)
    path = Path(out_dir) / f"{stem}.d3d9.json"
    write_text_atomic(path, json.dumps(document, indent=2) + "\n")
    return [path], {"exact": fit.exact, **document["in_scene_error"]}
