"""`jnp` and `np`, imported on first use: the model modules name JAX and numpy at import time
without loading them.

Commands that only list models (`brdf-fit models`) therefore answer without importing
either; the first attribute access (a model's `eval` being traced, its parameters being
validated) imports `jax.numpy` or `numpy`.
"""

from __future__ import annotations

import importlib
from types import ModuleType


class _LazyModule:
    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attribute: str):
        module: ModuleType = importlib.import_module(self._name)
        return getattr(module, attribute)


jnp = _LazyModule("jax.numpy")
np = _LazyModule("numpy")
