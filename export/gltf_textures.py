"""A spatially varying glTF fit as a glTF 2.0 asset: the sample with texture maps.

The mesh is the capture's sample, the square [-1, 1]^2 in the z = 0 plane facing +z, with
TEXCOORD_0 = ((x + 1) / 2, (y + 1) / 2) (Mitsuba's ``rectangle``) and TANGENT (1, 0, 0, 1)
(T = dp/du, B = N x T). glTF's uv (0, 0) is the first pixel of an image, as row 0 of the
toolkit's maps is v = 0, so the maps go in unflipped. The material is
`pbrMetallicRoughness` with factors 1 and:

- ``baseColorTexture``: base_color, sRGB-encoded 8-bit PNG (the specification's encoding);
- ``metallicRoughnessTexture``: linear 8-bit PNG, roughness in G, metallic in B (R 0);
- ``normalTexture`` (when normals were fitted): tangent space, OpenGL convention (+Y = B),
  0.5 + 0.5 n, linear 8-bit, ``scale`` 1;
- `gltf-clearcoat`: ``KHR_materials_clearcoat`` with ``clearcoatTexture`` (R) and
  ``clearcoatRoughnessTexture`` (G), factors 1, in ``extensionsUsed``.

Samplers take the nearest texel (a fitted texel is constant over its square, as in the
fit's renders) and clamp at the edges. Everything (geometry and PNG images) is in one
embedded base64 buffer, so one .gltf file is the whole asset.
"""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from brdf import InvalidParameterError, get_model

from .gltf_asset import CLEARCOAT_EXTENSION, GLTF_MODELS

_FLOAT, _USHORT = 5126, 5123
_NEAREST, _CLAMP = 9728, 33071


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """8-bit sRGB codes of linear values in [0, 1] (IEC 61966-2-1)."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def linear_codes(values: np.ndarray) -> np.ndarray:
    """8-bit codes of values in [0, 1], no transfer curve."""
    return np.round(np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0) * 255.0).astype(
        np.uint8
    )


def png_bytes(codes: np.ndarray) -> bytes:
    """PNG of (H, W, 3) uint8 codes (row 0 first: the image's top row)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(codes), "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def texture_images(model_name: str, maps: Mapping[str, np.ndarray], normal=None) -> dict:
    """name -> PNG bytes of the glTF textures of (T, T, C) parameter maps."""
    model = get_model(model_name)
    if model.name not in GLTF_MODELS:
        raise InvalidParameterError(
            f"the glTF texture export takes gltf and gltf-clearcoat fits only, not {model.name!r}"
        )
    shape = maps["base_color"].shape[:2]
    zero = np.zeros(shape)
    grey = {k: np.asarray(maps[k], dtype=np.float64)[..., 0] for k in maps if k != "base_color"}
    images = {
        "base_color": png_bytes(srgb_encode(maps["base_color"])),
        "metallic_roughness": png_bytes(
            linear_codes(np.stack([zero, grey["roughness"], grey["metallic"]], axis=-1))
        ),
    }
    if normal is not None:
        images["normal"] = png_bytes(linear_codes(0.5 + 0.5 * np.asarray(normal)))
    if model.name == "gltf-clearcoat":
        images["clearcoat"] = png_bytes(
            linear_codes(np.stack([grey["clearcoat"], grey["clearcoat_roughness"], zero], axis=-1))
        )
    return images


def _plane() -> tuple[np.ndarray, ...]:
    positions = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    normals = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    tangents = np.tile(np.array([1, 0, 0, 1], np.float32), (4, 1))
    uv = (positions[:, :2] + 1.0) / 2.0
    indices = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    return positions, normals, tangents, uv.astype(np.float32), indices


def textured_document(name: str, model_name: str, images: Mapping[str, bytes]) -> dict:
    """The glTF 2.0 document (a dict) of the sample with the textures `images`."""
    model = get_model(model_name)
    positions, normals, tangents, uv, indices = _plane()
    geometry = [positions.tobytes(), normals.tobytes(), tangents.tobytes(), uv.tobytes(),
                indices.tobytes()]  # fmt: skip
    blobs = [*geometry, *images.values()]
    padded = [b + b"\0" * (-len(b) % 4) for b in blobs]
    offsets = np.cumsum([0] + [len(b) for b in padded])[:-1]
    views = [
        {"buffer": 0, "byteOffset": int(o), "byteLength": len(b)}
        for o, b in zip(offsets, blobs, strict=True)
    ]
    for view, target in zip(views, (34962, 34962, 34962, 34962, 34963), strict=False):
        view["target"] = target
    accessors = [
        {"bufferView": 0, "componentType": _FLOAT, "count": 4, "type": "VEC3",
         "min": positions.min(axis=0).tolist(), "max": positions.max(axis=0).tolist()},
        {"bufferView": 1, "componentType": _FLOAT, "count": 4, "type": "VEC3"},
        {"bufferView": 2, "componentType": _FLOAT, "count": 4, "type": "VEC4"},
        {"bufferView": 3, "componentType": _FLOAT, "count": 4, "type": "VEC2"},
        {"bufferView": 4, "componentType": _USHORT, "count": 6, "type": "SCALAR"},
    ]  # fmt: skip
    keys = list(images)
    image_list = [
        {"bufferView": 5 + k, "mimeType": "image/png", "name": key} for k, key in enumerate(keys)
    ]
    textures = [{"sampler": 0, "source": k} for k in range(len(keys))]
    pbr = {
        "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 1.0, "roughnessFactor": 1.0,
        "baseColorTexture": {"index": keys.index("base_color")},
        "metallicRoughnessTexture": {"index": keys.index("metallic_roughness")},
    }  # fmt: skip
    material: dict = {"name": name, "pbrMetallicRoughness": pbr}
    if "normal" in images:
        material["normalTexture"] = {"index": keys.index("normal"), "scale": 1.0}
    used = {}
    if model.name == "gltf-clearcoat":
        coat = keys.index("clearcoat")
        material["extensions"] = {CLEARCOAT_EXTENSION: {
            "clearcoatFactor": 1.0, "clearcoatTexture": {"index": coat},
            "clearcoatRoughnessFactor": 1.0, "clearcoatRoughnessTexture": {"index": coat},
        }}  # fmt: skip
        used = {"extensionsUsed": [CLEARCOAT_EXTENSION]}
    data = b"".join(padded)
    uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode("ascii")
    return {
        "asset": {"version": "2.0", "generator": "brdf-fit fit-svbrdf (export.gltf_textures)"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": name}],
        "meshes": [{"name": "sample", "primitives": [{
            "attributes": {"POSITION": 0, "NORMAL": 1, "TANGENT": 2, "TEXCOORD_0": 3},
            "indices": 4, "material": 0}]}],
        "materials": [material],
        "textures": textures,
        "images": image_list,
        "samplers": [{"magFilter": _NEAREST, "minFilter": _NEAREST, "wrapS": _CLAMP, "wrapT": _CLAMP}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(data), "uri": uri}],
        **used,
    }  # fmt: skip


def write_textured_gltf(path, name: str, model_name: str, maps: Mapping[str, np.ndarray],
                        normal=None) -> Path:  # fmt: skip
    """Write the textured asset of (T, T, C) `maps` (and unit `normal`s) to `path`.

    **Arguments:**

    - `path`: the .gltf file to write.
    - `name`: the material's and node's name.
    - `model_name`: ``gltf`` or ``gltf-clearcoat``.
    - `maps`: parameter name -> (T, T, C) array, row 0 at v = 0, no NaN.
    - `normal`: (T, T, 3) unit tangent-space normals, or None.

    **Returns:**

    The path.
    """
    from brdf.outputs import write_text_atomic

    document = textured_document(name, model_name, texture_images(model_name, maps, normal))
    write_text_atomic(Path(path), json.dumps(document, indent=1) + "\n")
    return Path(path)
