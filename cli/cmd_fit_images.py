"""`brdf-fit fit-images`: fit models to photographs of a sample in known scenes."""

from __future__ import annotations

import argparse

from brdf.errors import InvalidParameterError

from . import options
from .photo_options import add_exposure_options

DESCRIPTION = """\
Fit each model to photographs of one object in known scenes; write DIR/params.json, .csv
and .md (recording the images, scenes, method and exposure) and DIR/mask.png (per pixel:
white used, black background, yellow silhouette, blue shadow, red saturated, magenta
several lights), and print the pixels used and dropped per reason.

Each IMAGE is a linear-RGB OpenEXR file or an sRGB PNG/JPEG (decoded with the standard sRGB
transfer function), taken with the scene's camera: a built-in scene (any image size) or a
Mitsuba .xml file (the image must have the file's film size). IMAGE@SCENE gives an image its
own scene; all images are fitted jointly.

--method samples (default, fast) turns every pixel that sees the object fully, is not
saturated, not in shadow and is lit by exactly ONE point, spot or directional light into a
reflectance sample and fits them with the engine: photograph one light per image (as in
Marschner et al. 1999) and fit several images under different lights together. Scenes with
area or environment lights need --method render: differentiable rendering with Mitsuba
(prb, Adam on the image error) of the model's plugin on the object.

Exposure (pixel = K * radiance): --exposure K, default 1 (the images are radiance), or
--white-reference IMAGE[@SCENE], a photograph of a white diffuse sphere (--white-albedo,
default 0.99) taken with the same set-up, from which K is measured and reported.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "fit-images",
        help="fit models to photographs of a sample in known scenes",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("images", nargs="+", metavar="IMAGE",
                        help="EXR (linear) or PNG/JPEG (sRGB) image, or IMAGE@SCENE")  # fmt: skip
    parser.add_argument("--scene", default=None,
                        help="scene of images without @SCENE: built-in name or Mitsuba .xml")  # fmt: skip
    parser.add_argument("--object", default=None, dest="object_id",
                        help="id of the object to fit when the scene has several shapes")  # fmt: skip
    parser.add_argument("--models", default=None, help=options.models_help())
    parser.add_argument("--out-dir", required=True, help="folder for the tables and mask.png")
    parser.add_argument("--material", default="photographed",
                        help="material name in the tables (default photographed); name it "
                        "as `brdf-fit render --reference` does to compare")  # fmt: skip
    parser.add_argument("--method", choices=("samples", "render"), default="samples",
                        help="samples (one light per image; default) or render")  # fmt: skip
    add_exposure_options(parser)
    parser.add_argument("--steps", type=options.count("--steps", 1, 100000), default=150,
                        help="render method: Adam steps (default 150)")  # fmt: skip
    parser.add_argument("--spp", type=options.spp, default=16,
                        help="render method: samples per pixel per step (default 16)")  # fmt: skip
    options.add_seed(parser)
    options.add_fit_options(parser, grazing_default="90")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    parser.set_defaults(func=run)


def _pairs(images, scene) -> list[tuple[str, str]]:
    pairs = []
    for item in images:
        image, at, own = item.rpartition("@") if "@" in item else (item, "", "")
        if at and not (image and own):
            raise InvalidParameterError(f"{item!r}: expected IMAGE@SCENE")
        chosen = own or scene
        if not chosen:
            raise InvalidParameterError(f"{item}: no scene (give --scene S or IMAGE@SCENE)")
        pairs.append((image, chosen))
    return pairs


def run(args: argparse.Namespace) -> int:
    from brdf import DEFAULT_MODELS, check_name, parse_model_list
    from scenes.specs import check_scene

    models = parse_model_list(args.models or ",".join(DEFAULT_MODELS))
    material = check_name(args.material, "--material", error=InvalidParameterError)
    pairs = _pairs(args.images, args.scene)
    white = None
    if args.white_reference:
        white = _pairs([args.white_reference], args.scene or pairs[0][1])[0]
    for _, scene in [*pairs, *([white] if white else [])]:
        check_scene(scene)
    from scenes.photo.headers import check_image_file

    for image, _ in [*pairs, *([white] if white else [])]:
        check_image_file(image)  # what the header declares, before anything is decoded
    from brdf.outputs import prepare_output_dir, write_image_png  # after the cheap checks
    from fitting import enable_compilation_cache, params_markdown, write_tables
    from scenes.photo.diff_render import RenderFitSettings
    from studies.image_fit import IMAGE_GRAZING_CUTOFF_DEG, ImageFitSettings, fit_images

    fit_options = options.fit_options(args, grazing_default=IMAGE_GRAZING_CUTOFF_DEG)
    render = RenderFitSettings(steps=args.steps, spp=args.spp, seed=args.seed,
                               progress=False if args.quiet else None)  # fmt: skip
    settings = ImageFitSettings(args.object_id, args.saturation, render=render)
    enable_compilation_cache()
    outcome = fit_images(
        pairs, models, fit_options, method=args.method, exposure=args.exposure,
        white_reference=white, white_albedo=args.white_albedo, settings=settings,
        material=material,
    )  # fmt: skip
    out_dir = prepare_output_dir(args.out_dir)
    write_image_png(out_dir / "mask.png", outcome.mask())
    write_tables(outcome.results, out_dir)
    print("\n".join(outcome.report_lines()))
    if not args.quiet:
        print(params_markdown(outcome.results), end="")
    return 0
