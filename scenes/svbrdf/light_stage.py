"""A virtual light stage: a spatially varying material on a UV-mapped sample, photographed
once per known point light.

`capture(material, settings, out_dir)` writes, for light k (k = 0 .. N - 1):

- ``light_KK.exr``: the linear-radiance image (Mitsuba, ``direct`` integrator, box pixel
  filter, the material's textured plugin, `scenes.svbrdf.plugin`);
- ``light_KK.xml``: that image's Mitsuba scene: the camera, the one point light and the
  sample (`rectangle` [-1, 1]^2, uv [0, 1]^2, or a unit `sphere`), whose BSDF in the file is
  a grey ``diffuse`` placeholder: a fit reads only the camera, the light and the geometry,
  as it would from a real light stage;

and ``truth/<param>.exr`` (the ground-truth maps at the texture size, in UV space, row 0 at
v = 0; grey parameters as three equal channels), ``truth/normal.exr`` (encoded 0.5 + 0.5 n)
where the material has a normal map, ``held_out_KK.exr/.xml`` for `held_out` further lights
that a fit leaves out (relighting), and ``capture.json`` (the settings, the lights, the
material, sorted keys). Each image is rendered from its own scene file, with the placeholder
replaced by the material's bitmaps: the image is that file's scene.

Layouts (`LAYOUTS`), all lights at `LIGHT_DISTANCE` from the sample's centre, the camera at
`CAMERA_DISTANCE` above it looking down (-z), up +y; a planar sample fills the image exactly
(a fronto-parallel plane maps pixels to uv affinely, so with resolution = k x texture size
each pixel lies inside one texel):

- ``dome``: three quarters of the lights where their mirror highlight falls on the sample
  (a sunflower pattern of highlight points over a disc of radius 1.25: a light at polar
  angle 2 atan(r / d) from the zenith puts its highlight at radius r), the rest at 50 and 65
  degrees from the zenith, evenly around;
- ``flash``: lights within 0.6 units of the camera (a flash moved around the lens):
  highlights near the sample's centre only, as a phone capture gives.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from brdf.checks import check_finite, check_integer, check_seed
from brdf.errors import InvalidParameterError
from brdf.registry import get_model
from export.mitsuba_textures import textured_plugin_xml

from ..images import write_exr
from ..mitsuba.loader import load_mitsuba
from .catalog import get_sv_material
from .plugin import encode_normals, register_svbrdf_plugins
from .textures import check_texture_size, material_maps

LAYOUTS = ("dome", "flash")
SHAPES = ("plane", "sphere")
CAMERA_DISTANCE = 4.0
LIGHT_DISTANCE = 4.0
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True)
class CaptureSettings:
    """How a sample is photographed (`capture`)."""

    lights: int = 16
    """Point lights, one image each (1 to 256)."""
    layout: str = "dome"
    """``dome`` or ``flash`` (see the module docstring)."""
    resolution: int = 64
    """Image width = height in pixels (8 to 4096)."""
    shape: str = "plane"
    """``plane`` (rectangle) or ``sphere``."""
    texture_size: int | None = None
    """Texels per side of the material's maps (None: the resolution)."""
    spp: int = 16
    """Samples per pixel (box filter over the pixel), stratified (Mitsuba rounds it up to a
    square)."""
    intensity: float = 50.0
    """Each light's intensity, W/sr (grey)."""
    noise: float = 0.0
    """Relative Gaussian noise per pixel and channel (0: none), seeded."""
    seed: int = 0
    held_out: int = 0
    """Further lights (``held_out_KK``) that a fit leaves out, for relighting."""

    def __post_init__(self) -> None:
        check_integer("lights", self.lights, 1, 256)
        check_integer("resolution", self.resolution, 8, 4096)
        check_integer("spp", self.spp, 1, 1 << 16)
        check_integer("held_out", self.held_out, 0, 64)
        check_seed(self.seed)
        if self.layout not in LAYOUTS:
            raise InvalidParameterError(
                f"layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}"
            )
        if self.shape not in SHAPES:
            raise InvalidParameterError(
                f"shape must be one of {', '.join(SHAPES)}, got {self.shape!r}"
            )
        if self.texture_size is not None:
            check_texture_size(self.texture_size, "texture_size")
        check_finite("intensity", self.intensity, 1e-6, 1e9)
        check_finite("noise", self.noise, 0.0, 1.0)

    @property
    def texels(self) -> int:
        return self.texture_size or self.resolution


def _sunflower(n: int, radius: float, twist: float) -> np.ndarray:
    k = np.arange(n) + 0.5
    r = radius * np.sqrt(k / n)
    angle = k * GOLDEN_ANGLE + twist
    return np.stack([r * np.cos(angle), r * np.sin(angle)], axis=1)


def _on_dome(polar: np.ndarray, azimuth: np.ndarray) -> np.ndarray:
    return LIGHT_DISTANCE * np.stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1
    )


def light_positions(layout: str, n: int, *, twist: float = 0.0) -> np.ndarray:
    """(n, 3) world positions of `n` lights of `layout` (`twist` rotates the pattern)."""
    if layout not in LAYOUTS:
        raise InvalidParameterError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if n == 0:
        return np.zeros((0, 3))
    if layout == "flash":
        offsets = _sunflower(n, 0.6, twist)
        return np.column_stack([offsets, np.full(n, CAMERA_DISTANCE)])
    specular = max(1, math.ceil(0.75 * n)) if n > 1 else 1
    points = _sunflower(specular, 1.25, twist)
    polar = 2.0 * np.arctan(np.hypot(points[:, 0], points[:, 1]) / LIGHT_DISTANCE)
    azimuth = np.arctan2(points[:, 1], points[:, 0])
    rest = n - specular
    low = np.radians(np.where(np.arange(rest) % 2 == 0, 50.0, 65.0))
    around = 2 * math.pi * (np.arange(rest) + 0.5) / max(rest, 1) + twist
    return np.concatenate([_on_dome(polar, azimuth), _on_dome(low, around)])


def held_out_positions(layout: str, n: int) -> np.ndarray:
    """Lights a fit did not see: the same layout, turned by half the golden angle."""
    return light_positions(layout, n, twist=0.5 * GOLDEN_ANGLE + 0.3)


def _vector(values) -> str:
    return ", ".join(f"{float(v):.9g}" for v in values)


def camera_fov_deg(shape: str) -> float:
    """Field of view on x: the plane fills the image exactly, the sphere with a margin."""
    if shape == "plane":
        return math.degrees(2.0 * math.atan(1.0 / CAMERA_DISTANCE))
    return math.degrees(2.0 * math.atan(1.1 / math.sqrt(CAMERA_DISTANCE**2 - 1.0)))


def shape_xml(shape: str, bsdf: str) -> str:
    """The sample's ``<shape id="sample">`` with its `bsdf` element inside."""
    if shape == "plane":
        head = '    <shape type="rectangle" id="sample">\n'
    else:  # the poles on the y axis: the camera looks at the equator
        head = (
            '    <shape type="sphere" id="sample">\n'
            '        <transform name="to_world"><rotate x="1" angle="-90"/></transform>\n'
        )
    return head + bsdf + "    </shape>\n"


PLACEHOLDER = (
    "        <!-- the sample's material is what a fit measures: a placeholder -->\n"
    '        <bsdf type="diffuse"/>\n'
)


def scene_xml(
    settings: CaptureSettings, position, bsdf: str = PLACEHOLDER, name: str = "light"
) -> str:
    """The Mitsuba 3 scene of one image: camera, one point light at `position`, the sample."""
    intensity = _vector([settings.intensity] * 3)
    return (
        '<scene version="3.0.0">\n'
        '    <integrator type="direct">\n'
        '        <boolean name="hide_emitters" value="true"/>\n'
        '        <integer name="bsdf_samples" value="0"/>\n'
        "    </integrator>\n"
        '    <sensor type="perspective">\n'
        f'        <float name="fov" value="{camera_fov_deg(settings.shape):.12g}"/>\n'
        '        <transform name="to_world">\n'
        f'            <lookat origin="0, 0, {CAMERA_DISTANCE:g}" target="0, 0, 0" up="0, 1, 0"/>\n'
        "        </transform>\n"
        '        <film type="hdrfilm">\n'
        f'            <integer name="width" value="{settings.resolution}"/>\n'
        f'            <integer name="height" value="{settings.resolution}"/>\n'
        '            <string name="pixel_format" value="rgb"/>\n'
        '            <rfilter type="box"/>\n'
        "        </film>\n"
        '        <sampler type="stratified">\n'
        f'            <integer name="sample_count" value="{settings.spp}"/>\n'
        "        </sampler>\n"
        "    </sensor>\n"
        f'    <emitter type="point" id="{name}">\n'
        f'        <point name="position" value="{_vector(position)}"/>\n'
        f'        <rgb name="intensity" value="{intensity}"/>\n'
        "    </emitter>\n" + shape_xml(settings.shape, bsdf) + "</scene>\n"
    )


@dataclass(frozen=True)
class Capture:
    """What `capture` wrote: (image, scene) pairs of the fit lights and of the held-out
    lights, the truth maps, capture.json, and the render time."""

    pairs: tuple[tuple[Path, Path], ...]
    held_out: tuple[tuple[Path, Path], ...]
    truth: tuple[Path, ...]
    record: Path
    render_s: float


def write_truth(maps, folder: Path) -> dict[str, Path]:
    """``truth/<param>.exr`` (and ``normal.exr``) of an `SVMaps`; name -> path."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, array in maps.params.items():
        paths[name] = folder / f"{name}.exr"
        write_exr(paths[name], np.broadcast_to(array, (*array.shape[:2], 3)))
    if maps.normal is not None:
        paths["normal"] = folder / "normal.exr"
        write_exr(paths["normal"], encode_normals(maps.normal))
    return paths


def _render(text: str, spp: int, seed: int) -> np.ndarray:
    mi = load_mitsuba()
    register_svbrdf_plugins()
    scene = mi.load_string(text)
    image = mi.render(scene, spp=spp, seed=seed)
    return np.array(image, dtype=np.float32)[..., :3]


def capture(material: str, settings: CaptureSettings, out_dir: str | os.PathLike) -> Capture:
    """Photograph the built-in spatially varying `material` (see the module docstring).

    **Arguments:**

    - `material`: a name of `scenes.svbrdf.SV_MATERIALS`.
    - `settings`: the `CaptureSettings`.
    - `out_dir`: the folder to write into (created).

    **Returns:**

    A `Capture` with the paths written.
    """
    from brdf.outputs import prepare_output_dir, write_text_atomic

    spec = get_sv_material(material)
    maps = material_maps(spec.name, settings.texels)
    out = prepare_output_dir(out_dir)
    truth = write_truth(maps, out / "truth")
    files = {k: str(v.resolve()) for k, v in truth.items() if k != "normal"}
    normal = str(truth["normal"].resolve()) if "normal" in truth else None
    bsdf = textured_plugin_xml(spec.model, files, normal, indent=8)
    rng = np.random.default_rng(settings.seed)
    groups = {
        "light": light_positions(settings.layout, settings.lights),
        "held_out": held_out_positions(settings.layout, settings.held_out),
    }
    written: dict[str, list] = {"light": [], "held_out": []}
    start = time.perf_counter()
    for prefix, positions in groups.items():
        for k, position in enumerate(positions):
            stem = f"{prefix}_{k:02d}"
            image = _render(scene_xml(settings, position, bsdf, stem), settings.spp,
                            settings.seed + 1000 * (prefix == "held_out") + k)  # fmt: skip
            if settings.noise > 0:
                image = image * (1.0 + settings.noise * rng.standard_normal(image.shape))
                image = np.maximum(image, 0.0).astype(np.float32)
            write_exr(out / f"{stem}.exr", image)
            write_text_atomic(out / f"{stem}.xml", scene_xml(settings, position, name=stem))
            written[prefix].append((out / f"{stem}.exr", out / f"{stem}.xml"))
    render_s = time.perf_counter() - start
    record = {
        "material": spec.name,
        "model": spec.model,
        "description": spec.description,
        "settings": asdict(settings),
        "texture_size": settings.texels,
        "camera": {"origin": [0.0, 0.0, CAMERA_DISTANCE], "target": [0.0, 0.0, 0.0],
                   "up": [0.0, 1.0, 0.0], "fov_x_deg": camera_fov_deg(settings.shape)},
        "lights": [p.tolist() for p in groups["light"]],
        "held_out_lights": [p.tolist() for p in groups["held_out"]],
        "intensity": settings.intensity,
        "truth": {k: str(v.relative_to(out)) for k, v in truth.items()},
        "normal_map": spec.normal_map,
        "render_s": render_s,
        "convention": "row 0 of every map is v = 0; normal maps are tangent space "
        "(T = dp/du, B = N x T), encoded 0.5 + 0.5 n",
    }  # fmt: skip
    write_text_atomic(out / "capture.json", json.dumps(record, indent=2, sort_keys=True) + "\n")
    return Capture(tuple(written["light"]), tuple(written["held_out"]),
                   tuple(truth.values()), out / "capture.json", render_s)  # fmt: skip


def read_capture_record(folder: str | os.PathLike) -> dict | None:
    """``capture.json`` of a capture folder, or None when there is none."""
    from brdf.inputs import read_json_file

    path = Path(folder) / "capture.json"
    return dict(read_json_file(path)) if path.is_file() else None


def model_of(material: str) -> str:
    """The registry model of a built-in spatially varying material."""
    return get_model(get_sv_material(material).model).name
