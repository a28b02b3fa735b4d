"""The exact Newton search of `fitting.newton`: the power lobes' moment pass and its model."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS
from brdf.samples import Samples
from fitting import FitOptions, newton, problem
from fitting.engine import _stages
from fitting.prepare import fit_rows, solver_arrays
from fitting.separable import SEPARABLE_FORMS
from fitting.solve import losses
from fitting.transforms import model_transforms

TRUTH = {
    "phong": {"kd": (0.5, 0.3, 0.2), "ks": (0.2, 0.3, 0.4), "exponent": 80.0},
    "blinn-phong": {"kd": (0.5, 0.3, 0.2), "ks": (0.2, 0.3, 0.4), "exponent": 300.0},
}


def _samples(name: str, n: int = 3000) -> Samples:
    """Samples of `name`'s truth with 2 % noise: half uniform pairs, half near the mirror."""
    rng = np.random.default_rng(0)

    def unit_up(v):
        v[:, 2] = np.abs(v[:, 2])
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    wi, wo = unit_up(rng.normal(size=(n, 3))), unit_up(rng.normal(size=(n, 3)))
    k = n // 2
    wo[:k] = unit_up(wi[:k] * np.array([-1.0, -1.0, 1.0]) + 0.08 * rng.normal(size=(k, 3)))
    params = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in TRUTH[name].items()}
    values = np.asarray(MODELS[name].eval(params, jnp.asarray(wi), jnp.asarray(wo)))
    values = values * (1.0 + 0.02 * rng.standard_normal(values.shape))
    return Samples(wi, wo, values, np.full(n, 1.0 / n), {"material": name})


def _problem_and_data(name: str, values_only: bool = False):
    """The variable-projection problem and its solver arrays (float64) for scattered samples
    of `name`'s truth; `values_only`: the data keep the values y instead of ya = a y."""
    options = FitOptions()
    stage = _stages(MODELS[name], options)[0]
    rows = fit_rows(_samples(name), None, options.grazing_cutoff_deg, name)
    data = solver_arrays(stage, rows, np.float64, compress=False)
    if values_only:
        s2 = data["s2"]
        y = np.where(s2 > 0, data["ya"] / np.where(s2 > 0, s2, 1.0), 0.0)
        data = {**{k: v for k, v in data.items() if k != "ya"}, "y": y}
    return stage, jax.tree_util.tree_map(jnp.asarray, data)


def _solver(stage):
    solve = jax.jit(functools.partial(newton.newton_solve, problem=stage))
    return lambda u, data: solve({"exponent": jnp.asarray(u)}, data)


def _generic(monkeypatch, name: str) -> None:
    """Make `name`'s form a plain one (no power lobe), as every other form is."""
    forms = dict(SEPARABLE_FORMS)
    forms[name] = dataclasses.replace(forms[name], power_scale=None)
    monkeypatch.setattr(problem, "SEPARABLE_FORMS", forms)


@pytest.mark.parametrize(("name", "values_only"), [("phong", True), ("blinn-phong", False)])
def test_power_lobe_derivatives_equal_the_generic_ones(monkeypatch, name, values_only):
    """From a pass (fresh) and from the model of a pass 0.5 % away in the exponent."""
    with jax.enable_x64(True):
        stage, data = _problem_and_data(name, values_only)
        power = jax.jit(newton._loss_derivatives(stage, data)[0])
        _generic(monkeypatch, name)
        generic = jax.jit(newton._loss_derivatives(stage, data)[0])
        transform = model_transforms(stage.model)["exponent"]
        for n in (3.0, 40.0, 900.0):
            point = jnp.asarray([transform.to_unconstrained(n)])
            near = jnp.asarray([transform.to_unconstrained(1.005 * n)])
            expected = generic(point, None, True)
            fresh = power(point, None, True)
            model = power(point, power(near, None, True)[3], False)
            assert float(fresh[4]) == 0.0
            if expected[2][0, 0] > 0:  # the Newton step's error: a few 1e-15 to 1e-11
                assert 0.0 < float(model[4]) < 1e-9
            else:  # no minimum near: the model's step is never trusted
                assert float(model[4]) == np.inf
            assert float(model[3][1]) == pytest.approx(1.005 * n)  # no pass: the near one's
            # The model's error is O(d^5) in the sums: O(d^4) in the gradient, O(d^3) in the
            # Hessian (d: the exponent's change since the pass).
            for ours, rtols in ((fresh, (1e-12,) * 3), (model, (1e-10, 1e-8, 1e-4))):
                for a, b, rtol in zip(ours[:3], expected[:3], rtols, strict=True):
                    np.testing.assert_allclose(a, b, rtol=rtol, atol=1e-15)


def test_power_lobe_search_reports_the_exact_loss_of_its_minimum(monkeypatch):
    """From near and far starts: the minimum the generic search finds, and the loss
    summed from the residual there (the model is trusted only close to a pass)."""
    with jax.enable_x64(True):
        stage, data = _problem_and_data("phong")
        solve = _solver(stage)
        ours = [solve(u, data) for u in (-1.2, -0.45, 0.0, 0.9)]
        _generic(monkeypatch, "phong")
        theirs = _solver(stage)(-0.45, data)
        exact = losses(stage, {"exponent": ours[0]["params"]["exponent"]}, data)[1]
    for out in ours:
        np.testing.assert_allclose(out["u"]["exponent"], theirs["u"]["exponent"], rtol=1e-7)
        np.testing.assert_allclose(out["loss"], theirs["loss"], rtol=1e-10)
        for k in ("kd", "ks"):
            np.testing.assert_allclose(out["params"][k], theirs["params"][k], rtol=1e-7)
    np.testing.assert_allclose(ours[0]["loss"], exact, rtol=1e-10)
    np.testing.assert_allclose(ours[0]["params"]["exponent"], TRUTH["phong"]["exponent"], rtol=0.05)
