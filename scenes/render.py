"""Renders of reference materials and fitted models, image I/O, error metrics and figures.

Images are (H, W, 3) float32 linear RGB. Error metrics are computed on the linear images over
all pixels and channels (background included, it is black in both):

- ``rmse = sqrt(mean((test - ref)^2))``
- ``psnr = 20 log10(peak / rmse)`` dB with ``peak = max(ref)`` (the reference's brightest
  linear value; +inf when the images are equal)
- ``relative_l2 = ||test - ref||_2 / ||ref||_2``

PNGs are tone-mapped by a fixed exposure (``value * 2**exposure``, default exposure 0, so
linear 1.0 is white), clipped to [0, 1] and encoded with the sRGB transfer curve; the scenes
are lit so that a white diffuse sphere peaks near 1.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from brdf.outputs import atomic_output, write_text_atomic
from brdf.errors import DataFormatError, InvalidParameterError, OutputError
from brdf.registry import get_model

from ._mitsuba import load_mitsuba
from .plugins import model_bsdf_dict, register_plugins, table_bsdf_dict
from .scene_defs import DEFAULT_SCENE, get_scene, parse_scene_list

REFERENCE_LABEL = "reference"


# --- Rendering --------------------------------------------------------------------------------


def _check_render_args(spp: int, resolution: tuple[int, int], seed: int) -> None:
    if int(spp) != spp or spp < 1 or spp > 1 << 16:
        raise InvalidParameterError(f"spp must be an integer in [1, 65536], got {spp}")
    if len(resolution) != 2 or any(int(r) != r or not 1 <= r <= 8192 for r in resolution):
        raise InvalidParameterError(
            f"resolution must be (width, height) in [1, 8192], got {resolution}"
        )
    if int(seed) != seed or seed < 0 or seed >= 1 << 32:
        raise InvalidParameterError(f"seed must be an integer in [0, 2^32), got {seed}")


def render(
    scene_name: str,
    bsdf_dict: Mapping,
    *,
    spp: int = 16,
    resolution: tuple[int, int] = (128, 128),
    seed: int = 0,
) -> np.ndarray:
    """Render scene `scene_name` with `bsdf_dict` on its object; (H, W, 3) float32 linear RGB.

    `resolution` is (width, height). Deterministic for a seed.
    """
    spec = get_scene(scene_name)
    _check_render_args(spp, resolution, seed)
    mi = load_mitsuba()
    register_plugins()
    scene = mi.load_dict(spec.build(bsdf_dict, tuple(resolution), int(spp)))
    image = mi.render(scene, spp=int(spp), seed=int(seed))
    return np.array(image, dtype=np.float32)[..., :3]


# --- Image files ------------------------------------------------------------------------------


def _check_image(image: np.ndarray) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3:
        raise InvalidParameterError(f"image must have shape (H, W, 3), got {array.shape}")
    return np.ascontiguousarray(array, dtype=np.float32)


def write_exr(path: str | os.PathLike, image: np.ndarray, *, force: bool = True) -> None:
    """Write an (H, W, 3) float32 linear RGB image as OpenEXR (ZIP, lossless), atomically."""
    import OpenEXR

    pixels = _check_image(image)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_output(path, force=force) as tmp:
        with OpenEXR.File(header, {"RGB": pixels}) as exr:
            exr.write(str(tmp))


def read_exr(path: str | os.PathLike) -> np.ndarray:
    """Read an RGB OpenEXR file as (H, W, 3) float32; `DataFormatError` when unreadable."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as exr:
            channels = exr.channels()
            if "RGB" in channels:
                pixels = channels["RGB"].pixels
            else:
                pixels = np.stack([channels[c].pixels for c in "RGB"], axis=-1)
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        raise DataFormatError(f"{path}: not a readable RGB OpenEXR image ({exc})") from exc
    return np.asarray(pixels, dtype=np.float32)


def tone_map(image: np.ndarray, *, exposure: float = 0.0) -> np.ndarray:
    """8-bit sRGB of a linear image: scale by 2**exposure, clip to [0, 1], sRGB curve."""
    x = np.clip(np.nan_to_num(_check_image(image), nan=0.0) * 2.0**exposure, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def write_png(
    path: str | os.PathLike, image: np.ndarray, *, exposure: float = 0.0, force: bool = True
) -> None:
    """Write the tone-mapped PNG of a linear image, atomically."""
    import matplotlib.image

    with atomic_output(path, force=force) as tmp:
        matplotlib.image.imsave(tmp, tone_map(image, exposure=exposure), format="png")


# --- Error metrics ----------------------------------------------------------------------------


def _pair(reference: np.ndarray, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.asarray(reference, dtype=np.float64)
    img = np.asarray(image, dtype=np.float64)
    if ref.shape != img.shape:
        raise InvalidParameterError(f"image shapes differ: {ref.shape} vs {img.shape}")
    return ref, img


def rmse(reference: np.ndarray, image: np.ndarray) -> float:
    """Root-mean-square difference over all pixels and channels (linear units)."""
    ref, img = _pair(reference, image)
    return float(np.sqrt(np.mean((img - ref) ** 2)))


def psnr(reference: np.ndarray, image: np.ndarray, *, peak: float | None = None) -> float:
    """20 log10(peak / rmse) in dB; peak defaults to max(reference); +inf for equal images."""
    ref, _ = _pair(reference, image)
    peak = float(np.max(ref)) if peak is None else float(peak)
    error = rmse(reference, image)
    if error == 0.0:
        return math.inf
    if peak <= 0.0:
        raise InvalidParameterError(f"psnr needs a positive peak, got {peak}")
    return float(20.0 * math.log10(peak / error))


def relative_l2(reference: np.ndarray, image: np.ndarray) -> float:
    """||image - reference||_2 / ||reference||_2 (inf for a black reference and a non-black image)."""
    ref, img = _pair(reference, image)
    diff = float(np.linalg.norm(img - ref))
    norm = float(np.linalg.norm(ref))
    if norm == 0.0:
        return 0.0 if diff == 0.0 else math.inf
    return diff / norm


def image_errors(reference: np.ndarray, image: np.ndarray) -> dict[str, float]:
    """rmse, psnr, relative_l2 and the peak used by psnr."""
    return {
        "rmse": rmse(reference, image),
        "psnr": psnr(reference, image),
        "relative_l2": relative_l2(reference, image),
        "peak": float(np.max(reference)),
    }


# --- Side-by-side figure ----------------------------------------------------------------------


def error_map(reference: np.ndarray, image: np.ndarray) -> np.ndarray:
    """Per-pixel |image - reference| averaged over RGB, (H, W) float64, linear units."""
    ref, img = _pair(reference, image)
    return np.mean(np.abs(img - ref), axis=-1)


def side_by_side_figure(
    reference: np.ndarray,
    images: Mapping[str, np.ndarray],
    errors: Mapping[str, Mapping[str, float]],
    *,
    title: str = "",
    exposure: float = 0.0,
):
    """Matplotlib figure: top row reference | each model, bottom row each model's error map.

    The error maps share one colour scale (0 to the largest 99.5th percentile over the models)
    and one colour bar; each model's RMSE / PSNR / relative L2 is printed above its image.
    """
    from matplotlib.figure import Figure

    labels = list(images)
    columns = 1 + len(labels)
    fig = Figure(figsize=(2.6 * columns + 0.8, 5.6), layout="constrained")
    axes = fig.subplots(2, columns, squeeze=False)
    maps = {label: error_map(reference, images[label]) for label in labels}
    vmax = max([float(np.percentile(m, 99.5)) for m in maps.values()] + [1e-6])
    axes[0, 0].imshow(tone_map(reference, exposure=exposure))
    axes[0, 0].set_title(f"{REFERENCE_LABEL}\npeak {float(np.max(reference)):.3g}", fontsize=9)
    axes[1, 0].axis("off")
    axes[1, 0].text(
        0.0,
        0.5,
        "bottom row:\n|model - reference|\nmean over RGB,\nlinear radiance\n\nPSNR peak =\nreference max",
        fontsize=8,
        va="center",
        transform=axes[1, 0].transAxes,
    )
    heat = None
    for col, label in enumerate(labels, start=1):
        e = errors[label]
        axes[0, col].imshow(tone_map(images[label], exposure=exposure))
        axes[0, col].set_title(
            f"{label}\nRMSE {e['rmse']:.3g}  PSNR {e['psnr']:.1f} dB\nrel. L2 {e['relative_l2']:.3f}",
            fontsize=8,
        )
        heat = axes[1, col].imshow(maps[label], cmap="inferno", vmin=0.0, vmax=vmax)
        axes[1, col].set_title(f"error: {label}", fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    if heat is not None:
        fig.colorbar(heat, ax=list(axes[1, 1:]), shrink=0.9, label="|error| (linear)")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def write_side_by_side(path: str | os.PathLike, *args, force: bool = True, **kwargs) -> None:
    """`side_by_side_figure(*args, **kwargs)` saved as PNG at `path`, atomically."""
    fig = side_by_side_figure(*args, **kwargs)
    with atomic_output(path, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


# --- Reference and fits -----------------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """What a comparison renders as ground truth.

    `material` names it in outputs; `aliases` are the names looked up in params records (the
    first with matching records wins); `bsdf` is a Mitsuba BSDF dict.
    """

    material: str
    bsdf: Mapping
    source: str = ""
    aliases: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((*self.aliases, self.material)))


def resolve_reference(spec: str | os.PathLike | Reference) -> Reference:
    """A catalog material name (its own Mitsuba BSDF) or a MERL .binary file (tabulated plugin).

    For a file, the material name is the sidecar metadata's ``material`` when present, else
    the file stem; both are accepted when matching params records.
    """
    if isinstance(spec, Reference):
        return spec
    text = os.fspath(spec)
    path = Path(text)
    if path.suffix == ".binary" or path.exists():
        from .sources import load_table

        table = load_table(text)
        stem = path.name.removesuffix(".binary")
        meta_name = str(table.metadata.get("material") or "") if table.metadata else ""
        names = tuple(n for n in (meta_name, stem) if n)
        return Reference(names[0], table_bsdf_dict(table), source=text, aliases=names)
    from .catalog import get_material

    material = get_material(text)
    bsdf = material.to_dict() if hasattr(material, "to_dict") else dict(material.bsdf)
    return Reference(material.name, bsdf, source=f"catalog:{material.name}")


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
    """Result of `compare`: one error record per (material, model, scene) and written paths."""

    errors: tuple[Mapping, ...]
    paths: tuple[Path, ...]


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _json_number(x: float) -> float | None:
    return x if math.isfinite(x) else None


def compare(
    reference: str | os.PathLike | Reference,
    records: Sequence[Mapping] | str | os.PathLike,
    scenes: Sequence[str] | str = (DEFAULT_SCENE,),
    *,
    models: Sequence[str] | None = None,
    spp: int = 16,
    resolution: tuple[int, int] = (128, 128),
    seed: int = 0,
    out_dir: str | os.PathLike,
    exposure: float = 0.0,
    progress: bool = True,
    force: bool = True,
) -> Comparison:
    """Render `reference` and its fitted models in `scenes`; write images, figures and errors.

    `records` are params.json records (or the path of a params.json). Everything is validated
    before the first render. Writes, under `out_dir/<material>/`: ``<scene>.<label>.exr`` and
    ``.png`` for the reference and each model, ``<scene>.compare.png`` (side by side), and
    `out_dir/errors.json` + ``errors.md``. Reference and fits share `seed` and `spp`.
    """
    scene_names = parse_scene_list(scenes)
    _check_render_args(spp, resolution, seed)
    if isinstance(records, (str, os.PathLike)):
        from fitting.tables import read_params

        records = read_params(records)
    ref = resolve_reference(reference)
    fits = select_fits(records, ref.names, models)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / _safe(ref.material)).mkdir(exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output directory ({exc.strerror})") from exc
    material_dir = out / _safe(ref.material)
    labels = [REFERENCE_LABEL] + [f.label for f in fits]
    targets = [
        material_dir / f"{s}.{_safe(lab)}.{ext}"
        for s in scene_names
        for lab in labels
        for ext in ("exr", "png")
    ]
    targets += [material_dir / f"{s}.compare.png" for s in scene_names]
    targets += [out / "errors.json", out / "errors.md"]
    if not force:
        existing = [str(t) for t in targets if t.exists()]
        if existing:
            raise OutputError(f"{existing[0]}: already exists (use --force to replace it)")

    from tqdm import tqdm

    errors: list[dict] = []
    paths: list[Path] = []
    bsdfs = {REFERENCE_LABEL: ref.bsdf, **{f.label: f.bsdf for f in fits}}
    with tqdm(
        total=len(scene_names) * len(labels), disable=not progress, desc="render", unit="img"
    ) as bar:
        for scene_name in scene_names:
            images: dict[str, np.ndarray] = {}
            seconds: dict[str, float] = {}
            for label in labels:
                bar.set_postfix_str(f"{scene_name}: {label}")
                start = time.perf_counter()
                images[label] = render(
                    scene_name, bsdfs[label], spp=spp, resolution=resolution, seed=seed
                )
                seconds[label] = time.perf_counter() - start
                exr_path = material_dir / f"{scene_name}.{_safe(label)}.exr"
                png_path = material_dir / f"{scene_name}.{_safe(label)}.png"
                write_exr(exr_path, images[label], force=force)
                write_png(png_path, images[label], exposure=exposure, force=force)
                paths += [exr_path, png_path]
                bar.update(1)
            reference_image = images[REFERENCE_LABEL]
            scene_errors = {f.label: image_errors(reference_image, images[f.label]) for f in fits}
            for f in fits:
                e = scene_errors[f.label]
                errors.append(
                    {
                        "material": ref.material,
                        "model": f.model,
                        "label": f.label,
                        "scene": scene_name,
                        "rmse": e["rmse"],
                        "psnr": _json_number(e["psnr"]),
                        "relative_l2": e["relative_l2"],
                        "peak": e["peak"],
                        "spp": int(spp),
                        "seed": int(seed),
                        "resolution": [int(resolution[0]), int(resolution[1])],
                        "render_s": round(seconds[f.label], 4),
                        "reference_render_s": round(seconds[REFERENCE_LABEL], 4),
                        "fit_status": f.record.get("status"),
                        "metric": f.record.get("metric"),
                        "reference": ref.source,
                    }
                )
            figure_path = material_dir / f"{scene_name}.compare.png"
            write_side_by_side(
                figure_path,
                reference_image,
                {f.label: images[f.label] for f in fits},
                scene_errors,
                title=f"{ref.material} - {scene_name} ({resolution[0]}x{resolution[1]}, {spp} spp, seed {seed})",
                exposure=exposure,
                force=force,
            )
            paths.append(figure_path)
    paths += write_errors(out, errors, force=force)
    return Comparison(tuple(errors), tuple(paths))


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


__all__ = [
    "Comparison",
    "FitToRender",
    "Reference",
    "compare",
    "error_map",
    "errors_markdown",
    "image_errors",
    "psnr",
    "read_exr",
    "relative_l2",
    "render",
    "resolve_reference",
    "rmse",
    "select_fits",
    "side_by_side_figure",
    "tone_map",
    "write_errors",
    "write_exr",
    "write_png",
    "write_side_by_side",
]
