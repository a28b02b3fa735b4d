"""`brdf-fit export`: fitted materials as shaders, fixed-function materials or Mitsuba XML."""

from __future__ import annotations

import argparse

from export import FORMATS

from . import options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export",
        help="write fitted materials as GLSL / HLSL / BRDF Explorer / D3D9 / Mitsuba XML / glTF",
        description="For every (material, model) record of PARAMS.json (or those chosen by "
        "--material / --model), write DIR/<material>.<model>.<suffix>: glsl (.brdf.glsl include, "
        ".vert/.frag per pixel, .gouraud.vert/.frag), hlsl (.brdf.hlsl, .hlsl with VSMain/PSMain), "
        "brdf-explorer (.brdf), d3d9 (.d3d9.json: D3DMATERIAL9, the scene's D3DLIGHT9, render "
        "states, and the in-scene error of the fixed-function approximation), mitsuba (.xml: the "
        "toolkit's exact brdf_<model> plugin, and for ggx, gltf and ggx-two-lobe the closest "
        "built-in Mitsuba BSDF in a comment, its in-scene error rendered and printed), "
        "gltf (.gltf: a glTF 2.0 asset with the material on a UV sphere; gltf records only).",
    )
    parser.add_argument("params", metavar="PARAMS_JSON", help="params.json of a fit")
    parser.add_argument("--format", required=True, choices=tuple(FORMATS))
    parser.add_argument("--out-dir", required=True)
    parser.add_argument("--material", default=None, help="only this material's records")
    parser.add_argument("--model", default=None, help="only this model's records")
    parser.add_argument("--scene", default="three-lights",
                        help="the d3d9 export's scene; for mitsuba, the scene(s), a comma list, "
                        "the built-in substitution is measured in (default three-lights)")  # fmt: skip
    parser.add_argument("--spp", type=options.spp, default=16,
                        help="mitsuba: samples per pixel of the substitution renders, 1 to 65536 "
                        "(default 16)")  # fmt: skip
    parser.add_argument("--resolution", type=options.resolution, default="64x64",
                        help="mitsuba: WxH of the substitution renders (default 64x64)")  # fmt: skip
    options.add_seed(parser)
    parser.add_argument("--no-measure", action="store_true",
                        help="mitsuba: do not render the substitution (the file says 'not "
                        "measured')")  # fmt: skip
    parser.add_argument("--no-force", action="store_true", help="refuse to replace files")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import check_output_dir
    from export import ExportOptions, export_records, select_records
    from fitting import read_params
    from scenes.scene_defs import get_scene, parse_scene_list

    measure = args.format == "mitsuba" and not args.no_measure
    scene_names = parse_scene_list(args.scene) if args.format == "mitsuba" else (args.scene,)
    spec = get_scene(scene_names[0])
    check_output_dir(args.out_dir)
    records = select_records(read_params(args.params), material=args.material, model=args.model)
    substitutions = []
    if measure:
        from scenes.mitsuba.substitution import measure_substitution
        from scenes.settings import RenderSettings

        settings = RenderSettings(args.spp, args.resolution, args.seed)
        measured_records = []
        for r in records:
            sub = measure_substitution(r, scene_names, settings=settings)
            substitutions.append(sub)
            extra = {"substitution": sub.measured} if sub.measured is not None else {}
            measured_records.append({**r, **extra})
        records = measured_records
    options = ExportOptions(scene=spec.name, lights=spec.lights, camera=spec.camera)
    results = export_records(
        records, args.format, args.out_dir, options=options, force=not args.no_force
    )
    for r in results:
        line = f"{r.material:<24} {r.model:<18} {len(r.paths)} file(s)"
        if "relative_l2" in r.info:
            psnr = "inf" if r.info["psnr"] is None else f"{r.info['psnr']:.1f}"
            kind = "exact" if r.info["exact"] else "approx."
            line += (
                f"  fixed function in {spec.name}: {kind}, rel. L2 "
                f"{r.info['relative_l2']:.4f}, PSNR {psnr} dB"
            )
        print(line)
    if substitutions:
        from scenes.mitsuba.substitution import substitution_line

        for sub in substitutions:
            if sub.chosen is None and sub.reason:
                print(f"{sub.material}.{sub.model}: no built-in Mitsuba BSDF: {sub.reason}")
            for error in sub.errors:
                print(substitution_line(sub, error))
    print(f"wrote {sum(len(r.paths) for r in results)} files under {args.out_dir}")
    return 0
