"""`brdf-fit fit-svbrdf`: per-texel maps of each model from photographs of a UV-mapped sample."""

from __future__ import annotations

import argparse

from brdf.errors import InvalidParameterError

from . import options
from .cmd_fit_images import _pairs as _scene_pairs
from .photo_options import add_exposure_options

DESCRIPTION = """\
Fit each model to every texel of a sample photographed under known lights, and write the maps:
OUT/maps/<model>.<param>.exr (linear, UV space, T x T, row 0 at v = 0) with a PNG preview,
<model>.<param>.stderr.exr (standard errors), <model>.error.exr/.png (relative residual per
texel), <model>.status.png/.exr (green converged, orange max_steps, red undetermined, purple
too few samples), <model>.normal.exr/.png with --normals (tangent space, OpenGL convention,
0.5 + 0.5 n); OUT/svbrdf.json (per model and map: statistics, status counts, texel count,
timings); OUT/mask.png (per pixel as fit-images' mask, cyan: texel edge); and the exports under
OUT/export/: a glTF 2.0 asset with textures (gltf fits), Mitsuba XML with bitmap textures (the
toolkit's plugin and the closest built-in BSDF), GLSL and HLSL that sample the maps.

IMAGE@SCENE pairs as fit-images takes them: each image a linear EXR or an sRGB PNG/JPEG taken
with its scene's camera, one light per image (a light stage's images, `brdf-fit capture`); an
image without @SCENE takes --scene, or else the scene file beside it (light_03.exr ->
light_03.xml).
Every used pixel maps to its texel through the ray's UV; pixels straddling a texel edge are
dropped (--keep-edges keeps them, for real photographs of continuous surfaces). Texels no
light reaches are `undetermined` and filled from their neighbours in the textures.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "fit-svbrdf",
        help="fit every texel of a UV-mapped sample photographed under known lights",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("images", nargs="+", metavar="IMAGE",
                        help="EXR (linear) or PNG/JPEG (sRGB) image, or IMAGE@SCENE")  # fmt: skip
    parser.add_argument("--scene", default=None,
                        help="scene of images without @SCENE: built-in name or Mitsuba .xml "
                        "(default: IMAGE.xml beside each image)")  # fmt: skip
    parser.add_argument("--object", default=None, dest="object_id",
                        help="id of the sample when the scene has several shapes")  # fmt: skip
    parser.add_argument("--models", default="gltf",
                        help="comma-separated models (default gltf; e.g. lambert,blinn-phong,ggx,gltf)")  # fmt: skip
    parser.add_argument("--texture-size", type=options.count("--texture-size", 4, 4096),
                        default=64, metavar="T", help="texels per side (default 64)")  # fmt: skip
    parser.add_argument("--normals", action="store_true",
                        help="fit a normal per texel (photometric stereo, then with the lobe)")  # fmt: skip
    parser.add_argument("--basis", type=options.count("--basis", 1, 64), default=0, metavar="K",
                        help="K basis BRDFs fitted to clusters, each texel a non-negative "
                        "combination (Lensch 2003; for captures with few lights)")  # fmt: skip
    parser.add_argument("--select", action="store_true",
                        help="fit the models cheapest first and keep the first meeting --tolerance")  # fmt: skip
    parser.add_argument("--tolerance", type=options.finite("--tolerance", 1e-12, 10.0),
                        default=0.05, help="--select: relative L2 over the used pixels (default 0.05)")  # fmt: skip
    parser.add_argument("--keep-edges", action="store_true",
                        help="use pixels straddling texel edges")  # fmt: skip
    add_exposure_options(parser)
    group = parser.add_argument_group("per-texel fit")
    group.add_argument("--grid", type=options.count("--grid", 2, 256), default=12,
                       help="start values per shape variable (default 12)")  # fmt: skip
    group.add_argument("--max-steps", type=options.count("--max-steps", 0, 10000), default=40)
    group.add_argument("--chunk", type=options.count("--chunk", 1, 1 << 22), default=4096,
                       help="texels per compiled call (default 4096)")  # fmt: skip
    group.add_argument("--precision", choices=("float64", "float32"), default="float64")
    group.add_argument("--devices", type=options.count("--devices", 1, 1024), default=None,
                       help="CPU devices to shard the tiles over (default 1: two devices' "
                       "concurrent runs have stalled XLA's CPU runtime on large fits)")  # fmt: skip
    options.add_seed(parser)
    parser.add_argument("--no-export", action="store_true", help="maps and svbrdf.json only")
    parser.add_argument("--out-dir", required=True)
    parser.add_argument("--quiet", action="store_true")
    options.add_cluster_options(parser)
    parser.set_defaults(func=run)


def _pairs(images, scene) -> list[tuple[str, str]]:
    """IMAGE@SCENE pairs; an image without one takes --scene, else its own IMAGE.xml beside it
    (a light stage's pairs, `brdf-fit capture`)."""
    from pathlib import Path

    if scene is None:
        images = [
            f"{item}@{Path(item).with_suffix('.xml')}"
            if "@" not in item and Path(item).with_suffix(".xml").is_file()
            else item
            for item in images
        ]
    return _scene_pairs(images, scene)


def run(args: argparse.Namespace) -> int:
    from brdf import parse_model_list
    from brdf.outputs import check_output_dir
    from scenes.specs import check_scene

    models = [m.name for m in parse_model_list(args.models)]
    on_cluster = args.workers is not None or args.scheduler is not None
    if on_cluster and args.basis:
        raise InvalidParameterError(
            "--basis fits run in this process (no --workers or --scheduler)"
        )
    pairs = _pairs(args.images, args.scene)
    white = (
        _pairs([args.white_reference], args.scene or pairs[0][1])[0]
        if args.white_reference
        else None
    )
    for _, scene in [*pairs, *([white] if white else [])]:
        check_scene(scene)
    check_output_dir(args.out_dir)
    from fitting import enable_compilation_cache
    from fitting.texel_tiles import use_cpu_devices

    devices = use_cpu_devices(args.devices or 1)
    from fitting.texels import TexelOptions
    from studies.svbrdf import SVBRDFSettings, fit_svbrdf
    from studies.svbrdf_exports import export_svbrdf
    from studies.svbrdf_outputs import write_svbrdf

    settings = SVBRDFSettings(
        texture_size=args.texture_size, object_id=args.object_id, saturation=args.saturation,
        keep_edges=args.keep_edges, basis=args.basis, select=args.select,
        tolerance=args.tolerance, seed=args.seed,
        texel=TexelOptions(grid=args.grid, max_steps=args.max_steps, chunk=args.chunk,
                           normals=args.normals, precision=args.precision),
    )  # fmt: skip
    enable_compilation_cache()
    with options.cluster(args) as client:  # one task per tile of texels, or all here
        fit = fit_svbrdf(pairs, models, settings, exposure=args.exposure, white_reference=white,
                         white_albedo=args.white_albedo, devices=devices,
                         map_tiles=_tile_mapper(client))  # fmt: skip
    exports = {} if args.no_export else export_svbrdf(fit, args.out_dir)
    path, _ = write_svbrdf(fit, args.out_dir, exports=exports)
    if not args.quiet:
        print(f"{fit.samples} samples from {len(fit.views)} images, exposure {fit.exposure:.6g} "
              f"({fit.exposure_source}); traced in {fit.timings['trace_s']:.2f} s")  # fmt: skip
        for maps in fit.maps:
            counts = ", ".join(f"{k} {n}" for k, n in maps.status_counts().items())
            print(
                f"{maps.model:<16} rel. L2 {maps.relative_error():.4g}  {maps.time_s:.2f} s  {counts}"
            )
        if settings.select:
            print(f"selected: {fit.selected or 'none met the tolerance'}")
        print(f"wrote {path}")
    return 0


def _tile_mapper(client):
    """The tiles' tasks on --workers / --scheduler (None: on this process's devices)."""
    if client is None:
        return None
    from studies.cluster.texels import tile_mapper

    return tile_mapper(client)
