"""The export formats and the one call that writes them for a list of params.json records.

`FORMATS` is the one registry (format name -> `ExportFormat`); `export_records` writes
``<out_dir>/<material>.<model>.<suffix>`` for every selected params.json record. This package
imports only `brdf`: scene lights and camera come in as plain records (`ExportOptions`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from brdf import DataFormatError, InvalidParameterError, OutputError, UnknownNameError, get_model

from .pbr_models import PBR_MODELS

_ELSEWHERE = {
    "gltf": " (ggx, ggx-f82, ggx-two-lobe and lambert records: --format materialx or usd)",
}
"""Where a format's refused records can go instead, appended to its refusal."""

FLOAT32_MAX = 3.4028234663852886e38
"""The largest float32: every exported parameter must fit (shaders and engines use float32)."""


@dataclass(frozen=True)
class ExportOptions:
    """What a format may need beyond the record: the scene's name, lights and camera (d3d9)."""

    scene: str = "three-lights"
    """The scene's name, recorded in the d3d9 file."""
    lights: tuple = ()
    """The scene's light records (`scenes.scene_defs` `PointLight`, `SpotLight`, ...), read by
    attribute; the d3d9 export needs at least one."""
    camera: object = None
    """The scene's `Camera` record (read by attribute); the d3d9 export needs it."""
    mesh: object = None
    """The scene's object as the fixed-function pipeline draws it (`export.fixed_function.Mesh`,
    e.g. `scenes.raster.pipeline.fixed_function_mesh`); the d3d9 export needs it."""
    fit_resolution: tuple[int, int] = (128, 128)
    """(width, height) of the d3d9 export's in-scene comparison."""
    exposure: float | None = None
    """The d3d9 export's light scale s (None: the fitted image's peak, so that the highlight
    fits in [0, 1]; 1: the scene's own radiometry)."""


@dataclass(frozen=True)
class ExportFormat:
    """A format: its name, the suffixes it writes and its writer."""

    name: str
    """The name `brdf-fit export --format` takes (``"glsl"``)."""
    suffixes: tuple[str, ...]
    """The suffixes of the files one record gives (``<material>.<model><suffix>``)."""
    description: str
    """One line for listings."""
    write: Callable = field(repr=False)
    """``write(record, out_dir, stem, options) -> (paths, info)``: writes one record's files
    into the existing folder `out_dir`, returns their paths and format-specific numbers."""
    models: tuple[str, ...] | None = None
    """The models whose records the format takes (None: every model)."""


@dataclass(frozen=True)
class ExportResult:
    """One written (material, model) export: its files and format-specific numbers."""

    material: str
    """The record's material name."""
    model: str
    """The record's model name."""
    paths: tuple[Path, ...]
    """The files written."""
    info: Mapping = field(default_factory=dict)
    """What the format measured: d3d9's in-scene error, mitsuba's ``substitution``."""


def _glsl(record, out_dir, stem, options):
    from .glsl import write_glsl

    return write_glsl(record, out_dir, stem), {}


def _hlsl(record, out_dir, stem, options):
    from .hlsl import write_hlsl

    return write_hlsl(record, out_dir, stem), {}


def _brdf_explorer(record, out_dir, stem, options):
    from .brdf_explorer import write_brdf_explorer

    return write_brdf_explorer(record, out_dir, stem), {}


def _mitsuba(record, out_dir, stem, options):
    """The exact element plus the closest built-in; a record carrying a
    `mitsuba_xml.MeasuredSubstitution` under ``"substitution"`` (put there by the caller that
    measured it, e.g. ``brdf-fit export``) gets that measurement and candidate in the file."""
    from .mitsuba_xml import MeasuredSubstitution, write_mitsuba

    measured = record.get("substitution")
    if not isinstance(measured, MeasuredSubstitution):
        measured = None  # a params.json field of that name is not a measurement
    paths = write_mitsuba(record, out_dir, stem, measured=measured)
    return paths, ({"substitution": measured} if measured is not None else {})


def _gltf(record, out_dir, stem, options):
    from .gltf_asset import write_gltf

    return write_gltf(record, out_dir, stem), {}


def _materialx(record, out_dir, stem, options):
    from .materialx_doc import write_materialx

    return write_materialx(record, out_dir, stem), {}


def _usd(record, out_dir, stem, options):
    from .usd_stage import write_usd

    return write_usd(record, out_dir, stem, options)


def _d3d9(record, out_dir, stem, options):
    from .d3d9 import write_d3d9

    if options.camera is None or not options.lights or options.mesh is None:
        raise InvalidParameterError("the d3d9 export needs the scene's lights, camera and mesh")
    return write_d3d9(
        record, out_dir, stem, lights=options.lights, camera=options.camera, mesh=options.mesh,
        scene=options.scene, resolution=options.fit_resolution, exposure=options.exposure,
    )  # fmt: skip


FORMATS: Mapping[str, ExportFormat] = MappingProxyType(
    {
        f.name: f
        for f in (
            ExportFormat(
                "glsl",
                (".brdf.glsl", ".vert", ".frag", ".gouraud.vert", ".gouraud.frag"),
                "GLSL brdf() include and 330-core programs (per pixel and Gouraud)",
                _glsl,
            ),
            ExportFormat(
                "hlsl", (".brdf.hlsl", ".hlsl"), "HLSL brdf() and VSMain/PSMain (SM5)", _hlsl
            ),
            ExportFormat(
                "brdf-explorer", (".brdf",), "Disney BRDF Explorer analytic .brdf", _brdf_explorer
            ),
            ExportFormat(
                "d3d9",
                (".d3d9.json",),
                "Direct3D 9 fixed-function D3DMATERIAL9, D3DLIGHT9 and render states",
                _d3d9,
            ),
            ExportFormat("mitsuba", (".xml",), "Mitsuba 3 <bsdf> element", _mitsuba),
            ExportFormat(
                "gltf",
                (".gltf",),
                "glTF 2.0 asset: the material on a UV sphere",
                _gltf,
                models=("gltf", "gltf-clearcoat"),
            ),
            ExportFormat(
                "materialx",
                (".mtlx",),
                "MaterialX 1.39 document: OpenPBR Surface (and gltf_pbr for glTF records)",
                _materialx,
                models=PBR_MODELS,
            ),
            ExportFormat(
                "usd",
                (".usda",),
                "USD stage: a UsdPreviewSurface material bound to a sphere",
                _usd,
                models=PBR_MODELS,
            ),
        )
    }
)
"""Format name -> `ExportFormat`, in the order `brdf-fit export --help` lists them."""


def get_format(name: str) -> ExportFormat:
    """The `ExportFormat` called `name`; `UnknownNameError` naming the formats otherwise."""
    try:
        return FORMATS[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown export format {name!r} (choose from {', '.join(FORMATS)})"
        ) from None


def safe_name(name: str) -> str:
    """`name` as a file name part: every character but letters, digits, ``-`` and ``_``
    becomes ``_``."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in str(name))


def select_records(
    records: Sequence[Mapping], *, material: str | None = None, model: str | None = None
) -> list[Mapping]:
    """The records of one material and some models.

    **Arguments:**

    - `records`: params.json records (mappings with ``material``, ``model``, ``params``).
    - `material`: keep this material's records only (None: every material).
    - `model`: keep the records of this model, or of these models as a comma-separated list
      (``"gltf,gltf-clearcoat"``; None: every model); an unknown name raises
      `UnknownNameError`.

    **Returns:**

    The matching records, in their order; `InvalidParameterError` when none matches.
    """
    names = [n.strip() for n in (model or "").split(",") if n.strip()]
    if model is not None and not names:
        raise InvalidParameterError(f"--model: no model named in {model!r}")
    wanted = {get_model(n).name for n in names}
    chosen = [
        r
        for r in records
        if (material is None or r.get("material") == material)
        and (not wanted or r.get("model") in wanted)
    ]
    if not chosen:
        have = sorted({f"{r.get('material')}/{r.get('model')}" for r in records})
        raise InvalidParameterError(
            f"no params record matches material={material or '*'} model={model or '*'} "
            f"(records: {', '.join(have) or 'none'})"
        )
    return chosen


def records_for_format(records: Sequence[Mapping], fmt: str) -> tuple[list, list]:
    """(taken, skipped): the records whose model format `fmt` takes, and the others.

    `InvalidParameterError` naming the models it takes when it takes none of them.
    """
    export_format = get_format(fmt)
    if export_format.models is None:
        return list(records), []
    taken = [r for r in records if r.get("model") in export_format.models]
    skipped = [r for r in records if r.get("model") not in export_format.models]
    if not taken:
        have = ", ".join(sorted({f"{r.get('material')}/{r.get('model')}" for r in records}))
        raise InvalidParameterError(
            f"the {fmt} export takes records of {', '.join(export_format.models)} only, and "
            f"none of these is one ({have or 'no records'}): fit with --models "
            f"{','.join(export_format.models)}{_ELSEWHERE.get(fmt, '')}"
        )
    return taken, skipped


def export_records(
    records: Sequence[Mapping],
    fmt: str,
    out_dir: str | os.PathLike,
    *,
    options: ExportOptions = ExportOptions(),
    force: bool = True,
) -> list[ExportResult]:
    """Write format `fmt` for every record, as ``<out_dir>/<material>.<model><suffix>``.

    Every record is validated (its model, its parameters, whether the format takes its model,
    no two with one file name) before the first file is written.

    **Arguments:**

    - `records`: params.json records (mappings with ``material``, ``model``, ``params``).
    - `fmt`: a name of `FORMATS`.
    - `out_dir`: the folder, created when missing.
    - `options`: what the format needs beyond the records (the d3d9 export: the scene's
      lights and camera).
    - `force`: replace existing files; False raises `OutputError` before writing anything
      when one exists.

    **Returns:**

    One `ExportResult` per record, in their order.
    """
    export_format = get_format(fmt)
    stems = []
    for r in records:
        try:
            model = get_model(r["model"])
            checked = model.validate(r["params"])
        except KeyError as exc:
            raise DataFormatError(f"params record has no {exc}") from None
        for name, value in checked.items():
            values = [float(v) for v in getattr(value, "flat", [value])]
            if any(abs(v) > FLOAT32_MAX for v in values):
                raise InvalidParameterError(
                    f"{r.get('material')}/{model.name}: {name}={value.tolist()} is beyond "
                    f"float32's range ({FLOAT32_MAX:.4g}), the precision shaders and engines use"
                )
        if export_format.models is not None and model.name not in export_format.models:
            raise InvalidParameterError(
                f"the {fmt} export takes records of {', '.join(export_format.models)} only; "
                f"{r.get('material')}/{model.name} is not one (fit with --models "
                f"{','.join(export_format.models)}, or select records with --model)"
                f"{_ELSEWHERE.get(fmt, '')}"
            )
        stems.append(f"{safe_name(r.get('material', 'material'))}.{safe_name(r['model'])}")
    if len(set(stems)) != len(stems):
        raise DataFormatError("several records share a (material, model): select one with --model")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output directory ({exc.strerror})") from exc
    if not force:
        for stem in stems:
            for suffix in export_format.suffixes:
                if (out / f"{stem}{suffix}").exists():
                    raise OutputError(f"{out / (stem + suffix)}: already exists (use --force)")
    results = []
    for record, stem in zip(records, stems, strict=True):
        paths, info = export_format.write(record, out, stem, options)
        results.append(
            ExportResult(str(record.get("material")), record["model"], tuple(paths), info)
        )
    return results
