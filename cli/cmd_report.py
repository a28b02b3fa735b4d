"""`brdf-fit report`: synthesis, fits, plots and renders of materials, as one readable study."""

from __future__ import annotations

import argparse

from . import options

DEFAULT_MATERIALS = "gold,chrome,red-plastic,gold-metallic-paint,red-fabric,white-diffuse"
DEFAULT_SCENES = "three-lights,grazing"
LOBE_SCALES = ("linear", "log", "both")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "report",
        help="fit, plot and render materials; write a self-contained index.md + index.html",
        description="Synthesise each material on the MERL grid, fit the models, plot lobes and "
        "half/difference slices, render reference and fits side by side, and write OUT/index.md "
        "and OUT/index.html (open index.html in a browser; no server needed). Default "
        f"materials: {DEFAULT_MATERIALS.replace(',', ', ')}.",
    )
    chosen = parser.add_mutually_exclusive_group()
    chosen.add_argument(
        "--materials", default=None, help="comma list of catalog names or MERL .binary files"
    )
    chosen.add_argument("--catalog", action="store_true", help="every catalog material")
    parser.add_argument("--models", default=None, help=options.models_help())
    parser.add_argument(
        "--scene",
        action="append",
        default=None,
        help=f"scene or comma list, repeatable (default {DEFAULT_SCENES}; 'none' for no renders)",
    )
    options.add_render_options(parser, spp_default=64, size="192x192")
    options.add_data_options(parser)
    options.add_seed(parser)
    options.add_fit_options(parser)
    parser.add_argument("--lobe-scale", choices=LOBE_SCALES, default="both")
    parser.add_argument("--slice-scale", choices=("cbrt", "log"), default="cbrt")
    parser.add_argument("--out-dir", required=True, help="report directory, e.g. reports/NAME")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    options.add_cluster_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import check_output_dir
    from brdf.registry import parse_model_list
    from scenes.catalog import CATALOG
    from scenes.scene_defs import parse_scene_list
    from scenes.specs import check_data_spec

    if args.catalog:
        materials = list(CATALOG)
    elif args.materials is not None:
        materials = [m.strip() for m in args.materials.split(",") if m.strip()]
    else:
        materials = None
    models = [m.name for m in parse_model_list(args.models)] if args.models else None
    for material in materials or ():
        check_data_spec(material)  # before JAX, Mitsuba and matplotlib load
    check_output_dir(args.out_dir)
    scenes = args.scene or [DEFAULT_SCENES]
    if [s.strip() for s in scenes] == ["none"]:
        scenes = []
    if scenes:
        parse_scene_list(scenes)
    on_cluster = args.workers is not None or args.scheduler is not None
    if not on_cluster:  # this process fits (on a cluster, the workers turn on their caches)
        from fitting import enable_compilation_cache

        enable_compilation_cache()
    with options.cluster(args) as client:  # one task per material, or all in this process
        report = _build(materials, models, scenes, args, client)
    if not args.quiet:
        print(report.summary)
        failed = [m.material for m in report.materials if m.errors]
        if failed:
            print(f"materials with errors (see the report): {', '.join(failed)}")
        print(f"wrote {report.index_html} and {report.index_md} in {report.total_s:.1f} s")
    return 0


def _build(materials, models, scenes, args: argparse.Namespace, client):
    from studies.cluster.reports import build_report_distributed

    return build_report_distributed(
        materials,
        client=client,
        out_dir=args.out_dir,
        models=models,
        options=options.fit_options(args),
        scenes=scenes,
        settings=options.render_settings(args),
        stride=args.stride,
        bin_position=args.bin_position,
        lobe_scale=args.lobe_scale,
        slice_scale=args.slice_scale,
        progress=not args.quiet,
    )
