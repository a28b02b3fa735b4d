"""`brdf-fit usage`: which direction pairs a scene exercises (a usage table, and its plot)."""

from __future__ import annotations

import argparse

from brdf.errors import InvalidParameterError

from . import options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "usage",
        help="trace a scene and write its usage table of (wi, wo) pairs on the MERL grid",
        description="Trace the camera rays of a scene with Mitsuba, weight each (view, light) "
        "direction pair by its contribution to the image, accumulate them on the MERL "
        "half/difference grid (normalised to sum 1) and write FILE.npz; --plot writes the "
        "theta_half x theta_diff marginal as a PNG (log colour scale).",
    )
    parser.add_argument("--scene", required=True,
                        help="a built-in scene (see `brdf-fit scenes`) or a Mitsuba .xml file")  # fmt: skip
    parser.add_argument("--out", required=True, metavar="FILE.npz")
    parser.add_argument("--plot", default=None, metavar="FILE.png")
    parser.add_argument("--object", default=None, metavar="ID",
                        help="id of the shape to fit, when the scene file has several")  # fmt: skip
    parser.add_argument("--resolution", type=options.resolution, default="128x128",
                        help="WxH film for built-in scenes (default 128x128)")  # fmt: skip
    parser.add_argument("--rays-per-pixel", type=options.count("--rays-per-pixel", 1, 256),
                        default=4)  # fmt: skip
    parser.add_argument("--light-samples", type=options.count("--light-samples", 1, 1024),
                        default=16,
                        help="direction samples per hit for non-delta lights (default 16)")  # fmt: skip
    parser.add_argument("--pairs", action="store_true", help="also store the scattered pairs")
    options.add_seed(parser)
    parser.add_argument("--force", action="store_true", help="replace existing files")
    parser.add_argument("--quiet", action="store_true")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from scenes.mitsuba.usage import compute_usage, write_usage
    from scenes.mitsuba.usage_plot import write_usage_plot

    if not str(args.out).lower().endswith(".npz"):
        raise InvalidParameterError(f"--out: {args.out!r} must end in .npz")
    if args.plot is not None and not str(args.plot).lower().endswith(".png"):
        raise InvalidParameterError(f"--plot: {args.plot!r} must end in .png")
    for target in (args.out, args.plot):
        if target is not None and Path(target).exists() and not args.force:
            raise InvalidParameterError(f"{target}: already exists (use --force to replace it)")
    usage = compute_usage(
        args.scene, resolution=args.resolution,
        rays_per_pixel=args.rays_per_pixel, light_samples=args.light_samples, seed=args.seed,
        object_id=args.object, keep_pairs=args.pairs,
    )  # fmt: skip
    write_usage(usage, args.out, force=args.force)
    if args.plot is not None:
        write_usage_plot(usage, args.plot, force=args.force)
    if not args.quiet:
        print(
            f"{usage.scene}: {usage.metadata['n_pairs']} direction pairs, "
            f"{usage.coverage() * 100:.3f} % of the MERL cells used, lights "
            f"{'grey' if usage.lights_grey else 'coloured'}; wrote {args.out}"
            + (f" and {args.plot}" if args.plot else "")
        )
    return 0
