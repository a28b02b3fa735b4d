"""`brdf-fit fit`: fit analytic models to reflectance data and write parameter tables."""

from __future__ import annotations

import argparse
import sys

from brdf import MODELS, parse_model_list
from brdf.errors import InvalidParameterError

from .engine import DEFAULT_MAX_STEPS, DEFAULT_RESTARTS, enable_compilation_cache, fit_many
from .metrics import DEFAULT_GRAZING_CUTOFF_DEG, METRICS
from .selection import DEFAULT_TOLERANCE
from .solvers import DEFAULT_SOLVER, SOLVERS
from .tables import params_markdown, write_tables


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "fit",
        help="fit models to MERL tables, samples files or catalog materials",
        description="Fit each model to each data set; write DIR/params.json, params.csv and "
        "params.md, and print the Markdown table.",
    )
    parser.add_argument("data", nargs="*", metavar="DATA",
                        help="MERL .binary file, samples .npz file or catalog material name")  # fmt: skip
    parser.add_argument("--catalog", action="store_true", help="fit every catalog material")
    parser.add_argument("--models", default=",".join(MODELS),
                        help=f"comma-separated models (default: {','.join(MODELS)})")  # fmt: skip
    parser.add_argument("--metric", default="ngan", help=f"one of {', '.join(METRICS)}")
    parser.add_argument("--solver", default=DEFAULT_SOLVER, help=f"one of {', '.join(SOLVERS)}")
    parser.add_argument("--out-dir", required=True, help="folder for the three tables")
    parser.add_argument("--bin-position", default="centre", help="centre or edge")
    parser.add_argument("--stride", type=int, default=1, help="use every K-th cell per axis")
    parser.add_argument("--restarts", type=int, default=DEFAULT_RESTARTS,
                        help="seeded restarts besides the data-driven start")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS)
    parser.add_argument("--precision", default="float64", help="float64 or float32")
    parser.add_argument("--standard-errors", action="store_true",
                        help="add Gauss-Newton standard errors")  # fmt: skip
    parser.add_argument("--grazing-cutoff", type=float, default=DEFAULT_GRAZING_CUTOFF_DEG,
                        metavar="DEG", help="exclude theta_i or theta_o above DEG (default 80)")  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    parser.add_argument("--scene", default=None,
                        help="fit for a scene: built-in name, Mitsuba .xml or usage .npz")  # fmt: skip
    parser.add_argument("--select", action="store_true",
                        help="with --scene: pick the cheapest model meeting --tolerance")  # fmt: skip
    parser.add_argument(
        "--tolerance",
        default=DEFAULT_TOLERANCE,
        help="in-scene relative L2 (default 0.1) or PSNR (e.g. 35dB)",
    )
    parser.add_argument("--channels", default="rgb", help="rgb, or auto (say if grey suffices)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    specs = list(args.data)
    if args.catalog:
        from scenes.catalog import CATALOG

        specs += [name for name in CATALOG if name not in specs]
    if not specs:
        raise InvalidParameterError("no DATA given (name files or materials, or use --catalog)")
    models = parse_model_list(args.models)
    enable_compilation_cache()
    total = len(specs) * len(models)
    bar = None
    if total > 1 and not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="fit", file=sys.stderr, leave=False)

    def progress(result) -> None:
        if bar is not None:
            bar.set_postfix_str(f"{result.material} / {result.model}", refresh=False)
            bar.update(1)

    if args.select and not args.scene:
        raise InvalidParameterError("--select needs --scene")
    if args.scene:
        from .selection import fit_for_scene, select_model

        if bar is not None:
            bar.close()

        common = dict(metric=args.metric, solver=args.solver, bin_position=args.bin_position,
                      stride=args.stride, restarts=args.restarts, seed=args.seed,
                      max_steps=args.max_steps, precision=args.precision)  # fmt: skip
        results = []
        for spec in specs:
            if args.select:
                sel = select_model(spec, args.scene, args.tolerance, models=models,
                                   channels=args.channels, **common)  # fmt: skip
                if not args.quiet:
                    print("\n".join(sel.lines()))
                results.append(sel.final_fit)
            else:
                results += [fit_for_scene(m, spec, args.scene, **common) for m in models]
        write_tables(results, args.out_dir)
        if not args.quiet:
            print(params_markdown(results), end="")
        return 0
    try:
        results = fit_many(
            specs, models, metric=args.metric, solver=args.solver, bin_position=args.bin_position,
            stride=args.stride, restarts=args.restarts, seed=args.seed, max_steps=args.max_steps,
            precision=args.precision, standard_errors=args.standard_errors,
            grazing_cutoff_deg=args.grazing_cutoff, progress=progress,
        )  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    write_tables(results, args.out_dir)
    if not args.quiet:
        print(params_markdown(results), end="")
    return 0
