"""`package_names`: a package's exported names imported from their modules on first use
(PEP 562), so that importing the package costs nothing until a name is used (`brdf` and
`scenes`: commands that do no numerics answer without numpy)."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping


def package_names(
    package: str, sources: Mapping[str, tuple[str, ...]]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The `__getattr__` and `__dir__` (PEP 562) of `package`, whose names `sources` gives per
    submodule: each is imported from its module on first use, then kept in the package."""
    module_of = {name: module for module, names in sources.items() for name in names}
    namespace = vars(sys.modules[package])

    def __getattr__(name: str):
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{module}", package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *module_of})

    return __getattr__, __dir__
