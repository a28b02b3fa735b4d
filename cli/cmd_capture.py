"""`brdf-fit capture`: photograph a spatially varying material under known point lights."""

from __future__ import annotations

import argparse

from . import options

DESCRIPTION = """\
Render a built-in spatially varying material (`brdf-fit materials --spatial`) on a UV-mapped
sample (a rectangle [-1, 1]^2 with uv [0, 1]^2, or a unit sphere) once per point light, as a
light stage does. Writes OUT/light_NN.exr (linear radiance) and OUT/light_NN.xml (that
image's Mitsuba scene: the camera, the one light and the sample, whose BSDF is a placeholder:
a fit reads only the camera, the light and the geometry), OUT/truth/<param>.exr (the
ground-truth maps at the texture size, in UV space, row 0 at v = 0; normal.exr encoded
0.5 + 0.5 n), OUT/held_out_NN.exr/.xml for --held-out lights a fit leaves out, and
OUT/capture.json. A user with a real light stage writes the same image/scene pairs.

Layouts: dome (three quarters of the lights placed so their highlights fall on the sample,
the rest low, 50 and 65 degrees from the zenith) or flash (lights within 0.6 units of the
camera: highlights near the centre only).
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "capture",
        help="photograph a spatially varying material under known point lights",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("material", metavar="SVMATERIAL", help="see `brdf-fit materials --spatial`")
    parser.add_argument("--lights", type=options.count("--lights", 1, 256), default=16,
                        help="point lights, one image each (default 16)")  # fmt: skip
    parser.add_argument("--layout", choices=("dome", "flash"), default="dome")
    parser.add_argument("--resolution", type=options.count("--resolution", 8, 4096), default=64,
                        metavar="R", help="image width = height in pixels (default 64)")  # fmt: skip
    parser.add_argument("--shape", choices=("plane", "sphere"), default="plane")
    parser.add_argument("--texture-size", type=options.count("--texture-size", 4, 4096),
                        default=None, metavar="T",
                        help="texels per side of the truth maps (default: the resolution)")  # fmt: skip
    parser.add_argument("--spp", type=options.spp, default=16,
                        help="samples per pixel, stratified (default 16)")  # fmt: skip
    parser.add_argument("--intensity", type=options.finite("--intensity", 1e-6, 1e9),
                        default=50.0, help="each light's intensity in W/sr (default 50)")  # fmt: skip
    parser.add_argument("--noise", type=options.finite("--noise", 0.0, 1.0), default=0.0,
                        help="relative Gaussian noise per pixel and channel (default 0)")  # fmt: skip
    parser.add_argument("--held-out", type=options.count("--held-out", 0, 64), default=0,
                        metavar="K", help="further lights for relighting, left out of a fit")  # fmt: skip
    options.add_seed(parser)
    parser.add_argument("--out-dir", required=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf.outputs import check_output_dir
    from scenes.svbrdf.catalog import get_sv_material

    get_sv_material(args.material)
    check_output_dir(args.out_dir)
    from scenes.svbrdf.light_stage import CaptureSettings, capture

    settings = CaptureSettings(
        lights=args.lights, layout=args.layout, resolution=args.resolution, shape=args.shape,
        texture_size=args.texture_size, spp=args.spp, intensity=args.intensity,
        noise=args.noise, seed=args.seed, held_out=args.held_out,
    )  # fmt: skip
    result = capture(args.material, settings, args.out_dir)
    print(
        f"{args.material}: {len(result.pairs)} images ({args.layout}, {args.resolution}x"
        f"{args.resolution}), {len(result.held_out)} held out, truth maps {settings.texels}x"
        f"{settings.texels}, rendered in {result.render_s:.2f} s; wrote {args.out_dir}"
    )
    return 0
