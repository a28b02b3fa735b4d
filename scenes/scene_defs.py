"""The comparison scenes: a unit sphere (or a low-polygon one) under a few light set-ups.

Every scene has the same camera (perspective, 30 degree field of view, 4.2 units in front of
the sphere on +z, y up), a black background (emitters hidden from the camera), a box pixel filter and Mitsuba's ``direct``
integrator: one bounce of light, with emitter and BSDF sampling combined by MIS. A single
convex object cannot light itself, so ``direct`` gives the same image as ``path`` and is
cheaper; under delta lights (point, spot, directional) the only noise is pixel
anti-aliasing, under the constant environment it is Monte-Carlo noise of the BSDF's sampling.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from brdf.errors import InvalidParameterError, UnknownNameError

from ._mitsuba import load_mitsuba

CAMERA_DISTANCE = 4.2
FIELD_OF_VIEW = 30.0  # degrees
LOWPOLY_SEGMENTS = (8, 12)  # latitude bands, longitude segments


@dataclass(frozen=True)
class SceneSpec:
    """A named scene: ``build(bsdf, resolution, spp)`` returns a Mitsuba scene dict.

    `bsdf` is a Mitsuba BSDF dict, `resolution` (width, height) in pixels, `spp` samples per
    pixel.
    """

    name: str
    description: str
    build: Callable[[Mapping, tuple[int, int], int], dict]


def _base(resolution: tuple[int, int], spp: int) -> dict:
    mi = load_mitsuba()
    width, height = resolution
    return {
        "type": "scene",
        "integrator": {"type": "direct", "hide_emitters": True},
        "sensor": {
            "type": "perspective",
            "fov": FIELD_OF_VIEW,
            "to_world": mi.ScalarTransform4f().look_at(
                origin=[0, 0, CAMERA_DISTANCE], target=[0, 0, 0], up=[0, 1, 0]
            ),
            "film": {
                "type": "hdrfilm",
                "width": int(width),
                "height": int(height),
                "pixel_format": "rgb",
                "rfilter": {"type": "box"},
            },
            "sampler": {"type": "independent", "sample_count": int(spp)},
        },
    }


def _sphere(bsdf: Mapping) -> dict:
    return {"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "bsdf": dict(bsdf)}


def _rgb(value: float) -> dict:
    return {"type": "rgb", "value": [value, value, value]}


def _three_lights() -> dict:
    mi = load_mitsuba()
    return {
        "key": {"type": "point", "position": [2.5, 2.5, 3.0], "intensity": _rgb(20.0)},
        "fill": {"type": "directional", "direction": [1.0, 0.3, -0.6], "irradiance": _rgb(0.5)},
        "rim": {
            "type": "spot",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=[-3.0, -1.0, 2.5], target=[-0.3, -0.3, 0.0], up=[0, 1, 0]
            ),
            "intensity": _rgb(16.0),
            "cutoff_angle": 14.0,
            "beam_width": 9.0,
        },
    }


def build_three_lights(bsdf: Mapping, resolution: tuple[int, int], spp: int) -> dict:
    return {**_base(resolution, spp), "sphere": _sphere(bsdf), **_three_lights()}


def build_ambient(bsdf: Mapping, resolution: tuple[int, int], spp: int) -> dict:
    return {
        **_base(resolution, spp),
        "sphere": _sphere(bsdf),
        "environment": {"type": "constant", "radiance": _rgb(1.0)},
    }


def build_grazing(bsdf: Mapping, resolution: tuple[int, int], spp: int) -> dict:
    # The light comes from +x and slightly behind the sphere: the lit part of the visible
    # side is a crescent at the right limb where both light and view are at grazing angles.
    return {
        **_base(resolution, spp),
        "sphere": _sphere(bsdf),
        "sun": {"type": "directional", "direction": [-1.0, -0.1, 0.35], "irradiance": _rgb(4.0)},
    }


def uv_sphere(latitude_bands: int, longitude_segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit UV sphere: vertices (V, 3) float32 and counter-clockwise (outward) faces (F, 3)."""
    theta = np.linspace(0.0, np.pi, latitude_bands + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, longitude_segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    vertices = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], axis=-1)
    faces = []
    for i in range(latitude_bands):
        for j in range(longitude_segments):
            a = i * longitude_segments + j
            b = i * longitude_segments + (j + 1) % longitude_segments
            c = a + longitude_segments
            d = b + longitude_segments
            if i > 0:
                faces.append((a, b, c))
            if i < latitude_bands - 1:
                faces.append((b, d, c))
    return vertices.reshape(-1, 3).astype(np.float32), np.asarray(faces, dtype=np.uint32)


def lowpoly_mesh(bsdf: Mapping, *, face_normals: bool):
    """A loaded `mi.Mesh` of the low-polygon sphere with `bsdf`; smooth normals are analytic."""
    mi = load_mitsuba()
    import drjit as dr

    vertices, faces = uv_sphere(*LOWPOLY_SEGMENTS)
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(dict(bsdf))
    props["face_normals"] = bool(face_normals)
    mesh = mi.Mesh(
        "lowpoly-sphere", len(vertices), len(faces), props, has_vertex_normals=not face_normals
    )
    params = mi.traverse(mesh)
    params["vertex_positions"] = dr.ravel(mi.Point3f(vertices.T))
    params["faces"] = dr.ravel(mi.Vector3u(faces.T))
    if not face_normals:
        params["vertex_normals"] = dr.ravel(mi.Normal3f(vertices.T))
    params.update()
    return mesh


def _lowpoly(face_normals: bool) -> Callable[[Mapping, tuple[int, int], int], dict]:
    def build(bsdf: Mapping, resolution: tuple[int, int], spp: int) -> dict:
        return {
            **_base(resolution, spp),
            "sphere": lowpoly_mesh(bsdf, face_normals=face_normals),
            **_three_lights(),
        }

    return build


SCENES: Mapping[str, SceneSpec] = MappingProxyType(
    {
        s.name: s
        for s in (
            SceneSpec(
                "three-lights",
                "sphere lit by a point key light, a directional fill and a spot rim light "
                "(14 deg cutoff, 9 deg beam width)",
                build_three_lights,
            ),
            SceneSpec(
                "ambient", "sphere under a uniform white environment (radiance 1)", build_ambient
            ),
            SceneSpec(
                "grazing",
                "sphere lit from the side and slightly behind: a crescent at grazing light and view",
                build_grazing,
            ),
            SceneSpec(
                "lowpoly-flat",
                f"{LOWPOLY_SEGMENTS[0]}x{LOWPOLY_SEGMENTS[1]} UV sphere with face normals "
                "(faceting), three lights",
                _lowpoly(True),
            ),
            SceneSpec(
                "lowpoly-smooth",
                f"{LOWPOLY_SEGMENTS[0]}x{LOWPOLY_SEGMENTS[1]} UV sphere with smooth normals "
                "(Mach bands at the edges), three lights",
                _lowpoly(False),
            ),
        )
    }
)
"""Scene name -> `SceneSpec`, in the order `brdf-fit scenes` lists them."""

DEFAULT_SCENE = "three-lights"


def get_scene(name: str) -> SceneSpec:
    """The scene called `name`; `UnknownNameError` listing the choices otherwise."""
    try:
        return SCENES[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown scene {name!r} (choose from {', '.join(SCENES)})"
        ) from None


def parse_scene_list(items: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Scene names from a comma list or a sequence of comma lists, validated, order kept."""
    if isinstance(items, str):
        items = [items]
    names = [n.strip() for item in items for n in item.split(",") if n.strip()]
    if not names:
        raise InvalidParameterError(f"no scene named (choose from {', '.join(SCENES)})")
    return tuple(dict.fromkeys(get_scene(n).name for n in names))
