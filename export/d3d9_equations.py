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
    colour   = Ambient + Diffuse + Emissive, specular = Specular, each clamped to [0, 1],
               then added (and clamped) by the pixel pipeline; ``clamp=False`` skips the clamps.

A directional light's Direction is the direction the light travels, so Ldir = -Direction.
Records are dicts shaped as the structs: colours ``{"r", "g", "b", "a"}``, vectors
``{"x", "y", "z"}``, angles in radians.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from brdf import InvalidParameterError

D3D_RANGE_MAX = math.sqrt(np.finfo(np.float32).max)
"""The largest Range D3D9 accepts (sqrt(FLT_MAX)): no range limit."""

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


def d3d_light(light, *, falloff: float | None = None) -> dict:
    """The D3DLIGHT9 record of a scene light (point, directional or spot): radiometric
    Diffuse = Specular = I / pi (or E / pi), Attenuation2 = 1, so that Cd = kd is Lambert."""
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
    record["Diffuse"] = color(scaled)
    record["Specular"] = color(scaled)
    return record


def global_ambient(lights: Sequence) -> np.ndarray:
    """D3DRS_AMBIENT (RGB) for the scene's constant lights: their radiance."""
    total = np.zeros(3)
    for light in lights:
        if light.kind == "constant":
            total += np.asarray(light.radiance, dtype=np.float64)
    return total


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def light_terms(positions, normals, camera_position, light: Mapping, power: float):
    """Per point (N,): Atten * Spot, max(0, N.Ldir) and the specular (N.H)^P factor."""
    p = np.asarray(positions, dtype=np.float64)
    n = _normalize(np.asarray(normals, dtype=np.float64))
    kind = light["Type"]
    if kind == "D3DLIGHT_DIRECTIONAL":
        ldir = np.broadcast_to(-_normalize(xyz_of(light["Direction"])), p.shape)
        atten = np.ones(len(p))
    else:
        to_light = xyz_of(light["Position"]) - p
        d = np.linalg.norm(to_light, axis=-1)
        ldir = to_light / d[:, None]
        a0, a1, a2 = (light[f"Attenuation{k}"] for k in range(3))
        atten = np.where(d <= light["Range"], 1.0 / (a0 + a1 * d + a2 * d * d), 0.0)
        if kind == "D3DLIGHT_SPOT":
            rho = ldir @ -_normalize(xyz_of(light["Direction"]))
            inner, outer = math.cos(light["Theta"] / 2), math.cos(light["Phi"] / 2)
            base = np.clip((rho - outer) / (inner - outer), 0.0, 1.0)
            spot = np.where(rho > inner, 1.0, np.where(rho <= outer, 0.0, base ** light["Falloff"]))
            atten = atten * spot
    n_l = np.sum(n * ldir, axis=-1)
    h = _normalize(_normalize(np.asarray(camera_position, dtype=np.float64) - p) + ldir)
    n_h = np.sum(n * h, axis=-1)
    lit = (n_l > 0) & (n_h > 0)
    spec = np.where(lit, np.power(np.where(lit, n_h, 1.0), power), 0.0)
    return atten, np.maximum(n_l, 0.0), spec


def d3d9_lighting(
    positions,
    normals,
    camera_position,
    material: Mapping,
    lights: Sequence[Mapping],
    ambient_rgb=(0.0, 0.0, 0.0),
    *,
    clamp: bool = True,
    specular_enable: bool = True,
) -> np.ndarray:
    """Fixed-function colour (N, 3) at points with normals, world space, LOCALVIEWER on."""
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
        return np.minimum(np.clip(colour, 0, 1) + np.clip(spec_colour, 0, 1), 1.0)
    return colour + spec_colour
