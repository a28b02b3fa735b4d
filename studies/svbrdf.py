"""Spatially varying BRDFs from photographs: images of a UV-mapped sample under known lights
-> per-texel maps of each model.

The chain, with `fit-images`' conventions (`studies.image_fit`): (image, scene) pairs; each
image read and checked, each scene traced (`scenes.svbrdf.texel_samples`: the same masks,
shadow, saturation, silhouette, several lights, plus texel edges), every used pixel mapped to
its texel through the hit's UV; exposure given or calibrated from a white reference
(`studies.image_fit.calibrate_exposure`); then per model every texel fitted by variable
projection (`fitting.texel_tiles`, `fitting.texels`). `--basis K` replaces the per-texel
shapes by K shared ones (`studies.svbrdf_basis`); `--select` picks the cheapest model whose
relative L2 over the used pixels meets the tolerance.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from brdf.checks import check_finite, check_integer
from brdf.errors import FitError, InvalidParameterError
from brdf.registry import MODELS, get_model
from fitting.texels import TexelOptions

from .image_fit import DEFAULT_WHITE_ALBEDO, ImageFitSettings, _exposure

DEFAULT_TOLERANCE = 0.05
"""--select's default: relative L2 of the fit over the used pixels."""


@dataclass(frozen=True)
class SVBRDFSettings:
    """How photographs are read and every texel fitted."""

    texture_size: int = 64
    """Texels per side of the maps (4 to 4096)."""
    texel: TexelOptions = field(default_factory=TexelOptions)
    object_id: str | None = None
    saturation: float | None = None
    keep_edges: bool = False
    """Use pixels that straddle texel edges (real photographs of continuous surfaces)."""
    basis: int = 0
    """K > 0: K shared lobe shapes (Lensch et al. 2003), `studies.svbrdf_basis`."""
    select: bool = False
    tolerance: float = DEFAULT_TOLERANCE
    max_samples: int = 256
    seed: int = 0

    def __post_init__(self) -> None:
        check_integer("texture size", self.texture_size, 4, 4096)
        check_integer("basis", self.basis, 0, 64)
        check_finite("tolerance", self.tolerance, 1e-12, 10.0)
        check_integer("max samples", self.max_samples, 8, 1 << 16)


@dataclass(frozen=True, eq=False)
class SVBRDFFit:
    """What `fit_svbrdf` gives: one `fitting.texel_tiles.TexelMaps` per model (in the
    order asked), the traced views, the exposure, the selected model and the timings."""

    maps: tuple
    views: tuple
    exposure: float
    exposure_source: str
    selected: str | None
    timings: dict
    settings: SVBRDFSettings
    samples: int
    basis: dict = field(default_factory=dict)

    def by_model(self, model: str):
        name = get_model(model).name
        return next(m for m in self.maps if m.model == name)


def cost_order(models: Sequence[str]) -> list[str]:
    """`models` cheapest first (the registry's order)."""
    order = list(MODELS)
    return sorted((get_model(m).name for m in models), key=order.index)


def fit_svbrdf(
    images: Sequence[tuple[object, object]],
    models: Sequence[str],
    settings: SVBRDFSettings | None = None,
    *,
    exposure: float | None = None,
    white_reference=None,
    white_albedo: float = DEFAULT_WHITE_ALBEDO,
    devices=None,
    progress=None,
    map_tiles=None,
) -> SVBRDFFit:
    """Fit each model to every texel of a sample photographed under known lights.

    Every image is read, checked and traced before any fit starts.

    **Arguments:**

    - `images`: (image, scene) pairs: an EXR (linear) or PNG/JPEG (sRGB) file or an array,
      and a built-in scene name or a Mitsuba .xml file with its camera and lights.
    - `models`: registry names, each fitted to every texel.
    - `settings`: `SVBRDFSettings`.
    - `exposure`, `white_reference`, `white_albedo`: as `studies.image_fit.fit_images`.
    - `devices`: JAX devices to shard the texels over (None: every device JAX sees).
    - `progress`: called with (model, tiles done, tiles).
    - `map_tiles`: fits the tiles elsewhere (`fitting.texel_tiles.fit_texels`'s; a Dask
      cluster's, `studies.cluster.texels.tile_mapper`); not with `settings.basis`.

    **Returns:**

    An `SVBRDFFit`.
    """
    from fitting.texel_tiles import fit_texels
    from scenes.svbrdf.texel_samples import read_views, texel_samples

    settings = settings or SVBRDFSettings()
    names = [get_model(m).name for m in models]
    if not names:
        raise InvalidParameterError("no model given")
    if not images:
        raise InvalidParameterError("no images given")
    if settings.basis and map_tiles is not None:
        raise InvalidParameterError("basis fits run in this process (no cluster)")
    t0 = time.perf_counter()
    views = read_views(images, settings.texture_size, object_id=settings.object_id,
                       saturation=settings.saturation, keep_edges=settings.keep_edges)  # fmt: skip
    read = ImageFitSettings(settings.object_id, settings.saturation)
    value, source = _exposure(exposure, white_reference, white_albedo, views[0].scene, read)
    samples = texel_samples(views, settings.texture_size, value)
    trace_s = time.perf_counter() - t0
    if len(samples) == 0:
        raise FitError(
            "no usable pixel in any image (each must see the sample fully, be unsaturated, lit "
            "by exactly one light and lie inside one texel)"
        )
    order = cost_order(names) if settings.select else names
    fitted, timings, selected, basis = [], {"trace_s": trace_s}, None, {}
    for name in order:
        t = time.perf_counter()
        report = None if progress is None else (lambda k, n, name=name: progress(name, k, n))
        arrays = (samples.texel, samples.wi, samples.wo, samples.y, samples.a)
        if settings.basis:
            from .svbrdf_basis import fit_basis

            maps, basis[name] = fit_basis(name, *arrays, settings.texture_size, settings.texel,
                                          settings.basis, seed=settings.seed, devices=devices)  # fmt: skip
        else:
            maps = fit_texels(name, *arrays, settings.texture_size, settings.texel, devices=devices,
                              max_samples=settings.max_samples, progress=report,
                              map_tiles=map_tiles)  # fmt: skip
        timings[f"{name}_s"] = time.perf_counter() - t
        fitted.append(maps)
        if settings.select and maps.relative_error() <= settings.tolerance:
            selected = name
            break
    if not settings.select:
        fitted = [next(m for m in fitted if m.model == n) for n in names]
    timings["total_s"] = time.perf_counter() - t0
    return SVBRDFFit(
        tuple(fitted), views, value, source, selected, timings, settings, len(samples), basis
    )
