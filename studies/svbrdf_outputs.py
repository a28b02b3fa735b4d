"""The files of a spatially varying fit: maps, previews, status, uncertainty and svbrdf.json.

Per model, under ``OUT/maps/`` (UV space, T x T, row 0 at v = 0, linear):

- ``<model>.<param>.exr`` (grey parameters as three equal channels) and a ``.png`` preview
  (values in [0, 1] as they are, sRGB-encoded; an exponent on a log scale from 1 to 1e6);
- ``<model>.<param>.stderr.exr``: Gauss-Newton standard errors (inf where undetermined);
- ``<model>.normal.exr`` / ``.png`` with `--normals`: tangent space, 0.5 + 0.5 n (OpenGL
  convention, B = N x T);
- ``<model>.error.exr`` / ``.png``: sqrt(loss / energy) per texel, the relative residual of
  its pixels;
- ``<model>.status.png`` (colours `STATUS_COLOURS`) and ``.status.exr`` (the codes).

Texels without a fit (no sample: no light reaches them, ``undetermined``; or ``too few
samples``) are filled from their neighbours (`fill_from_neighbours`) in every map and texture
written: no NaN anywhere. A texel ``undetermined`` in one parameter only (one the images do
not see) keeps its fit.
``OUT/svbrdf.json`` (sorted keys) holds, per model and per map, the statistics, the status
counts, the texel count and the timings; ``OUT/mask.png`` the images' pixel codes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from brdf.outputs import prepare_output_dir, write_image_png, write_text_atomic
from brdf.registry import get_model
from fitting.texels import STATUSES

STATUS_COLOURS = np.array([[40, 170, 60], [230, 160, 20], [200, 30, 30], [120, 40, 160]], np.uint8)
"""converged green, max_steps orange, undetermined red, too few samples purple."""
CONVENTION = (
    "UV space, row 0 of every map is v = 0 (the top row of the file; glTF's and Mitsuba's "
    "bitmap convention); normal maps tangent space (T = dp/du, B = N x T, OpenGL +Y), encoded "
    "0.5 + 0.5 n"
)


def fill_from_neighbours(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """(H, W, C) values with the unknown texels replaced by the mean of their known
    8-neighbours, repeated outwards until every texel is known (all unknown: zeros)."""
    values = np.array(values, dtype=np.float64)
    known = np.array(known, dtype=bool)
    if known.all():
        return values
    if not known.any():
        return np.zeros_like(values)
    values[~known] = 0.0
    while not known.all():
        total = np.zeros_like(values)
        weight = np.zeros(known.shape)
        padded_v = np.pad(values * known[..., None], ((1, 1), (1, 1), (0, 0)))
        padded_k = np.pad(known.astype(np.float64), 1)
        h, w = known.shape
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                total += padded_v[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
                weight += padded_k[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
        new = (~known) & (weight > 0)
        values[new] = total[new] / weight[new][:, None]
        known = known | new
    return values


def known_texels(maps) -> np.ndarray:
    """(T, T) texels with a fit: samples, not too few, every parameter finite (converged,
    max_steps, or undetermined in a parameter the images do not see, such as the coat's
    roughness where there is no coat: its fitted value reproduces the images)."""
    finite = np.all([np.all(np.isfinite(v), axis=-1) for v in maps.params.values()], axis=0)
    fitted = (maps.count > 0) & (maps.status != STATUSES.index("too few samples")) & finite
    return fitted.reshape(maps.size, maps.size)


def texture_maps(maps) -> dict[str, np.ndarray]:
    """name -> (T, T, C) parameter maps, filled (`fill_from_neighbours`), plus ``normal``
    (unit vectors) where normals were fitted."""
    size = maps.size
    known = known_texels(maps)
    out = {}
    for name, flat in maps.params.items():
        grid = np.nan_to_num(flat.reshape(size, size, -1), nan=0.0, posinf=0.0, neginf=0.0)
        out[name] = fill_from_neighbours(grid, known)
    normal = fill_from_neighbours(maps.normal.reshape(size, size, 3), known)
    out["normal"] = normal / np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    return out


def _preview(model_name: str, name: str, values: np.ndarray) -> np.ndarray:
    from scenes.images import tone_map

    if name == "exponent":
        values = np.log10(np.clip(values, 1.0, 1e6)) / 6.0
    elif name == "normal":
        values = 0.5 + 0.5 * values
    image = np.broadcast_to(values, (*values.shape[:2], 3))
    return tone_map(np.clip(image, 0.0, 1.0))


def _stats(values: np.ndarray, known: np.ndarray) -> dict:
    v = values[known].reshape(-1) if np.any(known) else np.zeros(1)
    v = v[np.isfinite(v)] if np.any(np.isfinite(v)) else np.zeros(1)
    q = np.percentile(v, [5, 50, 95])
    return {"min": float(v.min()), "max": float(v.max()), "mean": float(v.mean()),
            "p05": float(q[0]), "median": float(q[1]), "p95": float(q[2])}  # fmt: skip


def write_maps(maps, folder: Path, *, normals: bool) -> tuple[dict, list[Path]]:
    """One model's map files (see the module docstring): (json record, paths)."""
    from scenes.images import write_exr

    folder.mkdir(parents=True, exist_ok=True)
    size, model = maps.size, maps.model
    known = known_texels(maps)
    textures = texture_maps(maps)
    paths, record = [], {}
    for p in get_model(model).parameters:
        values = textures[p.name]
        stem = f"{model}.{p.name}"
        write_exr(folder / f"{stem}.exr", np.broadcast_to(values, (size, size, 3)))
        write_image_png(folder / f"{stem}.png", _preview(model, p.name, values))
        se = maps.stderr[p.name].reshape(size, size, -1)
        write_exr(folder / f"{stem}.stderr.exr", np.broadcast_to(se, (size, size, 3)))
        paths += [folder / f"{stem}.{kind}" for kind in ("exr", "png", "stderr.exr")]
        record[p.name] = {**_stats(values, known), "stderr_median": _stats(se, known)["median"]}
    if normals:
        write_exr(folder / f"{model}.normal.exr", 0.5 + 0.5 * textures["normal"])
        write_image_png(
            folder / f"{model}.normal.png", _preview(model, "normal", textures["normal"])
        )
        paths += [folder / f"{model}.normal.exr", folder / f"{model}.normal.png"]
        tilt = np.degrees(np.arccos(np.clip(textures["normal"][..., 2], -1.0, 1.0)))
        record["normal"] = {"tilt_deg": _stats(tilt[..., None], known)}
    error = np.sqrt(np.maximum(maps.loss, 0.0) / np.maximum(maps.energy, 1e-300)).reshape(
        size, size, 1
    )
    error = np.where(known[..., None], error, 0.0)
    write_exr(folder / f"{model}.error.exr", np.broadcast_to(error, (size, size, 3)))
    peak = max(float(error.max()), 1e-12)
    write_image_png(folder / f"{model}.error.png", _preview(model, "error", error / peak))
    codes = maps.status.reshape(size, size)
    write_exr(
        folder / f"{model}.status.exr",
        np.broadcast_to(codes[..., None], (size, size, 3)).astype(np.float32),
    )
    write_image_png(folder / f"{model}.status.png", STATUS_COLOURS[codes.astype(np.intp)])
    paths += [
        folder / f"{model}.{k}" for k in ("error.exr", "error.png", "status.exr", "status.png")
    ]
    summary = {
        "maps": record,
        "status_counts": maps.status_counts(),
        "texels": int(size * size),
        "texels_fitted": int(np.count_nonzero(known)),
        "relative_error": maps.relative_error(),
        "error": _stats(error, known),
        "error_peak_in_png": peak,
        "steps_mean": float(maps.steps[maps.count > 0].mean()) if np.any(maps.count > 0) else 0.0,
        "time_s": maps.time_s,
    }
    return summary, paths


def _clean(value):
    """JSON-safe: non-finite numbers become None."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def svbrdf_record(fit, summaries: dict, exports: dict | None = None) -> dict:
    """The svbrdf.json document of a fit and its models' map summaries."""
    settings = fit.settings
    views = [{"image": v.photo.source, "scene": v.scene, "pixels": v.counts} for v in fit.views]
    return _clean({
        "convention": CONVENTION,
        "texture_size": settings.texture_size,
        "models": summaries,
        "selected": fit.selected,
        "tolerance": settings.tolerance if settings.select else None,
        "exposure": fit.exposure,
        "exposure_source": fit.exposure_source,
        "samples": fit.samples,
        "views": views,
        "normals": settings.texel.normals,
        "basis": {m: {k: v for k, v in info.items() if k != "weights"} for m, info in fit.basis.items()}
        or None,
        "timings": fit.timings,
        "options": {"grid": settings.texel.grid, "max_steps": settings.texel.max_steps,
                    "precision": settings.texel.precision, "chunk": settings.texel.chunk,
                    "keep_edges": settings.keep_edges, "max_samples": settings.max_samples},
        "exports": exports or {},
    })  # fmt: skip


def write_svbrdf(fit, out_dir, *, exports: dict | None = None) -> tuple[Path, list[Path]]:
    """Write every model's maps, OUT/mask.png and OUT/svbrdf.json: (json path, paths)."""
    from scenes.svbrdf.texel_samples import mask_image

    out = prepare_output_dir(out_dir)
    summaries, paths = {}, []
    for maps in fit.maps:
        summaries[maps.model], written = write_maps(
            maps, out / "maps", normals=fit.settings.texel.normals
        )
        paths += written
    masks = [mask_image(v.codes) for v in fit.views]
    write_image_png(out / "mask.png", np.concatenate(masks, axis=1))
    record = svbrdf_record(fit, summaries, exports)
    path = out / "svbrdf.json"
    write_text_atomic(path, json.dumps(record, indent=2, sort_keys=True) + "\n")
    return path, [*paths, out / "mask.png", path]


def read_maps(folder, model: str) -> tuple[dict, np.ndarray | None]:
    """(name -> (T, T, C) parameter maps, unit normals or None) written by `write_maps`."""
    from scenes.images import read_exr

    folder = Path(folder)
    params = {}
    for p in get_model(model).parameters:
        values = np.asarray(read_exr(folder / f"{get_model(model).name}.{p.name}.exr"), np.float64)
        params[p.name] = values if p.colour else values[..., :1]
    normal_path = folder / f"{get_model(model).name}.normal.exr"
    normal = None
    if normal_path.is_file():
        n = 2.0 * np.asarray(read_exr(normal_path), np.float64) - 1.0
        normal = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return params, normal
