"""Commands that do no numerics answer at once: they import neither numpy, JAX, Mitsuba nor
matplotlib, and neither does refusing a bad argument (timings live in `brdf-fit bench`;
this checks the cause). Dask is imported only with --workers or --scheduler."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cli import COMMANDS

HEAVY = ("jax", "mitsuba", "drjit", "matplotlib", "moderngl", "dask", "distributed")
HEAVY = (*HEAVY, "MaterialX", "pxr")  # the materialx and usd exports load them on use
PROBE = """
import sys
from cli import main
try:
    code = main({argv!r})
except SystemExit as exc:
    code = exc.code
heavy = sorted(m for m in {heavy!r} if m in sys.modules)
print(code, ",".join(heavy) or "-")
"""


def imported_by(argv: list[str], heavy=HEAVY) -> tuple[int, str]:
    probe = PROBE.format(argv=argv, heavy=heavy)
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            timeout=120)  # fmt: skip
    assert result.returncode == 0, result.stderr
    code, heavy = result.stdout.split()[-2:]
    return int(code), heavy


@pytest.mark.parametrize(
    "argv",
    [["--help"], ["models"], ["materials"], ["scenes"]] + [[c, "--help"] for c in COMMANDS],
)
def test_command_without_numerics_imports_nothing_heavy(argv):
    code, heavy = imported_by(argv, ("numpy", *HEAVY))
    assert code == 0
    assert heavy == "-"


@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "gold", "--out-dir", "x", "--seed", "-1"],
        ["fit", "gold", "--out-dir", "x", "--stride", "1000"],
        ["render", "--reference", "gold", "--fit", "p.json", "--out-dir", "x", "--exposure", "nan"],
        ["render", "--reference", "gold", "--fit", "p.json", "--out-dir", "x", "--spp", "0"],
        ["fit", "gold", "--out-dir", "x", "--metric", "nope"],
        ["synth", "gold", "--out", "x.binary", "--seed", "2.5"],
        ["no-such-command"],
        ["fit", "gold", "--out-dir", "x", "--models", "nope"],
        ["fit", "no-such-material", "--out-dir", "x"],
        ["fit", "missing.binary", "--out-dir", "x"],
        ["fit", "gold", "--out-dir", "/proc/x"],
        ["synth", "no-such-material", "--out", "x.binary"],
        ["synth", "gold", "--out", "/proc/x.binary"],
        ["render", "--reference", "no-such-material", "--fit", "p.json", "--out-dir", "x"],
        ["render", "--reference", "gold", "--fit", "missing.json", "--out-dir", "x"],
        ["report", "--materials", "no-such-material", "--out-dir", "x"],
        ["report", "--models", "nope", "--out-dir", "x"],
        ["bench", "--models", "nope"],
        ["fit-images", "a.png", "--out-dir", "x"],
        ["fit-images", "a.png@three-lights", "--models", "nope", "--out-dir", "x"],
        ["fit", "gold", "--out-dir", "x", "--scene", "no-such-scene"],
        ["fit", "gold", "--out-dir", "x", "--scene", "missing.xml"],
        ["render", "--reference", "gold", "--fit", "p.json", "--out-dir", "x", "--scene", "nope"],
        ["report", "--out-dir", "x", "--scene", "no-such-scene"],
        ["fit-images", "a.png@no-such-scene", "--out-dir", "x"],
    ],
)
def test_bad_argument_is_refused_before_anything_heavy(argv):
    """Refused from the arguments alone: before numpy, JAX, Mitsuba or matplotlib load."""
    code, heavy = imported_by(argv, ("numpy", *HEAVY))
    assert code == 2
    assert heavy == "-"


def test_in_process_fit_and_synth_import_no_dask(tmp_path):
    """Without --workers or --scheduler, a fit (and a measurement) runs with no Dask loaded."""
    from brdf.samples import HEMISPHERE_PAIR_MEASURE, Samples, write_samples

    directions = np.tile([[0.0, 0.6, 0.8]], (8, 1))
    samples = Samples(directions, directions[:, [1, 0, 2]], np.full((8, 3), 0.2),
                      np.full(8, HEMISPHERE_PAIR_MEASURE / 8), {"material": "grey"})  # fmt: skip
    write_samples(samples, tmp_path / "grey.npz")
    fit = ["fit", str(tmp_path / "grey.npz"), "--models", "lambert", "--quiet",
           "--out-dir", str(tmp_path / "out")]  # fmt: skip
    synth = ["synth", "white-diffuse", "--samples", "16", "--out", str(tmp_path / "w.npz")]
    for argv in (fit, synth):
        assert imported_by(argv, ("dask", "distributed")) == (0, "-")
    assert (tmp_path / "out" / "params.json").exists() and (tmp_path / "w.npz").exists()


def test_cli_bench_defaults_match_the_bench():
    """`brdf-fit bench --help` names the bench's defaults without importing it (numpy)."""
    from cli import cmd_bench
    from studies import bench, bench_pair

    assert cmd_bench.DEFAULT_PAIRS == bench_pair.DEFAULT_PAIRS
    assert cmd_bench.DEFAULT_BENCH_MODELS == bench.DEFAULT_BENCH_MODELS
    assert cmd_bench.QUICK_STRIDE == bench.QUICK_STRIDE
    assert cmd_bench.DEFAULT_NOISE == bench.DEFAULT_NOISE
