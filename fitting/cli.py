"""`brdf-fit`: a thin shell over the library.

Each subcommand lives in a module `fitting/_cmd_<name>.py` that defines
``register(subparsers)``; the parser it adds sets ``func`` to a callable taking the parsed
arguments and returning an exit code. Library errors (`BRDFError`) become one line on
stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from importlib.metadata import version

from brdf.errors import BRDFError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="brdf-fit",
        description="Fit analytic BRDFs (Lambert, Phong, Blinn-Phong, Torrance-Sparrow) to "
        "measured-style reflectance and render the fits with Mitsuba 3.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version('brdf-fit')}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    package = importlib.import_module("fitting")
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        if info.name.startswith("_cmd_"):
            importlib.import_module(f"fitting.{info.name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BRDFError as exc:
        print(f"brdf-fit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"brdf-fit {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
