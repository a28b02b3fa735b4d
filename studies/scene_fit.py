"""Scene-aware fitting: the metric's weights times how much a scene uses each direction pair.

A scene's usage (`scenes.SceneUsage`) is turned into a density per unit direction-pair
measure, ``grid / cell_weights`` (for a sample standing for a block of cells, as
`MERLTable.to_samples(stride=k)` makes them: the block's sum over the block's measure; for
scattered samples: the density of the nearest cell). The extra weight of a sample is
``density * (2 pi)^2 + floor`` with ``floor = USAGE_FLOOR = 1e-3``: the density is relative to
a uniform use of the whole hemisphere pair, so cells the scene never uses keep a thousandth of
a uniform weight and the fit there stays sane. (Normalising by the maximum instead lets a few
tiny highlight cells set the scale, and the floor then swamps the rest.) By default the grid
is `SceneUsage.error_weights` (pixel coverage x (radiance / pdf)^2, the squared image error
per unit f_r error); ``weighting="usage"`` uses the contribution grid. The engine multiplies
these extra weights into the metric's own weights (solid angle, cos(theta_i)). Because the
weights already say which directions matter, scene-aware fits keep grazing samples
(`SCENE_GRAZING_CUTOFF_DEG` = 90 is the CLI's default instead of the global fit's 80).

The usage and the weights are computed once per (scene, data) (`SceneData`) and shared by
every model fitted or tried for it.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from brdf.errors import InvalidParameterError
from brdf.merl import MERL_SHAPE, cell_weights, merl_indices
from brdf.samples import HEMISPHERE_PAIR_MEASURE, Samples
from fitting import FitOptions, FitResult, fit
from scenes import (
    SCENES,
    Reference,
    RenderSettings,
    SceneUsage,
    image_errors,
    load_reflectance,
    load_table,
    model_bsdf_dict,
    render,
    resolve_reference,
    table_reference,
)

USAGE_FLOOR = 1e-3
"""Extra weight of unused cells, relative to a uniform use (see the module docstring)."""
SCENE_GRAZING_CUTOFF_DEG = 90.0
WEIGHTINGS = ("error", "usage")


def _block_sums(grid: np.ndarray, stride: int) -> np.ndarray:
    out = grid
    for axis, n in enumerate(MERL_SHAPE):
        out = np.add.reduceat(out, np.arange(0, n, stride), axis=axis)
    return out


def scene_weights(
    samples: Samples, usage, *, floor: float = USAGE_FLOOR, kind: str = "error"
) -> np.ndarray:
    """Extra per-sample weights (N,) for a scene: ``density * (2 pi)^2 + floor``.

    `usage` is a `scenes.mitsuba.usage.SceneUsage`; `kind` "error" uses its `error_weights` grid,
    "usage" its contribution grid. Samples made by `MERLTable.to_samples` (metadata
    ``grid == "merl"``) get their block's density; other samples their nearest cell's.
    """
    if not (math.isfinite(floor) and floor >= 0.0):
        raise InvalidParameterError(f"usage floor must be a finite number >= 0, got {floor}")
    metadata = samples.metadata or {}
    stride = int(metadata.get("stride", 1) or 1)
    n_grid = math.prod(len(range(0, n, stride)) for n in MERL_SHAPE)
    if metadata.get("grid") == "merl" and len(samples) == n_grid:
        grid = usage.grid(kind)
        density = _block_sums(grid, stride) / _block_sums(cell_weights(), stride)
        density = density.reshape(-1)
    else:
        i_th, i_td, i_pd = merl_indices(samples.wi, samples.wo)
        density = usage.density(kind=kind)[i_th, i_td, i_pd]
    if not (density.size and float(np.max(density)) > 0.0):
        raise InvalidParameterError(
            f"scene {usage.scene!r} uses none of the direction pairs of these samples"
        )
    return density * HEMISPHERE_PAIR_MEASURE + floor


@dataclass(frozen=True, eq=False)
class SceneData:
    """Samples of one material with a scene's usage and the extra weights it gives them."""

    material: str
    samples: Samples
    usage: SceneUsage
    weights: np.ndarray
    floor: float


def scene_data(
    material: str,
    samples: Samples,
    usage: SceneUsage,
    *,
    floor: float = USAGE_FLOOR,
    weighting: str = "error",
) -> SceneData:
    """The scene weights of `samples` under `usage` (`scene_weights`), computed once."""
    if weighting not in WEIGHTINGS:
        raise InvalidParameterError(
            f"weighting must be one of {', '.join(WEIGHTINGS)}, got {weighting!r}"
        )
    weights = scene_weights(samples, usage, floor=floor, kind=weighting)
    return SceneData(material, samples, usage, weights, float(floor))


def fit_for_scene(model, data: SceneData, options: FitOptions | None = None) -> FitResult:
    """Fit `model` to `data.samples` with the metric's weights times the scene's weights.

    The result's ``extra`` records ``scene`` and ``usage_floor``.
    """
    result = fit(model, data.samples, options, weights=data.weights, material=data.material)
    return dataclasses.replace(
        result, extra={**result.extra, "scene": data.usage.scene, "usage_floor": data.floor}
    )


def grey_samples(samples: Samples) -> Samples:
    """`samples` with every channel replaced by the RGB mean of f_r (NaN stays NaN)."""
    mean = np.mean(np.asarray(samples.values, dtype=np.float64), axis=1, keepdims=True)
    values = np.repeat(mean, 3, axis=1)
    return Samples(
        samples.wi, samples.wo, values, samples.weights, {**samples.metadata, "channels": "grey"}
    )


def with_grey_values(data: SceneData) -> SceneData:
    """`data` with grey samples (`grey_samples`) and the same weights."""
    return dataclasses.replace(data, samples=grey_samples(data.samples))


def load_with_reference(
    spec: object,
    *,
    bin_position: str | None = None,
    stride: int = 1,
    seed: int = 0,
    with_reference: bool = True,
) -> tuple[str, Samples, Reference | None]:
    """(material name, samples, render reference) of a data spec, each file read once.

    A MERL .binary file is read once and gives both the samples and the tabulated
    reference; a catalog material or BSDF JSON is measured and rendered as itself; an .npz
    of scattered samples has no reference (None), nor does anything without
    `with_reference`. `bin_position` None: the table's recorded one.
    """
    text = os.fspath(spec) if isinstance(spec, str | os.PathLike) else None
    if text is not None and text.lower().endswith(".binary"):
        table = load_table(text)
        samples = table.to_samples(bin_position=bin_position, stride=stride)
        name = str(samples.metadata.get("material", "unknown"))
        reference = table_reference(table, source=text) if with_reference else None
        return name, samples, reference
    name, samples = load_reflectance(spec, bin_position=bin_position, stride=stride, seed=seed)
    if not with_reference or (text is not None and text.lower().endswith(".npz")):
        return name, samples, None
    return name, samples, resolve_reference(spec)


def render_scene_name(usage: SceneUsage, scene=None) -> str:
    """The built-in scene to render for `usage` (in-scene errors need a built-in scene)."""
    for candidate in (scene if isinstance(scene, str) else None, usage.scene):
        if candidate in SCENES:
            return candidate
    raise InvalidParameterError(
        f"scene {usage.scene!r}: in-scene renders (model selection, the study) need one of the "
        f"built-in scenes ({', '.join(SCENES)}); usage and scene-aware fits work for any scene"
    )


def render_fit(scene_name: str, result: FitResult, settings: RenderSettings) -> np.ndarray:
    """The fit rendered in `scene_name` with its model's plugin."""
    bsdf = model_bsdf_dict(result.model, dict(result.params))
    return render_bsdf(scene_name, bsdf, settings)


def render_bsdf(scene_name: str, bsdf: Mapping, settings: RenderSettings) -> np.ndarray:
    return render(
        scene_name, bsdf, spp=settings.spp, resolution=settings.resolution, seed=settings.seed
    )


def fit_errors(reference_image: np.ndarray, scene_name: str, result: FitResult, settings) -> dict:
    """Image errors of the fit's render against `reference_image` (`scenes.image_errors`)."""
    return image_errors(reference_image, render_fit(scene_name, result, settings))
