"""Relighting a spatially varying fit: its maps drawn under the lights a fit did not see,
beside the photographs taken under them.

`relight_svbrdf(fit_json, capture_dir, out_dir)` reads a fit-svbrdf folder (``svbrdf.json``
and ``maps/``) and a light stage's folder with held-out pairs ``held_out_KK.exr`` /
``held_out_KK.xml`` (`brdf-fit capture --held-out N`). Per model and held-out light it
draws the sample with the fit's maps,

- method ``render``: Mitsuba with the textured plugin in the pair's own scene file, with the
  spp of the file and the seed the capture used for that image (equal seed and spp, as
  `brdf-fit render` compares uniform fits);
- method ``raster``: Mesa with the exported GLSL program (`scenes.svbrdf.relight`);

and writes ``OUT/<light>.<model>.<method>.exr`` and ``.png``, a reference | fits | error
figure ``OUT/<light>.<method>.png``, and ``OUT/relight.json`` (sorted keys): per image the
RMSE, PSNR (peak: the photograph's maximum) and relative L2, per model the mean and the
lowest PSNR, and where the capture has its ``truth/`` maps, the fitted maps' errors against
them (`studies.svbrdf_truth.map_errors`: RMSE per map, normal angles). Everything is read and checked before anything is written.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError
from brdf.registry import get_model

from .svbrdf_outputs import _clean, read_maps
from .svbrdf_truth import map_errors

METHODS = ("render", "raster")


@dataclass(frozen=True)
class RelightResult:
    """Per image: light, model, method, errors and seconds; the summary per model; the
    maps' errors against the capture's truth per model (`studies.svbrdf_truth`); paths."""

    rows: tuple[dict, ...]
    summary: dict
    paths: tuple[Path, ...]
    truth: dict


def held_out_pairs(capture_dir: str | os.PathLike) -> list[tuple[Path, Path]]:
    """The (image, scene) pairs ``held_out_KK.exr/.xml`` of a capture folder."""
    folder = Path(capture_dir)
    if not folder.is_dir():
        raise DataFormatError(f"{folder}: not a folder (give the capture's --out-dir)")
    pairs = [(p.with_suffix(".exr"), p) for p in sorted(folder.glob("held_out_*.xml"))]
    if not pairs:
        raise DataFormatError(
            f"{folder}: no held_out_KK.xml (photograph lights the fit did not see: "
            "brdf-fit capture --held-out N)"
        )
    missing = [str(image) for image, _ in pairs if not image.is_file()]
    if missing:
        raise DataFormatError(f"{missing[0]}: the held-out photograph is missing")
    return pairs


def fit_models(fit_json: str | os.PathLike, models: Sequence[str] | None = None) -> list[str]:
    """The models of a fit-svbrdf record that are asked for (all of them when None)."""
    from brdf.inputs import read_json_file

    record = read_json_file(Path(fit_json))
    if not isinstance(record, dict) or "models" not in record or "texture_size" not in record:
        raise DataFormatError(f"{fit_json}: not a fit-svbrdf svbrdf.json")
    have = [get_model(m).name for m in record["models"]]
    wanted = have if models is None else [get_model(m).name for m in models]
    absent = [m for m in wanted if m not in have]
    if absent:
        raise InvalidParameterError(
            f"{fit_json} has no {absent[0]} fit (it has {', '.join(have) or 'none'})"
        )
    return wanted


def _capture_record(capture_dir: Path) -> dict:
    path = capture_dir / "capture.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _seed(capture_dir: Path, scene: Path) -> int:
    settings = _capture_record(capture_dir).get("settings", {})
    k = int(scene.stem.rsplit("_", 1)[-1])
    return int(settings.get("seed", 0)) + 1000 + k


def _map_files(folder: Path, model: str) -> tuple[dict, str | None]:
    files = {p.name: folder / f"{model}.{p.name}.exr" for p in get_model(model).parameters}
    missing = [str(f) for f in files.values() if not f.is_file()]
    if missing:
        raise DataFormatError(f"{missing[0]}: map missing (the fit folder is incomplete)")
    normal = folder / f"{model}.normal.exr"
    return {k: str(v) for k, v in files.items()}, str(normal) if normal.is_file() else None


def relight_svbrdf(
    fit_json: str | os.PathLike,
    capture_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    models: Sequence[str] | None = None,
    method: str = "render",
    supersample: int = 4,
) -> RelightResult:
    """Draw a fit's maps under the held-out lights of `capture_dir` (module docstring)."""
    from brdf.outputs import prepare_output_dir, write_text_atomic
    from scenes.images import image_errors, read_exr, write_exr, write_png, write_side_by_side
    from scenes.svbrdf.relight import raster_maps, read_stage_scene, render_maps

    if method not in METHODS:
        raise InvalidParameterError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    names = fit_models(fit_json, models)
    pairs = held_out_pairs(capture_dir)
    maps_dir = Path(fit_json).parent / "maps"
    files = {m: _map_files(maps_dir, m) for m in names}
    stages = {scene: read_stage_scene(scene) for _, scene in pairs}
    references = {image: np.asarray(read_exr(image), np.float64) for image, _ in pairs}
    for image, scene in pairs:
        if references[image].shape[:2] != stages[scene].film[::-1]:
            raise DataFormatError(f"{image}: its size is not the film of {scene}")
    rows, paths = [], []
    out = prepare_output_dir(out_dir)
    for image, scene in pairs:
        reference, drawn = references[image], {}
        for model in names:
            if method == "render":
                picture, seconds = render_maps(scene, model, files[model][0], files[model][1],
                                               seed=_seed(Path(capture_dir), scene))  # fmt: skip
            else:
                params, normal = read_maps(maps_dir, model)
                picture, seconds = raster_maps(stages[scene], model, params, normal,
                                               supersample=supersample)  # fmt: skip
            drawn[model] = picture.astype(np.float64)
            stem = f"{scene.stem}.{model}.{method}"
            write_exr(out / f"{stem}.exr", picture)
            write_png(out / f"{stem}.png", picture)
            paths += [out / f"{stem}.exr", out / f"{stem}.png"]
            errors = image_errors(reference, drawn[model])
            rows.append({"light": scene.stem, "model": model, "method": method,
                         "time_s": seconds, **errors})  # fmt: skip
        errors = {m: image_errors(reference, v) for m, v in drawn.items()}
        figure = out / f"{scene.stem}.{method}.png"
        write_side_by_side(figure, reference, drawn, errors,
                           title=f"{scene.stem}: held-out light, {method}")  # fmt: skip
        paths.append(figure)
    summary = {}
    for model in names:
        values = [r["psnr"] for r in rows if r["model"] == model]
        summary[model] = {"mean_psnr": float(np.mean(values)), "min_psnr": float(min(values)),
                          "lights": len(values)}  # fmt: skip
    truth_dir, truth_model = Path(capture_dir) / "truth", _capture_record(Path(capture_dir))
    truth = {m: map_errors(maps_dir, m, truth_dir, truth_model.get("model")) for m in names}
    truth = {m: v for m, v in truth.items() if v is not None} if truth_dir.is_dir() else {}
    record = {"fit": str(Path(fit_json)), "capture": str(Path(capture_dir)), "method": method,
              "images": rows, "models": summary, "truth": truth}  # fmt: skip
    path = out / "relight.json"
    text = json.dumps(_clean(record), indent=2, sort_keys=True) + "\n"
    write_text_atomic(path, text)
    return RelightResult(tuple(rows), summary, (*paths, path), truth)
