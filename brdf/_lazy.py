"""`jnp`, imported on first use: the model modules name JAX at import time without loading it.

Commands that only list models (`brdf-fit models`) therefore answer without importing JAX;
the first attribute access (a model's `eval` being traced) imports `jax.numpy`.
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
