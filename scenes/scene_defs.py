"""The comparison scenes: a unit sphere (or a low-polygon one) under a few light set-ups.

Every scene has the same camera (perspective, 30 degree field of view, 4.2 units in front of
the sphere on +z, y up), a black background (emitters hidden from the camera), a box pixel
filter and Mitsuba's ``direct`` integrator: one bounce of light, with emitter and BSDF
sampling combined by MIS. A single convex object cannot light itself, so ``direct`` gives
the same image as ``path`` and is cheaper; under delta lights (point, spot, directional) the
only noise is pixel anti-aliasing and the choice of one light per sample, under the constant
environment it is Monte-Carlo noise of the BSDF's sampling.

Each scene's camera and lights are also plain frozen records (`Camera`, `PointLight`,
`DirectionalLight`, `SpotLight`, `ConstantLight` on `SceneSpec.camera` / `.lights`): the
Mitsuba dicts are built from them, and the OpenGL rasteriser and the Direct3D 9 export read the
same numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING

from brdf.errors import InvalidParameterError, UnknownNameError

from .mitsuba.loader import load_mitsuba

if TYPE_CHECKING:  # numpy is imported where it is used: `brdf-fit scenes` needs none
    import numpy as np

CAMERA_DISTANCE = 4.2
FIELD_OF_VIEW = 30.0  # degrees
LOWPOLY_SEGMENTS = (8, 12)  # latitude bands, longitude segments


@dataclass(frozen=True)
class Camera:
    """A pinhole camera as Mitsuba's ``perspective`` + ``look_at``: world units, fov on x."""

    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_x_deg: float


@dataclass(frozen=True)
class PointLight:
    """Isotropic point light: `intensity` in W/sr (RGB); irradiance at distance d is I / d^2."""

    name: str
    position: tuple[float, float, float]
    intensity: tuple[float, float, float]
    kind: str = "point"


@dataclass(frozen=True)
class DirectionalLight:
    """Distant light travelling along `direction` (world); `irradiance` in W/m^2 (RGB)."""

    name: str
    direction: tuple[float, float, float]
    irradiance: tuple[float, float, float]
    kind: str = "directional"


@dataclass(frozen=True)
class SpotLight:
    """Mitsuba's ``spot``: at `origin` aimed at `target`; `intensity` W/sr on the axis.

    Falloff 1 inside `beam_width_deg`, linear in angle down to 0 at `cutoff_deg` (half-angles).
    """

    name: str
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    intensity: tuple[float, float, float]
    cutoff_deg: float
    beam_width_deg: float
    kind: str = "spot"

    @property
    def axis(self) -> tuple[float, float, float]:
        """Unit direction the spot points along (origin -> target)."""
        import numpy as np

        d = np.asarray(self.target, dtype=np.float64) - np.asarray(self.origin, dtype=np.float64)
        return tuple(float(x) for x in d / np.linalg.norm(d))


@dataclass(frozen=True)
class ConstantLight:
    """Uniform environment of `radiance` (RGB, W/(m^2 sr)) from every direction."""

    name: str
    radiance: tuple[float, float, float]
    kind: str = "constant"


Light = PointLight | DirectionalLight | SpotLight | ConstantLight

CAMERA = Camera((0.0, 0.0, CAMERA_DISTANCE), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), FIELD_OF_VIEW)
"""The camera of every scene."""


def _grey(value: float) -> tuple[float, float, float]:
    return (value, value, value)


THREE_LIGHTS: tuple[Light, ...] = (
    PointLight("key", (2.5, 2.5, 3.0), _grey(20.0)),
    DirectionalLight("fill", (1.0, 0.3, -0.6), _grey(0.5)),
    SpotLight("rim", (-3.0, -1.0, 2.5), (-0.3, -0.3, 0.0), (0.0, 1.0, 0.0), _grey(16.0), 14.0, 9.0),
)
AMBIENT_LIGHTS: tuple[Light, ...] = (ConstantLight("environment", _grey(1.0)),)
# The light comes from +x and slightly behind the sphere: the lit part of the visible side is a
# crescent at the right limb where both light and view are at grazing angles.
GRAZING_LIGHTS: tuple[Light, ...] = (DirectionalLight("sun", (-1.0, -0.1, 0.35), _grey(4.0)),)


def _base(resolution: tuple[int, int], spp: int, camera: Camera = CAMERA) -> dict:
    mi = load_mitsuba()
    width, height = resolution
    return {
        "type": "scene",
        "integrator": {"type": "direct", "hide_emitters": True},
        "sensor": {
            "type": "perspective",
            "fov": camera.fov_x_deg,
            "to_world": mi.ScalarTransform4f().look_at(
                origin=list(camera.origin), target=list(camera.target), up=list(camera.up)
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


def _rgb(value: tuple[float, float, float]) -> dict:
    return {"type": "rgb", "value": list(value)}


def light_dict(light: Light) -> dict:
    """The Mitsuba emitter dict of a light record."""
    if light.kind == "point":
        return {
            "type": "point",
            "position": list(light.position),
            "intensity": _rgb(light.intensity),
        }
    if light.kind == "directional":
        return {
            "type": "directional",
            "direction": list(light.direction),
            "irradiance": _rgb(light.irradiance),
        }
    if light.kind == "spot":
        mi = load_mitsuba()
        return {
            "type": "spot",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=list(light.origin), target=list(light.target), up=list(light.up)
            ),
            "intensity": _rgb(light.intensity),
            "cutoff_angle": light.cutoff_deg,
            "beam_width": light.beam_width_deg,
        }
    if light.kind == "constant":
        return {"type": "constant", "radiance": _rgb(light.radiance)}
    raise InvalidParameterError(f"unknown light kind {light.kind!r}")


def lights_dict(lights: tuple[Light, ...]) -> dict:
    """Scene-dict entries (name -> emitter dict) of `lights`, in order."""
    return {light.name: light_dict(light) for light in lights}


def build_three_lights(bsdf: Mapping, resolution: tuple[int, int], spp: int) -> dict:
    return {**_base(resolution, spp), "sphere": _sphere(bsdf), **lights_dict(THREE_LIGHTS)}


def build_ambient(bsdf: Mapping, resolution: tuple[int, int], spp: int) -> dict:
    return {**_base(resolution, spp), "sphere": _sphere(bsdf), **lights_dict(AMBIENT_LIGHTS)}


def build_grazing(bsdf: Mapping, resolution: tuple[int, int], spp: int) -> dict:
    return {**_base(resolution, spp), "sphere": _sphere(bsdf), **lights_dict(GRAZING_LIGHTS)}


def uv_sphere(latitude_bands: int, longitude_segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit UV sphere: vertices (V, 3) float32 and counter-clockwise (outward) faces (F, 3)."""
    import numpy as np

    theta = np.linspace(0.0, np.pi, latitude_bands + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, longitude_segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    vertices = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], axis=-1)
    i, j = np.meshgrid(np.arange(latitude_bands), np.arange(longitude_segments), indexing="ij")
    a = i * longitude_segments + j
    b = i * longitude_segments + (j + 1) % longitude_segments
    c, d = a + longitude_segments, b + longitude_segments
    # Per quad (band i, segment j), in that order: (a, b, c) unless at the top pole band,
    # then (b, d, c) unless at the bottom one.
    upper = np.stack([a, b, c], axis=-1)[..., None, :]
    lower = np.stack([b, d, c], axis=-1)[..., None, :]
    keep = np.stack([i > 0, i < latitude_bands - 1], axis=-1)
    faces = np.concatenate([upper, lower], axis=-2)[keep]
    return vertices.reshape(-1, 3).astype(np.float32), faces.astype(np.uint32)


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
            **lights_dict(THREE_LIGHTS),
        }

    return build


@dataclass(frozen=True)
class SceneSpec:
    """A named scene: ``build(bsdf, resolution, spp)`` returns a Mitsuba scene dict.

    `bsdf` is a Mitsuba BSDF dict, `resolution` (width, height) in pixels, `spp` samples per
    pixel. `lights`, `camera` and `geometry` are the same scene as plain data, read by the
    OpenGL rasteriser and the Direct3D 9 export.
    """

    name: str
    description: str
    build: Callable[[Mapping, tuple[int, int], int], dict]
    lights: tuple[Light, ...] = ()
    camera: Camera = CAMERA
    geometry: str = "sphere"
    """``sphere`` (the analytic unit sphere), ``lowpoly-flat`` or ``lowpoly-smooth``."""


SCENES: Mapping[str, SceneSpec] = MappingProxyType(
    {
        s.name: s
        for s in (
            SceneSpec(
                "three-lights",
                "sphere lit by a point key light, a directional fill and a spot rim light "
                "(14 deg cutoff, 9 deg beam width)",
                build_three_lights,
                THREE_LIGHTS,
            ),
            SceneSpec(
                "ambient",
                "sphere under a uniform white environment (radiance 1)",
                build_ambient,
                AMBIENT_LIGHTS,
            ),
            SceneSpec(
                "grazing",
                "sphere lit from the side and slightly behind: a crescent at grazing light and view",
                build_grazing,
                GRAZING_LIGHTS,
            ),
            SceneSpec(
                "lowpoly-flat",
                f"{LOWPOLY_SEGMENTS[0]}x{LOWPOLY_SEGMENTS[1]} UV sphere with face normals "
                "(faceting), three lights",
                _lowpoly(True),
                THREE_LIGHTS,
                geometry="lowpoly-flat",
            ),
            SceneSpec(
                "lowpoly-smooth",
                f"{LOWPOLY_SEGMENTS[0]}x{LOWPOLY_SEGMENTS[1]} UV sphere with smooth normals "
                "(Mach bands at the edges), three lights",
                _lowpoly(False),
                THREE_LIGHTS,
                geometry="lowpoly-smooth",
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
