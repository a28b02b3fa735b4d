"""`brdf-fit raster` as a library call: rasterise fitted records, optionally beside Mitsuba.

Writes, under ``out_dir/<material>/``: ``<scene>.<model>.<shading>[.d3d9].exr`` and ``.png``;
with `compare`, Mitsuba's render of the same fit (``<scene>.<model>.mitsuba.exr/.png``), a
figure raster | Mitsuba | error (``<scene>.<model>.<shading>[.d3d9].compare.png``), and
``out_dir/errors.json`` + ``errors.md`` with the fields of `render`'s error records (material,
model, label, scene, psnr, rmse, relative_l2, peak, spp, seed, resolution) plus shading,
lighting and the timings of both renderers (``raster_s`` excludes the one-off GL set-up
``raster_setup_s``: shader compile and mesh upload).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brdf.outputs import prepare_output_dir, safe_file_name, write_figure_png

from .pipeline import RasterOptions, rasterize


@dataclass(frozen=True)
class RasterRun:
    """What `raster_records` did: one error/timing record per image, and the written paths."""

    records: tuple[dict, ...]
    paths: tuple[Path, ...]


def comparison_figure(raster: np.ndarray, mitsuba: np.ndarray, errors: Mapping, title: str):
    """Matplotlib figure: raster | Mitsuba | |raster - Mitsuba| (mean over RGB), every image
    at its own pixels (`scenes.image_grid`)."""
    from matplotlib.colors import Normalize

    from ..image_grid import ColourBar, Panel, heat_pixels, image_grid_figure
    from ..images import error_map, tone_map

    heat = error_map(mitsuba, raster)
    norm = Normalize(0.0, max(float(np.max(heat)), 1e-6))
    psnr = "inf" if errors["psnr"] is None else f"{errors['psnr']:.1f}"
    row = [
        Panel(tone_map(raster), "OpenGL raster"),
        Panel(tone_map(mitsuba), "Mitsuba (path traced)"),
        Panel(heat_pixels(heat, "inferno", norm),
              f"|error|  PSNR {psnr} dB, rel. L2 {errors['relative_l2']:.4f}"),
    ]  # fmt: skip
    bar = ColourBar("inferno", norm, "|error| (linear)", row=0)
    return image_grid_figure([row], title=title, colour_bar=bar)


def raster_records(
    records: Sequence[Mapping],
    scene_name: str,
    options: RasterOptions,
    out_dir: str | os.PathLike,
    *,
    compare: bool = False,
    spp: int = 256,
    seed: int = 0,
    force: bool = True,
) -> RasterRun:
    """Rasterise each params record in `scene_name`; with `compare`, render it with Mitsuba too."""
    from ..images import write_exr, write_png
    from ..mitsuba.comparison import write_errors
    from ..mitsuba.plugins import model_bsdf_dict
    from ..scene_defs import get_scene
    from .gl import renderer_name

    get_scene(scene_name)
    for r in records:
        model_bsdf_dict(r["model"], r["params"])  # validates before anything is written
    out = prepare_output_dir(out_dir)
    tag = options.shading + (".d3d9" if options.lighting == "d3d9" else "")
    results, paths = [], []
    for r in records:
        material, model = str(r.get("material", "material")), r["model"]
        folder = out / safe_file_name(material)
        prepare_output_dir(folder)
        start = time.perf_counter()
        raster = rasterize(scene_name, model, r["params"], options)
        total = time.perf_counter() - start
        stem = folder / f"{scene_name}.{safe_file_name(model)}.{tag}"
        write_exr(f"{stem}.exr", raster.image, force=force)
        write_png(f"{stem}.png", raster.image, force=force)
        paths += [Path(f"{stem}.exr"), Path(f"{stem}.png")]
        entry = {
            "material": material,
            "model": model,
            "label": f"{model} ({tag})",
            "scene": scene_name,
            "shading": options.shading,
            "lighting": options.lighting,
            "resolution": list(options.resolution),
            "supersample": options.supersample,
            "raster_s": round(raster.draw_s, 4),
            "raster_setup_s": round(raster.setup_s, 4),
            "raster_total_s": round(total, 4),
            "renderer": renderer_name(),
            "fit_status": r.get("status"),
        }
        if compare:
            entry.update(
                _compare(scene_name, r, raster.image, options, spp, seed, folder, tag, force, paths)
            )
        results.append(entry)
    if compare:
        paths += write_errors(out, results, force=force)
    return RasterRun(tuple(results), tuple(paths))


def _compare(scene_name, record, image, options, spp, seed, folder, tag, force, paths) -> dict:
    from ..images import image_errors, write_exr, write_png
    from ..mitsuba.plugins import model_bsdf_dict
    from ..mitsuba.rendering import render

    model = record["model"]
    start = time.perf_counter()
    mitsuba = render(
        scene_name,
        model_bsdf_dict(model, record["params"]),
        spp=spp,
        resolution=tuple(options.resolution),
        seed=seed,
    )
    seconds = time.perf_counter() - start
    stem = folder / f"{scene_name}.{safe_file_name(model)}"
    write_exr(f"{stem}.mitsuba.exr", mitsuba, force=force)
    write_png(f"{stem}.mitsuba.png", mitsuba, force=force)
    e = image_errors(mitsuba, image)
    psnr = e["psnr"] if math.isfinite(e["psnr"]) else None
    errors = {"rmse": e["rmse"], "psnr": psnr, "relative_l2": e["relative_l2"], "peak": e["peak"]}
    title = f"{record.get('material')} / {model} - {scene_name}, {tag} ({spp} spp Mitsuba)"
    figure = Path(f"{stem}.{tag}.compare.png")
    write_figure_png(comparison_figure(image, mitsuba, errors, title), figure, force=force)
    paths += [Path(f"{stem}.mitsuba.exr"), Path(f"{stem}.mitsuba.png"), figure]
    return {**errors, "spp": int(spp), "seed": int(seed), "mitsuba_s": round(seconds, 4)}
