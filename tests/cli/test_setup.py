"""The README's commands, CI and the Mitsuba/LLVM start-up."""

from __future__ import annotations

import glob
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cli import main

ROOT = Path(__file__).resolve().parents[2]


def readme_commands() -> list[str]:
    """Shell lines from the README's code blocks, comments stripped."""
    blocks = re.findall(r"```(?:sh|bash)\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    lines = [line.split("#")[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line]


def test_readme_test_command_is_what_ci_runs():
    test_commands = [c for c in readme_commands() if c.endswith(" test")]
    assert test_commands == ["bash scripts/bootstrap.sh test"]
    ci_lines = [
        line.strip()
        for line in (ROOT / ".ci" / "run").read_text().splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]
    assert test_commands[0] in ci_lines
    assert "set -euo pipefail" in ci_lines  # a failing (or test-less, exit 5) pytest fails CI
    assert ".venv/bin/ruff check ." in ci_lines
    assert ".venv/bin/ruff format --check ." in ci_lines


def test_readme_demo_command_is_in_bootstrap():
    assert "bash scripts/bootstrap.sh demo" in readme_commands()
    script = (ROOT / "scripts" / "bootstrap.sh").read_text()
    assert re.search(r"^\s*demo\)", script, re.M) and re.search(r"^\s*test\)", script, re.M)


def run_python(code: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **env},
    )


def test_import_does_not_load_mitsuba():
    code = "import sys, brdf, fitting, cli, studies, scenes; print('mitsuba' in sys.modules)"
    result = run_python(code)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


LOAD = "from scenes import load_mitsuba; load_mitsuba(); print('loaded')"


def test_missing_llvm_gives_one_clear_message():
    result = run_python(LOAD, DRJIT_LIBLLVM_PATH="/nonexistent/libLLVM.so")
    assert result.returncode == 1
    assert "LLVMUnavailableError" in result.stderr
    assert "apt-get install libllvm19" in result.stderr
    assert "LLVM ERROR" not in result.stderr


# LLVM 15 is the dangerous one: Dr.Jit accepts it, then aborts on the first kernel.
old_llvm = sorted(glob.glob("/usr/lib/*-linux-gnu/libLLVM-15.so*"))


@pytest.mark.skipif(not old_llvm, reason="no libLLVM 15 on this machine to test against")
def test_too_old_llvm_is_refused_before_it_aborts():
    result = run_python(LOAD, DRJIT_LIBLLVM_PATH=old_llvm[0])
    assert result.returncode == 1
    assert "needs libLLVM >= 16 (found 15." in result.stderr
    assert "LLVM ERROR" not in result.stderr


def test_usable_llvm_loads_the_variant():
    result = run_python("from scenes import load_mitsuba; print(load_mitsuba().variant())")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "llvm_ad_rgb"


def test_cli_help_and_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert re.match(r"brdf-fit \d+\.\d+\.\d+", capsys.readouterr().out)
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "models" in capsys.readouterr().out


def test_cli_models_lists_registry(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for name in ("lambert:", "phong:", "blinn-phong:", "torrance-sparrow:", "roughness", "f0"):
        assert name in out


def test_cli_console_script_answers():
    exe = Path(sys.executable).with_name("brdf-fit")
    result = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "usage: brdf-fit" in result.stdout
