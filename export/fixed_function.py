"""The Direct3D 9 / OpenGL 1.x fixed-function pipeline as the hardware draws it, in numpy.

The stages (MicrosoftDocs ``direct3d9/mathematics-of-lighting.md`` and the D3D9 vertex
outputs oD0 / oD1; OpenGL 2.1 section 2.14 with ``GL_SEPARATE_SPECULAR_COLOR``, the primary
and secondary colours; Wine's wined3d fixed-function shader writes the same:
``ffp_varying_diffuse = clamp(...)``, ``ffp_varying_specular = clamp(...)``):

1. Per vertex, lighting (`lit_vertices`): with Atten, Spot and Ldir of each light,

       diffuse  = Ca (Ga + sum La Atten Spot) + sum Cd Ld max(N.Ldir, 0) Atten Spot + Ce
       specular = sum Cs Ls max(N.H, 0)^P Atten Spot, where N.Ldir > 0

   D3D9 lights are `D3DLIGHT9` records (`export.d3d9_equations.light_terms`: Theta, Phi,
   Falloff); OpenGL lights are ``glLight`` records (`gl_light_terms`: GL_SPOT_EXPONENT,
   GL_SPOT_CUTOFF, cos^e falloff).
2. Each colour saturated to [0, 1] on its own.
3. Each interpolated over the triangle on its own, perspective-correct (Gouraud); with flat
   shading the provoking vertex's colour fills the triangle (the first vertex in D3D9, the
   last in OpenGL).
4. Added per pixel and saturated (the specular add follows the texture stages; there is no
   texture here).
5. Written to an 8-bit-per-channel back buffer (``D3DFMT_X8R8G8B8``, ``GL_RGBA8``) with sRGB
   writes on (``D3DRS_SRGBWRITEENABLE``, ``GL_FRAMEBUFFER_SRGB``), so that the linear
   radiance it holds is displayed as such: sRGB-encoded, rounded to the nearest k / 255
   (`framebuffer`).

D3DCOLOR where D3D9 has one: ``D3DRS_AMBIENT`` (Ga) is a D3DCOLOR, 8 bits per channel,
saturated (`d3dcolor`); the material and light colours are D3DCOLORVALUE floats (any value).
OpenGL's GL_LIGHT_MODEL_AMBIENT is a float colour.

`rasterize` finds, per pixel centre, the triangle of a `Mesh` seen there and the
perspective-correct weights of its vertices, with the camera of the scenes (Mitsuba's
``perspective``, fov on x, ``look_at``; row 0 at the top), so that the same mesh drawn by
OpenGL (`scenes.raster`) covers the same pixels.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from brdf import InvalidParameterError

from .d3d9_equations import light_terms, normalize, rgb_of

APIS = ("d3d9", "opengl")
FRAMEBUFFER_BITS = 8
MAX_CANDIDATES = 50_000_000
"""Most (triangle, pixel) pairs `rasterize` tests; a larger mesh or film is refused."""


def check_api(api: str) -> str:
    if api not in APIS:
        raise InvalidParameterError(f"api must be one of {', '.join(APIS)}, got {api!r}")
    return api


def d3dcolor_channels(rgb) -> tuple[int, int, int]:
    """The 8-bit channels of a D3DCOLOR holding `rgb`: saturated to [0, 1], rounded."""
    values = np.clip(np.nan_to_num(np.asarray(rgb, dtype=np.float64), nan=0.0), 0.0, 1.0)
    r, g, b = (int(v) for v in np.floor(values * 255.0 + 0.5))
    return r, g, b


def d3dcolor(rgb, alpha: int = 255) -> str:
    """``D3DCOLOR_ARGB(alpha, r, g, b)`` of `rgb` as ``0xAARRGGBB``."""
    r, g, b = d3dcolor_channels(rgb)
    return f"0x{alpha:02X}{r:02X}{g:02X}{b:02X}"


def d3dcolor_rgb(rgb) -> np.ndarray:
    """The colour a D3DCOLOR of `rgb` stands for: channels / 255."""
    return np.asarray(d3dcolor_channels(rgb), dtype=np.float64) / 255.0


def framebuffer(
    values: np.ndarray, bits: int | None = FRAMEBUFFER_BITS, *, srgb: bool = True
) -> np.ndarray:
    """The linear values an sRGB back buffer (``D3DRS_SRGBWRITEENABLE``, GL_FRAMEBUFFER_SRGB)
    of `bits` per channel holds for `values` in [0, 1]: encoded with the sRGB curve, rounded
    to k / (2^bits - 1), decoded (with `srgb` False: rounded as they are; `bits` None: a
    float buffer, unchanged)."""
    if bits is None:
        return values
    levels = float(2**bits - 1)
    x = np.clip(values, 0.0, 1.0)
    if not srgb:
        return np.floor(x * levels + 0.5) / levels
    return srgb_decode(np.floor(srgb_encode(x) * levels + 0.5) / levels)


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve (IEC 61966-2-1) of values clamped to [0, 1]."""
    x = np.clip(np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_decode(code: np.ndarray) -> np.ndarray:
    """Linear values of sRGB-encoded values in [0, 1] (the inverse of `srgb_encode`)."""
    c = np.asarray(code, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


# --- Geometry ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh: `positions` and unit `normals` (V, 3) float64 per vertex, `faces`
    (F, 3) vertex indices. Face normals (flat) are vertices split per face."""

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        positions = np.asarray(self.positions, dtype=np.float64)
        normals = normalize(np.asarray(self.normals, dtype=np.float64))
        faces = np.asarray(self.faces, dtype=np.int64)
        if positions.ndim != 2 or positions.shape[1] != 3 or normals.shape != positions.shape:
            raise InvalidParameterError("mesh positions and normals must be (V, 3) arrays")
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.size == 0:
            raise InvalidParameterError("mesh faces must be a non-empty (F, 3) array")
        if faces.min() < 0 or faces.max() >= len(positions):
            raise InvalidParameterError("mesh faces index vertices that do not exist")
        for name, value in (("positions", positions), ("normals", normals), ("faces", faces)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)


@dataclass(frozen=True, eq=False)
class Coverage:
    """What each covered pixel sees of a mesh: `mask` (H, W), and per covered pixel in
    row-major order the `face`, its three `vertices` and their perspective-correct `weights`
    (N, 3), summing to 1; `camera_position` (3,)."""

    mask: np.ndarray
    face: np.ndarray
    vertices: np.ndarray
    weights: np.ndarray
    camera_position: np.ndarray

    def interpolate(self, per_vertex: np.ndarray) -> np.ndarray:
        """(N, k) per pixel: the weighted sum of the per-vertex values (V, k)."""
        return np.einsum("nj,njk->nk", self.weights, per_vertex[self.vertices])

    def provoking(self, per_vertex: np.ndarray, api: str) -> np.ndarray:
        """(N, k): the value of each pixel's triangle's provoking vertex (flat shading)."""
        column = 0 if check_api(api) == "d3d9" else 2
        return per_vertex[self.vertices[:, column]]

    def restricted(self) -> tuple[np.ndarray, Coverage]:
        """(used, coverage): the mesh vertices the pixels see, and this coverage with its
        vertices indexed into them (to light only those)."""
        used, index = np.unique(self.vertices, return_inverse=True)
        local = Coverage(
            self.mask, self.face, index.reshape(self.vertices.shape), self.weights,
            self.camera_position,
        )  # fmt: skip
        return used, local

    def image(self, values: np.ndarray) -> np.ndarray:
        """(H, W, k) with `values` (N, k) at the covered pixels and 0 elsewhere."""
        out = np.zeros((*self.mask.shape, values.shape[-1]))
        out[self.mask] = values
        return out


def camera_frame(camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(origin, right, up, forward) of a scene camera record (Mitsuba's look_at)."""
    origin = np.asarray(camera.origin, dtype=np.float64)
    forward = normalize(np.asarray(camera.target, dtype=np.float64) - origin)
    right = normalize(np.cross(forward, np.asarray(camera.up, dtype=np.float64)))
    return origin, right, np.cross(right, forward), forward


def rasterize(mesh: Mesh, camera, resolution: tuple[int, int]) -> Coverage:
    """Per pixel centre, the nearest triangle of `mesh` that covers it (depth test), and the
    perspective-correct weights of its vertices there."""
    width, height = (int(v) for v in resolution)
    origin, right, up, forward = camera_frame(camera)
    tan_x = math.tan(math.radians(camera.fov_x_deg) / 2)
    tan_y = tan_x * height / width
    rel = mesh.positions - origin
    depth = rel @ forward
    front = depth > 1e-6
    safe = np.where(front, depth, 1.0)
    sx = ((rel @ right) / safe / tan_x + 1.0) * 0.5 * width  # pixel units, x to the right
    sy = (1.0 - (rel @ up) / safe / tan_y) * 0.5 * height  # row 0 at the top
    faces = mesh.faces[np.all(front[mesh.faces], axis=1)]
    fx, fy = sx[faces], sy[faces]
    x0 = np.maximum(np.ceil(fx.min(axis=1) - 0.5), 0).astype(np.int64)
    x1 = np.minimum(np.floor(fx.max(axis=1) - 0.5), width - 1).astype(np.int64)
    y0 = np.maximum(np.ceil(fy.min(axis=1) - 0.5), 0).astype(np.int64)
    y1 = np.minimum(np.floor(fy.max(axis=1) - 0.5), height - 1).astype(np.int64)
    nx, ny = np.maximum(x1 - x0 + 1, 0), np.maximum(y1 - y0 + 1, 0)
    counts = nx * ny
    total = int(counts.sum())
    if total > MAX_CANDIDATES:
        raise InvalidParameterError(
            f"rasterize: {total} triangle-pixel pairs to test, more than {MAX_CANDIDATES}"
        )
    tri = np.repeat(np.arange(len(faces)), counts)
    local = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    px = x0[tri] + local % nx[tri] + 0.5
    py = y0[tri] + local // nx[tri] + 0.5
    ax, ay = fx[tri, 0], fy[tri, 0]
    bx, by = fx[tri, 1], fy[tri, 1]
    cx, cy = fx[tri, 2], fy[tri, 2]
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    ok = np.abs(area) > 1e-300
    area = np.where(ok, area, 1.0)
    l0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
    l1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
    l2 = 1.0 - l0 - l1
    screen = np.stack([l0, l1, l2], axis=-1)
    inside = ok & np.all(screen >= -1e-12, axis=1)
    tri, px, py, screen = tri[inside], px[inside], py[inside], screen[inside]
    inverse_w = 1.0 / depth[faces[tri]]
    weights = screen * inverse_w
    z = 1.0 / weights.sum(axis=1)  # eye depth at the pixel
    weights *= z[:, None]
    pixel = (py - 0.5).astype(np.int64) * width + (px - 0.5).astype(np.int64)
    order = np.lexsort((z, pixel))
    pixel, tri, weights = pixel[order], tri[order], weights[order]
    first = np.ones(len(pixel), dtype=bool)
    first[1:] = pixel[1:] != pixel[:-1]
    pixel, tri, weights = pixel[first], tri[first], weights[first]
    mask = np.zeros(height * width, dtype=bool)
    mask[pixel] = True
    # the pixels are sorted, so they are in the row-major order of `mask`
    return Coverage(mask.reshape(height, width), tri, faces[tri], weights, origin)


# --- Lighting ---------------------------------------------------------------------------------


def _gl_vector(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def gl_light_terms(positions, normals, camera_position, light: Mapping, power: float):
    """Per point (N,): att * spot, max(0, N.L) and the specular max(N.H, 0)^s factor of a
    ``glLight`` record (GL_POSITION w = 0: directional; GL_SPOT_CUTOFF 180: no spot;
    otherwise spot = max(-L.d, 0)^GL_SPOT_EXPONENT inside the cutoff cone, 0 outside)."""
    p = np.asarray(positions, dtype=np.float64)
    n = normalize(np.asarray(normals, dtype=np.float64))
    position = _gl_vector(light["GL_POSITION"])
    if position[3] == 0.0:
        ldir = np.broadcast_to(normalize(position[:3]), p.shape)
        atten = np.ones(len(p))
    else:
        to_light = position[:3] / position[3] - p
        d = np.linalg.norm(to_light, axis=-1)
        ldir = to_light / d[:, None]
        k0, k1, k2 = (
            float(light[f"GL_{k}_ATTENUATION"]) for k in ("CONSTANT", "LINEAR", "QUADRATIC")
        )
        atten = 1.0 / (k0 + k1 * d + k2 * d * d)
        cutoff = float(light.get("GL_SPOT_CUTOFF", 180.0))
        if cutoff != 180.0:
            axis = normalize(_gl_vector(light["GL_SPOT_DIRECTION"]))
            cos_angle = -ldir @ axis
            exponent = float(light["GL_SPOT_EXPONENT"])
            inside = cos_angle >= math.cos(math.radians(cutoff))
            atten = atten * np.where(inside, np.maximum(cos_angle, 0.0) ** exponent, 0.0)
    n_l = np.sum(n * ldir, axis=-1)
    h = normalize(normalize(np.asarray(camera_position, dtype=np.float64) - p) + ldir)
    n_h = np.sum(n * h, axis=-1)
    lit = n_l > 0
    spec = np.where(lit, np.power(np.maximum(np.where(lit, n_h, 1.0), 0.0), power), 0.0)
    return atten, np.maximum(n_l, 0.0), spec


def _light_colour(light: Mapping, api: str, key: str) -> np.ndarray:
    if api == "d3d9":
        return rgb_of(light[key])
    return rgb_of(light[f"GL_{key.upper()}"])


@dataclass(frozen=True, eq=False)
class LightSums:
    """The light sums of the lighting equations at some points, independent of the
    material's colours: (N, 3) each, for one specular exponent."""

    ambient: np.ndarray  # Ga + sum La Atten Spot
    diffuse: np.ndarray  # sum Ld max(N.L, 0) Atten Spot
    specular: np.ndarray  # sum Ls (N.H)^P Atten Spot, where N.L > 0


def light_sums(
    positions, normals, camera_position, lights: Sequence[Mapping], ambient, power: float, api
) -> LightSums:
    """The `LightSums` at the points for D3DLIGHT9 (`api` "d3d9") or glLight records."""
    check_api(api)
    terms = light_terms if api == "d3d9" else gl_light_terms
    count = len(np.asarray(positions))
    total_ambient = np.broadcast_to(np.asarray(ambient, dtype=np.float64), (count, 3)).copy()
    diffuse = np.zeros((count, 3))
    specular = np.zeros((count, 3))
    for light in lights:
        atten, n_l, spec = terms(positions, normals, camera_position, light, power)
        total_ambient += atten[:, None] * _light_colour(light, api, "Ambient")
        diffuse += (atten * n_l)[:, None] * _light_colour(light, api, "Diffuse")
        specular += (atten * spec)[:, None] * _light_colour(light, api, "Specular")
    return LightSums(total_ambient, diffuse, specular)


def material_colours(material: Mapping, api: str) -> dict[str, np.ndarray]:
    """Ambient, Diffuse, Specular, Emissive (RGB) and Power of a D3DMATERIAL9 or glMaterial."""
    if check_api(api) == "d3d9":
        out = {k: rgb_of(material[k]) for k in ("Ambient", "Diffuse", "Specular", "Emissive")}
        return {**out, "Power": float(material["Power"])}
    keys = {"Ambient": "GL_AMBIENT", "Diffuse": "GL_DIFFUSE", "Specular": "GL_SPECULAR"}
    out = {k: rgb_of(material[v]) for k, v in keys.items()}
    return {
        **out,
        "Emissive": rgb_of(material["GL_EMISSION"]),
        "Power": float(material["GL_SHININESS"]),
    }


def lit_points(
    positions, normals, camera_position, material: Mapping, lights: Sequence[Mapping], ambient,
    api: str,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(diffuse, specular) (N, 3) at points with normals, before saturation (stage 1)."""
    m = material_colours(material, api)
    sums = light_sums(positions, normals, camera_position, lights, ambient, m["Power"], api)
    diffuse = m["Ambient"] * sums.ambient + m["Diffuse"] * sums.diffuse + m["Emissive"]
    return diffuse, m["Specular"] * sums.specular


def lit_vertices(
    mesh: Mesh, camera_position, material: Mapping, lights: Sequence[Mapping], ambient, api: str
) -> tuple[np.ndarray, np.ndarray]:
    """(diffuse, specular) (V, 3) at the mesh's vertices, before saturation (stage 1)."""
    return lit_points(mesh.positions, mesh.normals, camera_position, material, lights, ambient, api)


def draw_pixels(
    coverage: Coverage,
    diffuse: np.ndarray,
    specular: np.ndarray,
    *,
    api: str = "d3d9",
    shading: str = "gouraud",
    clamp: bool = True,
    bits: int | None = FRAMEBUFFER_BITS,
) -> np.ndarray:
    """(N, 3) pixel values (stages 2 to 5) from per-vertex `diffuse` and `specular` (V, 3):
    each saturated (unless not `clamp`), interpolated (``gouraud``) or taken from the
    provoking vertex (``flat``), added, saturated and stored with `bits` per channel."""
    if shading not in ("gouraud", "flat"):
        raise InvalidParameterError(f"shading must be gouraud or flat, got {shading!r}")
    if clamp:
        diffuse, specular = np.clip(diffuse, 0.0, 1.0), np.clip(specular, 0.0, 1.0)
    pick = coverage.interpolate if shading == "gouraud" else (lambda v: coverage.provoking(v, api))
    total = pick(diffuse) + pick(specular)
    if not clamp:
        return total
    return framebuffer(np.clip(total, 0.0, 1.0), bits)


def draw(
    mesh: Mesh,
    camera,
    resolution: tuple[int, int],
    material: Mapping,
    lights: Sequence[Mapping],
    ambient=(0.0, 0.0, 0.0),
    *,
    api: str = "d3d9",
    shading: str = "gouraud",
    clamp: bool = True,
    bits: int | None = FRAMEBUFFER_BITS,
) -> np.ndarray:
    """(H, W, 3) image of `mesh` lit by fixed function: every stage of the module docstring.

    **Arguments:**

    - `mesh`: the object (`Mesh`), world coordinates.
    - `camera`: the scene's camera record (``origin``, ``target``, ``up``, ``fov_x_deg``).
    - `resolution`: (width, height) in pixels.
    - `material`: a D3DMATERIAL9 record (d3d9) or a glMaterial record (opengl).
    - `lights`: D3DLIGHT9 records (d3d9) or glLight records (opengl).
    - `ambient`: Ga, the global ambient (D3DRS_AMBIENT as the colour it stands for, or
      GL_LIGHT_MODEL_AMBIENT).
    - `api`: ``"d3d9"`` or ``"opengl"``: the light records' form and flat shading's
      provoking vertex.
    - `shading`: ``"gouraud"`` or ``"flat"``.
    - `clamp`: saturate as the hardware does (False: the unclamped sums, a float buffer).
    - `bits`: bits per channel of the back buffer (None: float).
    """
    coverage = rasterize(mesh, camera, resolution)
    diffuse, specular = lit_vertices(mesh, coverage.camera_position, material, lights, ambient, api)
    pixels = draw_pixels(
        coverage, diffuse, specular, api=api, shading=shading, clamp=clamp, bits=bits
    )
    return coverage.image(pixels)


# --- Errors -----------------------------------------------------------------------------------


def relative_l2_psnr(target: np.ndarray, approx: np.ndarray, peak: float) -> tuple[float, float]:
    """(||approx - target|| / ||target||, PSNR in dB with `peak`); inf PSNR when equal."""
    diff = np.asarray(approx, dtype=np.float64) - target
    norm = float(np.linalg.norm(target))
    error = float(np.linalg.norm(diff))
    rel = (0.0 if error == 0.0 else math.inf) if norm == 0.0 else error / norm
    mse = error * error / max(diff.size, 1)
    psnr = math.inf if mse == 0 or peak <= 0 else 20 * math.log10(peak / math.sqrt(mse))
    return rel, psnr


def image_errors(target: np.ndarray, drawn: np.ndarray, exposure: float = 1.0) -> dict:
    """How far a fixed-function image is from the target radiance image.

    `drawn` holds what the pipeline writes (radiance / `exposure`, in [0, 1]); `target` the
    radiance. Linear: `exposure` x drawn against target (relative L2, PSNR with peak =
    max(target)). Display-referred: both at the exposure (target / `exposure`), clamped to
    [0, 1] and sRGB-encoded (relative L2, PSNR with peak 1).
    """
    target = np.asarray(target, dtype=np.float64)
    drawn = np.asarray(drawn, dtype=np.float64)
    linear = relative_l2_psnr(target, exposure * drawn, float(np.max(target, initial=0.0)))
    display = relative_l2_psnr(srgb_encode(target / exposure), srgb_encode(drawn), 1.0)
    return {
        "linear": {"relative_l2": linear[0], "psnr": linear[1]},
        "display": {"relative_l2": display[0], "psnr": display[1]},
    }
