"""`brdf-fit tradeoff`: sweep data density, precision, solver, iteration cap and render spp."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from fitting import METRICS

from . import options

DEFAULT_MATERIAL = "gold-metallic-paint"
DEFAULT_MODEL = "torrance-sparrow"
DEFAULT_SCENE = "three-lights"


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(float(t)) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "tradeoff",
        help="measure fit time against fit and render error over a sweep of settings",
        description="Fit one material under one-at-a-time variations of data density, "
        "precision, solver, iteration cap and render spp; write tradeoff.csv, tradeoff.md "
        "and tradeoff.png (Pareto plot) into --out-dir.",
    )
    parser.add_argument("--material", default=DEFAULT_MATERIAL,
                        help=f"catalog material or MERL .binary (default {DEFAULT_MATERIAL})")  # fmt: skip
    parser.add_argument("--model", default=DEFAULT_MODEL, help=f"default {DEFAULT_MODEL}")
    parser.add_argument("--metric", default="ngan", help=f"one of {', '.join(METRICS)}")
    parser.add_argument("--scene", default=DEFAULT_SCENE, help=f"default {DEFAULT_SCENE}")
    parser.add_argument("--out-dir", required=True, help="folder for the outputs")
    parser.add_argument("--quick", action="store_true", help="a tiny sweep, for tests")
    parser.add_argument("--strides", type=_ints, help="grid strides (default 1,2,4,8)")
    parser.add_argument("--scattered", type=_ints,
                        help="scattered sample counts (default 1e3,1e4,1e5,1e6)")  # fmt: skip
    parser.add_argument("--max-steps", type=_ints, help="iteration caps (default 1,2,4,8,16,256)")
    parser.add_argument(
        "--spp", type=_ints, help="fitted-render spp (default 4,16,64,256; base 64)"
    )
    parser.add_argument("--base-stride", type=options.stride,
                        help="grid stride of the base fit (default 2)")  # fmt: skip
    options.add_seed(parser)
    parser.add_argument("--cache-dir", metavar="DIR",
                        help="persistent compilation cache (default ~/.cache/brdf-fit/jax)")  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress, no table")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import get_model
    from fitting import enable_compilation_cache
    from studies.tradeoff import DEFAULT_SWEEP, QUICK_SWEEP, run_tradeoff
    from studies.tradeoff_outputs import tradeoff_markdown, write_tradeoff

    model = get_model(args.model).name
    sweep = QUICK_SWEEP if args.quick else DEFAULT_SWEEP
    overrides = {
        "strides": args.strides, "scattered": args.scattered, "max_steps": args.max_steps,
        "spp": args.spp, "base_stride": args.base_stride,
    }  # fmt: skip
    sweep = replace(sweep, **{k: v for k, v in overrides.items() if v is not None})
    enable_compilation_cache(args.cache_dir)

    def progress(point) -> None:
        if not args.quiet:
            print(f"  {point.sweep:9s} {point.label:18s} fit {point.fit_time_s:8.3f} s  "
                  f"full loss {point.full_loss:.4g}  PSNR {point.render_psnr:.2f} dB",
                  file=sys.stderr)  # fmt: skip

    points = run_tradeoff(
        args.material, model=model, sweep=sweep, metric=args.metric, scene=args.scene,
        seed=args.seed, progress=progress,
    )  # fmt: skip
    write_tradeoff(points, args.out_dir, title=f"{args.material}, {model}, {args.metric}")
    if not args.quiet:
        print(tradeoff_markdown(points), end="")
    return 0
