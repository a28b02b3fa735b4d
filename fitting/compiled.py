"""Compiled kernels: each solve, search or pass is one jitted function, compiled ahead of
time per (kind, problem, argument shapes, precision) and memoised in-process; the traced
function is kept across processes by `fitting.trace_cache` and the compiled one by JAX's
persistent compilation cache (`fitting.cache`). The compile time is reported apart."""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from . import trace_cache


def _signature(tree) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((leaf.shape, str(leaf.dtype)) for leaf in leaves)


def _lowered(kind: str, kernel, problem, a, b, signatures: tuple, x64: bool, directory):
    """The solver lowered for these argument shapes: deserialised from the traced-solver
    cache in `directory` (`fitting.trace_cache`; None: no cache) where it holds it, else
    traced (and stored there)."""
    fn = jax.jit(functools.partial(kernel, problem=problem))
    key = trace_cache.cache_key(kind, problem, signatures, x64) if directory else None
    if key is None:
        return fn.lower(a, b)
    exported = trace_cache.load(directory, key)
    if exported is None:
        exported = trace_cache.export(fn, a, b)
        if exported is None:
            return fn.lower(a, b)
        trace_cache.store(directory, key, exported)
    return jax.jit(exported.call).lower(a, b)


@functools.lru_cache(maxsize=64)
def _compiled(kind: str, kernel, problem, sig_a: tuple, sig_b: tuple, x64: bool, options: tuple):
    """Ahead-of-time compiled solver for these shapes (memoised); returns (fn, compile_s)."""

    def structs(sig):
        treedef, leaves = sig
        return jax.tree_util.tree_unflatten(
            treedef, [jax.ShapeDtypeStruct(s, jnp.dtype(d)) for s, d in leaves]
        )

    t0 = time.perf_counter()
    with jax.enable_x64(x64):
        lowered = _lowered(kind, kernel, problem, structs(sig_a), structs(sig_b), (sig_a, sig_b),
                           x64, trace_cache.traced_dir())  # fmt: skip
        compiled = lowered.compile(compiler_options=dict(options)) if options else lowered.compile()
    return compiled, time.perf_counter() - t0


LEGACY_EMITTERS = (("xla_cpu_use_fusion_emitters", False),)
"""XLA options of the column passes: XLA's CPU fusion emitters of before its MLIR ones, which
compile a pass's one large multi-output reduction in half the time into code twice as fast
(measured on the GGX models' passes over 32768 rows)."""
QUICK = (*LEGACY_EMITTERS, ("xla_backend_optimization_level", 0))
"""XLA options of kernels whose run time is negligible beside their compile time (a few
hundred numbers in, a fraction of a millisecond to run): also LLVM's lowest optimisation
level, which halves their compilation."""


def run_compiled(kind: str, kernel, problem, a, b, x64: bool, options: tuple = ()):
    """(outputs as numpy, the compile time this call paid) of `kernel(a, b, problem=...)`,
    compiled ahead of time for these argument shapes (with XLA `options`, pairs such as
    `QUICK`) and memoised; `kind` names the kernel in the traced-solver cache."""
    key = (_signature(a), _signature(b))
    before = _compiled.cache_info().hits
    compiled, compile_s = _compiled(kind, kernel, problem, *key, x64, options)
    paid = compile_s if _compiled.cache_info().hits == before else 0.0
    with jax.enable_x64(x64):
        out = compiled(a, b)
    return jax.tree_util.tree_map(np.asarray, out), paid  # (jax.device_get: 0.15 ms more)
