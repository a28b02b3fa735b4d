"""The in-scene error of replacing the toolkit's exact plugin by the closest built-in BSDF.

`measure_substitution(record)` renders the record's exact plugin (``brdf_<model>``) and each
built-in candidate of `export.mitsuba_builtin.builtin_candidates` in the given scenes, with the
same seed, spp and resolution, and compares each candidate's image with the plugin's
(`scenes.images.image_errors`: relative L2 and PSNR, peak = the plugin image's maximum). The
candidate with the lowest mean relative L2 over the scenes is chosen; `Substitution.measured`
is what `export.mitsuba_xml.write_mitsuba` records in the file's comment.

The default settings are cheap (`DEFAULT_SUBSTITUTION_SETTINGS`: 64 x 64, 16 spp, seed 0):
under the delta lights of ``three-lights`` and ``grazing`` both renders draw the same pixel
positions and light choices, so what differs is the BSDFs (two renders of one BSDF with
different seeds differ far more: rel. L2 0.24 for gold in three-lights at these settings,
mostly the choice of light); under the ``ambient``
environment the two BSDFs sample differently and Monte Carlo noise adds to the error (raise
spp there).

    from fitting import read_params
    from scenes.mitsuba.substitution import measure_substitution

    (record,) = [r for r in read_params("out/params.json") if r["model"] == "ggx"]
    sub = measure_substitution(record, ("three-lights", "grazing"))
    for e in sub.errors:
        print(e["scene"], e["relative_l2"], e["psnr"])
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from brdf.errors import DataFormatError
from brdf.outputs import json_number
from brdf.registry import get_model
from export.mitsuba_builtin import BuiltinCandidate, builtin_candidates
from export.mitsuba_xml import MeasuredSubstitution

from ..images import image_errors
from ..scene_defs import DEFAULT_SCENE, parse_scene_list
from ..settings import RenderSettings
from .plugins import model_bsdf_dict
from .rendering import render

DEFAULT_SUBSTITUTION_SETTINGS = RenderSettings(16, (64, 64), 0)


@dataclass(frozen=True)
class Substitution:
    """The measured substitution of one record.

    `chosen` is the candidate with the lowest mean relative L2 (None when the record has no
    built-in substitution: `reason` says why, empty for a model whose element is already
    built-in (lambert) or that has none (phong, blinn-phong, torrance-sparrow)); `errors` one record per scene for the chosen candidate,
    `candidates` the same for every candidate (label -> records); `images`, when kept,
    (scene, "plugin" or candidate label) -> (H, W, 3) linear RGB.
    """

    material: str
    model: str
    chosen: BuiltinCandidate | None
    errors: tuple[Mapping, ...]
    candidates: Mapping[str, tuple[Mapping, ...]]
    settings: RenderSettings
    reason: str = ""
    images: Mapping[tuple[str, str], np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def measured(self) -> MeasuredSubstitution | None:
        """The measurement as the Mitsuba XML writer records it (None without a built-in)."""
        if self.chosen is None:
            return None
        return MeasuredSubstitution(
            self.chosen.label,
            tuple((e["scene"], e["relative_l2"], e["psnr"]) for e in self.errors),
            settings_text(self.settings),
        )


def settings_text(settings: RenderSettings) -> str:
    width, height = settings.resolution
    return f"{width}x{height}, {settings.spp} spp, seed {settings.seed}"


def measure_substitution(
    record: Mapping,
    scenes: Sequence[str] | str = (DEFAULT_SCENE,),
    *,
    settings: RenderSettings = DEFAULT_SUBSTITUTION_SETTINGS,
    keep_images: bool = False,
) -> Substitution:
    """Render `record` (a params.json record: ``model``, ``params``, ``material``) with its
    exact plugin and its built-in candidates in `scenes`; see the module docstring."""
    scene_names = parse_scene_list(scenes)
    try:
        model = get_model(record["model"])
        params = record["params"]
    except (KeyError, TypeError) as exc:
        raise DataFormatError(f"params record has no usable {exc}") from None
    material = str(record.get("material", "material"))
    candidates, reason = builtin_candidates(model.name, params)
    if not candidates:
        return Substitution(material, model.name, None, (), {}, settings, reason)
    exact = model_bsdf_dict(model.name, params)
    images: dict[tuple[str, str], np.ndarray] = {}
    per_candidate: dict[str, list[dict]] = {c.label: [] for c in candidates}
    for scene in scene_names:
        images[scene, "plugin"] = _render(scene, exact, settings)
        for c in candidates:
            images[scene, c.label] = _render(scene, c.bsdf, settings)
            e = image_errors(images[scene, "plugin"], images[scene, c.label])
            per_candidate[c.label].append(
                {
                    "material": material,
                    "model": model.name,
                    "builtin": c.name,
                    "candidate": c.label,
                    "scene": scene,
                    "relative_l2": e["relative_l2"],
                    "psnr": json_number(e["psnr"]),
                    "rmse": e["rmse"],
                    "peak": e["peak"],
                    "spp": settings.spp,
                    "resolution": list(settings.resolution),
                    "seed": settings.seed,
                }
            )
    chosen = min(candidates, key=lambda c: _mean_l2(per_candidate[c.label]))
    return Substitution(
        material,
        model.name,
        chosen,
        tuple(per_candidate[chosen.label]),
        {label: tuple(rows) for label, rows in per_candidate.items()},
        settings,
        images=images if keep_images else {},
    )


def _render(scene: str, bsdf: Mapping, settings: RenderSettings) -> np.ndarray:
    return render(scene, bsdf, spp=settings.spp, resolution=settings.resolution, seed=settings.seed)


def _mean_l2(rows: Sequence[Mapping]) -> float:
    values = [r["relative_l2"] for r in rows]
    return math.inf if any(not math.isfinite(v) for v in values) else float(np.mean(values))


def substitution_line(sub: Substitution, error: Mapping) -> str:
    """``gold.ggx: roughconductor+diffuse [schlick-fit] in three-lights: rel L2 0.0016, PSNR
    90.3 dB (64x64, 16 spp)``, the CLI's line for one scene."""
    psnr = "inf" if error["psnr"] is None else f"{error['psnr']:.1f}"
    width, height = sub.settings.resolution
    return (
        f"{sub.material}.{sub.model}: {sub.chosen.name} [{sub.chosen.label}] in "
        f"{error['scene']}: rel L2 {error['relative_l2']:.4f}, PSNR {psnr} dB "
        f"({width}x{height}, {sub.settings.spp} spp)"
    )


__all__ = [
    "DEFAULT_SUBSTITUTION_SETTINGS",
    "Substitution",
    "measure_substitution",
    "settings_text",
    "substitution_line",
]
