"""A real OpenGL 3.3 pipeline (Mesa llvmpipe via headless EGL) drawing the Mitsuba scenes.

Same camera (Mitsuba's ``perspective`` fov on x and ``look_at`` as the projection and view
matrices), same geometry (a finely tessellated UV sphere for the sphere scenes, the low-poly
sphere of ``lowpoly-*``), same lights, with the exported GLSL program of a fitted model
(`export.glsl`, lighting ``physical``) or the Direct3D 9 fixed-function equations (lighting
``d3d9``). Shading ``pixel`` (per fragment, interpolated normals), ``gouraud`` (per vertex,
interpolated colour) or ``flat`` (face normals, one colour per triangle from its provoking
vertex). Images are (H, W, 3) float32 linear RGB read from a float framebuffer, row 0 at
the top; ``supersample`` s renders s x s samples per pixel and box-filters them (Mitsuba's
box filter).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..scene_defs import LOWPOLY_SEGMENTS, SceneSpec, get_scene, uv_sphere
from .gl import gl_context
from .lighting import d3d9_program, d3d9_uniforms, physical_uniforms, set_uniforms
from .options import RasterOptions

SPHERE_SEGMENTS = (256, 512)
"""Latitude bands, longitude segments of the sphere standing in for Mitsuba's analytic one."""
NEAR, FAR = 0.1, 100.0


# --- Camera -----------------------------------------------------------------------------------


def look_at(origin, target, up) -> np.ndarray:
    """gluLookAt: world -> camera (camera looks down -z), 4x4 float64."""
    eye = np.asarray(origin, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, np.asarray(up, dtype=np.float64))
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_x_deg: float, aspect: float, near: float = NEAR, far: float = FAR):
    """gluPerspective with fovy = 2 atan(tan(fov_x / 2) / aspect), 4x4 float64."""
    cot_y = aspect / math.tan(math.radians(fov_x_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = cot_y / aspect, cot_y
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def view_projection(camera, resolution: tuple[int, int]) -> np.ndarray:
    w, h = resolution
    return perspective(camera.fov_x_deg, w / h) @ look_at(camera.origin, camera.target, camera.up)


# --- Meshes -----------------------------------------------------------------------------------


def scene_mesh(spec: SceneSpec, shading: str) -> tuple[np.ndarray, np.ndarray]:
    """Triangle-list positions and normals (3F, 3) float32 of the scene's object, read-only
    (built once per geometry and normal kind).

    Smooth normals are the sphere's (the unit position); `flat` shading and the
    ``lowpoly-flat`` scene use face normals.
    """
    return _mesh(spec.geometry, shading == "flat" or spec.geometry == "lowpoly-flat")


@functools.cache
def _mesh(geometry: str, face_normals: bool) -> tuple[np.ndarray, np.ndarray]:
    segments = SPHERE_SEGMENTS if geometry == "sphere" else LOWPOLY_SEGMENTS
    vertices, faces = uv_sphere(*segments)
    positions = vertices[faces.reshape(-1)].astype(np.float64)
    if face_normals:
        tri = positions.reshape(-1, 3, 3)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        n *= np.sign(np.sum(n * tri.mean(axis=1), axis=-1))[:, None]  # outward
        normals = np.repeat(n, 3, axis=0)
    else:
        normals = positions / np.linalg.norm(positions, axis=-1, keepdims=True)
    mesh = positions.astype(np.float32), normals.astype(np.float32)
    for array in mesh:
        array.flags.writeable = False
    return mesh


def fixed_function_mesh(spec: SceneSpec, shading: str = "gouraud"):
    """The scene's object as an indexed `export.fixed_function.Mesh` (the same triangles as
    `scene_mesh`; face normals split the vertices per face), built once per kind."""
    return _indexed_mesh(spec.geometry, shading == "flat" or spec.geometry == "lowpoly-flat")


@functools.cache
def _indexed_mesh(geometry: str, face_normals: bool):
    from export.fixed_function import Mesh

    segments = SPHERE_SEGMENTS if geometry == "sphere" else LOWPOLY_SEGMENTS
    vertices, faces = uv_sphere(*segments)
    if not face_normals:
        return Mesh(vertices, vertices, faces)
    positions, normals = _mesh(geometry, True)
    return Mesh(positions, normals, np.arange(len(positions)).reshape(-1, 3))


# --- Programs ---------------------------------------------------------------------------------


def program_for(model: str | None, params: Mapping | None, options: RasterOptions):
    """(vertex, fragment) GLSL for the fitted model (physical) or the D3D9 equations."""
    from export.glsl import program_sources

    if options.lighting == "physical":
        return program_sources(model, params, shading=options.shading)
    return d3d9_program(options.shading)


def common_uniforms(spec: SceneSpec, resolution: tuple[int, int]) -> dict:
    return {
        "u_model": np.eye(4).T.astype(np.float32).tobytes(),
        "u_normal_matrix": np.eye(3).T.astype(np.float32).tobytes(),
        "u_view_projection": view_projection(spec.camera, resolution)
        .T.astype(np.float32)
        .tobytes(),
        "u_camera_position": tuple(float(x) for x in spec.camera.origin),
    }


def _apply(program, uniforms: Mapping) -> None:
    for name, value in uniforms.items():
        if name in program and isinstance(value, bytes):
            program[name].write(value)
    set_uniforms(program, {k: v for k, v in uniforms.items() if not isinstance(v, bytes)})


@dataclass(frozen=True)
class RasterImage:
    """A rasterised image and its timings (seconds): set-up (compile, upload) and draw+read."""

    image: np.ndarray
    setup_s: float
    draw_s: float


def draw(
    spec: SceneSpec, vertex: str, fragment: str, uniforms: Mapping, options: RasterOptions
) -> RasterImage:
    """Draw the scene's mesh with the program and uniforms; box-filtered float image. Flat
    shading takes the colour of a triangle's first vertex with d3d9 lighting (as Direct3D 9),
    of its last one otherwise (as OpenGL)."""
    import moderngl

    ctx = gl_context()
    first = options.lighting == "d3d9"
    provoking = moderngl.FIRST_VERTEX_CONVENTION if first else moderngl.LAST_VERTEX_CONVENTION
    start = time.perf_counter()
    s = options.supersample
    w, h = options.resolution
    program = ctx.program(vertex_shader=vertex, fragment_shader=fragment)
    _apply(program, {**common_uniforms(spec, options.resolution), **uniforms})
    positions, normals = scene_mesh(spec, options.shading)
    vbo = ctx.buffer(np.hstack([positions, normals]).astype("f4").tobytes())
    vao = ctx.vertex_array(program, [(vbo, "3f 3f", "a_position", "a_normal")])
    colour = ctx.texture((w * s, h * s), 4, dtype="f4")
    depth = ctx.depth_renderbuffer((w * s, h * s))
    fbo = ctx.framebuffer(color_attachments=[colour], depth_attachment=depth)
    setup = time.perf_counter() - start
    start = time.perf_counter()
    fbo.use()
    ctx.viewport = (0, 0, w * s, h * s)
    ctx.enable(moderngl.DEPTH_TEST)
    ctx.disable(moderngl.CULL_FACE)
    fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
    ctx.provoking_vertex = provoking
    try:
        vao.render(moderngl.TRIANGLES)
    finally:
        ctx.provoking_vertex = moderngl.LAST_VERTEX_CONVENTION
    raw = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32)
    pixels = raw.reshape(h * s, w * s, 4)[::-1, :, :3]
    image = pixels.reshape(h, s, w, s, 3).mean(axis=(1, 3), dtype=np.float64)
    elapsed = time.perf_counter() - start
    for obj in (vao, vbo, fbo, colour, depth, program):
        obj.release()
    return RasterImage(image.astype(np.float32), setup, elapsed)


def rasterize(
    scene_name: str,
    model: str,
    params: Mapping,
    options: RasterOptions = RasterOptions(),  # noqa: B008 (a frozen dataclass)
    *,
    d3d9=None,
) -> RasterImage:
    """Draw `scene_name` with the fitted `model`/`params`.

    Lighting ``physical`` uses the exported GLSL program; ``d3d9`` draws as the Direct3D 9
    fixed-function pipeline does, with `d3d9` = (material, lights, ambient) records or
    (material, lights, ambient, exposure), by default the material the d3d9 export fits
    for the scene; its image (radiance / exposure) is multiplied by the exposure, so that
    both lightings give radiance.
    """
    spec = get_scene(scene_name)
    from export.glsl import MAX_LIGHTS

    vertex, fragment = program_for(model, params, options)
    exposure = 1.0
    if options.lighting == "physical":
        uniforms = physical_uniforms(spec.lights, MAX_LIGHTS)
    else:
        if d3d9 is None:
            from export.d3d9 import fit_fixed_function

            fit = fit_fixed_function(
                model, params, spec.lights, spec.camera, fixed_function_mesh(spec)
            )
            d3d9 = (fit.material, fit.lights, fit.ambient, fit.exposure)
        material, lights, ambient, *scale = d3d9
        exposure = float(scale[0]) if scale else 1.0
        uniforms = d3d9_uniforms(material, list(lights), ambient, clamp=options.clamp)
    image = draw(spec, vertex, fragment, uniforms, options)
    if exposure == 1.0:
        return image
    return RasterImage((image.image * exposure).astype(np.float32), image.setup_s, image.draw_s)


def vertex_colours(
    scene_name: str,
    vertex_source: str,
    uniforms: Mapping,
    shading: str = "gouraud",
    varying: str = "v_color",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run a lighting vertex shader over the scene's mesh with transform feedback.

    Returns (positions, normals, `varying`) per vertex: what the pipeline computes at the
    vertices, before interpolation (the d3d9 program's are ``v_diffuse`` and ``v_specular``).
    """
    from .gl import transform_feedback

    spec = get_scene(scene_name)
    positions, normals = scene_mesh(spec, shading)
    values = {**common_uniforms(spec, (1, 1)), **uniforms}
    colours = transform_feedback(
        vertex_source,
        {"a_position": positions, "a_normal": normals},
        varying,
        prepare=lambda program: _apply(program, values),
    )
    return positions, normals, colours
