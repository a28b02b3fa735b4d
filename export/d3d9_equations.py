"""The Direct3D 9 fixed-function lighting equations in numpy, and scene lights as D3DLIGHT9.

Equations (MicrosoftDocs ``direct3d9/attenuation-and-spotlight-factor.md``,
``specular-lighting.md``, ``diffuse-lighting.md``, ``ambient-lighting.md``; the same as Wine's
``wined3d`` fixed-function shader), per vertex or pixel with position P, unit normal N,
camera Cp, and for each light i with Ldir the unit vector towards the light:

    Atten = 1 / (att0 + att1 d + att2 d^2) (point, spot; 0 beyond Range), 1 (directional)
    Spot  = 1 if rho > cos(Theta/2), 0 if rho <= cos(Phi/2),
            else ((rho - cos(Phi/2)) / (cos(Theta/2) - cos(Phi/2)))^Falloff,
            rho = dot(normalize(Direction), -Ldir); 1 for point and directional lights
    Ambient  = Ca (Ga + sum La Atten Spot)
    Diffuse  = Cd sum Ld max(0, N.Ldir) Atten Spot
    Specular = Cs sum Ls (N.H)^P Atten Spot, where N.Ldir > 0 and N.H > 0;
               H = normalize(normalize(Cp - P) + Ldir) (LOCALVIEWER)
    colour   = Ambient + Diffuse + Emissive (oD0), specular = Specular (oD1), each clamped
               to [0, 1]; ``clamp=False`` skips the clamps. The pipeline interpolates the
               two over a triangle on their own and adds them per pixel
               (`export.fixed_function`); at one point that is their clamped sum.

A directional light's Direction is the direction the light travels, so Ldir = -Direction.
Records are dicts shaped as the structs: colours ``{"r", "g", "b", "a"}``, vectors
``{"x", "y", "z"}``, angles in radians.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence

import numpy as np

from brdf import InvalidParameterError

D3D_RANGE_MAX = math.sqrt(np.finfo(np.float32).max)
"""The largest Range D3D9 accepts (sqrt(FLT_MAX)): no range limit."""
GL_MAX_SPOT_EXPONENT = 128.0
"""OpenGL's limit of GL_SPOT_EXPONENT (and of GL_SHININESS): [0, 128]."""

LIGHT_TYPES = {
    "point": "D3DLIGHT_POINT",
    "spot": "D3DLIGHT_SPOT",
    "directional": "D3DLIGHT_DIRECTIONAL",
}


def color(rgb, alpha: float = 1.0) -> dict:
    r, g, b = (float(v) for v in rgb)
    return {"r": r, "g": g, "b": b, "a": float(alpha)}


def vector(xyz) -> dict:
    x, y, z = (float(v) for v in xyz)
    return {"x": x, "y": y, "z": z}


def rgb_of(c: Mapping) -> np.ndarray:
    return np.array([c["r"], c["g"], c["b"]], dtype=np.float64)


def xyz_of(v: Mapping) -> np.ndarray:
    return np.array([v["x"], v["y"], v["z"]], dtype=np.float64)


def mitsuba_spot_curve(theta: np.ndarray, beam: float, cutoff: float) -> np.ndarray:
    """Mitsuba's spot falloff at angle `theta` from the axis (radians): 1, linear, 0."""
    inside = np.where(theta <= beam, 1.0, (cutoff - theta) / (cutoff - beam))
    return np.where(theta < cutoff, inside, 0.0)


def d3d_spot_curve(theta: np.ndarray, theta_full: float, phi_full: float, falloff: float):
    """D3D9's spot factor at angle `theta` from the axis; Theta, Phi are full cone angles."""
    rho = np.cos(theta)
    inner, outer = math.cos(theta_full / 2), math.cos(phi_full / 2)
    base = np.clip((rho - outer) / (inner - outer), 0.0, 1.0)
    return np.where(rho > inner, 1.0, np.where(rho <= outer, 0.0, base**falloff))


@functools.cache
def best_spot_falloff(beam: float, cutoff: float) -> float:
    """Falloff making D3D9's cosine-space curve closest (L2 over solid angle) to Mitsuba's."""
    theta = np.linspace(beam, cutoff, 512)
    weight = np.sin(theta)
    target = mitsuba_spot_curve(theta, beam, cutoff)
    grid = np.geomspace(0.25, 4.0, 801)
    errors = [
        np.sum(weight * (d3d_spot_curve(theta, 2 * beam, 2 * cutoff, f) - target) ** 2)
        for f in grid
    ]
    return float(grid[int(np.argmin(errors))])


def gl_spot_curve(theta: np.ndarray, cutoff: float, exponent: float) -> np.ndarray:
    """OpenGL's spot factor at angle `theta` from the axis: cos^exponent inside `cutoff`."""
    return np.where(theta <= cutoff, np.cos(theta) ** exponent, 0.0)


@functools.cache
def best_gl_spot_exponent(beam: float, cutoff: float) -> float:
    """GL_SPOT_EXPONENT in [0, 128] making cos^e inside the cutoff closest (L2 over solid
    angle, from the axis to the cutoff) to Mitsuba's curve."""
    theta = np.linspace(0.0, cutoff, 512)
    weight = np.sin(theta)
    target = mitsuba_spot_curve(theta, beam, cutoff)
    grid = np.linspace(0.0, GL_MAX_SPOT_EXPONENT, 2561)
    errors = [np.sum(weight * (gl_spot_curve(theta, cutoff, e) - target) ** 2) for e in grid]
    return float(grid[int(np.argmin(errors))])


def d3d_light(light, *, falloff: float | None = None, scale: float = 1.0) -> dict:
    """The D3DLIGHT9 record of a scene light (point, directional or spot): radiometric
    Diffuse = Specular = I / pi (or E / pi), Attenuation2 = 1, so that Cd = kd is Lambert;
    the colours divided by `scale` (an exposure: the drawn image is radiance / scale)."""
    if light.kind not in LIGHT_TYPES:
        raise InvalidParameterError(f"a {light.kind!r} light has no D3DLIGHT9 form")
    zero = color((0.0, 0.0, 0.0), 0.0)
    record = {
        "Name": light.name,
        "Type": LIGHT_TYPES[light.kind],
        "Ambient": zero,
        "Position": vector((0, 0, 0)),
        "Direction": vector((0, 0, 0)),
        "Range": D3D_RANGE_MAX,
        "Falloff": 0.0,
        "Attenuation0": 0.0,
        "Attenuation1": 0.0,
        "Attenuation2": 1.0,
        "Theta": 0.0,
        "Phi": 0.0,
    }
    if light.kind == "directional":
        scaled = np.asarray(light.irradiance) / math.pi
        record.update(Direction=vector(light.direction), Attenuation2=0.0)
    else:
        scaled = np.asarray(light.intensity) / math.pi
        record["Position"] = vector(light.position if light.kind == "point" else light.origin)
    if light.kind == "spot":
        beam, cutoff = math.radians(light.beam_width_deg), math.radians(light.cutoff_deg)
        record.update(
            Direction=vector(light.axis),
            Theta=2 * beam,
            Phi=2 * cutoff,
            Falloff=best_spot_falloff(beam, cutoff) if falloff is None else float(falloff),
        )
    record["Diffuse"] = color(scaled / scale)
    record["Specular"] = color(scaled / scale)
    return check_d3d_light(record)


def gl_light(record: Mapping, *, spot_exponent: float | None = None) -> dict:
    """The ``glLight`` parameters of a D3DLIGHT9 record (same colours and attenuation; a
    spot keeps its outer cone as GL_SPOT_CUTOFF = Phi / 2 with GL_SPOT_EXPONENT
    `spot_exponent`, by default the one closest to Mitsuba's falloff)."""
    entry = {
        "name": record["Name"],
        "GL_AMBIENT": dict(record["Ambient"]),
        "GL_DIFFUSE": dict(record["Diffuse"]),
        "GL_SPECULAR": dict(record["Specular"]),
        "GL_CONSTANT_ATTENUATION": record["Attenuation0"],
        "GL_LINEAR_ATTENUATION": record["Attenuation1"],
        "GL_QUADRATIC_ATTENUATION": record["Attenuation2"],
    }
    if record["Type"] == "D3DLIGHT_DIRECTIONAL":
        d = record["Direction"]
        entry["GL_POSITION"] = [-d["x"], -d["y"], -d["z"], 0.0]
        entry.update(GL_CONSTANT_ATTENUATION=1.0, GL_QUADRATIC_ATTENUATION=0.0)
    else:
        pos = record["Position"]
        entry["GL_POSITION"] = [pos["x"], pos["y"], pos["z"], 1.0]
    entry["GL_SPOT_CUTOFF"] = 180.0
    if record["Type"] == "D3DLIGHT_SPOT":
        d = record["Direction"]
        if spot_exponent is None:
            spot_exponent = best_gl_spot_exponent(record["Theta"] / 2, record["Phi"] / 2)
        entry["GL_SPOT_DIRECTION"] = [d["x"], d["y"], d["z"]]
        entry["GL_SPOT_CUTOFF"] = math.degrees(record["Phi"] / 2)
        entry["GL_SPOT_EXPONENT"] = float(spot_exponent)
    return entry


def check_d3d_light(record: Mapping) -> Mapping:
    """`record` when ``IDirect3DDevice9::SetLight`` takes it; `InvalidParameterError` naming
    the light and the field otherwise.

    SetLight returns D3DERR_INVALIDCALL for a negative Attenuation of a point or spot light
    (Wine's ``wined3d_stateblock_set_light`` checks exactly that); the D3DLIGHT9 reference
    gives the other ranges: Attenuation0..2 from 0 to infinity, not all 0 (a point or spot
    light would divide by zero), Range from 0 to sqrt(FLT_MAX), 0 <= Theta <= Phi <= pi, and a
    Direction of non-zero length for directional and spot lights. Every number is finite.
    """
    name = record.get("Name", "light")
    kind = record.get("Type")
    if kind not in LIGHT_TYPES.values():
        raise InvalidParameterError(f"D3DLIGHT9 {name}: Type must be one of "
                                    f"{', '.join(LIGHT_TYPES.values())}, got {kind!r}")  # fmt: skip
    numbers = {k: record[k] for k in ("Range", "Falloff", "Theta", "Phi")}
    numbers.update({f"Attenuation{k}": record[f"Attenuation{k}"] for k in range(3)})
    for key in ("Diffuse", "Specular", "Ambient"):
        numbers.update({f"{key}.{c}": record[key][c] for c in "rgba"})
    for key in ("Position", "Direction"):
        numbers.update({f"{key}.{c}": record[key][c] for c in "xyz"})
    for key, value in numbers.items():
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise InvalidParameterError(f"D3DLIGHT9 {name}: {key} must be finite, got {value!r}")
    if kind == "D3DLIGHT_DIRECTIONAL":
        ranges = {}
    else:
        attenuation = [record[f"Attenuation{k}"] for k in range(3)]
        for k, value in enumerate(attenuation):
            if value < 0 or math.copysign(1.0, value) < 0:
                raise InvalidParameterError(
                    f"D3DLIGHT9 {name}: Attenuation{k} must be >= 0 (SetLight refuses a "
                    f"negative one), got {value!r}"
                )
        if not any(attenuation):
            raise InvalidParameterError(f"D3DLIGHT9 {name}: Attenuation0..2 are all 0")
        ranges = {"Range": (0.0, D3D_RANGE_MAX)}
    if kind == "D3DLIGHT_SPOT":
        ranges.update(Phi=(0.0, math.pi), Theta=(0.0, record["Phi"]), Falloff=(0.0, math.inf))
    for key, (low, high) in ranges.items():
        if not low <= record[key] <= high:
            raise InvalidParameterError(
                f"D3DLIGHT9 {name}: {key} must be in [{low:g}, {high:g}], got {record[key]!r}"
            )
    if kind != "D3DLIGHT_POINT" and not np.any(xyz_of(record["Direction"])):
        raise InvalidParameterError(f"D3DLIGHT9 {name}: Direction must not be (0, 0, 0)")
    return record


def global_ambient(lights: Sequence) -> np.ndarray:
    """D3DRS_AMBIENT (RGB) for the scene's constant lights: their radiance."""
    total = np.zeros(3)
    for light in lights:
        if light.kind == "constant":
            total += np.asarray(light.radiance, dtype=np.float64)
    return total


def normalize(v: np.ndarray) -> np.ndarray:
    """`v` divided by its length along the last axis."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def light_terms(positions, normals, camera_position, light: Mapping, power: float):
    """Per point (N,): Atten * Spot, max(0, N.Ldir) and the specular (N.H)^P factor."""
    p = np.asarray(positions, dtype=np.float64)
    n = normalize(np.asarray(normals, dtype=np.float64))
    kind = light["Type"]
    if kind == "D3DLIGHT_DIRECTIONAL":
        ldir = np.broadcast_to(-normalize(xyz_of(light["Direction"])), p.shape)
        atten = np.ones(len(p))
    else:
        to_light = xyz_of(light["Position"]) - p
        d = np.linalg.norm(to_light, axis=-1)
        ldir = to_light / d[:, None]
        a0, a1, a2 = (light[f"Attenuation{k}"] for k in range(3))
        atten = np.where(d <= light["Range"], 1.0 / (a0 + a1 * d + a2 * d * d), 0.0)
        if kind == "D3DLIGHT_SPOT":
            rho = ldir @ -normalize(xyz_of(light["Direction"]))
            inner, outer = math.cos(light["Theta"] / 2), math.cos(light["Phi"] / 2)
            base = np.clip((rho - outer) / (inner - outer), 0.0, 1.0)
            spot = np.where(rho > inner, 1.0, np.where(rho <= outer, 0.0, base ** light["Falloff"]))
            atten = atten * spot
    n_l = np.sum(n * ldir, axis=-1)
    h = normalize(normalize(np.asarray(camera_position, dtype=np.float64) - p) + ldir)
    n_h = np.sum(n * h, axis=-1)
    lit = (n_l > 0) & (n_h > 0)
    spec = np.where(lit, np.power(np.where(lit, n_h, 1.0), power), 0.0)
    return atten, np.maximum(n_l, 0.0), spec


def d3d9_colours(
    positions,
    normals,
    camera_position,
    material: Mapping,
    lights: Sequence[Mapping],
    ambient_rgb=(0.0, 0.0, 0.0),
    *,
    clamp: bool = True,
    specular_enable: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The two fixed-function colours (N, 3) at points with normals, world space, LOCALVIEWER
    on: (colour, specular), oD0 and oD1, each clamped to [0, 1] unless not `clamp`."""
    count = len(np.asarray(positions))
    ambient = np.broadcast_to(np.asarray(ambient_rgb, dtype=np.float64), (count, 3)).copy()
    diffuse = np.zeros((count, 3))
    specular = np.zeros((count, 3))
    for light in lights:
        atten, n_l, spec = light_terms(
            positions, normals, camera_position, light, material["Power"]
        )
        ambient += atten[:, None] * rgb_of(light["Ambient"])
        diffuse += (atten * n_l)[:, None] * rgb_of(light["Diffuse"])
        specular += (atten * spec)[:, None] * rgb_of(light["Specular"])
    colour = (
        rgb_of(material["Ambient"]) * ambient
        + rgb_of(material["Diffuse"]) * diffuse
        + rgb_of(material["Emissive"])
    )
    spec_colour = rgb_of(material["Specular"]) * specular if specular_enable else 0.0 * specular
    if clamp:
        return np.clip(colour, 0, 1), np.clip(spec_colour, 0, 1)
    return colour, spec_colour


def d3d9_lighting(*args, clamp: bool = True, **kwargs) -> np.ndarray:
    """Fixed-function colour (N, 3) at points with normals: the sum of `d3d9_colours` (same
    arguments), clamped to [0, 1] as the pixel pipeline does (unless not `clamp`). This is
    the pixel's value where the point is a vertex, or with per-pixel lighting."""
    colour, spec_colour = d3d9_colours(*args, clamp=clamp, **kwargs)
    if clamp:
        return np.minimum(colour + spec_colour, 1.0)
    return colour + spec_colour
