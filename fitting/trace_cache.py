"""Traced solvers kept across processes, beside JAX's persistent compilation cache.

The compilation cache (`fitting.cache`) lets a later process skip XLA compilation, but every
process still traces and lowers each solver, which takes seconds for the Newton search (its
Hessian is traced through the model). This cache stores the lowered solver
(`jax.export`, serialised StableHLO) under a key made of the solve kind, the problem, the
argument shapes, the precision, the versions of the numerical packages and the source of
`brdf` and `fitting`; a later process deserialises it instead of tracing. Used only where the
compilation cache is on (its directory's sibling ``traced/``) and only for registry models
(a user's own model may share a registered name). Only an optimisation: a file that cannot
be read, written or deserialised is ignored and the solver is traced as usual.
"""

from __future__ import annotations

import functools
import hashlib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

KEYED_PACKAGES = ("jax", "jaxlib", "optimistix", "equinox", "lineax")
TRACED_DIR_NAME = "traced"


def traced_dir() -> Path | None:
    """The cache directory, or None when JAX's persistent compilation cache is off."""
    import jax

    compilation_dir = jax.config.jax_compilation_cache_dir
    return Path(compilation_dir).parent / TRACED_DIR_NAME if compilation_dir else None


@functools.cache
def _code_digest() -> str:
    """Digest of the package versions and of every source file of `brdf` and `fitting` (the
    code a solver is traced from)."""
    import brdf

    digest = hashlib.sha256()
    for name in KEYED_PACKAGES:
        try:
            digest.update(f"{name}={version(name)};".encode())
        except PackageNotFoundError:
            digest.update(f"{name}=none;".encode())
    for package in (Path(brdf.__file__).parent, Path(__file__).parent):
        for path in sorted(package.glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def cache_key(kind: str, problem, signatures: tuple, x64: bool) -> str | None:
    """File name of a solver, or None when it must not be cached (a model not in the registry)."""
    from brdf.registry import MODELS

    if MODELS.get(problem.model.name) is not problem.model:
        return None
    fields = (
        kind, problem.model.name, problem.metric, repr(problem.solver), problem.max_steps,
        problem.projection, problem.fixed, repr(signatures), x64, _code_digest(),
    )  # fmt: skip
    return hashlib.sha256(repr(fields).encode()).hexdigest()[:40] + ".jaxexport"


@functools.cache
def _register_results() -> None:
    """Let `jax.export` serialise optimistix's RESULTS items (an equinox enumeration, the
    solvers' status output); other enumerations stay unserialisable (not cached)."""
    import jax
    import optimistix as optx
    from jax import export

    item_type, results_aux = jax.tree_util.tree_structure(optx.RESULTS.successful).node_data()

    def serialize_aux(aux) -> bytes:
        if aux != results_aux:
            raise TypeError("only optimistix.RESULTS items are serialised")
        return b""

    export.register_pytree_node_serialization(
        item_type, serialized_name="optimistix.RESULTS", serialize_auxdata=serialize_aux,
        deserialize_auxdata=lambda _: results_aux,
    )  # fmt: skip


LAPACK_WITHOUT_GUARANTEE = ("lapack_sormqr_ffi", "lapack_dormqr_ffi")
"""CPU custom calls the solvers use (QR in Levenberg-Marquardt's linear solve) that
`jax.export` does not list as stable across jaxlib versions; safe here, the key holds the
jaxlib version."""


def export(fn, a, b):
    """`jax.export.export(fn)(a, b)`, or None when the solver cannot be exported."""
    from jax import export as jax_export

    checks = [jax_export.DisabledSafetyCheck.custom_call(t) for t in LAPACK_WITHOUT_GUARANTEE]
    try:
        return jax_export.export(fn, disabled_checks=checks)(a, b)
    except Exception:  # an unexportable solver is traced every time, as without this cache
        return None


def load(directory: Path, key: str):
    """The deserialised `jax.export.Exported` stored under `key`, or None."""
    from jax import export

    _register_results()
    try:
        return export.deserialize(bytearray((directory / key).read_bytes()))
    except Exception:  # a missing, truncated or foreign file: trace instead
        return None


def store(directory: Path, key: str, exported) -> None:
    """Write `exported` under `key` atomically; a failure leaves the cache as it was."""
    from brdf.outputs import atomic_output

    _register_results()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with atomic_output(directory / key) as tmp:
            tmp.write_bytes(bytes(exported.serialize()))
    except Exception:  # an unwritable directory or an unserialisable solver: trace next time
        pass
