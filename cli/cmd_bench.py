"""`brdf-fit bench`: time our fits against scipy.optimize.least_squares on one table."""

from __future__ import annotations

import argparse
import json
import os
import sys

from brdf import MODELS
from brdf.errors import InvalidParameterError
from fitting import PRECISIONS, SOLVERS

from . import options

DEFAULT_BENCH_MODELS = tuple(MODELS)
DEFAULT_NOISE = 0.01
QUICK_STRIDE = 8
QUICK_CATALOG = ("gold", "white-diffuse")
DEFAULT_PAIRS = 21
QUICK_PAIRS = 3


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bench",
        help="benchmark our fits against scipy least_squares on a synthesised MERL table",
        description="Synthesise a full MERL table of a Blinn-Phong + Lambert material, fit "
        "each model with ours (steady state, compile reported apart) and with "
        "scipy.optimize.least_squares (trf, finite differences) on the identical residual, "
        "and print model, times, ratio, losses, compile time and peak memory.",
    )
    parser.add_argument("--models", default=",".join(DEFAULT_BENCH_MODELS),
                        help=f"comma-separated models (default: {','.join(DEFAULT_BENCH_MODELS)})")  # fmt: skip
    parser.add_argument("--stride", type=options.stride, default=None,
                        help=f"use every K-th MERL cell per axis (default 1; --quick: {QUICK_STRIDE})")  # fmt: skip
    parser.add_argument("--quick", action="store_true",
                        help=f"coarse grid (stride {QUICK_STRIDE}) and one timed repeat, for tests")  # fmt: skip
    parser.add_argument("--repeats", type=options.count("--repeats", 1, 100), default=None,
                        help="timed steady-state calls of our fit per model (default 3; --quick: 1)")  # fmt: skip
    parser.add_argument("--pairs", type=options.count("--pairs", 1, 1000), default=None,
                        help="back-to-back phong / blinn-phong rounds when both are benched "
                        f"(default {DEFAULT_PAIRS}; --quick: {QUICK_PAIRS})")  # fmt: skip
    parser.add_argument("--noise", type=options.finite("--noise", 0.0, 10.0), default=DEFAULT_NOISE,
                        help=f"multiplicative noise of the synthesised table (default {DEFAULT_NOISE})")  # fmt: skip
    options.add_seed(parser)
    parser.add_argument("--solver", default="auto",
                        help=f"one of {', '.join(SOLVERS)}")  # fmt: skip
    parser.add_argument("--precision", default="float64", help=" or ".join(PRECISIONS))
    parser.add_argument("--no-baseline", action="store_true", help="skip scipy (ours only)")
    parser.add_argument("--no-catalog", action="store_true",
                        help="skip the catalog run (fit --catalog with the benched models; "
                        "--quick: two materials at stride 8)")  # fmt: skip
    parser.add_argument("--texels", type=options.count("--texels", 0, 4096), default=None, metavar="T",
                        help="texels per side of the per-texel fit's run (texels/s; default 64, "
                        "--quick: 0; 0 skips it)")  # fmt: skip
    parser.add_argument("--json", metavar="FILE", help="write the records as JSON")
    parser.add_argument("--cache-dir", metavar="DIR",
                        help="persistent compilation cache (default ~/.cache/brdf-fit/jax)")  # fmt: skip
    options.add_cluster_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import parse_model_list

    models = parse_model_list(args.models)  # before JAX loads
    if args.texels is not None and 0 < args.texels < 4:
        raise InvalidParameterError(f"--texels must be 0 or 4 to 4096, got {args.texels}")
    on_cluster = args.workers is not None or args.scheduler is not None
    if on_cluster and args.no_catalog:
        raise InvalidParameterError(
            "--workers and --scheduler run the catalog run's tasks (drop --no-catalog)"
        )
    from brdf.outputs import write_text_atomic
    from fitting import FitOptions, enable_compilation_cache
    from studies.bench import bench_markdown, run_bench, synthesize_bench_table
    from studies.bench_catalog import catalog_markdown, run_catalog_bench
    from studies.bench_pair import PAIR, pair_line, run_pairs

    stride = args.stride if args.stride is not None else (QUICK_STRIDE if args.quick else 1)
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 3)
    enable_compilation_cache(args.cache_dir)

    def progress(record) -> None:
        print(f"  {record.model}: ours {record.time_s:.3f} s, baseline "
              f"{record.baseline_time_s:.3f} s", file=sys.stderr)  # fmt: skip

    names = [m.name for m in models]
    fit_options = FitOptions(solver=args.solver, precision=args.precision, seed=args.seed)
    table = synthesize_bench_table(noise=args.noise, seed=args.seed)
    records = run_bench(
        names, stride=stride, repeats=repeats, seed=args.seed, baseline=not args.no_baseline,
        table=table, progress=progress, options=fit_options,
    )  # fmt: skip
    pair = None
    if set(PAIR) <= set(names):
        pairs = args.pairs or (QUICK_PAIRS if args.quick else DEFAULT_PAIRS)
        pair = run_pairs(table.to_samples(stride=stride), pairs, options=fit_options)
    catalog = None
    if not args.no_catalog:
        materials = QUICK_CATALOG if args.quick else None
        catalog_stride = QUICK_STRIDE if args.quick else 1
        if on_cluster:  # one task per material; the timings above stay in this process
            catalog = _cluster_catalog(materials, names, catalog_stride, args)
        else:
            catalog = run_catalog_bench(materials, names, stride=catalog_stride)
    texels = args.texels if args.texels is not None else (0 if args.quick else 64)
    texel_record = None
    if texels:
        from studies.bench_texels import run_texel_bench

        texel_record = run_texel_bench(texels)
    if args.json:
        out = {"models": [r.to_record() for r in records],
               "texels": None if texel_record is None else texel_record.to_record(),
               "pair": None if pair is None else pair.to_record(),
               "catalog": None if catalog is None else catalog.to_record()}  # fmt: skip
        write_text_atomic(args.json, json.dumps(out, sort_keys=True, indent=2) + "\n")
    n = records[0].n_samples if records else 0
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"brdf-fit bench: {n} fitted samples (stride {stride}), steady-state median of "
          f"{repeats}; ratio = baseline / ours; peak mem = peak RSS growth during the call; "
          f"machine load (1, 5, 15 min) {load}; {os.cpu_count()} cores")  # fmt: skip
    print(bench_markdown(records), end="")
    if pair is not None:
        print(pair_line(pair), end="")
    if texel_record is not None:
        from studies.bench_texels import texel_line

        print(texel_line(texel_record), end="")
    if catalog is not None and on_cluster:
        from studies.cluster.bench import cluster_catalog_markdown

        print(cluster_catalog_markdown(catalog), end="")
    elif catalog is not None:
        print(catalog_markdown(catalog), end="")
    return 0


def _cluster_catalog(materials, names, stride: int, args: argparse.Namespace):
    """The catalog run as one task per material on --workers / --scheduler."""
    from studies.cluster.bench import run_catalog_bench_distributed

    with options.cluster(args) as client:
        return run_catalog_bench_distributed(materials, names, client=client, stride=stride)
