"""`brdf-fit tradeoff`: the Pareto front, the full-table loss and the written outputs."""

from __future__ import annotations

import csv
import math

import numpy as np

from cli import main
from studies.tradeoff import TradeoffPoint, full_table_loss, mark_fronts, pareto_front


def test_pareto_front_hand_made_set():
    #        A    B    C    D    E    F (dup of B)  G (nan)
    x = [1.0, 2.0, 3.0, 2.5, 0.5, 2.0, math.nan]
    y = [5.0, 2.0, 1.0, 3.0, 9.0, 2.0, 0.1]
    # D is beaten by B (faster and better); all others trade time for error.
    assert pareto_front(x, y) == [True, True, True, False, True, True, False]


def test_pareto_front_single_dominating_point():
    assert pareto_front([1.0, 2.0, 3.0], [1.0, 2.0, 0.5]) == [True, False, True]
    assert pareto_front([1.0, 1.0], [2.0, 1.0]) == [False, True]
    assert pareto_front([], []) == []


def _point(sweep, label, t, loss, rmse):
    return TradeoffPoint(sweep=sweep, label=label, data="d", n_samples=1, precision="float64",
                         solver="s", max_steps=1, spp=1, fit_time_s=t, compile_s=0.0,
                         iterations=1, status="converged", fit_loss=loss, full_loss=loss,
                         render_rmse=rmse, render_psnr=0.0, render_time_s=0.0)  # fmt: skip


def test_mark_fronts_keeps_spp_points_off_the_loss_front():
    points = mark_fronts([
        _point("base", "base", 1.0, 1.0, 0.5),
        _point("spp", "spp 64", 1.0, 1.0, 0.3),
        _point("solver", "slow", 2.0, 2.0, 0.9),
        _point("density", "fast", 0.1, 3.0, 0.4),
    ])  # fmt: skip
    assert [p.pareto_loss for p in points] == [True, False, False, True]
    assert [p.pareto_render for p in points] == [False, True, False, True]


def test_full_table_loss_is_zero_at_the_truth_and_grows_away():
    from studies.bench import BENCH_PARAMS, synthesize_bench_table

    samples = synthesize_bench_table(noise=0.0).to_samples(stride=5)
    exact = full_table_loss("blinn-phong", BENCH_PARAMS, samples)
    off = full_table_loss("blinn-phong", {**BENCH_PARAMS, "exponent": 100.0}, samples)
    assert exact < 1e-9 * off
    assert off > 0


def test_cli_tradeoff_quick_writes_csv_md_png(tmp_path, capsys):
    out = tmp_path / "trade"
    code = main(["tradeoff", "--quick", "--out-dir", str(out), "--quiet",
                 "--cache-dir", str(tmp_path / "jax")])  # fmt: skip
    assert code == 0
    rows = list(csv.DictReader((out / "tradeoff.csv").read_text().splitlines()))
    sweeps = {r["sweep"] for r in rows}
    assert {"base", "density", "max_steps", "spp"} <= sweeps
    times = np.array([float(r["fit_time_s"]) for r in rows])
    losses = np.array([float(r["full_loss"]) for r in rows])
    assert np.all(times > 0) and np.all(np.isfinite(losses)) and np.all(losses > 0)
    assert all(np.isfinite(float(r["render_psnr"])) for r in rows)
    on_front = [r["pareto_loss"] == "True" for r in rows]
    assert any(on_front)
    fit_rows = [i for i, r in enumerate(rows) if r["sweep"] != "spp"]
    expected = pareto_front(times[fit_rows], losses[fit_rows])
    assert [on_front[i] for i in fit_rows] == expected
    capped = next(r for r in rows if r["label"] == "max_steps 4")
    assert int(capped["iterations"]) <= 4
    md = (out / "tradeoff.md").read_text()
    assert md.count("\n| ") == len(rows) + 1 and "Pareto (loss)" in md
    assert (out / "tradeoff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob(".*"))  # no temporary files left behind
    assert capsys.readouterr().out == ""


def test_cli_tradeoff_bad_max_steps_exits_2(tmp_path, capsys):
    code = main(["tradeoff", "--quick", "--out-dir", str(tmp_path / "o"), "--max-steps", "0"])
    assert code == 2
    assert "max_steps" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
