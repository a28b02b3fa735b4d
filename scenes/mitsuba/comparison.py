"""Render a reference and its fitted models side by side: images, figures and error tables."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError, OutputError
from brdf.outputs import json_number, prepare_output_dir, safe_file_name, write_text_atomic
from brdf.registry import get_model

from ..images import REFERENCE_LABEL, image_errors, write_exr, write_png, write_side_by_side
from ..scene_defs import DEFAULT_SCENE, parse_scene_list
from ..settings import RenderSettings
from .plugins import model_bsdf_dict
from .rendering import Reference, render, resolve_reference

DEFAULT_COMPARE_SETTINGS = RenderSettings(16, (128, 128), 0)


@dataclass(frozen=True)
class FitToRender:
    """One fitted model to render: its label in outputs, model name, Mitsuba dict, record."""

    label: str
    model: str
    bsdf: Mapping
    record: Mapping = field(repr=False)


def select_fits(
    records: Sequence[Mapping], names: Sequence[str], models: Sequence[str] | None = None
) -> list[FitToRender]:
    """The records of the first of `names` with records (restricted to `models`, in order).

    Labels are model names; several records of one model are told apart by their metric
    (``model[metric]``). Raises `InvalidParameterError` when the material or a requested model
    has no record, naming what the records do have.
    """
    names = list(names)
    material = next((n for n in names if any(r.get("material") == n for r in records)), None)
    if material is None:
        have = sorted({str(r.get("material")) for r in records})
        raise InvalidParameterError(
            f"params have no record of material {' or '.join(map(repr, names))} "
            f"(materials present: {', '.join(have) or 'none'})"
        )
    rows = [r for r in records if r.get("material") == material]
    wanted = (
        [get_model(m).name for m in models]
        if models
        else list(dict.fromkeys(r["model"] for r in rows))
    )
    fits: list[FitToRender] = []
    for model_name in wanted:
        matching = [r for r in rows if r.get("model") == model_name]
        if not matching:
            have = sorted({str(r.get("model")) for r in rows})
            raise InvalidParameterError(
                f"params have no {model_name!r} record for material {material!r} "
                f"(models present: {', '.join(have)})"
            )
        for record in matching:
            label = (
                model_name if len(matching) == 1 else f"{model_name}[{record.get('metric', '?')}]"
            )
            try:
                bsdf = model_bsdf_dict(model_name, record["params"])
            except (KeyError, TypeError) as exc:
                raise DataFormatError(
                    f"params record {material!r}/{model_name!r} has no usable 'params' ({exc})"
                ) from exc
            fits.append(FitToRender(label, model_name, bsdf, record))
    labels = [f.label for f in fits]
    duplicated = sorted({x for x in labels if labels.count(x) > 1})
    if duplicated:
        raise DataFormatError(
            f"params have several records for material {material!r} that cannot be told apart: "
            f"{', '.join(duplicated)}"
        )
    return fits


# --- The comparison ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    """What `compare` gives: the error records, the written paths and the images."""

    errors: tuple[Mapping, ...]
    """One error record per (material, model, scene): psnr, rmse, relative_l2, peak, spp,
    seed, resolution, render times, the fit's status and metric."""
    paths: tuple[Path, ...]
    """The files written."""
    images: Mapping[tuple[str, str], np.ndarray] = field(default_factory=dict, repr=False)
    """(scene, label) -> (H, W, 3) linear RGB; label ``"reference"`` or the fit's."""


def _error_record(ref: Reference, fit: FitToRender, scene: str, errors, seconds, settings):
    return {
        "material": ref.material,
        "model": fit.model,
        "label": fit.label,
        "scene": scene,
        "rmse": errors["rmse"],
        "psnr": json_number(errors["psnr"]),
        "relative_l2": errors["relative_l2"],
        "peak": errors["peak"],
        "spp": settings.spp,
        "seed": settings.seed,
        "resolution": list(settings.resolution),
        "render_s": round(seconds[fit.label], 4),
        "reference_render_s": round(seconds[REFERENCE_LABEL], 4),
        "fit_status": fit.record.get("status"),
        "metric": fit.record.get("metric"),
        "reference": ref.source,
    }


@dataclass(frozen=True)
class RenderedComparison:
    """The renders and error records of `render_comparison`, nothing written yet: `write`
    writes them (images, side-by-side figures, errors) and returns the `Comparison`."""

    reference: Reference
    fits: tuple[FitToRender, ...]
    scenes: tuple[str, ...]
    images: Mapping[tuple[str, str], np.ndarray] = field(repr=False)
    errors: tuple[Mapping, ...]
    settings: RenderSettings
    out_dir: Path
    exposure: float = 0.0
    force: bool = True

    @property
    def material_dir(self) -> Path:
        return self.out_dir / safe_file_name(self.reference.material)

    def figure_path(self, scene: str) -> Path:
        """Where `write` puts the side-by-side figure of `scene`."""
        return self.material_dir / f"{scene}.compare.png"

    def write(self) -> Comparison:
        paths = _write_comparison(self)
        return Comparison(self.errors, tuple(paths), self.images)


def compare(
    reference: str | os.PathLike | Reference,
    records: Sequence[Mapping],
    scenes: Sequence[str] | str = (DEFAULT_SCENE,),
    *,
    models: Sequence[str] | None = None,
    settings: RenderSettings = DEFAULT_COMPARE_SETTINGS,
    out_dir: str | os.PathLike,
    exposure: float = 0.0,
    progress: bool = True,
    force: bool = True,
) -> Comparison:
    """Render a reference and its fitted models in scenes; write images, figures and errors.

    Everything is validated and rendered before the first file is written, so a failure
    leaves no output. Writes, under ``out_dir/<material>/``: ``<scene>.<label>.exr`` and
    ``.png`` for the reference and each model, ``<scene>.compare.png`` (side by side), and
    ``out_dir/errors.json`` + ``errors.md``. Reference and fits share the settings' seed and
    spp.

    **Arguments:**

    - `reference`: a catalog material name, a MERL .binary file or a `Reference`
      (`resolve_reference`).
    - `records`: params.json records (`fitting.read_params`); the reference's are rendered.
    - `scenes`: scene names, or a comma list.
    - `models`: render only these models' records, in this order (None: every model of the
      reference's records).
    - `settings`: spp, resolution and seed of every render.
    - `out_dir`: the output folder.
    - `exposure`: the PNGs' exposure (``value * 2**exposure`` before tone mapping).
    - `progress`: show a progress bar on a terminal.
    - `force`: replace existing files; False raises `OutputError` before rendering when one
      exists.

    **Returns:**

    The `Comparison`: error records, written paths and images.
    """
    return render_comparison(
        reference, records, scenes, models=models, settings=settings, out_dir=out_dir,
        exposure=exposure, progress=progress, force=force,
    ).write()  # fmt: skip


def render_comparison(
    reference: str | os.PathLike | Reference,
    records: Sequence[Mapping],
    scenes: Sequence[str] | str = (DEFAULT_SCENE,),
    *,
    models: Sequence[str] | None = None,
    settings: RenderSettings = DEFAULT_COMPARE_SETTINGS,
    out_dir: str | os.PathLike,
    exposure: float = 0.0,
    progress: bool = True,
    force: bool = True,
) -> RenderedComparison:
    """The renders and errors of `compare`, written by the result's `write` (so that a
    caller can write them while it renders something else).

    **Arguments:**

    The same as `compare`'s.

    **Returns:**

    A `RenderedComparison`; its `write()` writes the files and returns the `Comparison`.
    """
    scene_names = parse_scene_list(scenes)
    ref = resolve_reference(reference)
    fits = select_fits(records, ref.names, models)
    out = Path(out_dir)
    material_dir = out / safe_file_name(ref.material)
    labels = [REFERENCE_LABEL] + [f.label for f in fits]
    if not force:
        targets = [material_dir / f"{s}.{safe_file_name(lab)}.{ext}" for s in scene_names
                   for lab in labels for ext in ("exr", "png")]  # fmt: skip
        targets += [material_dir / f"{s}.compare.png" for s in scene_names]
        existing = [str(t) for t in [*targets, out / "errors.json"] if t.exists()]
        if existing:
            raise OutputError(f"{existing[0]}: already exists (use --force to replace it)")
    from tqdm import tqdm

    bsdfs = {REFERENCE_LABEL: ref.bsdf, **{f.label: f.bsdf for f in fits}}
    images: dict[tuple[str, str], np.ndarray] = {}
    errors: list[dict] = []
    show = progress and _is_terminal()
    with tqdm(total=len(scene_names) * len(labels), disable=not show, desc="render", unit="img",
              leave=False) as bar:  # fmt: skip
        for scene_name in scene_names:
            seconds: dict[str, float] = {}
            for label in labels:
                bar.set_postfix_str(f"{scene_name}: {label}")
                start = time.perf_counter()
                images[scene_name, label] = render(
                    scene_name, bsdfs[label], spp=settings.spp, resolution=settings.resolution,
                    seed=settings.seed,
                )  # fmt: skip
                seconds[label] = time.perf_counter() - start
                bar.update(1)
            reference_image = images[scene_name, REFERENCE_LABEL]
            for f in fits:
                e = image_errors(reference_image, images[scene_name, f.label])
                errors.append(_error_record(ref, f, scene_name, e, seconds, settings))
    return RenderedComparison(
        ref, tuple(fits), tuple(scene_names), images, tuple(errors), settings, out, exposure,
        force,
    )  # fmt: skip


def _is_terminal() -> bool:
    import sys

    return sys.stderr.isatty()


def _write_comparison(c: RenderedComparison) -> list[Path]:
    prepare_output_dir(c.material_dir)
    paths: list[Path] = []
    width, height = c.settings.resolution
    for (scene_name, label), image in c.images.items():
        exr_path = c.material_dir / f"{scene_name}.{safe_file_name(label)}.exr"
        png_path = c.material_dir / f"{scene_name}.{safe_file_name(label)}.png"
        write_exr(exr_path, image, force=c.force)
        write_png(png_path, image, exposure=c.exposure, force=c.force)
        paths += [exr_path, png_path]
    for scene_name in c.scenes:
        figure_path = c.figure_path(scene_name)
        scene_errors = {e["label"]: e for e in c.errors if e["scene"] == scene_name}
        write_side_by_side(
            figure_path,
            c.images[scene_name, REFERENCE_LABEL],
            {f.label: c.images[scene_name, f.label] for f in c.fits},
            {label: {**e, "psnr": math.inf if e["psnr"] is None else e["psnr"]}
             for label, e in scene_errors.items()},
            title=f"{c.reference.material} - {scene_name} ({width}x{height}, "
            f"{c.settings.spp} spp, seed {c.settings.seed})",
            exposure=c.exposure,
            force=c.force,
        )  # fmt: skip
        paths.append(figure_path)
    return paths + write_errors(c.out_dir, c.errors, force=c.force)


def errors_markdown(errors: Sequence[Mapping]) -> str:
    """Markdown tables of error records, one per (material, scene), models ranked by PSNR."""
    lines = ["# Render errors", "", "Linear images; PSNR peak = max of the reference image.", ""]
    groups: dict[tuple[str, str], list[Mapping]] = {}
    for e in errors:
        groups.setdefault((e["material"], e["scene"]), []).append(e)
    for (material, scene), rows in groups.items():
        lines += [
            f"## {material} / {scene}",
            "",
            "| rank | model | PSNR (dB) | RMSE | rel. L2 |",
            "|---:|---|---:|---:|---:|",
        ]
        ranked = sorted(rows, key=lambda e: -(e["psnr"] if e["psnr"] is not None else math.inf))
        for rank, e in enumerate(ranked, start=1):
            p = "inf" if e["psnr"] is None else f"{e['psnr']:.2f}"
            lines.append(
                f"| {rank} | {e['label']} | {p} | {e['rmse']:.4g} | {e['relative_l2']:.4f} |"
            )
        lines.append("")
    return "\n".join(lines)


def write_errors(
    out_dir: str | os.PathLike, errors: Sequence[Mapping], *, force: bool = True
) -> list[Path]:
    """Write `out_dir/errors.json` (sort_keys) and `errors.md`; return the paths."""
    import json

    out = Path(out_dir)
    json_path, md_path = out / "errors.json", out / "errors.md"
    write_text_atomic(
        json_path, json.dumps(list(errors), indent=2, sort_keys=True) + "\n", force=force
    )
    write_text_atomic(md_path, errors_markdown(errors), force=force)
    return [json_path, md_path]
