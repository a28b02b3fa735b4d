"""Fitted models as Direct3D 9 fixed-function materials (D3DMATERIAL9 + D3DLIGHT9 + states),
and the same for OpenGL 1.x (glMaterial + glLight), fitted to what the pipeline draws.

Mapping (derivation in docs/realtime.md). Lights carry radiometric colours divided by an exposure
s: Diffuse = Specular = I / (pi s) (point, spot) or E / (pi s) (directional), Attenuation =
(0, 0, 1) (1 / d^2), spot Theta = 2 beam width, Phi = 2 cutoff, Falloff fitted to Mitsuba's
linear-in-angle curve; a constant environment L becomes D3DRS_AMBIENT = L / s, a D3DCOLOR
(8 bits per channel, saturated at 1; the material's Ambient carries the rest). The drawn
image is radiance / s: s = the largest value of the fitted model's image in the scene (1
when it is at most 1, rounded up to two significant digits), so the highlight fits in [0, 1].

Fixed function lights each vertex, saturates the diffuse and the specular colour to [0, 1]
each, interpolates them separately and adds them per pixel (`export.fixed_function`). Lambert
maps exactly per vertex (Cd = kd, Ca = kd); the specular lobes do not: fixed-function
specular is Cs Ls (N.H)^P Atten, with no cos(theta_i), no normalisation, and (N.H)^P is
Blinn-Phong's shape only. For them the export fits, in the scene, the material whose image
*as the pipeline draws it* is closest to the fitted model's own image (least squares in
linear radiance): Power P by a search over a log grid, and per channel Cd, Cs (and Ca under
ambient light) >= 0 by Gauss-Newton on the saturated, interpolated image, started from the
unclamped least-squares solution and scaled copies of it. The OpenGL section is fitted on
its own, within GL's limits (GL_SHININESS <= 128, the cos^e spot, a float ambient).

Errors are of the image the pipeline draws (8-bit sRGB back buffer) against the fitted model's
per-pixel image on the same mesh: linear (exposure x drawn against the radiance) and
display-referred (both at the exposure, clamped to [0, 1], sRGB-encoded).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf import InvalidParameterError, get_model

from .d3d9_equations import (
    GL_MAX_SPOT_EXPONENT,
    check_d3d_light,
    color,
    d3d_light,
    gl_light,
    global_ambient,
    light_terms,
    rgb_of,
)
from .fixed_function import (
    Coverage,
    Mesh,
    check_api,
    d3dcolor,
    d3dcolor_rgb,
    draw_pixels,
    gl_light_terms,
    image_errors,
    lit_points,
    rasterize,
)
from .scene_eval import SphereView, physical_radiance

FIT_RESOLUTION = (128, 128)
GL_MAX_SHININESS = 128.0
"""OpenGL's limit of GL_SHININESS: [0, 128]."""
CLOSE_RELATIVE_L2 = 0.1
"""A fixed-function image within this relative L2 of the model's image, linear and
display-referred, is called close (the in-scene tolerance `fit --scene --select` uses by
default)."""
_POWER_GRID = {"d3d9": np.geomspace(1.0, 1e5, 16), "opengl": np.geomspace(1.0, 128.0, 8)}
_GN_STEPS = 12
_GOLDEN_STEPS = 8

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
    "D3DRS_SRGBWRITEENABLE": True,
}
GL_STATES = {
    "GL_LIGHTING": True,
    "GL_NORMALIZE": True,
    "GL_COLOR_MATERIAL": False,
    "GL_LIGHT_MODEL_LOCAL_VIEWER": True,
    "GL_LIGHT_MODEL_COLOR_CONTROL": "GL_SEPARATE_SPECULAR_COLOR",
    "glShadeModel": "GL_SMOOTH",
    "GL_FRAMEBUFFER_SRGB": True,
}
"""OpenGL states assumed; GL_SEPARATE_SPECULAR_COLOR (OpenGL 1.2) keeps the specular colour
apart as D3D9 does: with the default GL_SINGLE_COLOR it is added and saturated per vertex."""


@dataclass(frozen=True)
class FixedFunctionFit:
    """A fixed-function material for a fitted model in a scene (one API), and how well the
    image the pipeline draws with it reproduces the model's image there."""

    api: str
    """``"d3d9"`` or ``"opengl"``."""
    material: dict
    """D3DMATERIAL9 (d3d9) or glMaterial (opengl) record."""
    lights: tuple[dict, ...]
    """D3DLIGHT9 or glLight records, colours divided by the exposure."""
    ambient: tuple[float, float, float]
    """The global ambient as drawn: the colour D3DRS_AMBIENT's D3DCOLOR stands for, or
    GL_LIGHT_MODEL_AMBIENT."""
    exposure: float
    """s: the lights are the radiometric ones / s, the drawn image is radiance / s."""
    exact: bool
    """Whether the per-vertex colours are the model's own (Lambert)."""
    errors: Mapping
    """``{"linear": {"relative_l2", "psnr"}, "display": {...}}`` (`fixed_function.image_errors`)."""
    resolution: tuple[int, int] = FIT_RESOLUTION
    vertices: int = 0
    """Vertices of the scene's mesh."""
    note: str = field(default="")

    @property
    def relative_l2(self) -> float:
        return float(self.errors["linear"]["relative_l2"])

    @property
    def psnr(self) -> float:
        return float(self.errors["linear"]["psnr"])

    @property
    def close(self) -> bool:
        display = float(self.errors["display"]["relative_l2"])
        return max(self.relative_l2, display) <= CLOSE_RELATIVE_L2


def material(diffuse, specular, power: float, ambient=None, emissive=(0.0, 0.0, 0.0)) -> dict:
    """A D3DMATERIAL9 record (colours as {r, g, b, a})."""
    return {
        "Diffuse": color(diffuse),
        "Ambient": color(diffuse if ambient is None else ambient),
        "Specular": color(specular),
        "Emissive": color(emissive),
        "Power": float(power),
    }


def gl_material(diffuse, specular, shininess: float, ambient=None) -> dict:
    """A glMaterial record (front and back: GL_FRONT_AND_BACK)."""
    return {
        "GL_AMBIENT": color(diffuse if ambient is None else ambient),
        "GL_DIFFUSE": color(diffuse),
        "GL_SPECULAR": color(specular),
        "GL_EMISSION": color((0.0, 0.0, 0.0)),
        "GL_SHININESS": float(shininess),
    }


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


def exposure_for(target: np.ndarray) -> float:
    """s = max(1, max(target)), rounded up to two significant digits."""
    top = float(np.max(target, initial=0.0))
    if not top > 1.0:
        return 1.0
    place = math.floor(math.log10(top)) - 1
    return float(round(math.ceil(top / 10.0**place * (1 - 1e-12)) * 10.0**place, -place))


# --- The fit ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Problem:
    """The light sums at the vertices the pixels see, and the target per pixel, one API."""

    coverage: Coverage  # its vertices re-indexed into the used ones
    ambient: np.ndarray  # (U, 3) Ga + sum La Atten Spot
    diffuse: np.ndarray  # (U, 3) sum Ld max(N.L, 0) Atten Spot
    lit: tuple  # per light: (Atten Spot (U,), N.H where lit else 0 (U,), Ls (3,))
    target: np.ndarray  # (N, 3) radiance / exposure

    def specular(self, power: float) -> np.ndarray:
        total = np.zeros_like(self.diffuse)
        for atten, n_h, colour in self.lit:
            total += (atten * np.power(n_h, power))[:, None] * colour
        return np.where(total < 1e-30, 0.0, total)  # no subnormal numbers: they are slow


def _problem(mesh: Mesh, coverage: Coverage, lights, ambient, api, target) -> _Problem:
    used, local = coverage.restricted()
    p, n = mesh.positions[used], mesh.normals[used]
    terms = light_terms if api == "d3d9" else gl_light_terms
    key = (lambda k: k) if api == "d3d9" else (lambda k: f"GL_{k.upper()}")
    total_ambient = np.broadcast_to(np.asarray(ambient, dtype=np.float64), p.shape).copy()
    diffuse = np.zeros_like(p)
    lit = []
    for light in lights:
        atten, n_l, n_h = terms(p, n, coverage.camera_position, light, 1.0)
        total_ambient += atten[:, None] * rgb_of(light[key("Ambient")])
        diffuse += (atten * n_l)[:, None] * rgb_of(light[key("Diffuse")])
        lit.append((atten, n_h, rgb_of(light[key("Specular")])))
    return _Problem(local, total_ambient, diffuse, tuple(lit), target)


class _Channels:
    """Clamped least squares of the three channels at once: per channel c, pixel =
    sat(W sat(D_c x_c) + W sat(s_c x_s,c)) against the target; x_c >= 0 (Cd, Ca, Cs)."""

    def __init__(self, coverage: Coverage, d_columns: np.ndarray, s_columns, target):
        self.vertices, self.weights = coverage.vertices, coverage.weights
        self.d, self.s, self.t = d_columns, s_columns, target  # (U, 3, k), (U, 3), (N, 3)

    def _interp(self, values: np.ndarray) -> np.ndarray:
        w = self.weights.reshape(self.weights.shape + (1,) * (values.ndim - 1))
        return sum(w[:, j] * values[self.vertices[:, j]] for j in range(3))

    def evaluate(self, x: np.ndarray, jacobian: bool = False):
        """Residual (N, 3) at coefficients `x` (3, k + 1); with the Jacobian (N, 3, k + 1)."""
        u = np.einsum("uck,ck->uc", self.d, x[:, :-1])
        v = self.s * x[:, -1]
        pixel = self._interp(np.minimum(u, 1.0)) + self._interp(np.minimum(v, 1.0))
        residual = np.minimum(pixel, 1.0) - self.t
        if not jacobian:
            return residual
        open_d = (u < 1.0)[..., None] * self.d
        open_s = ((v < 1.0) * self.s)[..., None]
        j = self._interp(np.concatenate([open_d, open_s], axis=-1))
        return residual, j * (pixel < 1.0)[..., None]

    def costs(self, x: np.ndarray) -> np.ndarray:
        """(3,) sums of squared residuals per channel."""
        r = self.evaluate(x)
        return np.einsum("nc,nc->c", r, r)

    def linear_start(self) -> np.ndarray:
        """Per channel, the unclamped least-squares solution (the sums interpolated)."""
        a = self._interp(np.concatenate([self.d, self.s[..., None]], axis=-1))  # (N, 3, k+1)
        gram = np.einsum("nci,ncj->cij", a, a)
        rhs = np.einsum("nci,nc->ci", a, self.t)
        return np.stack([_nonnegative_lstsq(gram[c], rhs[c]) for c in range(3)])

    def solve(self, starts: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The best of the `starts` (each (3, k + 1)) per channel, refined by Gauss-Newton."""
        costs = np.stack([self.costs(x) for x in starts])  # (S, 3)
        pick = np.argmin(costs, axis=0)
        x = np.stack([starts[pick[c]][c] for c in range(3)])
        return self._gauss_newton(x)

    def _gauss_newton(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, j = self.evaluate(x, jacobian=True)
        cost = np.einsum("nc,nc->c", r, r)
        active = np.ones(3, dtype=bool)
        for _ in range(_GN_STEPS):
            gram = np.einsum("nci,ncj->cij", j, j)
            rhs = np.einsum("nci,nc->ci", j, np.einsum("nci,ci->nc", j, x) - r)
            y = np.stack([_nonnegative_lstsq(gram[c], rhs[c]) for c in range(3)])
            step = np.where(active, 1.0, 0.0)
            moved = np.zeros(3, dtype=bool)
            for _ in range(8):
                trial = x + step[:, None] * (y - x)
                trial_cost = self.costs(trial)
                better = active & ~moved & (trial_cost < cost * (1 - 1e-9))
                x = np.where(better[:, None], trial, x)
                cost = np.where(better, trial_cost, cost)
                moved |= better
                step = np.where(moved, 0.0, step * 0.5)
                if np.all(moved | ~active):
                    break
            active &= moved
            if not active.any():
                break
            r, j = self.evaluate(x, jacobian=True)
        return x, cost


def _fit_power(problem: _Problem, power: float, use_ambient: bool, previous=None):
    """Per channel coefficients (3, 3) (Cd, Ca, Cs; Ca 0 without ambient) and the cost."""
    spec = problem.specular(power)
    d = problem.diffuse[..., None]
    if use_ambient:
        d = np.concatenate([d, problem.ambient[..., None]], axis=-1)
    channels = _Channels(problem.coverage, d, spec, problem.target)
    x0 = channels.linear_start()
    starts = [x0] + ([previous] if previous is not None else [])
    for k in (2, 4, 6, 8):  # the specular scaled down (a highlight that saturates), or all
        starts.append(np.concatenate([x0[:, :-1], x0[:, -1:] * 4.0**-k / 4.0**-1], axis=1))
    starts += [x0 * 0.5, x0 * 0.125]
    x, cost = channels.solve(starts)
    coefficients = np.zeros((3, 3))
    coefficients[:, 0], coefficients[:, 2] = x[:, 0], x[:, -1]
    if use_ambient:
        coefficients[:, 1] = x[:, 1]
    return coefficients, float(np.sum(cost)), x


def _search_power(problem: _Problem, use_ambient: bool, api: str):
    """Power on a coarse log grid, then a golden-section search around the best."""
    results = {}

    def at(power: float):
        if power not in results:
            near = min(results, key=lambda q: abs(math.log(q / power)), default=None)
            warm = None if near is None else results[near][2]
            results[power] = _fit_power(problem, power, use_ambient, warm)
        return results[power][1]

    grid = [float(p) for p in _POWER_GRID[api]]
    costs = [at(p) for p in grid]
    i = int(np.argmin(costs))
    lo, hi = math.log(grid[max(i - 1, 0)]), math.log(grid[min(i + 1, len(grid) - 1)])
    ratio = (math.sqrt(5) - 1) / 2
    a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    for _ in range(_GOLDEN_STEPS):
        if at(math.exp(a)) <= at(math.exp(b)):
            hi, b = b, a
            a = hi - ratio * (hi - lo)
        else:
            lo, a = a, b
            b = lo + ratio * (hi - lo)
    best = min(results, key=lambda q: results[q][1])
    return best, results[best][0]


def _scene_lights(lights: Sequence, exposure: float, api: str) -> tuple[dict, ...]:
    records = tuple(
        d3d_light(light, scale=exposure) for light in lights if light.kind != "constant"
    )
    return records if api == "d3d9" else tuple(gl_light(r) for r in records)


@dataclass(frozen=True)
class _CameraKey:
    origin: tuple
    target: tuple
    up: tuple
    fov_x_deg: float


def _camera_key(camera) -> _CameraKey:
    return _CameraKey(
        tuple(map(float, camera.origin)), tuple(map(float, camera.target)),
        tuple(map(float, camera.up)), float(camera.fov_x_deg),
    )  # fmt: skip


@functools.lru_cache(maxsize=8)
def _coverage(mesh: Mesh, camera: _CameraKey, resolution: tuple[int, int]) -> Coverage:
    """`rasterize`, once per (mesh object, camera, resolution): the D3D9 and OpenGL fits of
    every record in a scene see the same pixels."""
    return rasterize(mesh, camera, resolution)


def target_image(model_name: str, params: Mapping, coverage: Coverage, mesh: Mesh, lights):
    """(N, 3): the fitted model's radiance per pixel, lit at the interpolated point with the
    interpolated normal (as ``raster --shading pixel`` draws the mesh)."""
    points = coverage.interpolate(mesh.positions)
    normals = coverage.interpolate(mesh.normals)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    view = SphereView(coverage.mask, points, normals, coverage.camera_position)
    return physical_radiance(model_name, params, view, lights)


def fit_fixed_function(
    model_name: str,
    params: Mapping[str, object],
    lights: Sequence,
    camera,
    mesh: Mesh,
    *,
    api: str = "d3d9",
    resolution: tuple[int, int] = FIT_RESOLUTION,
    exposure: float | None = None,
) -> FixedFunctionFit:
    """The fixed-function material whose image, as the pipeline draws it, is closest to the
    fitted model's image in the scene given by `lights`, `camera` and `mesh`.

    **Arguments:**

    - `model_name`, `params`: the fitted model.
    - `lights`: the scene's light records (`scenes.scene_defs`, read by attribute).
    - `camera`: the scene's camera record.
    - `mesh`: the scene's object as the pipeline draws it (`fixed_function.Mesh`).
    - `api`: ``"d3d9"`` (D3DMATERIAL9, D3DLIGHT9, Power unbounded) or ``"opengl"``
      (glMaterial, glLight, GL_SHININESS <= 128).
    - `resolution`: (width, height) of the comparison.
    - `exposure`: s, the lights' scale (radiance = s x the drawn value); None: `exposure_for`
      the model's image, so that its highlight fits in [0, 1]; 1 keeps the scene's own
      radiometry, and the highlight clips as a display clips it.

    **Returns:**

    A `FixedFunctionFit` (material, lights, exposure, errors, note).
    """
    check_api(api)
    model = get_model(model_name)
    p = model.validate(params)
    coverage = _coverage(mesh, _camera_key(camera), tuple(resolution))
    if not coverage.mask.any():
        raise InvalidParameterError("the scene's camera sees none of the mesh")
    target = target_image(model.name, p, coverage, mesh, lights)
    if exposure is None:
        exposure = exposure_for(target)
    elif not (isinstance(exposure, int | float) and math.isfinite(exposure) and exposure > 0):
        raise InvalidParameterError(f"exposure must be a finite number > 0, got {exposure!r}")
    exposure = float(exposure)
    records = _scene_lights(lights, exposure, api)
    radiance = global_ambient(lights) / exposure
    ambient = d3dcolor_rgb(radiance) if api == "d3d9" else radiance
    use_ambient = bool(np.any(radiance > 0))
    carried = np.divide(radiance, ambient, out=np.ones(3), where=ambient > 0)
    if set(p) == {"kd"}:  # Lambert: exact per vertex
        kd = np.asarray(p["kd"], dtype=np.float64)
        coefficients, power = np.stack([kd, kd * carried, np.zeros(3)], axis=1), 1.0
        exact = True
    else:
        problem = _problem(mesh, coverage, records, ambient, api, target / exposure)
        power, coefficients = _search_power(problem, use_ambient, api)
        exact = False
    ca = coefficients[:, 1] if use_ambient else coefficients[:, 0]
    if api == "d3d9":
        mat = material(coefficients[:, 0], coefficients[:, 2], power, ambient=ca)
    else:
        mat = gl_material(coefficients[:, 0], coefficients[:, 2], power, ambient=ca)
    used, local = coverage.restricted()  # only the vertices the pixels see are lit
    diffuse, specular = lit_points(
        mesh.positions[used], mesh.normals[used], coverage.camera_position, mat, records,
        ambient, api,
    )  # fmt: skip
    drawn = draw_pixels(local, diffuse, specular, api=api)
    errors = image_errors(target, drawn, exposure)
    fit = FixedFunctionFit(
        api, mat, records, tuple(float(v) for v in ambient), exposure, exact, errors,
        tuple(resolution), len(mesh.positions),
    )  # fmt: skip
    return FixedFunctionFit(**{**fit.__dict__, "note": _note(fit, model.name)})


def _note(fit: FixedFunctionFit, model: str) -> str:
    linear, display = fit.errors["linear"], fit.errors["display"]
    numbers = (
        f"relative L2 {linear['relative_l2']:.3g} linear, {display['relative_l2']:.3g} "
        "display-referred"
    )
    if fit.exact:
        head = (
            "the material is exact per vertex (Cd = kd, Ca = kd); what is left is Gouraud "
            "interpolation and the lights' own shape (the spot's falloff)"
        )
    else:
        shape = (
            "" if model == "blinn-phong" else f", and only the (N.H)^P shape, which {model} lacks"
        )
        head = (
            "best approximation: fixed-function specular has no cos(theta_i) and no "
            f"normalisation{shape}"
        )
    if not fit.close:
        return (
            f"cannot come close: as the pipeline draws it (per vertex, each colour saturated "
            f"to [0, 1], 8-bit), the best {fit.api} material is {numbers} from the model's "
            f"image ({head})"
        )
    return f"{head}; as the pipeline draws it: {numbers}"


# --- The files --------------------------------------------------------------------------------


def _error_record(fit: FixedFunctionFit) -> dict:
    def finite(value):
        return float(value) if math.isfinite(value) else None

    return {
        "linear": {
            "relative_l2": finite(fit.errors["linear"]["relative_l2"]),
            "psnr": finite(fit.errors["linear"]["psnr"]),
        },
        "display_referred": {
            "relative_l2": finite(fit.errors["display"]["relative_l2"]),
            "psnr": finite(fit.errors["display"]["psnr"]),
        },
        "close": fit.close,
        "resolution": list(fit.resolution),
        "drawn": "as the pipeline draws it: the scene's mesh "
        f"({fit.vertices} vertices) lit per vertex, the diffuse and the specular colour "
        "each saturated to [0, 1], interpolated separately, added per pixel, 8-bit sRGB back "
        "buffer; linear: exposure x the drawn image against the fitted model's per-pixel "
        "image; display-referred: both at the exposure, clamped to [0, 1], sRGB-encoded "
        "(PSNR peak 1)",
    }


def gl_section(fit: FixedFunctionFit) -> dict:
    """The ``opengl`` section of a d3d9 document: its own fit (`api` ``"opengl"``)."""
    if fit.api != "opengl":
        raise InvalidParameterError(f"the opengl section needs an opengl fit, got {fit.api}")
    return {
        "glMaterial": fit.material,
        "glLight": list(fit.lights),
        "GL_LIGHT_MODEL_AMBIENT": color(fit.ambient),
        "states": GL_STATES,
        "exposure": fit.exposure,
        "in_scene_error": _error_record(fit),
        "note": fit.note + "; fitted on its own for OpenGL's limits: GL_SHININESS <= 128, "
        "the spot as GL_SPOT_CUTOFF = the outer cone with a cos^e GL_SPOT_EXPONENT fitted to "
        "Mitsuba's falloff",
    }


def d3d9_document(record: Mapping, fit: FixedFunctionFit, scene: str, gl_fit=None) -> dict:
    """The ``.d3d9.json`` content for a params record, its D3D9 fit and its OpenGL fit."""
    for light in fit.lights:
        check_d3d_light(light)
    if gl_fit is not None:
        for light in gl_fit.lights:
            check_gl_light(light)
        if gl_fit.material["GL_SHININESS"] > GL_MAX_SHININESS:
            raise InvalidParameterError("GL_SHININESS must be in [0, 128]")
    return {
        "material": record.get("material"),
        "model": record["model"],
        "scene": scene,
        "D3DMATERIAL9": fit.material,
        "D3DLIGHT9": list(fit.lights),
        "render_states": {**RENDER_STATES, "D3DRS_AMBIENT": d3dcolor(fit.ambient)},
        "exposure": fit.exposure,
        "exposure_note": "the lights' colours are the radiometric ones divided by the "
        "exposure s (by default the peak of the fitted model's image, so that the highlight "
        "fits in [0, 1]): the drawn image times s is radiance (D3DRS_AMBIENT is the "
        "environment radiance / s, a D3DCOLOR)",
        "coordinates": "world space of the scene (right-handed, y up); fixed-function lighting "
        "is invariant under the view transform, so set these with an identity world matrix "
        "and the scene's camera (flip z for a left-handed set-up)",
        "exact": fit.exact,
        "in_scene_error": _error_record(fit),
        "note": fit.note,
        "opengl": None if gl_fit is None else gl_section(gl_fit),
    }


def check_gl_light(light: Mapping) -> Mapping:
    """`light` when glLight takes it: attenuation factors >= 0 and not all 0, GL_SPOT_EXPONENT
    in [0, 128], GL_SPOT_CUTOFF in [0, 90] or 180 (GL_INVALID_VALUE otherwise)."""
    name = light.get("name", "light")
    factors = [light[f"GL_{k}_ATTENUATION"] for k in ("CONSTANT", "LINEAR", "QUADRATIC")]
    if any(not math.isfinite(k) or k < 0 or math.copysign(1.0, k) < 0 for k in factors):
        raise InvalidParameterError(f"glLight {name}: attenuation factors must be >= 0")
    if not any(factors):
        raise InvalidParameterError(f"glLight {name}: attenuation factors are all 0")
    cutoff = light.get("GL_SPOT_CUTOFF", 180.0)
    if not (0.0 <= cutoff <= 90.0 or cutoff == 180.0):
        raise InvalidParameterError(f"glLight {name}: GL_SPOT_CUTOFF must be in [0, 90] or 180")
    if not 0.0 <= light.get("GL_SPOT_EXPONENT", 0.0) <= GL_MAX_SPOT_EXPONENT:
        raise InvalidParameterError(f"glLight {name}: GL_SPOT_EXPONENT must be in [0, 128]")
    return light


def write_d3d9(
    record: Mapping,
    out_dir,
    stem: str,
    *,
    lights,
    camera,
    mesh,
    scene: str,
    resolution: tuple[int, int] = FIT_RESOLUTION,
    exposure: float | None = None,
):
    """Write ``<stem>.d3d9.json``: the D3DMATERIAL9 fitted to the record in the scene, the
    scene's D3DLIGHT9 and render states, the OpenGL equivalent fitted for OpenGL's limits,
    and the in-scene errors of both as their pipelines draw them.

    **Arguments:**

    - `record`: a params.json record (``model``, ``params``; ``material`` is recorded).
    - `out_dir`: the existing folder.
    - `stem`: the file's name before ``.d3d9.json``.
    - `lights`: the scene's light records (read by attribute).
    - `camera`: the scene's camera record.
    - `mesh`: the scene's object (`fixed_function.Mesh`).
    - `scene`: the scene's name, recorded in the file.
    - `resolution`: (width, height) of the in-scene comparison.
    - `exposure`: the lights' scale s (None: the highlight fits in [0, 1]; see
      `fit_fixed_function`).

    **Returns:**

    ``([path], info)``: info holds ``exact``, ``exposure``, ``close``, the linear
    ``relative_l2`` / ``psnr``, the ``display_relative_l2`` / ``display_psnr``, the note, and
    ``opengl`` (the same for the OpenGL fit).
    """
    import json
    from pathlib import Path

    from brdf.outputs import write_text_atomic

    fits = {
        api: fit_fixed_function(
            record["model"],
            record["params"],
            lights,
            camera,
            mesh,
            api=api,
            resolution=resolution,
            exposure=exposure,
        )  # fmt: skip
        for api in ("d3d9", "opengl")
    }
    document = d3d9_document(record, fits["d3d9"], scene, fits["opengl"])
    path = Path(out_dir) / f"{stem}.d3d9.json"
    write_text_atomic(path, json.dumps(document, indent=2) + "\n")
    return [path], {**fit_info(fits["d3d9"]), "opengl": fit_info(fits["opengl"])}


def fit_info(fit: FixedFunctionFit) -> dict:
    """The numbers `brdf-fit export` prints for a fit."""
    error = _error_record(fit)
    return {
        "exact": fit.exact,
        "exposure": fit.exposure,
        "close": fit.close,
        "relative_l2": error["linear"]["relative_l2"],
        "psnr": error["linear"]["psnr"],
        "display_relative_l2": error["display_referred"]["relative_l2"],
        "display_psnr": error["display_referred"]["psnr"],
        "note": fit.note,
    }
