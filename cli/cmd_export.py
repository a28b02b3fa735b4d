"""`brdf-fit export`: fitted materials as shaders, fixed-function materials or Mitsuba XML."""

from __future__ import annotations

import argparse

FORMAT_NAMES = ("glsl", "hlsl", "brdf-explorer", "d3d9", "mitsuba", "gltf")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export",
        help="write fitted materials as GLSL / HLSL / BRDF Explorer / D3D9 / Mitsuba XML / glTF",
        description="For every (material, model) record of PARAMS.json (or those chosen by "
        "--material / --model), write DIR/<material>.<model>.<suffix>: glsl (.brdf.glsl include, "
        ".vert/.frag per pixel, .gouraud.vert/.frag), hlsl (.brdf.hlsl, .hlsl with VSMain/PSMain), "
        "brdf-explorer (.brdf), d3d9 (.d3d9.json: D3DMATERIAL9, the scene's D3DLIGHT9, render "
        "states, and the in-scene error of the fixed-function approximation), mitsuba (.xml), "
        "gltf (.gltf: a glTF 2.0 asset with the material on a UV sphere; gltf records only).",
    )
    parser.add_argument("params", metavar="PARAMS_JSON", help="params.json of a fit")
    parser.add_argument("--format", required=True, choices=FORMAT_NAMES)
    parser.add_argument("--out-dir", required=True)
    parser.add_argument("--material", default=None, help="only this material's records")
    parser.add_argument("--model", default=None, help="only this model's records")
    parser.add_argument("--scene", default="three-lights",
                        help="the d3d9 export's scene (default three-lights)")  # fmt: skip
    parser.add_argument("--no-force", action="store_true", help="refuse to replace files")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from export import ExportOptions, export_records, select_records
    from fitting import read_params
    from scenes.scene_defs import get_scene

    spec = get_scene(args.scene)
    records = select_records(read_params(args.params), material=args.material, model=args.model)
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
    print(f"wrote {sum(len(r.paths) for r in results)} files under {args.out_dir}")
    return 0
