"""`jnp` and `np`, imported on first use: the model modules name JAX and numpy at import time
without loading them; and `package_names`, the same for a package's exported names.

Commands that only list models (`brdf-fit models`) therefore answer without importing
either; the first attribute access (a model's `eval` being traced, its parameters being
validated) imports `jax.numpy` or `numpy`.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from types import ModuleType


class _LazyModule:
    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attribute: str):
        module: ModuleType = importlib.import_module(self._name)
        return getattr(module, attribute)


jnp = _LazyModule("jax.numpy")
np = _LazyModule("numpy")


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
