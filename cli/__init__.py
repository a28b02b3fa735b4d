"""The `brdf-fit` command line: one module per subcommand (`cli.cmd_<name>`), the shared
options in `cli.options`, the entry point `cli.app.main`."""

from __future__ import annotations

from brdf.lazy_names import package_names

_SOURCES: dict[str, tuple[str, ...]] = {"app": ("COMMANDS", "main")}

__getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)
