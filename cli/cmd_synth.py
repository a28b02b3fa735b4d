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
        description="Measure each MATERIAL (a catalog name, see `brdf-fit materials`, or a "
        "Mitsuba BSDF dict as JSON text or a .json file) with the virtual gonioreflectometer: "
        "one into --out, many into --out-dir, here or as tasks on --workers / --scheduler.",
    )
    parser.add_argument("materials", nargs="*", metavar="MATERIAL")
    parser.add_argument("--catalog", action="store_true", help="measure every catalog material")
    out = parser.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", type=Path, help="output FILE.binary or FILE.npz (one material)")
    out.add_argument("--out-dir", type=Path, metavar="DIR",
                     help="write DIR/<material>.binary (.npz with --samples) per material")  # fmt: skip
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
    parser.add_argument("--force", action="store_true", help="replace existing output files")
    options.add_cluster_options(parser)
    parser.set_defaults(func=run)  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from brdf.outputs import check_output_dir, prepare_output_dir
    from scenes.catalog import CATALOG
    from scenes.specs import check_material
    from studies.cluster.measure import output_paths, synthesize_many

    materials = list(args.materials)
    if args.catalog:
        materials += [name for name in CATALOG if name not in materials]
    if not materials:
        raise InvalidParameterError("no MATERIAL given (name materials, or use --catalog)")
    if args.out is not None and len(materials) > 1:
        raise InvalidParameterError(
            f"--out names one file for {len(materials)} materials (use --out-dir DIR)"
        )
    suffix = ".npz" if args.samples else ".binary"
    paths = [args.out] if args.out is not None else output_paths(materials, args.out_dir, suffix)
    for path in paths:
        _check_output(path, args)
    check_output_dir(args.out.parent if args.out is not None else args.out_dir)
    for material in materials:
        check_material(material)  # before numpy, JAX and Mitsuba load
    if args.out_dir is not None:
        prepare_output_dir(args.out_dir)
    measurement = dict(
        n_samples=args.samples, strategy=args.strategy, bin_position=args.bin_position,
        noise=args.noise, missing_fraction=args.missing, clamp=args.clamp, seed=args.seed,
    )  # fmt: skip
    with options.cluster(args) as client:
        written = synthesize_many(materials, paths, measurement, client=client, force=args.force)
        for path, name in written:
            print(f"wrote {path} ({name})", flush=True)
    return 0


def _check_output(path: Path, args: argparse.Namespace) -> None:
    """An output file's name, and that it may be written, before any work."""
    suffix = path.suffix.lower()
    if suffix not in (".binary", ".npz"):
        raise InvalidParameterError(f"--out {path}: expected a .binary or .npz file name")
    if args.samples is not None and suffix == ".binary":
        raise InvalidParameterError("--samples: scattered samples need an .npz output")
    if path.exists() and not args.force:
        raise OutputError(f"{path}: already exists (use --force to replace it)")
    if args.out is not None and not path.parent.is_dir():
        raise OutputError(f"{path}: directory {path.parent} does not exist")
