"""Write docs/performance.md from one run of `brdf-fit bench`.

    .venv/bin/python scripts/performance.py                   # the page, as committed
    .venv/bin/python scripts/performance.py --out /tmp/p.md -- --quick --no-baseline

Arguments after ``--`` go to `brdf-fit bench` (its default: every registry model, the full
MERL grid, the scipy baseline, the phong / blinn-phong pairs and the catalog run). The page
states the machine, its load average before and after the run, the date, the commit and the
command; every time is rounded to the digits its run-to-run spread supports (the spread of
the bench's repeats where it has them, else two significant figures).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "performance.md"
COMMAND = ".venv/bin/python scripts/performance.py"


def significant(x: float, digits: int = 2) -> str:
    """`x` to `digits` significant figures, without an exponent for everyday sizes."""
    if not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(x))))
    return f"{round(x, decimals):.{decimals}f}"


def to_spread(x: float, values: list[float]) -> str:
    """`x` rounded to the decimal of the leading digit of the spread of `values`."""
    spread = max(values) - min(values) if len(values) > 1 else 0.0
    if spread <= 0 or not math.isfinite(spread):
        return significant(x)
    decimals = max(0, -math.floor(math.log10(spread)))
    return f"{round(x, decimals):.{decimals}f}"


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        kib = next(
            int(line.split()[1])
            for line in Path("/proc/meminfo").read_text().splitlines()
            if line.startswith("MemTotal")
        )
        memory = f"{kib / 2**20:.0f} GiB"
    except (OSError, StopIteration, ValueError):
        memory = "unknown memory"
    return f"{cpu}, {os.cpu_count()} cores, {memory}, {platform.system()} {platform.release()}"


def commit() -> str:
    def git(*args: str) -> str:
        run = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
        return run.stdout.strip() if run.returncode == 0 else ""

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    return head + (" with local changes" if git("status", "--porcelain", "--", *SOURCES) else "")


SOURCES = ("brdf", "fitting", "scenes", "studies", "cli")


def load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def bench_table(models: list[dict]) -> list[str]:
    lines = [
        "| model | ours (s) | of which data prep (s) | first call (s) | scipy (s) | ratio "
        "| our loss | scipy's loss, relative | status | peak memory (MiB) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in models:
        times = r["times_s"]
        base = r["baseline_time_s"]
        loss, base_loss = r["loss"], r["baseline_loss"]
        relative = (base_loss - loss) / loss if loss and math.isfinite(base_loss) else math.nan
        lines.append(
            f"| `{r['model']}` | {to_spread(r['time_s'], times)} | {significant(r['prepare_s'])} "
            f"| {significant(r['first_call_s'])} | {significant(base)} "
            f"| {significant(r['ratio'])}x | {loss:.4g} "
            f"| {'-' if math.isnan(relative) else f'{relative:+.1e}'} | {r['status']} "
            f"| {r['peak_mib']:.0f} |"
        )
    return lines


def pair_lines(pair: dict | None) -> list[str]:
    if not pair:
        return []
    ratios = pair["ratios"]
    return [
        f"`{pair['numerator']}` takes {significant(statistics.median(ratios))} times "
        f"`{pair['denominator']}`'s time: the median of {len(ratios)} back-to-back pairs on the "
        f"same table, the order alternating (range {significant(min(ratios))} to "
        f"{significant(max(ratios))}).",
        "",
    ]


def catalog_lines(catalog: dict | None) -> list[str]:
    if not catalog:
        return []
    c = catalog
    return [
        "`fit --catalog` as a user runs it, in one process: each of the catalog's "
        f"{c['materials']} materials measured on the MERL grid (stride {c['stride']}), then "
        "fitted with every benched model:",
        "",
        "| materials x models | wall (s) | of which synthesis (s) | fits' own time (s) "
        "| compile (s) | peak memory growth (MiB) | converged |",
        "|---|---|---|---|---|---|---|",
        f"| {c['materials']} x {len(c['models'])} | {significant(c['wall_s'])} "
        f"| {significant(c['synthesis_s'])} | {significant(c['fit_time_s'])} "
        f"| {significant(c['compile_s'])} | {c['peak_mib']:.0f} "
        f"| {c['converged']}/{c['fits']} |",
        "",
    ]


def measure(bench_args: list[str]) -> dict:
    """Run the bench; its records with the machine, load, date, commit and versions."""
    before, code = load(), commit()
    versions = {p: version(p) for p in ("brdf-fit", "jax", "mitsuba", "scipy")}
    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    with tempfile.TemporaryDirectory(prefix="brdf-performance-") as tmp:
        out = Path(tmp) / "bench.json"
        command = [sys.executable, "-m", "cli", "bench", *bench_args, "--json", str(out)]
        subprocess.run(command, cwd=ROOT, check=True)
        bench = json.loads(out.read_text())
    return {
        "bench": bench,
        "bench_args": list(bench_args),
        "load_before": before,
        "load_after": load(),
        "date": date,
        "commit": code,
        "machine": machine(),
        "cores": os.cpu_count(),
        "versions": versions,
    }


def page(run: dict) -> str:
    result, bench_args = run["bench"], run["bench_args"]
    before, after = run["load_before"], run["load_after"]
    models = result["models"]
    shown = " ".join(["brdf-fit", "bench", *map(shlex.quote, bench_args)])
    regenerate = COMMAND + (" -- " + " ".join(map(shlex.quote, bench_args)) if bench_args else "")
    stride = models[0]["stride"] if models else 1
    samples = models[0]["n_samples"] if models else 0
    busy = max(float(x) for x in (*before.split(", "), *after.split(", "))) > 0.5 * run["cores"]
    shared = (
        "\n  Other jobs shared the machine: the times move from run to run, the small fits' the most."
        if busy
        else ""
    )
    versions = ", ".join(f"{name} {v}" for name, v in run["versions"].items())
    lines = [
        "# Performance",
        "",
        f"Generated by `{regenerate}` (which runs `{shown} --json`); do not edit by hand.",
        "",
        f"- Machine: {run['machine']}.",
        f"- Load average (1, 5, 15 min): {before} before the run, {after} after it.{shared}",
        f"- Date: {run['date']}; commit {run['commit']}; {versions}.",
        "",
        "## Our engine against scipy on the same residual",
        "",
        "`brdf-fit bench` synthesises a full MERL table of a Blinn-Phong + Lambert material (1 %",
        "multiplicative noise) and fits it with every model twice: with the toolkit's engine",
        "(`fitting.fit`, its defaults) and with `scipy.optimize.least_squares` (trf,",
        "finite-difference Jacobian) on the identical residual, data and start. "
        f"{samples:,} samples (stride {stride}).",
        "",
        "- *ours*: the median of the steady-state calls (`FitResult.time_s`, compilation",
        "  excluded), rounded to the spread of those calls; *data prep*: the part of it that",
        "  selects and merges the rows; *first call*: the whole first call, compilation or the",
        "  persistent cache's load included;",
        "- *scipy*: one call, its own masking and start included; *ratio*: scipy's time over ours;",
        "- *scipy's loss, relative*: (scipy's loss - ours) / ours: positive where ours is lower;",
        "- *peak memory*: the growth of resident memory during one of our calls.",
        "",
        *bench_table(models),
        "",
        *pair_lines(result.get("pair")),
        *catalog_lines(result.get("catalog")),
        "Times other than the bench's are on the pages of their commands, each with the command",
        "that reproduces it: [fitting](fitting.md#speed), [photographs](photographs.md#timings),",
        "[rendering](rendering.md#timings), [the OpenGL pipeline](realtime.md#the-opengl-pipeline).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=PAGE, help=f"the page (default {PAGE})")
    parser.add_argument("--json", type=Path, help="also write the run's records here")
    parser.add_argument("--from-json", type=Path, help="write the page from a --json file")
    parser.add_argument("bench_args", nargs="*", help="arguments for brdf-fit bench (after --)")
    args = parser.parse_args(argv)
    if args.from_json:
        run = json.loads(args.from_json.read_text())
    else:
        run = measure(args.bench_args)
    if args.json:
        args.json.write_text(json.dumps(run, indent=2, sort_keys=True) + "\n")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(page(run))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
