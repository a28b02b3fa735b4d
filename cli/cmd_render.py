"""`brdf-fit render`: render a reference material and its fitted models side by side."""

from __future__ import annotations

import argparse

from . import options
from .svbrdf_relight import is_svbrdf_fit, run_relight


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "render",
        help="render a reference and its fitted models; write EXR/PNG, side-by-side figures, errors",
        description="Render the reference (a catalog material, or a MERL .binary file through the "
        "tabulated plugin) and each fitted model with equal seed and spp; write per-image EXR and "
        "PNG, one side-by-side PNG per scene, and OUT/errors.json + errors.md.",
    )
    parser.add_argument("--reference", required=True, metavar="MATERIAL_OR_FILE",
                        help="catalog material or MERL file; with an svbrdf.json fit, the "
                        "capture folder (its held_out_KK pairs)")  # fmt: skip
    parser.add_argument("--fit", required=True, metavar="PARAMS_JSON",
                        help="params.json of a fit, or svbrdf.json of fit-svbrdf")  # fmt: skip
    parser.add_argument("--models", default=None, help="comma list (default: all in the params)")
    parser.add_argument(
        "--scene",
        action="append",
        default=None,
        help="scene name or comma list, repeatable (default three-lights; see `brdf-fit scenes`)",
    )
    options.add_render_options(parser, spp_default=64, size="256x256")
    options.add_seed(parser)
    parser.add_argument("--exposure", type=options.finite("--exposure", -64.0, 64.0), default=0.0,
                        help="PNG exposure in stops, -64 to 64 (default 0)")  # fmt: skip
    parser.add_argument("--out-dir", required=True)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--no-force", action="store_true", help="refuse to replace files")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import check_output_dir
    from brdf.registry import parse_model_list
    from fitting import read_params
    from scenes.scene_defs import parse_scene_list
    from scenes.specs import check_reference

    models = [m.name for m in parse_model_list(args.models)] if args.models else None
    if is_svbrdf_fit(args.fit):
        return run_relight(args, args.reference, models, "render")
    check_output_dir(args.out_dir)
    check_reference(args.reference)
    if args.scene:
        parse_scene_list(args.scene)
    records = read_params(args.fit)  # before JAX, Mitsuba and matplotlib load
    from scenes import DEFAULT_SCENE, compare

    result = compare(
        args.reference,
        records,
        args.scene or [DEFAULT_SCENE],
        models=models,
        settings=options.render_settings(args),
        out_dir=args.out_dir,
        exposure=args.exposure,
        progress=not args.quiet,
        force=not args.no_force,
    )
    if not args.quiet:
        for e in result.errors:
            psnr = "inf" if e["psnr"] is None else f"{e['psnr']:.2f}"
            print(
                f"{e['material']}  {e['scene']:<14} {e['label']:<18} PSNR {psnr} dB  RMSE {e['rmse']:.4g}"
            )
        print(f"wrote {len(result.paths)} files under {args.out_dir}")
    return 0
