"""`brdf-fit raster`: draw fitted materials with a real OpenGL pipeline (Mesa via EGL)."""

from __future__ import annotations

import argparse

from export import SHADINGS
from scenes.raster import LIGHTINGS

from . import options
from .svbrdf_relight import is_svbrdf_fit, run_relight


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "raster",
        help="draw the fits with OpenGL (flat / Gouraud / per-pixel), optionally beside Mitsuba",
        description="Rasterise each fitted record in a scene with its exported GLSL program "
        "(--lighting physical: Mitsuba's radiometry) or the Direct3D 9 fixed-function equations "
        "(--lighting d3d9, the d3d9 export's material). Writes OUT/<material>/<scene>.<model>."
        "<shading>.exr/.png; --compare also renders Mitsuba and writes errors.json/.md and "
        "raster | Mitsuba | error figures; --mach-bands adds the flat | Gouraud | pixel study of "
        "the low-poly sphere.",
    )
    parser.add_argument("--fit", required=True, metavar="PARAMS_JSON",
                        help="params.json of a fit, or svbrdf.json of fit-svbrdf")  # fmt: skip
    parser.add_argument("--scene", default="three-lights",
                        help="scene (default three-lights); with an svbrdf.json fit, the "
                        "capture folder (its held_out_KK pairs)")  # fmt: skip
    parser.add_argument("--shading", choices=SHADINGS, default="pixel")
    parser.add_argument("--lighting", choices=LIGHTINGS, default="physical")
    parser.add_argument("--material", default=None, help="only this material's records")
    parser.add_argument("--model", default=None, help="only this model's records")
    options.add_render_options(parser, spp_default=256, size="256x256")
    options.add_seed(parser)
    parser.add_argument("--supersample", type=options.count("--supersample", 1, 8), default=4,
                        help="s x s samples per pixel, box filtered (default 4)")  # fmt: skip
    parser.add_argument("--no-clamp", action="store_true",
                        help="d3d9 lighting: do not clamp colours to [0, 1]")  # fmt: skip
    parser.add_argument("--compare", action="store_true",
                        help="render Mitsuba too (--spp) and write errors")  # fmt: skip
    parser.add_argument("--mach-bands", action="store_true",
                        help="also write the flat | Gouraud | pixel Mach band study")  # fmt: skip
    parser.add_argument("--out-dir", required=True)
    parser.add_argument("--no-force", action="store_true", help="refuse to replace files")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if is_svbrdf_fit(args.fit):
        return run_relight(args, args.scene, [args.model] if args.model else None, "raster")
    from export import select_records
    from fitting import read_params
    from scenes.raster import RasterOptions
    from scenes.raster.outputs import raster_records

    records = select_records(read_params(args.fit), material=args.material, model=args.model)
    raster_options = RasterOptions(
        resolution=tuple(args.resolution),
        shading=args.shading,
        lighting=args.lighting,
        supersample=args.supersample,
        clamp=not args.no_clamp,
    )
    result = raster_records(
        records,
        args.scene,
        raster_options,
        args.out_dir,
        compare=args.compare,
        spp=args.spp,
        seed=args.seed,
        force=not args.no_force,
    )
    for e in result.records:
        line = f"{e['material']:<24} {e['label']:<28} raster {e['raster_s']:.3f} s"
        if args.compare:
            psnr = "inf" if e["psnr"] is None else f"{e['psnr']:.2f}"
            line += (
                f"  Mitsuba {e['mitsuba_s']:.2f} s  PSNR {psnr} dB  rel. L2 {e['relative_l2']:.4f}"
            )
        print(line)
    paths = list(result.paths)
    if args.mach_bands:
        paths += _mach_bands(records, raster_options, args.out_dir)
    print(f"wrote {len(paths)} files under {args.out_dir}")
    return 0


def _mach_bands(records, raster_options, out_dir) -> list:
    import json
    from pathlib import Path

    from brdf.outputs import prepare_output_dir, write_text_atomic
    from scenes.raster.mach import mach_bands, write_mach_figure

    paths = []
    summaries = []
    for r in records:
        images, profiles = mach_bands(
            r["model"], r["params"], resolution=raster_options.resolution,
            supersample=raster_options.supersample,
        )  # fmt: skip
        folder = prepare_output_dir(Path(out_dir) / str(r.get("material", "material")))
        figure = folder / f"lowpoly.{r['model']}.mach-bands.png"
        write_mach_figure(figure, images, profiles, f"{r.get('material')} / {r['model']}")
        paths.append(figure)
        for p in profiles.values():
            summaries.append({"material": r.get("material"), "model": r["model"], **p.summary()})
            s = summaries[-1]
            print(
                f"{s['material']:<24} {s['model']:<18} {s['shading']:<8} mean value jump "
                f"{s['mean_value_jump']:.4g}  mean slope jump {s['mean_slope_jump']:.4g} /px"
            )
    path = Path(out_dir) / "mach-bands.json"
    write_text_atomic(path, json.dumps(summaries, indent=2) + "\n")
    return paths + [path]
