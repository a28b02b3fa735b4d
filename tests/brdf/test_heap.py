"""`brdf.heap`: every thread allocates from one glibc arena once `use_one_arena` is called (as
the CLI does, first), so `release_free_memory` can hand back what worker threads freed."""

from __future__ import annotations

import importlib
import subprocess
import sys

from cli import main

ARENAS = """
import ctypes, sys, tempfile, threading
import numpy as np
from brdf import heap
if sys.argv[1] == "one":
    assert heap.use_one_arena()
held = []
worker = threading.Thread(target=lambda: held.append(np.ones(1 << 16)))
worker.start()
worker.join()
heap.release_free_memory()
libc = ctypes.CDLL(None)
libc.fopen.restype = ctypes.c_void_p
libc.fclose.argtypes = [ctypes.c_void_p]
libc.malloc_info.argtypes = [ctypes.c_int, ctypes.c_void_p]
with tempfile.NamedTemporaryFile("r") as report:
    stream = libc.fopen(report.name.encode(), b"w")
    libc.malloc_info(0, stream)
    libc.fclose(stream)
    print(report.read().count("<heap nr="))
"""


def _arenas(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", ARENAS, mode], capture_output=True, text=True,
                         check=True)  # fmt: skip
    return int(out.stdout)


def test_one_arena_serves_every_thread():
    assert _arenas("many") >= 2  # glibc's default: the worker thread got an arena of its own
    assert _arenas("one") == 1


def test_the_cli_asks_for_one_arena_before_any_command(monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(
        importlib.import_module("cli.app"), "use_one_arena", lambda: calls.append(True) or True
    )
    assert main(["models"]) == 0
    assert calls == [True]
    assert "lambert" in capsys.readouterr().out
