"""`brdf-fit fit`: fit analytic models to reflectance data and write parameter tables."""

from __future__ import annotations

import argparse
import functools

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
                        help="MERL .binary file, samples .npz file, catalog material name, a "
                        "folder of .binary files, or a quoted pattern ('data/*.binary')")  # fmt: skip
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
    options.add_cluster_options(parser, fits=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import DEFAULT_MODELS, check_output_dir, parse_model_list
    from scenes.catalog import CATALOG
    from scenes.specs import check_data_spec, check_scene
    from studies.cluster.fits import data_specs

    specs = data_specs(args.data)
    if args.catalog:
        specs += [name for name in CATALOG if name not in specs]
    if not specs:
        raise InvalidParameterError("no DATA given (name files or materials, or use --catalog)")
    if args.select and not args.scene:
        raise InvalidParameterError("--select needs --scene")
    on_cluster = args.workers is not None or args.scheduler is not None
    if args.scene and on_cluster:
        raise InvalidParameterError(
            "--scene fits run in this process (no --workers or --scheduler)"
        )
    if args.send_data and not on_cluster:
        raise InvalidParameterError("--send-data needs --workers or --scheduler")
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
    from fitting import params_markdown, write_tables

    if not on_cluster:  # this process fits (on a cluster, the workers turn on their caches)
        from studies.cluster.tasks import use_caches

        use_caches(args.cache_dir)
    if args.scene:
        results = _fit_for_scene(_datasets(specs, args), models, fit_options, args)
    else:
        results = _fit_all(specs, models, fit_options, args)
    write_tables(results, args.out_dir)  # once every fit has ended
    if not args.quiet:
        print(params_markdown(results), end="")
    return 0


def _datasets(specs, args):
    """(name, samples, reference) per spec of a scene fit, each resolved once, one at a time
    (the reference only for --select)."""
    from studies.scene_fit import load_with_reference

    for spec in specs:
        yield load_with_reference(spec, with_reference=bool(args.select), **_loading(args))


def _loading(args) -> dict:
    return dict(bin_position=args.bin_position, stride=args.stride, seed=args.seed)


def _fit_all(specs, models, fit_options, args) -> list:
    """Every model fitted to every data set: here, one data set after another, or as one
    task per data set on --workers / --scheduler (the same records, in the same order)."""
    from studies.cluster.fits import Loading, fit_many_distributed

    bar = options.progress_bar(len(specs) * len(models), quiet=args.quiet, unit="fit")

    def progress(result) -> None:
        if bar is not None:
            bar.set_postfix_str(f"{result.material} / {result.model}", refresh=False)
            bar.update(1)

    datasets = specs
    if args.send_data:  # read here, one at a time, as the tasks take them
        from scenes.sources import load_data

        datasets = map(functools.partial(load_data, **_loading(args)), specs)
    try:
        with options.cluster(args) as client:
            return fit_many_distributed(
                datasets, models, fit_options, client=client, loading=Loading(**_loading(args)),
                cache_dir=args.cache_dir, progress=progress,
            )  # fmt: skip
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
