"""The one place that loads Mitsuba and picks its variant.

Mitsuba is imported lazily, on the first call of `load_mitsuba()`; importing `brdf`,
`fitting` or `scenes` never loads it. Dr.Jit's LLVM backend needs libLLVM >= 16: an older
library aborts the process on the first kernel ("LLVM ERROR: Cannot select ... fmaximum"),
so the version is checked before any kernel runs, and a newer system library is preferred
when Dr.Jit's own search would pick an old one.
"""

from __future__ import annotations

import functools
import glob
import os
import re
import types

from brdf.errors import LLVMUnavailableError

VARIANT = "llvm_ad_rgb"
MIN_LLVM = 16
LLVM_FIX = (
    "install a newer LLVM with `apt-get install libllvm19` (Debian 12), "
    "or point DRJIT_LIBLLVM_PATH at a libLLVM.so of version >= 16"
)
_LIB_PATTERNS = ("/usr/lib/*-linux-gnu/libLLVM*.so*", "/usr/lib/llvm-*/lib/libLLVM*.so*")


def _newest_system_llvm() -> str | None:
    """Path of the newest libLLVM >= MIN_LLVM on the system, or None."""
    best: tuple[int, str] | None = None
    for pattern in _LIB_PATTERNS:
        for path in glob.glob(pattern):
            match = re.search(r"libLLVM(?:-|\.so\.)(\d+)", os.path.basename(path))
            if match and int(match.group(1)) >= MIN_LLVM:
                candidate = (int(match.group(1)), path)
                best = candidate if best is None or candidate > best else best
    return best[1] if best else None


@functools.cache
def load_mitsuba() -> types.ModuleType:
    """Import Mitsuba with the `llvm_ad_rgb` variant set, and return the module.

    Raises `LLVMUnavailableError` (naming the fix) when no usable libLLVM is present.
    """
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        found = _newest_system_llvm()
        if found:
            os.environ["DRJIT_LIBLLVM_PATH"] = found
    import drjit as dr

    version = dr.detail.llvm_version()
    if not dr.has_backend(dr.JitBackend.LLVM) or version[0] < MIN_LLVM:
        found = "none" if version[0] < 0 else ".".join(map(str, version))
        raise LLVMUnavailableError(
            f"Mitsuba's CPU variant needs libLLVM >= {MIN_LLVM} (found {found}): {LLVM_FIX}"
        )
    import mitsuba as mi

    mi.set_variant(VARIANT)
    return mi
