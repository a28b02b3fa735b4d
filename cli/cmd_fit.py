"""`brdf-fit fit`: fit analytic models to reflectance data and write parameter tables."""

from __future__ import annotations

import argparse
import operator

from brdf.errors import InvalidParameterError

from . import options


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
    parser.add_argument("--models", default=None, help=options.models_help())
    parser.add_argument("--out-dir", required=True, help="folder for the three tables")
    options.add_data_options(parser)
    options.add_seed(parser)
    options.add_fit_options(parser, grazing_default="80; 90 with --scene")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    scene = parser.add_argument_group("scene-aware fitting")
    scene.add_argument("--scene", default=None,
                       help="fit for a scene: built-in name, Mitsuba .xml or usage .npz")  # fmt: skip
    scene.add_argument("--select", action="store_true",
                       help="with --scene: pick the cheapest model meeting --tolerance")  # fmt: skip
    scene.add_argument("--tolerance", default="0.1",
                       help="in-scene relative L2 (default 0.1) or PSNR (e.g. 35dB)")  # fmt: skip
    scene.add_argument("--channels", default="rgb", help="rgb, or auto (say if grey suffices)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import DEFAULT_MODELS, check_output_dir, parse_model_list
    from scenes.catalog import CATALOG
    from scenes.specs import check_data_spec, check_scene

    specs = list(args.data)
    if args.catalog:
        specs += [name for name in CATALOG if name not in specs]
    if not specs:
        raise InvalidParameterError("no DATA given (name files or materials, or use --catalog)")
    if args.select and not args.scene:
        raise InvalidParameterError("--select needs --scene")
    if args.scene:
        check_scene(args.scene, usage=True)
    for spec in specs:  # every name and file checked before the first fit
        check_data_spec(spec)
    models = parse_model_list(args.models or ",".join(DEFAULT_MODELS))
    check_output_dir(args.out_dir)
    if args.scene:
        from studies.scene_fit import SCENE_GRAZING_CUTOFF_DEG

        fit_options = options.fit_options(args, grazing_default=SCENE_GRAZING_CUTOFF_DEG)
    else:
        fit_options = options.fit_options(args)
    if args.select:
        from studies.selection import parse_tolerance

        parse_tolerance(args.tolerance)  # checked before any work
    from fitting import enable_compilation_cache, params_markdown, write_tables

    enable_compilation_cache()
    datasets = _datasets(specs, args)
    if args.scene:
        results = _fit_for_scene(datasets, models, fit_options, args)
    else:
        results = _fit_all(datasets, models, fit_options, len(specs) * len(models), args.quiet)
    write_tables(results, args.out_dir)
    if not args.quiet:
        print(params_markdown(results), end="")
    return 0


def _datasets(specs, args):
    """(name, data, reference) per spec, each resolved once, one at a time: a scene fit
    takes samples (and the reference, for --select), a plain fit a whole MERL table as it
    is (`scenes.load_data`: no array of its cells' directions is formed)."""
    from scenes.sources import load_data
    from studies.scene_fit import load_with_reference

    loading = dict(bin_position=args.bin_position, stride=args.stride, seed=args.seed)
    for spec in specs:
        if args.scene:
            yield load_with_reference(spec, with_reference=bool(args.select), **loading)
        else:
            yield (*load_data(spec, **loading), None)


def _fit_all(datasets, models, fit_options, total: int, quiet: bool) -> list:
    from fitting import fit_many

    bar = options.progress_bar(total, quiet=quiet, unit="fit")

    def progress(result) -> None:
        if bar is not None:
            bar.set_postfix_str(f"{result.material} / {result.model}", refresh=False)
            bar.update(1)

    try:
        # (name, data) of each; map holds no data set while the next one is loaded
        pairs = map(operator.itemgetter(0, 1), datasets)
        return fit_many(pairs, models, fit_options, progress=progress)
    finally:
        if bar is not None:
            bar.close()


def _fit_for_scene(datasets, models, fit_options, args) -> list:
    """Scene-aware fits: the scene's usage is traced once, its weights computed once per data
    set and shared by every model (and by every candidate of --select)."""
    from scenes import load_usage
    from studies.scene_fit import fit_for_scene, scene_data
    from studies.selection import select_model

    usage = load_usage(args.scene)
    results = []
    for name, samples, reference in datasets:
        data = scene_data(name, samples, usage)
        if not args.select:
            results += [fit_for_scene(m, data, fit_options) for m in models]
            continue
        if reference is None:
            raise InvalidParameterError(
                f"{name}: --select renders the reference, so it needs a catalog material or a "
                "MERL .binary file (scattered .npz samples cannot be rendered)"
            )
        selection = select_model(
            data, reference, args.tolerance, fit_options, models=models,
            channels=args.channels, scene=args.scene,
        )  # fmt: skip
        if not args.quiet:
            print("\n".join(selection.lines()))
        results.append(selection.final_fit)
    return results
