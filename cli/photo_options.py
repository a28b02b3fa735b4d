"""Options of the commands that read photographs (`fit-images`, `fit-svbrdf`): the exposure,
or a white reference to calibrate it, and the clip level."""

from __future__ import annotations

import argparse

from . import options


def add_exposure_options(parser: argparse.ArgumentParser) -> None:
    """--exposure K | --white-reference IMAGE[@SCENE], --white-albedo, --saturation."""
    exposure = parser.add_mutually_exclusive_group()
    exposure.add_argument("--exposure", type=options.finite("--exposure", 1e-30), default=None,
                          metavar="K", help="pixel = K * radiance (default 1)")  # fmt: skip
    exposure.add_argument("--white-reference", default=None, metavar="IMAGE[@SCENE]",
                          help="image of a white diffuse sphere in the same set-up")  # fmt: skip
    parser.add_argument("--white-albedo", type=options.finite("--white-albedo", 1e-6, 1.0),
                        default=0.99, help="albedo of the white reference (default 0.99)")  # fmt: skip
    parser.add_argument("--saturation", type=options.finite("--saturation", 1e-30), default=None,
                        help="clip level in linear units (default: 1.0 for PNG/JPEG, a "
                        "clipped plateau for EXR)")  # fmt: skip
