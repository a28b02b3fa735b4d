"""`package_names`: the one way a package of this toolkit publishes its API.

A package's ``__init__.py`` names its public names once, per submodule, and takes its
``__getattr__``, ``__dir__`` and ``__all__`` from that one mapping::

    _SOURCES = {"catalog": ("CATALOG", "Material"), "images": ("read_exr", "write_exr")}
    __getattr__, __dir__, __all__ = package_names(__name__, _SOURCES)

Each name is imported from its module on first use (PEP 562), so that importing a package
costs nothing until a name is used: commands that do no numerics answer without numpy, JAX,
Mitsuba or matplotlib. A package made of subpackages (`scenes`) also publishes theirs:
``subpackages=("mitsuba",)`` adds every name of ``scenes.mitsuba.__all__``. This module
imports nothing of the toolkit (a leaf).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence


def package_names(
    package: str, sources: Mapping[str, Sequence[str]], *, subpackages: Sequence[str] = ()
) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """The PEP 562 ``__getattr__`` and ``__dir__`` of a package, and its ``__all__``.

    **Arguments:**

    - `package`: the package's ``__name__``.
    - `sources`: submodule (relative to `package`) -> the public names it defines.
    - `subpackages`: subpackages (relative to `package`) whose whole ``__all__`` the package
      publishes too; they are imported now (their own names load on first use).

    **Returns:**

    ``(__getattr__, __dir__, __all__)``: a name is imported from its module on first use,
    then kept in the package; ``__all__`` is every name, sorted. A name given twice is a
    `ValueError`.
    """
    module_of: dict[str, str] = {}
    rooms = {room: importlib.import_module(f".{room}", package).__all__ for room in subpackages}
    for module, names in (*sources.items(), *rooms.items()):
        for name in names:
            if module_of.setdefault(name, module) != module:
                raise ValueError(
                    f"{package}: {name!r} is published by {module_of[name]!r} and {module!r}"
                )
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

    return __getattr__, __dir__, sorted(module_of)
