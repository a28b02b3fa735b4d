"""The process's C heap (glibc malloc): one arena for every thread, and its free pages handed
back to the system. Both are no-ops where the C library is not glibc.

glibc gives threads arenas of their own, and `malloc_trim` leaves the free memory at the top
of a thread's arena resident: a solver's temporary buffer, allocated on one of XLA's worker
threads (28 MB in Phong's full-grid search), then stays in the resident size of a run over
many tables, at whichever table it first lands there. With one arena it is handed back
like the rest.
"""

from __future__ import annotations

import ctypes
import functools

_M_ARENA_MAX = -8  # mallopt parameter (glibc malloc.h)


@functools.cache
def _glibc():
    try:
        libc = ctypes.CDLL(None)  # the C library the interpreter runs on
    except OSError:
        return None
    return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None


def use_one_arena() -> bool:
    """Let every thread allocate from glibc's main arena (`mallopt(M_ARENA_MAX, 1)`); it
    applies to threads that have not allocated yet, so call it before threads start (the
    CLI does, first). True where it was set."""
    libc = _glibc()
    return libc is not None and bool(libc.mallopt(_M_ARENA_MAX, 1))


def release_free_memory() -> None:
    """Hand the heap's free pages back to the system (glibc `malloc_trim`). Between data
    sets of `fitting.fit_many`: the arrays of a fit are freed, but glibc keeps their pages,
    and a run over many full tables would otherwise grow by 100-200 MB of free memory."""
    libc = _glibc()
    if libc is not None:
        libc.malloc_trim(0)
