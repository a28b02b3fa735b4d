"""Data specs checked without numerics (so that a command refuses a bad one at once): data
file paths, catalog material names, and Mitsuba BSDF dicts as mappings, JSON text or .json
files. Nothing here imports numpy, JAX or Mitsuba (`scenes.mitsuba.gonio` loads and measures)."""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path

from brdf.errors import InvalidParameterError, UnknownNameError
from brdf.inputs import check_input_file, name_from_filename, parse_json_text, read_json_file

from .catalog import CATALOG, get_material
from .scene_defs import SCENES

MAX_BSDF_JSON_BYTES = 1024 * 1024
_PLUGIN_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
_UNIT = (0.0, 1.0, False)
_ALBEDO = (0.0, 1.0e3, False)
_IOR = (0.0, 1.0e3, True)
BSDF_RANGES: dict[str, tuple[float, float, bool]] = {
    "alpha": (0.0, 1.0, True),
    "alpha_u": (0.0, 1.0, True),
    "alpha_v": (0.0, 1.0, True),
    **dict.fromkeys(
        (
            "roughness",
            "weight",
            "metallic",
            "specular",
            "spec_tint",
            "anisotropic",
            "sheen",
            "sheen_tint",
            "clearcoat",
            "clearcoat_gloss",
            "spec_trans",
            "diff_trans",
            "flatness",
            "opacity",
        ),
        _UNIT,
    ),  # fmt: skip
    **dict.fromkeys(
        (
            "reflectance",
            "diffuse_reflectance",
            "specular_reflectance",
            "specular_transmittance",
            "base_color",
            "eta",
            "k",
        ),
        _ALBEDO,
    ),  # fmt: skip
    **dict.fromkeys(("int_ior", "ext_ior", "eta_ior"), _IOR),
}
"""Allowed [low, high] (low excluded when the flag is set) of BSDF dict parameters by key."""


def bsdf_spec(bsdf: object) -> tuple[str, object]:
    """(name, parsed spec) of a catalog name, JSON text, a .json path or a mapping."""
    if isinstance(bsdf, Mapping):
        try:
            text = json.dumps(bsdf, allow_nan=False)  # plain copy; fails on non-JSON content
        except (TypeError, ValueError, RecursionError) as exc:
            raise InvalidParameterError(f"BSDF dict: not plain JSON data ({exc})") from None
        return "custom", parse_json_text(text, "BSDF dict", error=InvalidParameterError)
    if not isinstance(bsdf, str):
        raise InvalidParameterError(
            f"bsdf: {type(bsdf).__name__}, expected a material name, a BSDF dict or JSON"
        )
    text = bsdf.strip()
    if text in CATALOG:
        material = get_material(text)
        return material.name, material.to_dict()
    if text.startswith("{"):
        return "custom", parse_json_text(text, "BSDF JSON", error=InvalidParameterError)
    looks_like_file = len(text) < 4096 and "\0" not in text and os.path.lexists(text)
    if text.endswith(".json") or looks_like_file:
        if not looks_like_file:
            raise InvalidParameterError(f"{text[:200]}: no such BSDF JSON file")
        spec = read_json_file(text, max_bytes=MAX_BSDF_JSON_BYTES, error=InvalidParameterError)
        return name_from_filename(text, ".json"), spec
    shown = text if len(text) <= 60 else text[:57] + "..."
    raise UnknownNameError(
        f"unknown material {shown!r} (known: {', '.join(CATALOG)}; or give a Mitsuba "
        "BSDF dict as JSON text or a .json file)"
    )


def check_bsdf_dict(spec: object, where: str = "BSDF dict") -> None:
    """Check a Mitsuba BSDF dict before loading it; `InvalidParameterError` naming the key.

    It must be a JSON object with a 'type' that is a plugin name ([A-Za-z0-9_-], at most
    64 characters); no null anywhere (Mitsuba 3.9's load_dict segfaults on None); every
    number anywhere in it finite; and the parameters named in
    `BSDF_RANGES` (roughness alpha, weights, albedos, ...) inside their ranges at any
    depth (a nested BSDF of a blendbsdf or twosided is checked the same way; the 'value'
    of an rgb/spectrum dict takes its parent key's range).
    """
    if not isinstance(spec, dict) or "type" not in spec:
        shown = repr(spec) if len(repr(spec)) <= 80 else repr(spec)[:77] + "..."
        raise InvalidParameterError(f"{where} {shown}: needs a 'type' key (e.g. 'diffuse')")
    kind = spec["type"]
    if not isinstance(kind, str) or not _PLUGIN_NAME.fullmatch(kind):
        raise InvalidParameterError(f"{where}: 'type' {str(kind)[:40]!r} is not a plugin name")
    for key, value in spec.items():
        _check_bsdf_value(value, f"{where}.{key}", BSDF_RANGES.get(key))


def _check_bsdf_value(value: object, where: str, allowed: tuple | None) -> None:
    if isinstance(value, str) and where.endswith(".filename"):
        check_input_file(value, error=InvalidParameterError)  # never a FIFO or a device
        return
    if value is None:  # Mitsuba's load_dict crashes (segfault) on None
        raise InvalidParameterError(f"{where}: null is not a BSDF parameter value")
    if isinstance(value, bool | str):
        return
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise InvalidParameterError(f"{where}: {value!r} is not a finite number")
        if allowed is not None:
            low, high, low_open = allowed
            if value < low or (low_open and value == low) or value > high:
                bracket = "(" if low_open else "["
                raise InvalidParameterError(
                    f"{where}: {value!r} is outside {bracket}{low:g}, {high:g}]"
                )
        return
    if isinstance(value, list):
        for i, item in enumerate(value):
            _check_bsdf_value(item, f"{where}[{i}]", allowed)
        return
    if isinstance(value, dict):
        if "type" in value and value.get("type") not in ("rgb", "spectrum"):
            check_bsdf_dict(value, where)
            return
        for key, item in value.items():
            inner = allowed if key == "value" else BSDF_RANGES.get(key)
            _check_bsdf_value(item, f"{where}.{key}", inner)
        return
    raise InvalidParameterError(f"{where}: unsupported value of type {type(value).__name__}")


DATA_SUFFIXES = (".binary", ".npz")


def data_path(spec: object) -> Path | None:
    """The path of a data-file spec (a path object, or text ending in .binary or .npz)."""
    if isinstance(spec, os.PathLike) or (
        isinstance(spec, str) and spec.strip().lower().endswith(DATA_SUFFIXES)
    ):
        return Path(spec)
    return None


def check_data_spec(spec: object) -> None:
    """Check a data spec without measuring or reading it (so a command can refuse a bad one
    before any work): a data file must be a readable regular file of a known suffix, a
    material a catalog name or a valid BSDF dict / JSON."""
    path = data_path(spec)
    if path is not None:
        if path.suffix.lower() not in DATA_SUFFIXES:
            raise InvalidParameterError(f"{path}: expected a .binary or .npz data file")
        check_input_file(path)
        return
    check_material(spec)


def check_material(spec: object) -> None:
    """Check a material spec (a catalog name, or a BSDF dict, JSON text or .json file)
    without loading it."""
    _, bsdf = bsdf_spec(spec)
    check_bsdf_dict(bsdf)


def reference_path(spec: object) -> Path | None:
    """The MERL file of a render reference, or None for a catalog material name."""
    path = Path(os.fspath(spec))
    return path if path.suffix == ".binary" or path.exists() else None


def check_reference(spec: object) -> None:
    """Check a render reference (a catalog material name or a MERL .binary file) without
    reading it."""
    path = reference_path(spec)
    if path is not None:
        check_input_file(path)
    else:
        get_material(os.fspath(spec))


def unknown_scene(text: str) -> UnknownNameError:
    """The error for a scene spec that is neither a built-in scene nor a scene file."""
    return UnknownNameError(
        f"unknown scene {text!r} (choose from {', '.join(SCENES)}, or give a Mitsuba .xml file)"
    )


def check_scene(spec: object, *, usage: bool = False) -> None:
    """Check a scene spec without loading it: a built-in scene name or a Mitsuba .xml file
    (the forms `scenes.mitsuba.usage` loads), and with `usage` a usage .npz file."""
    text = os.fspath(spec)
    if text in SCENES:
        return
    suffix = Path(text).suffix.lower()
    if suffix == ".xml" or (usage and suffix == ".npz"):
        check_input_file(Path(text))
        return
    raise unknown_scene(text)
