"""`brdf-fit bench`: the scipy baseline solves our problem, and the bench prints its table."""

from __future__ import annotations

import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS, get_model
from cli import main
from fitting import FitOptions
from fitting.metrics import metric_residual
from fitting.prepare import FitRows, solver_arrays
from fitting.problem import Problem
from fitting.solve import residual_fn
from fitting.solvers import SolverConfig
from studies.baseline import baseline_problem, fitted_samples, scipy_fit
from studies.bench import BENCH_PARAMS, bench_markdown, measure_peak, synthesize_bench_table


@pytest.fixture(scope="module")
def coarse_samples():
    return synthesize_bench_table(noise=0.01, seed=3).to_samples(stride=6)


@pytest.mark.parametrize("model_name", list(MODELS))
def test_baseline_residual_equals_engine_residual(coarse_samples, model_name):
    """At one (non-optimal) point the numpy residual equals the engine's own residual
    (joint search, projection=False) and the metric's residual of model.eval."""
    model = get_model(model_name)
    problem = baseline_problem(model, coarse_samples)
    u = problem.u0 + np.linspace(-0.3, 0.4, problem.u0.size)
    ours_numpy = problem.residual(u)

    data = fitted_samples(coarse_samples)
    jax_problem = Problem(model, "ngan", SolverConfig(), 8, False)
    with jax.enable_x64(True):
        rows = FitRows(data.wi, data.wo, data.values, data.weights)
        arrays = solver_arrays(jax_problem, rows, np.float64)
        residual, _ = residual_fn(jax_problem)
        u_tree = {k: jnp.asarray(v) for k, v in problem.unflatten(u).items()}
        engine_r = np.asarray(residual(u_tree, arrays))[:, : len(data.weights)]
        params = {k: jnp.asarray(v) for k, v in problem.physical(u).items()}
        fitted = model.eval(params, jnp.asarray(data.wi), jnp.asarray(data.wo)).T
        root_w = jnp.asarray(np.sqrt(data.weights / (3 * data.weights.sum())))
        metric_r = np.asarray(metric_residual("ngan", jnp.asarray(data.values.T), fitted,
                                              jnp.asarray(data.wi[:, 2]), root_w))  # fmt: skip
    assert ours_numpy.shape == (3 * len(data.weights),)
    assert np.max(np.abs(ours_numpy)) > 0
    np.testing.assert_allclose(ours_numpy, engine_r.reshape(-1), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(ours_numpy, metric_r.reshape(-1), rtol=1e-7, atol=1e-13)


def test_baseline_start_is_the_engine_start(coarse_samples):
    from fitting.starts import initial_params
    from fitting.transforms import model_transforms

    model = get_model("blinn-phong")
    problem = baseline_problem(model, coarse_samples)
    data = fitted_samples(coarse_samples)
    start = initial_params(model, data.wi, data.wo, data.values, data.weights)
    for name, value in problem.physical(problem.u0).items():
        np.testing.assert_allclose(value, start[name], rtol=1e-9)
    assert set(model_transforms(model)) == set(problem.names)


def test_baseline_fit_recovers_the_synthesised_material(coarse_samples):
    result = scipy_fit("blinn-phong", coarse_samples)
    assert result.time_s > 0 and result.nfev >= 1
    np.testing.assert_allclose(result.params["exponent"], BENCH_PARAMS["exponent"], rtol=0.05)
    np.testing.assert_allclose(result.params["kd"], BENCH_PARAMS["kd"], rtol=0.05)


def test_measure_peak_sees_an_allocation():
    """A 40 MiB array held while the call waits (as a fit does, in XLA or Mitsuba) shows as
    growth, also in a process whose heap keeps free memory resident (`measure_peak` trims
    it first: served from there, the array's pages were resident before the call)."""

    def held() -> float:
        values = np.ones(40 * 2**20 // 8)
        time.sleep(0.05)  # the sampler thread's turn (every 2 ms)
        return float(values.sum())

    result, peak = measure_peak(held)
    assert result == 40 * 2**20 // 8
    assert peak > 20


def test_cli_bench_quick_prints_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    code = main(["bench", "--quick", "--models", "blinn-phong,phong", "--json", str(out),
                 "--cache-dir", str(tmp_path / "jax")])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    written = json.loads(out.read_text())
    records = written["models"]
    assert [r["model"] for r in records] == ["blinn-phong", "phong"]
    pair = written["pair"]
    assert len(pair["ratios"]) == 3  # 2 x 1 repeat + 1
    assert pair["median"] == pytest.approx(float(np.median(pair["ratios"])))
    assert f"median {pair['median']:.2f}x" in printed
    r = records[0]
    assert r["time_s"] > 0 and r["baseline_time_s"] > 0
    assert 0 < r["prepare_s"] <= r["time_s"]
    assert r["ratio"] == pytest.approx(r["baseline_time_s"] / r["time_s"])
    assert np.isfinite(r["loss"]) and np.isfinite(r["baseline_loss"])
    assert r["compile_s"] >= 0 and r["first_call_s"] >= r["compile_s"]
    header = (
        "| model | our time (s) | of which data prep (s) | first call (s) | baseline time (s) |"
    )
    assert header in printed
    row = next(line for line in printed.splitlines() if line.startswith("| blinn-phong |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert float(cells[1]) == pytest.approx(r["time_s"], abs=1e-3)
    assert float(cells[2]) == pytest.approx(r["prepare_s"], abs=1e-3)
    assert float(cells[4]) == pytest.approx(r["baseline_time_s"], abs=1e-3)
    assert cells[5].endswith("x")
    assert "machine load" in printed
    catalog = written["catalog"]
    assert catalog["materials"] == 2 and catalog["fits"] == 4 and catalog["converged"] == 4
    assert catalog["models"] == ["blinn-phong", "phong"]
    assert catalog["wall_s"] >= catalog["synthesis_s"] > 0
    assert "| catalog fit |" in printed
    assert out.read_text() == json.dumps(written, sort_keys=True, indent=2) + "\n"


def test_pairs_time_both_models_back_to_back(coarse_samples):
    from studies.bench_pair import pair_line, run_pairs

    record = run_pairs(coarse_samples, 4, options=FitOptions(restarts=0))
    assert (record.numerator, record.denominator) == ("phong", "blinn-phong")
    assert len(record.numerator_times_s) == len(record.denominator_times_s) == 4
    assert all(t > 0 for t in record.numerator_times_s + record.denominator_times_s)
    times = zip(record.numerator_times_s, record.denominator_times_s, strict=True)
    expected = [a / b for a, b in times]
    assert record.ratios == pytest.approx(expected)
    assert record.median == pytest.approx(float(np.median(expected)))
    assert "4 back-to-back pairs" in pair_line(record)
    assert json.loads(json.dumps(record.to_record()))["median"] == pytest.approx(record.median)


def test_bench_markdown_has_one_row_per_record(coarse_samples):
    from studies.bench import bench_model

    record = bench_model("phong", coarse_samples, stride=6, repeats=1,
                         options=FitOptions(restarts=0))  # fmt: skip
    text = bench_markdown([record, record])
    assert text.count("| phong |") == 2
    assert record.loss_ok == (record.loss <= record.baseline_loss * (1 + 1e-9))


def test_cli_bench_unknown_model_exits_2(tmp_path, capsys):
    code = main(["bench", "--quick", "--models", "lambertian", "--json", str(tmp_path / "b.json")])
    assert code == 2
    assert "lambertian" in capsys.readouterr().err
    assert not (tmp_path / "b.json").exists()
