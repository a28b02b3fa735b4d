"""A fitted glTF material as a glTF 2.0 asset: the material on a UV sphere, one .gltf file.

The material is `pbrMetallicRoughness` with the fitted base colour, metallic and roughness
factors (the `gltf` model's parameters are the specification's, so an engine uses them
unchanged); a `gltf-clearcoat` record adds the `KHR_materials_clearcoat` extension with
`clearcoatFactor` = clearcoat and `clearcoatRoughnessFactor` = clearcoat_roughness (listed in
`extensionsUsed`, not `extensionsRequired`: a viewer without it still shows the base). The sphere (radius 1, SPHERE_RINGS x SPHERE_SEGMENTS quads, positions and
normals float32, indices uint16) is in one embedded base64 buffer.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from brdf import InvalidParameterError, get_model

GLTF_MODELS = ("gltf", "gltf-clearcoat")
CLEARCOAT_EXTENSION = "KHR_materials_clearcoat"
SPHERE_RINGS = 32
SPHERE_SEGMENTS = 64
_FLOAT, _USHORT = 5126, 5123
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def uv_sphere(rings: int = SPHERE_RINGS, segments: int = SPHERE_SEGMENTS):
    """(positions (n, 3) float32, normals (n, 3) float32, indices (m,) uint16), CCW outside."""
    theta = np.linspace(0.0, math.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    normals = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1)
    normals = normals.reshape(-1, 3).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    row = segments + 1
    quads = []
    for i in range(rings):
        for j in range(segments):
            a, b = i * row + j, (i + 1) * row + j
            if i > 0:
                quads.append((a, b, a + 1))
            if i < rings - 1:
                quads.append((a + 1, b, b + 1))
    return normals.copy(), normals, np.asarray(quads, dtype=np.uint16).reshape(-1)


def material_json(name: str, params: Mapping[str, np.ndarray]) -> dict:
    """The glTF material of validated `gltf` or `gltf-clearcoat` parameters."""
    colour = [float(v) for v in params["base_color"]]
    material = {
        "name": name,
        "pbrMetallicRoughness": {
            "baseColorFactor": [*colour, 1.0],
            "metallicFactor": float(params["metallic"]),
            "roughnessFactor": float(params["roughness"]),
        },
    }
    if "clearcoat" in params:
        material["extensions"] = {
            CLEARCOAT_EXTENSION: {
                "clearcoatFactor": float(params["clearcoat"]),
                "clearcoatRoughnessFactor": float(params["clearcoat_roughness"]),
            }
        }
    return material


def gltf_document(name: str, model_name: str, params: Mapping[str, object]) -> dict:
    """The glTF 2.0 document (a dict) of a `gltf` or `gltf-clearcoat` record on a UV sphere."""
    model = get_model(model_name)
    if model.name not in GLTF_MODELS:
        raise InvalidParameterError(
            f"the gltf export takes records of the {' and '.join(GLTF_MODELS)} models only, "
            f"not {model.name!r} (fit with --models gltf or --models gltf-clearcoat)"
        )
    positions, normals, indices = uv_sphere()
    blobs = [positions.tobytes(), normals.tobytes(), indices.tobytes()]
    offsets = np.cumsum([0] + [len(b) for b in blobs])[:-1]
    data = b"".join(blobs)
    targets = (_ARRAY_BUFFER, _ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER)
    views = [
        {"buffer": 0, "byteOffset": int(o), "byteLength": len(b), "target": t}
        for o, b, t in zip(offsets, blobs, targets, strict=True)
    ]
    accessors = [
        {"bufferView": 0, "componentType": _FLOAT, "count": len(positions), "type": "VEC3",
         "min": positions.min(axis=0).tolist(), "max": positions.max(axis=0).tolist()},
        {"bufferView": 1, "componentType": _FLOAT, "count": len(normals), "type": "VEC3"},
        {"bufferView": 2, "componentType": _USHORT, "count": len(indices), "type": "SCALAR"},
    ]  # fmt: skip
    uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode("ascii")
    material = material_json(name, model.validate(params))
    used = {"extensionsUsed": sorted(material["extensions"])} if "extensions" in material else {}
    return {
        "asset": {"version": "2.0", "generator": "brdf-fit export --format gltf"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": name}],
        "meshes": [{"name": "sphere", "primitives": [{
            "attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "material": 0}]}],
        "materials": [material],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(data), "uri": uri}],
        **used,
    }  # fmt: skip


def write_gltf(record: Mapping, out_dir, stem: str) -> list:
    """Write ``<stem>.gltf``: a glTF 2.0 asset with the record's material on a UV sphere
    (`gltf_document`).

    **Arguments:**

    - `record`: a gltf or gltf-clearcoat params.json record (``material``, ``model``,
      ``params``); the material name names the glTF material.
    - `out_dir`: the folder to write into, which exists.
    - `stem`: the asset's file name without ``.gltf``.

    **Returns:**

    ``[path]`` of the asset.
    """
    from brdf.outputs import write_text_atomic

    path = Path(out_dir) / f"{stem}.gltf"
    document = gltf_document(str(record.get("material", stem)), record["model"], record["params"])
    write_text_atomic(path, json.dumps(document, indent=1) + "\n")
    return [path]
