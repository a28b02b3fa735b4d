"""The linear step of the GGX models' variable projection: exact bounded least squares
(`fitting.box_qp`), its derivatives, and the jets and passes that feed it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from brdf import get_model
from fitting import box_qp, column_sums, jets
from fitting.column_forms import ALBEDOS, ALBEDOS_AND_COAT, ALBEDOS_AND_TINT, BASE_COLOR
from fitting.problem import Problem
from fitting.separable import SEPARABLE_FORMS
from fitting.solvers import SolverConfig
from fitting.transforms import model_transforms

LAYOUTS = [
    (ALBEDOS, False),
    (BASE_COLOR, True),
    (ALBEDOS_AND_COAT, False),
    (ALBEDOS_AND_TINT, False),
]


def _problem(layout, offset, rng, n=40, collinear=False):
    """Random columns (m, n) and targets (3, n); `collinear`: two nearly parallel columns."""
    m = layout.k + offset
    columns = rng.normal(size=(m, n)) * rng.uniform(0.1, 2.0, (m, 1))
    if collinear:
        columns[1] = 2.0 * columns[0] + 1e-3 * rng.normal(size=n)
    targets = rng.normal(size=(3, n)) + columns[:1]
    return columns, targets


def _reference(layout, offset, columns, targets) -> float:
    """The bounded optimum's loss by scipy's exact bounded-variable least squares, all
    channels in one problem (a grey coefficient shared by them); with constraint rows, by
    SLSQP per channel from several starts."""
    if layout.rows:
        from scipy.optimize import minimize

        c, d = layout.constraints()
        total = 0.0
        for channel in range(3):

            def f(x, t=targets[channel]):
                return float(np.sum((t - x @ columns) ** 2))

            best = min(
                (minimize(f, x0, method="SLSQP", constraints=[{"type": "ineq", "fun": lambda x: c @ x - d}],
                          options={"ftol": 1e-15, "maxiter": 2000})
                 for x0 in np.random.default_rng(channel).uniform(0, 1, (6, layout.k))),
                key=lambda r: r.fun,
            )  # fmt: skip
            total += best.fun
        return total
    k, n = layout.k, columns.shape[1]
    rows, lower, upper = [], [], []
    for j, colour in enumerate(layout.colour):
        for c in range(3) if colour else (None,):
            block = np.zeros((3, n))
            if c is None:
                block[:] = columns[j]
            else:
                block[c] = columns[j]
            rows.append(block.reshape(-1))
            lower.append(0.0)
            upper.append(layout.upper[j])
    target = (targets - (columns[k] if offset else 0.0)).reshape(-1)
    result = lsq_linear(np.stack(rows, 1), target, bounds=(lower, upper), method="bvls", tol=1e-14)
    return float(np.sum(result.fun**2))


@pytest.mark.parametrize("layout,offset", LAYOUTS)
def test_bounded_least_squares_is_exact_and_feasible(layout, offset):
    rng = np.random.default_rng(7)
    with jax.enable_x64(True):
        solve = jax.jit(lambda g, h: box_qp.profile(layout, box_qp.blocks(layout, g, h, offset)))
        for case in range(12):
            columns, targets = _problem(layout, offset, rng, collinear=case % 4 == 0)
            loss, y, t = solve(columns @ columns.T, targets @ columns.T)
            x = np.stack([np.asarray(c) for c in layout.coefficients(y, t)], 1)  # (3, k)
            assert np.all(x >= -1e-12) and np.all(x <= np.array(layout.upper) + 1e-12)
            if layout.rows:  # the cone's further constraints
                assert np.all(x @ np.array(layout.rows).T >= -1e-10)
            full = np.concatenate([x, np.ones((3, 1))], 1) if offset else x
            direct = float(np.sum((targets - full @ columns) ** 2))
            assert float(loss) + float(np.sum(targets**2)) == pytest.approx(direct, rel=1e-10)
            reference = _reference(layout, offset, columns, targets)
            assert direct <= reference * (1 + 1e-9) + 1e-12
            assert direct == pytest.approx(reference, rel=1e-6 if layout.rows else 1e-9)


@pytest.mark.parametrize("layout,offset", LAYOUTS)
def test_loss_derivatives_are_the_bounded_problems(layout, offset):
    """Gradient and Hessian in the sums (envelope theorem and implicit differentiation, the
    pattern held) against central differences of the exact loss."""
    rng = np.random.default_rng(3)
    with jax.enable_x64(True):
        columns, targets = _problem(layout, offset, rng)
        m = columns.shape[0]
        pairs, _ = column_sums.sum_layout(m)
        s0 = np.concatenate([[columns[j] @ columns[k] for j, k in pairs],
                             (targets @ columns.T).reshape(-1)])  # fmt: skip

        def blocks_of(s):
            gram, h = column_sums.unpack_sums(s, m)
            return box_qp.blocks(layout, gram, h, offset)

        exact = jax.jit(lambda s: box_qp.profile(layout, blocks_of(s))[0])
        derivatives = jax.jit(lambda s: box_qp.loss_derivatives(layout, blocks_of, s)[:3])
        value, gradient, hessian = derivatives(s0)
        step = 1e-5 * (1.0 + np.abs(s0))
        probes = np.concatenate([s0 + step[:, None] * np.eye(len(s0)),
                                 s0 - step[:, None] * np.eye(len(s0))])  # fmt: skip
        losses = np.array([float(exact(p)) for p in probes]).reshape(2, -1)
        np.testing.assert_allclose(gradient, (losses[0] - losses[1]) / (2 * step), rtol=1e-5,
                                   atol=1e-7)  # fmt: skip
        gradients = np.stack([np.asarray(derivatives(p)[1]) for p in probes]).reshape(
            2, len(s0), -1
        )
        hessian_numeric = (gradients[0] - gradients[1]) / (2 * step[:, None])
        np.testing.assert_allclose(hessian, hessian_numeric, rtol=1e-4, atol=1e-6)
        assert float(value) == pytest.approx(float(exact(s0)), rel=1e-12)


def test_jets_carry_the_exact_derivatives():
    """A jet expression of two variables equals JAX's own gradient and Hessian, and keeps no
    derivative that is identically zero."""
    rows = np.linspace(0.1, 2.0, 5)

    def f(u):
        a, b = jnp.sin(u[0]) + 2.0, u[1] ** 2 + 1.0
        return (a * rows + 3.0) / (b + rows) - a * a + 1.0 / jnp.sqrt(b * rows)

    def by_jets(u):
        def variable(i, fn):
            (value, d), (_, dd) = jax.jvp(lambda x: jax.jvp(fn, (x,), (1.0,)), (u[i],), (1.0,))
            return jets.variable(value, i, d, dd)

        a = variable(0, lambda x: jnp.sin(x) + 2.0)
        b = variable(1, lambda x: x**2 + 1.0)
        root = (b * rows).apply(jnp.sqrt, lambda x: 0.5 / jnp.sqrt(x), lambda x: -0.25 * x**-1.5)
        jet = (a * rows + 3.0) / (b + rows) - a * a + 1.0 / root
        assert set(a.d2) == {(0, 0)} and set((a * a).d1) == {0}
        return jet.value, jet.d1, jet.d2

    with jax.enable_x64(True):
        u = jnp.asarray([0.3, -0.7])
        value, d1, d2 = jax.jit(by_jets)(u)
        expected = jax.jit(lambda u: (f(u), jax.jacfwd(f)(u), jax.hessian(f)(u)))(u)
        np.testing.assert_allclose(value, expected[0], rtol=1e-13)
        for v in (0, 1):
            np.testing.assert_allclose(d1[v], expected[1][:, v], rtol=1e-12)
            for w in (v, 1):
                np.testing.assert_allclose(d2[v, w], expected[2][:, v, w], rtol=1e-12)


@pytest.mark.parametrize("name", ["ggx", "gltf-clearcoat", "ggx-two-lobe"])
def test_column_pass_derivatives_are_the_sums(name):
    """The fused pass's sums equal the sums computed directly from the columns, and their
    first and second derivatives in the searched shape (jets) the pass's own central
    differences."""
    rng = np.random.default_rng(11)
    model = get_model(name)
    problem = Problem(model, "ngan", SolverConfig(), 32, True)
    form = SEPARABLE_FORMS[name]
    wi, wo = (np.abs(rng.normal(size=(300, 3))) for _ in range(2))
    wi, wo = (v / np.linalg.norm(v, axis=1, keepdims=True) for v in (wi, wo))
    transforms = model_transforms(model)
    with jax.enable_x64(True):
        data = {"s2": jnp.asarray(rng.uniform(0.1, 1.0, 300)),
                "ya": jnp.asarray(rng.uniform(0.0, 1.0, (3, 300))),
                "features": {k: jnp.asarray(v) for k, v in form.features(wi, wo).items()}}  # fmt: skip
        p = len(problem.search_names)
        u = rng.uniform(-1.0, 1.0, p)
        sums = jax.jit(column_sums.column_sums(problem, transforms, data, 2))

        def direct(u):
            shape = {n: transforms[n].to_physical(u[i]) for i, n in enumerate(problem.search_names)}
            basis = jnp.stack(
                [data["s2"] * e for e in column_sums.column_values(problem, shape, data)]
            )
            gram, h = basis @ basis.T, data["ya"] @ basis.T
            pairs, _ = column_sums.sum_layout(form.n_columns)
            return jnp.concatenate([jnp.stack([gram[j, k] for j, k in pairs]), h.reshape(-1)])

        s, s_u, s_uu = sums(u)
        np.testing.assert_allclose(s, jax.jit(direct)(u), rtol=1e-11)
        h = 1e-5
        for v in range(p):
            up, down = sums(u + h * np.eye(p)[v]), sums(u - h * np.eye(p)[v])
            np.testing.assert_allclose(s_u[:, v], (up[0] - down[0]) / (2 * h), rtol=1e-7, atol=1e-9)
            np.testing.assert_allclose(s_uu[:, :, v], (up[1] - down[1]) / (2 * h), rtol=1e-6,
                                       atol=1e-8)  # fmt: skip
