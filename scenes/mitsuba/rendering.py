"""Mitsuba renders of a scene with a BSDF on its object, and the references fits are compared to.

`render` is deterministic for a seed; see `scenes.images` for image files and errors and
`scenes.mitsuba.comparison` for the side-by-side comparison of a reference and its fits.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..scene_defs import get_scene
from ..settings import RenderSettings
from ..specs import reference_path
from .loader import load_mitsuba
from .plugins import register_plugins, table_bsdf_dict


def render(
    scene_name: str,
    bsdf_dict: Mapping,
    *,
    spp: int = 16,
    resolution: tuple[int, int] = (128, 128),
    seed: int = 0,
) -> np.ndarray:
    """Render a built-in scene with a BSDF on its object (Mitsuba, deterministic for a seed).

    **Arguments:**

    - `scene_name`: a name of `SCENES`.
    - `bsdf_dict`: a Mitsuba BSDF dict (a built-in, or a model's plugin from
      `model_bsdf_dict`, registered here).
    - `spp`: samples per pixel, 1 to 65536.
    - `resolution`: (width, height), each 1 to 8192.
    - `seed`: Mitsuba's sampler seed.

    **Returns:**

    The image, (H, W, 3) float32 linear RGB.
    """
    spec = get_scene(scene_name)
    settings = RenderSettings(spp, resolution, seed)
    mi = load_mitsuba()
    register_plugins()
    scene = mi.load_dict(spec.build(bsdf_dict, settings.resolution, settings.spp))
    image = mi.render(scene, spp=settings.spp, seed=settings.seed)
    return np.array(image, dtype=np.float32)[..., :3]


@dataclass(frozen=True)
class Reference:
    """What a comparison renders as ground truth."""

    material: str
    """The name in outputs (file names, error tables)."""
    bsdf: Mapping
    """The Mitsuba BSDF dict rendered."""
    source: str = ""
    """Where it came from (``catalog:gold``, or the MERL file's path)."""
    aliases: tuple[str, ...] = ()
    """The names looked up in params records besides `material` (the first with matching
    records wins)."""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((*self.aliases, self.material)))


def resolve_reference(spec: str | os.PathLike | Reference) -> Reference:
    """The `Reference` of a catalog material or a MERL file.

    **Arguments:**

    - `spec`: a catalog material name (rendered with its own Mitsuba BSDF), a MERL .binary
      file (the tabulated ``merl_table`` plugin: the material name is the sidecar metadata's
      ``material`` when present, else the file stem; both match params records), or a
      `Reference`, returned as it is.

    **Returns:**

    The `Reference`.
    """
    if isinstance(spec, Reference):
        return spec
    text = os.fspath(spec)
    if reference_path(text) is not None:
        from ..sources import load_table

        return table_reference(load_table(text), source=text)
    from ..catalog import get_material

    material = get_material(text)
    bsdf = material.to_dict() if hasattr(material, "to_dict") else dict(material.bsdf)
    return Reference(material.name, bsdf, source=f"catalog:{material.name}")


def table_reference(table, *, source: str) -> Reference:
    """The `Reference` of a MERL table already read from `source` (tabulated plugin).

    The material name is the sidecar metadata's ``material`` when present, else the file
    stem; both are accepted when matching params records.
    """
    stem = Path(source).name.removesuffix(".binary")
    meta_name = str(table.metadata.get("material") or "") if table.metadata else ""
    names = tuple(n for n in (meta_name, stem) if n)
    return Reference(names[0], table_bsdf_dict(table), source=source, aliases=names)
