"""`brdf-fit export`: fitted materials as shaders, fixed-function materials or Mitsuba XML."""

from __future__ import annotations

import argparse

from export import FORMATS

from . import options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export",
        help="write fitted materials as GLSL / HLSL / BRDF Explorer / D3D9 / Mitsuba XML / glTF / "
        "MaterialX / USD",
        description="For every (material, model) record of PARAMS.json (or those chosen by "
        "--material / --model), write DIR/<material>.<model>.<suffix>: glsl (.brdf.glsl include, "
        ".vert/.frag per pixel, .gouraud.vert/.frag), hlsl (.brdf.hlsl, .hlsl with VSMain/PSMain), "
        "brdf-explorer (.brdf), d3d9 (.d3d9.json: D3DMATERIAL9, the scene's D3DLIGHT9, render "
        "states and the OpenGL equivalent, each fitted to the image its fixed-function pipeline "
        "draws, with that image's in-scene error, linear and display-referred), mitsuba (.xml: the "
        "toolkit's exact brdf_<model> plugin, and for ggx, ggx-f82, gltf and ggx-two-lobe the closest "
        "built-in Mitsuba BSDF in a comment, its in-scene error rendered and printed), "
        "gltf (.gltf: a glTF 2.0 asset with the material on a UV sphere; it exports the "
        "gltf and gltf-clearcoat records and names the records it skips), materialx (.mtlx: "
        "an OpenPBR Surface, and gltf_pbr for glTF records, the mapping in its doc strings; "
        "lambert, ggx, ggx-f82, gltf, gltf-clearcoat and ggx-two-lobe records), usd (.usda: a "
        "UsdPreviewSurface bound to a sphere, its in-scene error in --scene measured, written "
        "and printed; the same records).",
    )
    parser.add_argument("params", metavar="PARAMS_JSON", help="params.json of a fit")
    parser.add_argument("--format", required=True, choices=tuple(FORMATS))
    parser.add_argument("--out-dir", required=True)
    parser.add_argument("--material", default=None, help="only this material's records")
    parser.add_argument("--model", default=None,
                        help="only this model's records, or these models' (a comma list)")  # fmt: skip
    parser.add_argument("--scene", default="three-lights",
                        help="the d3d9 and usd exports' scene; for mitsuba, the scene(s), a comma list, "
                        "the built-in substitution is measured in (default three-lights)")  # fmt: skip
    parser.add_argument("--spp", type=options.spp, default=16,
                        help="mitsuba: samples per pixel of the substitution renders, 1 to 65536 "
                        "(default 16)")  # fmt: skip
    parser.add_argument("--resolution", type=options.resolution, default="64x64",
                        help="mitsuba: WxH of the substitution renders (default 64x64)")  # fmt: skip
    parser.add_argument("--exposure", type=options.finite("--exposure", 1e-6, 1e12), default=None,
                        metavar="S", help="d3d9: divide the lights by S (default: the peak of "
                        "the fitted image, so the highlight fits in [0, 1]; 1: the scene's own "
                        "radiometry, the highlight clipped as a display clips it)")  # fmt: skip
    options.add_seed(parser)
    parser.add_argument("--no-measure", action="store_true",
                        help="mitsuba: do not render the substitution (the file says 'not "
                        "measured')")  # fmt: skip
    parser.add_argument("--no-force", action="store_true", help="refuse to replace files")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import check_output_dir
    from export import ExportOptions, export_records, records_for_format, select_records
    from fitting import read_params
    from scenes.scene_defs import get_scene, parse_scene_list

    measure = args.format == "mitsuba" and not args.no_measure
    scene_names = parse_scene_list(args.scene) if args.format == "mitsuba" else (args.scene,)
    spec = get_scene(scene_names[0])
    check_output_dir(args.out_dir)
    records = select_records(read_params(args.params), material=args.material, model=args.model)
    records, skipped = records_for_format(records, args.format)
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
    mesh = None
    if args.format == "d3d9":
        from scenes.raster.pipeline import fixed_function_mesh

        mesh = fixed_function_mesh(spec)
    options = ExportOptions(
        scene=spec.name, lights=spec.lights, camera=spec.camera, mesh=mesh, exposure=args.exposure
    )
    results = export_records(
        records, args.format, args.out_dir, options=options, force=not args.no_force
    )
    if skipped:
        from export import get_format

        names = ", ".join(f"{r.get('material')}/{r.get('model')}" for r in skipped)
        takes = ", ".join(get_format(args.format).models)
        print(f"skipped {len(skipped)} record(s) the {args.format} export does not take "
              f"(it takes {takes}): {names}")  # fmt: skip
    for r in results:
        line = f"{r.material:<24} {r.model:<18} {len(r.paths)} file(s)"
        print(line)
        preview = r.info.get("preview")
        if preview:
            print(f"  UsdPreviewSurface in {preview['scene']}: rel. L2 {preview['relative_l2']:.4f}, "
                  f"PSNR {preview['psnr']:.1f} dB against the fitted model")  # fmt: skip
        for api, info in (("d3d9", r.info), ("opengl", r.info.get("opengl"))):
            if info and "relative_l2" in info:
                print(f"  {api:<6} in {spec.name}: {_fixed_function_line(info)}")
    if substitutions:
        from scenes.mitsuba.substitution import substitution_line

        for sub in substitutions:
            if sub.chosen is None and sub.reason:
                print(f"{sub.material}.{sub.model}: no built-in Mitsuba BSDF: {sub.reason}")
            for error in sub.errors:
                print(substitution_line(sub, error))
    print(f"wrote {sum(len(r.paths) for r in results)} files under {args.out_dir}")
    return 0


def _fixed_function_line(info) -> str:
    def db(value):
        return "inf" if value is None else f"{value:.1f}"

    verdict = (
        "exact per vertex" if info["exact"] else ("close" if info["close"] else "cannot come close")
    )
    return (
        f"{verdict}: rel. L2 {info['relative_l2']:.4f} linear (PSNR {db(info['psnr'])} dB), "
        f"{info['display_relative_l2']:.4f} display-referred (PSNR {db(info['display_psnr'])} "
        f"dB), exposure {info['exposure']:g}"
    )
