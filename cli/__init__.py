"""The `brdf-fit` command line: one module per subcommand (`cli.cmd_<name>`), the shared
options in `cli.options`, the entry point `cli.main.main`."""

from .main import COMMANDS, main

__all__ = ["COMMANDS", "main"]
