"""`brdf-fit synth`: measure a material with the virtual gonioreflectometer into a file."""

from __future__ import annotations

import argparse
from pathlib import Path

from brdf.checks import BIN_POSITIONS
from brdf.errors import InvalidParameterError, OutputError

from . import options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "synth",
        help="measure a material into a MERL .binary table or an .npz samples file",
        description="Measure MATERIAL (a catalog name, see `brdf-fit materials`, or a Mitsuba "
        "BSDF dict as JSON text or a .json file) with the virtual gonioreflectometer.",
    )
    parser.add_argument("material", metavar="MATERIAL")
    parser.add_argument("--out", required=True, type=Path, help="output FILE.binary or FILE.npz")
    parser.add_argument(
        "--noise",
        type=options.finite("--noise"),
        default=0.0,
        help="multiplicative log-normal noise (relative spread), default 0",
    )
    options.add_seed(parser)
    parser.add_argument(
        "--missing",
        type=options.finite("--missing"),
        default=0.0,
        help="fraction of valid cells/samples made missing, in [0, 1)",
    )
    parser.add_argument(
        "--clamp",
        type=options.finite("--clamp"),
        default=None,
        help="largest storable f_r (1/sr); larger values are clamped",
    )
    parser.add_argument(
        "--bin-position",
        choices=BIN_POSITIONS,
        default="centre",
        help="where each MERL cell's direction pair sits (default centre)",
    )
    parser.add_argument(
        "--samples",
        type=options.count("--samples", 1, 10**8),
        default=None,
        metavar="N",
        help="N scattered pairs instead of the MERL grid (.npz output only)",
    )
    parser.add_argument(
        "--strategy",
        choices=("uniform", "stratified"),
        default="uniform",
        help="scattered-pair strategy with --samples (default uniform)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing output file")
    parser.set_defaults(func=run)  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from brdf.outputs import check_output_dir
    from scenes.specs import check_material

    suffix = args.out.suffix.lower()
    if suffix not in (".binary", ".npz"):
        raise InvalidParameterError(f"--out {args.out}: expected a .binary or .npz file name")
    if args.samples is not None and suffix == ".binary":
        raise InvalidParameterError("--samples: scattered samples need an .npz output")
    if args.out.exists() and not args.force:
        raise OutputError(f"{args.out}: already exists (use --force to replace it)")
    if not args.out.parent.is_dir():
        raise OutputError(f"{args.out}: directory {args.out.parent} does not exist")
    check_output_dir(args.out.parent)  # writable, not under /proc
    check_material(args.material)  # before numpy, JAX and Mitsuba load
    from brdf.merl import MERLTable, write_merl
    from brdf.samples import write_samples
    from scenes.sources import synthesize

    data = synthesize(
        args.material, n_samples=args.samples, strategy=args.strategy,
        bin_position=args.bin_position, noise=args.noise, missing_fraction=args.missing,
        clamp=args.clamp, seed=args.seed,
    )  # fmt: skip
    if isinstance(data, MERLTable):
        if suffix == ".binary":
            write_merl(data, args.out, force=args.force)
        else:
            write_samples(data.to_samples(bin_position=args.bin_position), args.out,
                          force=args.force)  # fmt: skip
    else:
        write_samples(data, args.out, force=args.force)
    print(f"wrote {args.out} ({data.metadata['material']})")
    return 0
