"""The traced-solver cache: a stored solver gives the traced one's result bit for bit; a
broken file, a user's own model and a missing cache all fall back to tracing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from brdf import MODELS
from brdf.samples import Samples
from fitting import compiled, fit, trace_cache
from fitting.problem import Problem


@pytest.fixture
def traced(tmp_path, monkeypatch):
    """Solvers traced afresh, with the traced-solver cache in tmp_path."""
    monkeypatch.setattr(trace_cache, "traced_dir", lambda: tmp_path)
    compiled._compiled.cache_clear()
    yield tmp_path
    compiled._compiled.cache_clear()


def _samples(n=3000):
    """Blinn-Phong samples at random pairs (values from the model in float32)."""
    import jax.numpy as jnp

    rng = np.random.default_rng(5)
    wi, wo = (np.abs(rng.normal(size=(n, 3))) for _ in range(2))
    wi, wo = (v / np.linalg.norm(v, axis=1, keepdims=True) for v in (wi, wo))
    params = {"kd": jnp.asarray([0.5, 0.3, 0.2]), "ks": jnp.asarray([0.2, 0.3, 0.4]),
              "exponent": jnp.asarray(120.0)}  # fmt: skip
    values = np.asarray(MODELS["blinn-phong"].eval(params, jnp.asarray(wi), jnp.asarray(wo)))
    return Samples(wi, wo, values, np.full(n, 1.0 / n), {"material": "scattered"})


def _fit(name="blinn-phong"):
    result = fit(name, _samples())
    return result.loss, {k: np.asarray(v).tolist() for k, v in result.params.items()}


def test_stored_solver_gives_the_traced_fit_and_a_broken_file_is_replaced(traced, monkeypatch):
    monkeypatch.setattr(trace_cache, "traced_dir", lambda: None)
    uncached = _fit()
    monkeypatch.setattr(trace_cache, "traced_dir", lambda: traced)
    compiled._compiled.cache_clear()
    assert _fit() == uncached
    stored = sorted(traced.glob("*.jaxexport"))
    assert stored

    def no_tracing(*args, **kwargs):
        raise AssertionError("traced although the solver was stored")

    with monkeypatch.context() as patch:
        patch.setattr(trace_cache, "export", no_tracing)
        compiled._compiled.cache_clear()
        assert _fit() == uncached
    for path in stored:
        path.write_bytes(path.read_bytes()[:100])
    compiled._compiled.cache_clear()
    assert _fit() == uncached
    assert all(trace_cache.load(traced, p.name) is not None for p in stored)


def test_own_model_is_not_cached(traced):
    own = dataclasses.replace(MODELS["blinn-phong"], formula="a user's copy")
    problem = Problem(own, "ngan", solve_config(), 10, True)
    assert trace_cache.cache_key("newton", problem, (), False) is None
    registered = dataclasses.replace(problem, model=MODELS["blinn-phong"])
    key = trace_cache.cache_key("newton", registered, (), False)
    assert key and key != trace_cache.cache_key("newton", registered, (), True)


def solve_config():
    from fitting.solvers import SolverConfig

    return SolverConfig()


def test_a_solver_with_lineax_qr_is_exported():
    """Levenberg-Marquardt's QR solve lowers to LAPACK ormqr, which jax.export does not list
    as stable; the cache allows it (its key holds the jaxlib version)."""
    import jax
    import jax.numpy as jnp
    import lineax as lx

    def solve_qr(a, b):
        return lx.linear_solve(lx.MatrixLinearOperator(a), b, solver=lx.QR(), throw=False).value

    a = jax.ShapeDtypeStruct((6, 3), jnp.float32)
    b = jax.ShapeDtypeStruct((6,), jnp.float32)
    exported = trace_cache.export(jax.jit(solve_qr), a, b)
    assert exported is not None
    assert "ormqr" in exported.mlir_module()
    matrix = np.arange(18.0, dtype=np.float32).reshape(6, 3) ** 0.5
    rhs = np.linspace(0.0, 1.0, 6, dtype=np.float32)
    np.testing.assert_allclose(exported.call(matrix, rhs), solve_qr(matrix, rhs), rtol=1e-6)
