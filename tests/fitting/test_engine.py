"""The fitting engine: forms, transforms, masking, statuses, solvers, metrics, errors."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS
from brdf.errors import FitError, InvalidParameterError, UnknownNameError
from brdf.samples import Samples
from fitting import SOLVERS, FitOptions, fit
from fitting.column_forms import F82_LOWEST
from fitting.separable import SEPARABLE_FORMS
from fitting.transforms import model_transforms

TRUTH = {
    "lambert": {"kd": (0.6, 0.4, 0.2)},
    "phong": {"kd": (0.5, 0.3, 0.2), "ks": (0.2, 0.3, 0.4), "exponent": 80.0},
    "blinn-phong": {"kd": (0.5, 0.3, 0.2), "ks": (0.2, 0.3, 0.4), "exponent": 300.0},
    "torrance-sparrow": {
        "kd": (0.5, 0.3, 0.2),
        "ks": (0.2, 0.3, 0.4),
        "roughness": 0.15,
        "f0": 0.3,
    },
    "ggx": {
        "kd": (0.5, 0.3, 0.2),
        "ks": (0.2, 0.3, 0.4),
        "roughness": 0.15,
        "f0": (0.9, 0.5, 0.1),
    },
    "ggx-f82": {
        "kd": (0.1, 0.1, 0.1),
        "ks": (0.9, 0.9, 0.9),
        "roughness": 0.15,
        "f0": (0.55, 0.55, 0.57),
        "f82": (0.6, 0.6, 0.65),
    },
    "gltf": {"base_color": (0.9, 0.6, 0.3), "metallic": 0.3, "roughness": 0.4},
    "gltf-clearcoat": {
        "base_color": (0.9, 0.6, 0.3),
        "metallic": 0.3,
        "roughness": 0.5,
        "clearcoat": 0.7,
        "clearcoat_roughness": 0.15,
    },
    "ggx-two-lobe": {
        "kd": (0.5, 0.3, 0.2),
        "ks": (0.2, 0.3, 0.4),
        "roughness": 0.3,
        "f0": (0.9, 0.5, 0.1),
        "coat": 0.1,
        "coat_roughness": 0.05,
    },
}


def _directions(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def scattered(name, n=6000, seed=0, params=None):
    """Samples from the model itself: half uniform pairs, half near the mirror direction."""
    rng = np.random.default_rng(seed)
    wi, wo = _directions(rng, n), _directions(rng, n)
    k = n // 2
    near = wi[:k] * np.array([-1.0, -1.0, 1.0]) + 0.08 * rng.normal(size=(k, 3))
    near[:, 2] = np.abs(near[:, 2])
    wo[:k] = near / np.linalg.norm(near, axis=1, keepdims=True)
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in (params or TRUTH[name]).items()}
        values = np.asarray(MODELS[name].eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    return Samples(wi, wo, values, np.full(n, 1.0 / n), {"material": f"{name}-scattered"})


def close(result, truth, rtol):
    for k, v in truth.items():
        np.testing.assert_allclose(result.params[k], v, rtol=rtol, atol=rtol * 1e-2, err_msg=k)


def test_every_model_has_a_separable_form():
    """Variable projection applies to every registry model (`fitting.column_forms`)."""
    assert set(MODELS) == set(SEPARABLE_FORMS)


@pytest.mark.parametrize("name", list(SEPARABLE_FORMS))
def test_separable_form_matches_model_eval(name):
    rng = np.random.default_rng(3)
    wi, wo = _directions(rng, 500), _directions(rng, 500)
    model = MODELS[name]
    form = SEPARABLE_FORMS[name]
    rng_params = {
        k: rng.uniform(0.05, 0.95, np.shape(v)) for k, v in model.default_params().items()
    }
    if "f82" in rng_params:  # the form's range: f82 >= 25/49, where the model's F >= 0
        rng_params["f82"] = rng.uniform(F82_LOWEST, 0.95, 3)
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in rng_params.items()}
        expected = np.asarray(model.eval(p, jnp.asarray(wi), jnp.asarray(wo)))
        feats = {k: jnp.asarray(v) for k, v in form.features(wi, wo).items()}
        if form.is_columns:  # sum_j x_j E_j (+ O), x from the parameters and back
            columns = form.columns(p, feats)
            x = form.from_params(p)
            value = sum(np.asarray(c)[:, None] * np.broadcast_to(np.asarray(xj), 3)
                        for c, xj in zip(columns, x, strict=False))  # fmt: skip
            if form.has_offset:
                value = value + np.asarray(columns[-1])[:, None]
            again = form.to_params(tuple(jnp.broadcast_to(jnp.asarray(xj), 3) for xj in x))
            for k, v in again.items():
                np.testing.assert_allclose(v, rng_params[k], rtol=1e-12, err_msg=k)
        else:
            value = np.broadcast_to(np.asarray(p["kd"]) / np.pi, expected.shape)
            if form.lobe is not None:
                value = value + np.asarray(p["ks"]) * np.asarray(form.lobe(p, feats))[:, None]
    np.testing.assert_allclose(value, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", list(MODELS))
def test_transforms_round_trip_and_respect_ranges(name):
    model = MODELS[name]
    with jax.enable_x64(True):
        for pname, tr in model_transforms(model).items():
            p = model.parameter(pname)
            lowest = max(p.lower if p.fit_lower is None else p.fit_lower, 1e-6)
            values = np.array([lowest + 1e-3, p.default, min(p.upper, 1e5) * 0.999])
            back = np.asarray(tr.to_physical(jnp.asarray(tr.to_unconstrained(values))))
            np.testing.assert_allclose(back, values, rtol=1e-8)
            extreme = np.asarray(tr.to_physical(jnp.array([-50.0, 0.0, 50.0])))
            assert p.contains(extreme[1:]) and extreme[0] >= p.lower


@pytest.mark.parametrize("name", list(MODELS))
def test_fit_recovers_scattered_samples(name):
    result = fit(name, scattered(name))
    assert result.status == "converged", result.message
    close(result, TRUTH[name], 1e-5)
    assert result.loss < 1e-12 and result.rmse < 1e-6 and result.relative_error < 1e-5
    # the data-driven start, two seeded ones, a column search's grid starts (at most 3), and
    # for two lobes the two from the measured lobe
    assert 1 + 2 <= result.restarts <= 1 + 2 + 3 + 2 or name == "lambert"
    assert result.restarts_agreed >= 1


@pytest.mark.parametrize("solver", SOLVERS)
def test_fit_every_solver_recovers(solver):
    result = fit("blinn-phong", scattered("blinn-phong"), solver=solver, restarts=0)
    assert result.status == "converged", result.message
    close(result, TRUTH["blinn-phong"], 1e-4)
    assert result.extra["solver"] == solver


@pytest.mark.parametrize("metric", ["log", "cbrt"])
def test_fit_nonlinear_metrics_recover(metric):
    result = fit("torrance-sparrow", scattered("torrance-sparrow"), metric=metric, restarts=0)
    assert result.status == "converged", result.message
    assert result.metric == metric
    close(result, TRUTH["torrance-sparrow"], 1e-4)


def test_fit_joint_search_agrees_with_projection():
    data = scattered("phong", seed=1)
    joint = fit("phong", data, projection=False, restarts=0)
    projected = fit("phong", data, restarts=0)
    assert joint.extra["projection"] is False and projected.extra["projection"] is True
    close(joint, projected.params, 1e-4)


@pytest.mark.parametrize("name", ["blinn-phong", "torrance-sparrow"])
def test_fit_merging_grid_samples_is_exact(name):
    from brdf.merl import MERLTable, grid_directions

    wi, wo = grid_directions("centre")
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in TRUTH[name].items()}
        values = np.asarray(MODELS[name].eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    rng = np.random.default_rng(0)
    values = values * (1 + 0.05 * rng.standard_normal(values.shape))
    data = MERLTable(np.maximum(values, 0), {"material": "noisy"}).to_samples(stride=6)
    merged = fit(name, data, restarts=0)
    full = fit(name, data, restarts=0, compress=False)
    assert merged.extra["solver_rows"] * 4 < full.extra["solver_rows"]
    close(merged, full.params, 1e-7)
    np.testing.assert_allclose([merged.loss, merged.rmse, merged.relative_error],
                               [full.loss, full.rmse, full.relative_error], rtol=1e-8)  # fmt: skip


@pytest.fixture(scope="module")
def full_grid_table():
    from brdf.merl import MERLTable, grid_directions

    wi, wo = grid_directions("centre")
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in TRUTH["blinn-phong"].items()}
        values = np.asarray(MODELS["blinn-phong"].eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    values = values * (1 + 0.05 * np.random.default_rng(0).standard_normal(values.shape))
    return MERLTable(np.maximum(values, 0), {"material": "noisy"})


@pytest.mark.parametrize("name", ["blinn-phong", "torrance-sparrow"])  # phong: blinn's path
def test_fit_shared_grid_rows_equal_the_general_path(name, full_grid_table):
    from fitting.prepare import fit_rows

    data = full_grid_table.to_samples()
    copied = Samples(data.wi.copy(), data.wo.copy(), data.values, data.weights.copy())
    assert fit_rows(data, None, 80.0, "x").grid is not None
    assert fit_rows(copied, None, 80.0, "x").grid is None
    shared, general = fit(name, data, restarts=0), fit(name, copied, restarts=0)
    close(shared, general.params, 1e-12)
    np.testing.assert_allclose(shared.loss, general.loss, rtol=1e-12)
    assert shared.extra["solver_rows"] == general.extra["solver_rows"]


def test_power_search_on_a_subsample_then_all_rows_is_the_search_on_all_rows(
    full_grid_table, monkeypatch
):
    """Phong's exponent searched on every k-th row, then polished on all 909,696: the
    minimum that the search on all rows from the start reaches."""
    import fitting.engine
    from fitting.prepare import fit_rows

    assert len(fit_rows(full_grid_table, None, 80.0, "x")) > fitting.engine.POWER_SEARCH_ROWS
    thinned = fit("phong", full_grid_table, restarts=0)
    monkeypatch.setattr(fitting.engine, "POWER_SEARCH_ROWS", 10**9)
    direct = fit("phong", full_grid_table, restarts=0)
    assert thinned.status == direct.status == "converged"
    close(thinned, direct.params, 1e-7)
    np.testing.assert_allclose(thinned.loss, direct.loss, rtol=1e-10)


def test_fit_of_a_table_is_that_of_its_samples_without_the_grids_directions(
    full_grid_table, monkeypatch
):
    import weakref

    import brdf.merl_grid
    from fitting.prepare import fit_rows

    samples = full_grid_table.to_samples()
    expected = fit("phong", samples, restarts=0)

    def no_grid(key, array):
        raise AssertionError(f"a whole grid's array was formed: {key}")

    monkeypatch.setattr(brdf.merl_grid, "_HELD", weakref.WeakValueDictionary())  # none held
    monkeypatch.setattr(brdf.merl_grid, "_held", no_grid)
    assert fit_rows(full_grid_table, None, 80.0, "x").grid is not None
    result = fit("phong", full_grid_table, restarts=0)
    assert result.params == expected.params and result.loss == expected.loss
    assert result.extra["bin_position"] == expected.extra["bin_position"] == "centre"


def test_fit_shared_grid_with_a_missing_cell_takes_the_general_path(full_grid_table):
    from fitting.prepare import fit_rows

    values = full_grid_table.values.copy()
    values[0, 0, 0] = np.nan  # a fitted cell (theta_h, theta_d, phi_d all near 0)
    holed = type(full_grid_table)(values, {"material": "holed"})
    full = len(fit_rows(full_grid_table.to_samples(), None, 80.0, "x"))
    for data in (holed.to_samples(), holed):
        rows = fit_rows(data, None, 80.0, "x")
        assert rows.grid is None and np.isfinite(rows.values).all()
        assert len(rows) == full - 1


def test_fit_float32_is_close_to_float64():
    data = scattered("blinn-phong")
    result = fit("blinn-phong", data, precision="float32", restarts=0)
    assert result.status in ("converged", "max_steps")
    close(result, TRUTH["blinn-phong"], 2e-2)


def test_fit_missing_and_grazing_samples_never_enter():
    data = scattered("blinn-phong", n=4000)
    values = data.values.copy()
    values[::7] = np.nan  # missing
    grazing = np.degrees(np.arccos(data.wi[:, 2])) > 80
    values[grazing] = 1e6  # garbage beyond the cut-off must not matter
    dirty = Samples(data.wi, data.wo, values, data.weights, data.metadata)
    result = fit("blinn-phong", dirty, restarts=0)
    keep = np.isfinite(values).all(axis=1) & ~grazing
    clean = fit("blinn-phong", data.subset(keep), restarts=0)
    assert result.extra["n_samples"] == clean.extra["n_samples"]
    close(result, clean.params, 1e-9)


def test_fit_zero_extra_weights_equal_subset():
    data = scattered("phong", n=4000)
    weights = np.ones(len(data))
    weights[: len(data) // 3] = 0.0
    weighted = fit("phong", data, weights=weights, restarts=0)
    subset = fit("phong", data.subset(weights > 0), restarts=0)
    close(weighted, subset.params, 1e-9)


def test_fit_black_data_is_finite_and_honest():
    data = scattered("blinn-phong", params={"kd": 0.0, "ks": 0.0, "exponent": 10.0})
    result = fit("torrance-sparrow", data)
    assert result.status == "converged"
    assert all(np.all(np.isfinite(v)) for v in result.params.values())
    assert result.params["kd"] == (0.0, 0.0, 0.0) and result.params["ks"] == (0.0, 0.0, 0.0)
    assert "not determined" in result.message
    assert math.isfinite(result.relative_error)


def test_fit_mirror_like_data_is_finite():
    data = scattered("blinn-phong", params={"kd": 0.0, "ks": 0.9, "exponent": 1e6})
    for name in ("phong", "blinn-phong", "torrance-sparrow"):
        result = fit(name, data, restarts=1)
        assert result.status in ("converged", "max_steps"), result.message
        assert all(np.all(np.isfinite(v)) for v in result.params.values())
        assert np.isfinite([result.loss, result.rmse, result.relative_error]).all()
        MODELS[name].validate(result.params)


def test_fit_standard_errors_cover_the_truth():
    data = scattered("blinn-phong", n=8000)
    rng = np.random.default_rng(5)
    noisy = dataclasses.replace(
        data, values=data.values * (1 + 0.02 * rng.standard_normal(data.values.shape))
    )
    result = fit("blinn-phong", noisy, standard_errors=True, restarts=0)
    se = result.standard_errors
    for k, v in TRUTH["blinn-phong"].items():
        s = np.asarray(se[k])
        assert np.all(np.isfinite(s)) and np.all(s > 0), k
        assert np.all(np.abs(np.asarray(result.params[k]) - v) <= 5 * s), k


def test_fit_is_deterministic_for_a_seed():
    data = scattered("torrance-sparrow", seed=2)
    a, b = fit("torrance-sparrow", data, seed=4), fit("torrance-sparrow", data, seed=4)
    assert a.params == b.params and a.loss == b.loss


def test_fit_result_record_has_contract_keys():
    record = fit("phong", scattered("phong"), restarts=0).to_record()
    for key in ("material", "model", "params", "metric", "loss", "rmse", "iterations", "time_s",
                "status", "compile_s", "relative_error", "restarts", "bin_position"):  # fmt: skip
        assert key in record
    assert isinstance(record["params"]["kd"], list) and len(record["params"]["kd"]) == 3
    assert isinstance(record["params"]["exponent"], float)


@pytest.mark.parametrize(
    "kwargs,error",
    [
        ({"metric": "l1"}, UnknownNameError),
        ({"solver": "adam"}, UnknownNameError),
        ({"precision": "float16"}, InvalidParameterError),
        ({"grazing_cutoff_deg": 0.0}, InvalidParameterError),
        ({"weights": np.ones(3)}, InvalidParameterError),
        ({"restarts": -1}, InvalidParameterError),
    ],
)
def test_fit_bad_arguments_raise_named_errors(kwargs, error):
    with pytest.raises(error):
        fit("phong", scattered("phong", n=200), **kwargs)


def test_fit_empty_after_masking_raises():
    data = scattered("phong", n=200)
    empty = dataclasses.replace(data, values=np.full_like(data.values, np.nan))
    with pytest.raises(FitError, match="no samples left"):
        fit("phong", empty)


def test_fit_a_cutoff_that_leaves_no_cell_of_the_full_grid_raises(full_grid_table):
    """The full grid's own rows, none of them fitted: the same error, not an IndexError."""
    from fitting import fit_many

    with pytest.raises(FitError, match="no samples left"):
        fit("blinn-phong", full_grid_table, grazing_cutoff_deg=1e-9)
    with pytest.raises(FitError, match="no samples left"):
        fit_many(
            [("noisy", full_grid_table)], ["phong", "ggx"], FitOptions(grazing_cutoff_deg=1e-9)
        )


def test_fit_unknown_model_raises():
    with pytest.raises(UnknownNameError):
        fit("ward", scattered("phong", n=200))


@pytest.mark.parametrize(
    "material", ["chrome", "black-obsidian", "red-fabric", "blue-metallic-paint"]
)
def test_fit_catalog_materials_cross_model_finite(material):
    from scenes.sources import load_reflectance

    name, samples = load_reflectance(material, stride=6)
    for model in ("lambert", "phong", "blinn-phong", "torrance-sparrow"):
        result = fit(model, samples, material=name, restarts=1)
        assert result.status in ("converged", "max_steps"), (model, result.message)
        assert np.isfinite([result.loss, result.rmse, result.relative_error]).all()
        MODELS[model].validate(result.params)


def test_fit_many_holds_no_data_set_while_fitting_its_rows(full_grid_table):
    import weakref

    from brdf.merl import MERLTable
    from fitting import fit_many

    refs = []

    def table(name):
        made = MERLTable(full_grid_table.values.copy(), {"material": name})
        refs.append(weakref.ref(made.values))
        return made

    def datasets():
        for name in ("first", "second"):
            yield name, table(name)

    freed = []
    results = fit_many(
        datasets(), ["blinn-phong"], progress=lambda r: freed.append(refs[-1]() is None)
    )
    assert [r.material for r in results] == ["first", "second"]
    assert freed == [True, True]  # each table was freed before its rows were fitted


def test_fit_many_derives_from_the_grid_before_it_loads_a_solver(full_grid_table, monkeypatch):
    import fitting.engine
    import fitting.grid
    from fitting import fit_many

    fitting.grid.grid_geometry.cache_clear()  # the grid derived afresh in this fit
    models = ["phong", "blinn-phong", "torrance-sparrow"]
    seen = []
    run = fitting.engine.run_compiled

    def first_solve(kind, kernel, problem, a, b, x64, options):
        if not seen:
            grid = fitting.grid.grid_geometry("centre", 80.0)
            seen.append(sorted(k[1] for k in grid._cache if k[0] == "merge"))
        return run(kind, kernel, problem, a, b, x64, options)

    monkeypatch.setattr(fitting.engine, "run_compiled", first_solve)
    results = fit_many([("noisy", full_grid_table)], models, FitOptions(restarts=0))
    assert [r.status for r in results] == ["converged"] * 3
    assert seen == [sorted(models)]


@pytest.mark.parametrize("name", ["ggx", "gltf"])
def test_reciprocal_cells_merge_exactly(name, full_grid_table):
    """A GGX model's columns are symmetric in (cos_i, cos_o): the full grid's cells phi_d
    and 180 - phi_d merge into one row each, with the same fit as the unmerged rows."""
    merged = fit(name, full_grid_table, restarts=0)
    full = fit(name, full_grid_table, restarts=0, compress=False)
    assert merged.extra["solver_rows"] * 1.8 < full.extra["solver_rows"]
    close(merged, full.params, 1e-9)
    np.testing.assert_allclose(merged.loss, full.loss, rtol=1e-10)


def test_grid_keeps_the_merge_basis_not_the_features_of_rows_that_merge(full_grid_table):
    from fitting.prepare import fit_rows

    grid = fit_rows(full_grid_table.to_samples(), None, 80.0, "x").grid
    for name, merges in (("blinn-phong", True), ("torrance-sparrow", True), ("phong", False)):
        assert (grid.merge_basis(SEPARABLE_FORMS[name]) is not None) == merges
        assert (("features", name) in grid._cache) == (not merges)


@pytest.mark.parametrize("name", ["phong", "ggx"])
def test_grid_subsample_arrays_equal_the_general_path(name, full_grid_table):
    """Every k-th row of the full grid: the solver's arrays from the grid's kept columns
    equal those the general path computes from the rows' directions (a power lobe keeps
    the values y, whose product with s2 is the general path's ya)."""
    from fitting.engine import _stages
    from fitting.prepare import FitRows, fit_rows, solver_arrays

    stage = _stages(MODELS[name], FitOptions())[0]
    sub = fit_rows(full_grid_table, None, 80.0, "x").every(29)
    ours = dict(solver_arrays(stage, sub, np.float64, compress=False))
    plain = FitRows(*sub.directions(), sub.values, sub.weight)
    general = solver_arrays(stage, plain, np.float64, compress=False)
    assert ("y" in ours) == (name == "phong")
    if "y" in ours:
        ours["ya"] = ours["s2"] * ours.pop("y")
    leaves = jax.tree_util.tree_leaves_with_path
    ours_leaves, general_leaves = dict(leaves(ours)), dict(leaves(general))
    assert ours_leaves.keys() == general_leaves.keys()
    for key, value in general_leaves.items():
        np.testing.assert_array_equal(ours_leaves[key], value, err_msg=str(key))


def test_full_grid_rows_sum_their_lambert_column_once(full_grid_table):
    """The energy and kd's column sums of full-grid rows: those of their arrays."""
    from fitting.prepare import fit_rows

    rows = fit_rows(full_grid_table, None, 80.0, "x")
    a = rows.grid.a_padded()
    ya = a * rows.padded_values
    sums = rows.lambert_sums()
    np.testing.assert_allclose(rows.energy, np.sum(ya * ya), rtol=1e-13)
    np.testing.assert_allclose(sums["g11"], np.sum((a / np.pi) ** 2), rtol=1e-13)
    np.testing.assert_allclose(sums["h1"], np.sum(a / np.pi * ya, axis=1), rtol=1e-13)
    weighted = rows.weight * rows.cos_i**2 / (3.0 * rows.weight.sum())
    np.testing.assert_allclose(rows.energy, np.sum(weighted * (rows.values**2).T), rtol=1e-12)
