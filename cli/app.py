"""`brdf-fit`: a thin shell over the library.

Each subcommand is one module `cli/cmd_<name>.py` named in `COMMANDS` that defines
``register(subparsers)``; the parser it adds sets ``func`` to a callable taking the parsed
arguments and returning an exit code. Command modules import nothing heavy at import time, so
``--help``, listings and argument errors answer at once. Library errors (`BRDFError`) and
argument errors become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from brdf.errors import BRDFError
from brdf.heap import use_one_arena

COMMANDS = (
    "models",
    "materials",
    "scenes",
    "synth",
    "fit",
    "fit-images",
    "capture",
    "fit-svbrdf",
    "render",
    "export",
    "raster",
    "usage",
    "report",
    "bench",
    "tradeoff",
)
"""The subcommands, in the order `brdf-fit --help` lists them."""


class UsageError(Exception):
    """A command line that does not parse; `main` prints it as one line, exit code 2."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block) and exit code 2."""

    def error(self, message: str):
        raise UsageError(self.prog, message)


class VersionAction(argparse.Action):
    """--version: the installed package's version, looked up only when asked for (importing
    importlib.metadata costs every other command about 40 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show the version and exit"):  # fmt: skip
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from importlib.metadata import version

        print(f"{parser.prog} {version('brdf-fit')}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="brdf-fit",
        description="Fit analytic BRDFs (Lambert, Phong, Blinn-Phong, Torrance-Sparrow) to "
        "measured-style reflectance and render the fits with Mitsuba 3.",
    )
    parser.add_argument("--version", action=VersionAction)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"cli.cmd_{name.replace('-', '_')}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    use_one_arena()  # before any library starts a thread (see `brdf.heap`)
    parser = build_parser()
    command = "brdf-fit"
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        command = f"brdf-fit {args.command}"
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning(command)
            return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"{exc.prog}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except BRDFError as exc:
        print(f"{command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return 130


def _one_line_warning(command: str):
    """A `warnings.showwarning` that prints one line: "<command>: warning: <message>"."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"{command}: warning: {_one_line(message)}", file=sys.stderr)

    return show


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    sys.exit(main())
