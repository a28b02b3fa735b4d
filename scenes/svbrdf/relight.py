"""A spatially varying fit drawn in a light stage's scene: Mitsuba with the textured plugin,
and a real OpenGL pipeline (Mesa) with the exported GLSL program that samples the maps.

Both read one image's scene file (``light_KK.xml`` / ``held_out_KK.xml`` of `brdf-fit
capture`, or a real light stage's file of the same shape): its camera, its point lights and
the sample. `render_maps` puts the fit's bitmaps on the sample (its BSDF replaced by the
textured plugin, `export.mitsuba_textures.textured_plugin_xml`) and renders the scene as it
is (its integrator, film and sampler); `raster_maps` draws a planar sample (``rectangle``,
uv [0, 1]^2, tangent dp/du) with `export.texture_shaders.glsl_program`, the maps as float
textures at their nearest texel, the scene's camera and point lights with Mitsuba's
radiometry, s x s samples per pixel box-filtered (the capture's box pixel filter).
"""

from __future__ import annotations

import os
import time
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brdf.errors import DataFormatError

from ..mitsuba.loader import load_mitsuba
from .plugin import register_svbrdf_plugins


@dataclass(frozen=True)
class StageScene:
    """What a drawing needs of one image's scene file: camera (origin, target, up, fov on
    x), film (width, height), point lights ((position, intensity W/sr) pairs), the sample's
    shape type."""

    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_x_deg: float
    film: tuple[int, int]
    lights: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...]
    shape: str


def _values(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.replace(",", " ").split())


def _named(element, tag: str, name: str):
    return next((e for e in element.iter(tag) if e.get("name") == name), None)


def _sample(root, path) -> ET.Element:
    shapes = root.findall("shape")
    picked = [s for s in shapes if s.get("id") == "sample"] or shapes
    if len(picked) != 1:
        raise DataFormatError(f"{path}: expected one sample shape (id 'sample'), got {len(picked)}")
    return picked[0]


def read_stage_scene(path: str | os.PathLike) -> StageScene:
    """The `StageScene` of a light stage's scene file (`DataFormatError`, one line, when it
    is not one)."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise DataFormatError(f"{path}: not a readable Mitsuba scene ({exc})") from None
    sensor = root.find("sensor")
    look = None if sensor is None else sensor.find("transform/lookat")
    if look is None:
        raise DataFormatError(f"{path}: no sensor with a <lookat> transform")
    fov = _named(sensor, "float", "fov")
    width, height = _named(sensor, "integer", "width"), _named(sensor, "integer", "height")
    if fov is None or width is None or height is None:
        raise DataFormatError(f"{path}: the sensor needs fov, width and height")
    lights = []
    for emitter in root.findall("emitter"):
        if emitter.get("type") != "point":
            raise DataFormatError(f"{path}: only point lights are drawn, got {emitter.get('type')}")
        position = _named(emitter, "point", "position")
        intensity = _named(emitter, "rgb", "intensity")
        lights.append((_values(position.get("value")), _values(intensity.get("value"))))
    return StageScene(
        _values(look.get("origin")), _values(look.get("target")), _values(look.get("up")),
        float(fov.get("value")), (int(width.get("value")), int(height.get("value"))),
        tuple(lights), str(_sample(root, path).get("type")),
    )  # fmt: skip


def scene_with_maps(path: str | os.PathLike, bsdf_xml: str) -> str:
    """The scene file's text with the sample's BSDF replaced by `bsdf_xml`."""
    root = ET.parse(path).getroot()
    shape = _sample(root, path)
    for child in list(shape):
        if child.tag in ("bsdf", "ref"):
            shape.remove(child)
    shape.append(ET.fromstring(bsdf_xml))
    return ET.tostring(root, encoding="unicode")


def render_maps(
    path: str | os.PathLike,
    model: str,
    files: Mapping[str, str],
    normal: str | None = None,
    *,
    spp: int | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, float]:
    """(image (H, W, 3) float32, seconds): the scene file `path` rendered by Mitsuba with
    the maps `files` (parameter -> EXR, every parameter of `model`; `normal` the encoded
    normal map) on its sample, at the file's spp unless `spp`."""
    from export.mitsuba_textures import textured_plugin_xml

    mi = load_mitsuba()
    register_svbrdf_plugins()
    absolute = {k: str(Path(v).resolve()) for k, v in files.items()}
    bsdf = textured_plugin_xml(model, absolute, str(Path(normal).resolve()) if normal else None)
    start = time.perf_counter()
    scene = mi.load_string(scene_with_maps(path, bsdf))
    image = np.array(mi.render(scene, spp=spp or 0, seed=seed), dtype=np.float32)[..., :3]
    return image, time.perf_counter() - start


def _plane_mesh() -> np.ndarray:
    """Two triangles of the rectangle [-1, 1]^2: position, normal, tangent, uv per vertex."""
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, -1], [1, 1], [-1, 1]], np.float64)
    rows = [[x, y, 0, 0, 0, 1, 1, 0, 0, 1, (x + 1) / 2, (y + 1) / 2] for x, y in corners]
    return np.asarray(rows, np.float32)


def raster_maps(
    scene: StageScene,
    model: str,
    maps: Mapping[str, np.ndarray],
    normal: np.ndarray | None = None,
    *,
    supersample: int = 4,
) -> tuple[np.ndarray, float]:
    """(image (H, W, 3) float32, seconds of draw and read-back): the planar sample of
    `scene` drawn on Mesa with the maps ((T, T, C) arrays, row 0 at v = 0; `normal` unit
    tangent-space normals) by the exported GLSL program."""
    import moderngl

    from export.texture_shaders import MAX_LIGHTS, glsl_program, map_names

    from ..raster.gl import gl_context
    from ..raster.pipeline import look_at, perspective

    if scene.shape != "rectangle":
        raise DataFormatError(
            f"raster draws a planar sample (rectangle), not a {scene.shape}: use brdf-fit render"
        )
    if len(scene.lights) > MAX_LIGHTS:
        raise DataFormatError(f"at most {MAX_LIGHTS} point lights, got {len(scene.lights)}")
    ctx = gl_context()
    vertex, fragment = glsl_program(model, normal is not None)
    program = ctx.program(vertex_shader=vertex, fragment_shader=fragment)
    w, h = scene.film
    s = supersample
    matrix = perspective(scene.fov_x_deg, w / h) @ look_at(scene.origin, scene.target, scene.up)
    values = {"u_model": np.eye(4), "u_normal_matrix": np.eye(3), "u_view_projection": matrix}
    for name, value in values.items():
        if name in program:
            program[name].write(np.asarray(value).T.astype(np.float32).tobytes())
    program["u_camera_position"].value = tuple(float(x) for x in scene.origin)
    pad = [(0.0, 0.0, 0.0)] * (MAX_LIGHTS - len(scene.lights))
    program["u_point_count"].value = len(scene.lights)
    for name, column in (("u_point_position", 0), ("u_point_intensity", 1)):
        data = [tuple(light[column]) for light in scene.lights] + pad
        program[name].write(np.asarray(data, np.float32).tobytes())
    if "u_directional_count" in program:
        program["u_directional_count"].value = 0
    textures = []
    for unit, name in enumerate(map_names(model, normal is not None)):
        array = normal * 0.5 + 0.5 if name == "normal" else maps[name]
        size = array.shape[:2]
        data = np.ascontiguousarray(np.broadcast_to(array, (*size, 3)), dtype=np.float32)
        texture = ctx.texture((size[1], size[0]), 3, data.tobytes(), dtype="f4")
        texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        texture.use(location=unit)
        textures.append(texture)
        if f"u_map_{name}" in program:
            program[f"u_map_{name}"].value = unit
    vbo = ctx.buffer(_plane_mesh().tobytes())
    layout = (("a_position", 3), ("a_normal", 3), ("a_tangent", 4), ("a_uv", 2))
    used = [name for name, _ in layout if name in program]  # the compiler drops unread ones
    fmt = " ".join(f"{n}f" if name in program else f"{4 * n}x" for name, n in layout)
    vao = ctx.vertex_array(program, [(vbo, fmt, *used)])
    colour = ctx.texture((w * s, h * s), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[colour])
    start = time.perf_counter()
    fbo.use()
    ctx.viewport = (0, 0, w * s, h * s)
    ctx.disable(moderngl.CULL_FACE)
    fbo.clear(0.0, 0.0, 0.0, 0.0)
    vao.render(moderngl.TRIANGLES)
    raw = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32)
    pixels = raw.reshape(h * s, w * s, 4)[::-1, :, :3]
    image = pixels.reshape(h, s, w, s, 3).mean(axis=(1, 3), dtype=np.float64)
    elapsed = time.perf_counter() - start
    for obj in (vao, vbo, fbo, colour, program, *textures):
        obj.release()
    return image.astype(np.float32), elapsed
