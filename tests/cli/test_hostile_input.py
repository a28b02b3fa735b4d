"""Issue 16's command-line and status cases: each failed before (traceback, silent wrong
answer or leftover files) and is now one error line, exit code 2 and nothing written, or an
honest status."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf import MODELS, MERLTable, write_merl
from brdf.merl import grid_directions
from cli import main
from fitting import fit

SMALL = ["--stride", "9", "--restarts", "0"]


def run_cli(*argv: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """The real command in a subprocess, stderr not a terminal (as in a log or CI)."""
    return subprocess.run(
        [sys.executable, "-m", "cli", *argv], capture_output=True, text=True, timeout=300,
        env={**os.environ, **(env or {})},
    )  # fmt: skip


def test_fit_bad_second_spec_is_refused_before_the_first_fit(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["fit", "gold", "no-such-material", "--out-dir", str(out), *SMALL]) == 2
    err = capsys.readouterr().err
    assert "no-such-material" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_fit_fifo_data_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    result = run_cli("fit", str(fifo), "--models", "lambert", "--out-dir", str(tmp_path / "o"))
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert "FIFO" in result.stderr and not (tmp_path / "o").exists()


def test_unwritable_compilation_cache_is_only_skipped(tmp_path):
    out = tmp_path / "out"
    result = run_cli("fit", "white-diffuse", "--models", "lambert", "--out-dir", str(out),
                     "--quiet", *SMALL, env={"XDG_CACHE_HOME": "/proc/no-cache-here"})  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert json.loads((out / "params.json").read_text())[0]["status"] == "converged"


def test_several_fits_leave_no_progress_residue_on_a_log(tmp_path):
    result = run_cli("fit", "white-diffuse", "red-plastic", "--models", "lambert,phong",
                     "--out-dir", str(tmp_path / "out"), *SMALL)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""


def test_render_of_an_all_missing_table_writes_nothing(tmp_path, capsys):
    table = tmp_path / "empty.binary"
    write_merl(MERLTable(np.full((90, 90, 180, 3), np.nan), {"material": "empty"}), table)
    record = fit("lambert", MERLTable(np.full((90, 90, 180, 3), 0.1)).to_samples(stride=9),
                 material="empty").to_record()  # fmt: skip
    params = tmp_path / "params.json"
    params.write_text(json.dumps([record]))
    out = tmp_path / "renders"
    code = main(["render", "--reference", str(table), "--fit", str(params), "--out-dir", str(out),
                 "--spp", "2", "--resolution", "16x16", "--quiet"])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.rglob("*"))


@pytest.mark.parametrize(
    "argv, problem",
    [
        (["render", "--exposure", "nan"], "--exposure"),
        (["render", "--exposure", "inf"], "--exposure"),
        (["fit", "--seed", "-1"], "seed"),
        (["fit", "--stride", "1000"], "stride"),
        (["synth", "--seed", "-1"], "seed"),
    ],
)
def test_impossible_arguments_one_line(tmp_path, capsys, argv, problem):
    command, *rest = argv
    base = {
        "render": ["render", "--reference", "gold", "--fit", "p.json", "--out-dir", "o"],
        "fit": ["fit", "gold", "--out-dir", str(tmp_path / "o")],
        "synth": ["synth", "gold", "--out", str(tmp_path / "g.binary")],
    }[command]
    assert main([*base, *rest]) == 2
    err = capsys.readouterr().err
    assert problem in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_exact_bound_optimum_is_converged():
    """Torrance-Sparrow data with f0 = 1 exactly: the optimum is on the bound and exact."""
    wi, wo = (a[::3, ::3, ::3].reshape(-1, 3) for a in grid_directions("centre"))
    truth = {"kd": (0.1, 0.05, 0.02), "ks": (0.8, 0.6, 0.3), "roughness": 0.08, "f0": 1.0}
    with jax.enable_x64(True):
        p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in truth.items()}
        values = np.asarray(MODELS["torrance-sparrow"].eval(p, jnp.asarray(wi), jnp.asarray(wo)))
    from brdf import Samples

    samples = Samples(wi, wo, values, np.ones(len(wi)), {"material": "f0-one"})
    result = fit("torrance-sparrow", samples)
    assert result.status == "converged", result.message
    assert result.params["f0"] == pytest.approx(1.0, abs=1e-6)
    assert result.params["roughness"] == pytest.approx(0.08, rel=1e-6)
