"""Parameter tables: params.json (the contract later commands read), params.csv, params.md.

params.json is a JSON list of records (`FitResult.to_record`), keys sorted, one per
(material, model), in fitting order. Colour parameters are [r, g, b] lists; non-finite
numbers are written as null.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from brdf.errors import DataFormatError
from brdf.inputs import check_name, read_json_file
from brdf.outputs import atomic_output, prepare_output_dir

TABLE_NAMES = ("params.json", "params.csv", "params.md")
REQUIRED_KEYS = {
    "material": str,
    "model": str,
    "params": dict,
    "metric": str,
    "loss": (int, float, type(None)),
    "rmse": (int, float, type(None)),
    "iterations": int,
    "time_s": (int, float, type(None)),
    "status": str,
}
STATUSES = ("converged", "max_steps", "failed")
PARAMETER_ORDER = ("kd", "ks", "exponent", "roughness", "f0")


def _records(results: Iterable) -> list[dict]:
    return [r if isinstance(r, Mapping) else r.to_record() for r in results]


def params_json(results: Iterable) -> str:
    """params.json text for FitResults (or records)."""
    return json.dumps(_records(results), sort_keys=True, indent=2, allow_nan=False) + "\n"


def _ordered_parameter_names(records: Sequence[Mapping]) -> list[str]:
    names = {name for r in records for name in r["params"]}
    return [n for n in PARAMETER_ORDER if n in names] + sorted(names - set(PARAMETER_ORDER))


def params_csv(results: Iterable) -> str:
    """params.csv text: one row per fit; colour parameters as name_r, name_g, name_b."""
    records = _records(results)
    names = _ordered_parameter_names(records)
    colour = {n for r in records for n, v in r["params"].items() if isinstance(v, list)}
    param_cols: list[str] = []
    for n in names:
        param_cols += [f"{n}_{c}" for c in "rgb"] if n in colour else [n]
    head = ["material", "model", "metric", "status"]
    tail = ["loss", "rmse", "relative_error", "iterations", "time_s", "compile_s", "restarts",
            "restarts_agreed", "message"]  # fmt: skip
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(head + param_cols + tail)
    for r in records:
        row = [r.get(k, "") for k in head]
        for n in names:
            v = r["params"].get(n)
            if n in colour:
                row += list(v) if isinstance(v, list) else ["", "", ""]
            else:
                row.append("" if v is None else v)
        row += ["" if r.get(k) is None else r.get(k) for k in tail]
        writer.writerow(row)
    return out.getvalue()


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, list):
        return "(" + ", ".join(_fmt(v) for v in x) + ")"
    x = float(x)
    if not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    return f"{x:.3g}" if 1e-3 <= abs(x) < 1e4 else f"{x:.2e}"


def params_rows(results: Iterable) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the parameter table like Ngan et al.'s: material x model,
    parameters and errors, formatted; the material is named on its first row only."""
    records = _records(results)
    names = _ordered_parameter_names(records)
    header = ["material", "model", *names, "loss", "rmse", "rel. error", "iters", "time (s)",
              "status"]  # fmt: skip
    rows = []
    previous = None
    for r in records:
        material = r["material"] if r["material"] != previous else ""
        previous = r["material"]
        cells = [material, r["model"], *(_fmt(r["params"].get(n)) for n in names)]
        cells += [_fmt(r.get("loss")), _fmt(r.get("rmse")), _fmt(r.get("relative_error")),
                  str(r.get("iterations", "")), _fmt(r.get("time_s")), r.get("status", "")]  # fmt: skip
        rows.append(cells)
    return header, rows


def params_markdown(results: Iterable) -> str:
    """The parameter table (`params_rows`) as Markdown."""
    header, rows = params_rows(results)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cells) + " |" for cells in rows]
    return "\n".join(lines) + "\n"


def write_tables(
    results: Iterable, out_dir: str | os.PathLike, *, force: bool = True
) -> list[Path]:
    """Write params.json, params.csv and params.md into `out_dir` (created if missing).

    All three are written to temporary files first and renamed only when every one was
    written, so a failure leaves none of them behind.
    """
    records = _records(results)
    texts = (params_json(records), params_csv(records), params_markdown(records))
    directory = prepare_output_dir(out_dir)
    paths = [directory / name for name in TABLE_NAMES]
    with contextlib.ExitStack() as stack:
        temps = [stack.enter_context(atomic_output(p, force=force)) for p in paths]
        for tmp, text in zip(temps, texts, strict=True):
            tmp.write_text(text, encoding="utf-8")
    return paths


def _check_number_list(value, where: str) -> None:
    if isinstance(value, list):
        if len(value) != 3 or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise ValueError(f"{where}: expected a number or [r, g, b]")
    elif value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise ValueError(f"{where}: expected a number or [r, g, b]")


def read_params(path: str | os.PathLike) -> list[dict]:
    """Records of a params.json file, validated; `DataFormatError` naming the problem."""
    path = Path(path)
    records = read_json_file(path)  # strict: no NaN, bounded depth and size, no special files
    if not isinstance(records, list):
        raise DataFormatError(f"{path}: expected a JSON list of fit records")
    for i, record in enumerate(records):
        where = f"{path}: record {i}"
        if not isinstance(record, dict):
            raise DataFormatError(f"{where}: expected an object")
        for key, kind in REQUIRED_KEYS.items():
            if key not in record:
                raise DataFormatError(f"{where}: missing key {key!r}")
            value = record[key]
            if isinstance(value, bool) or not isinstance(value, kind):
                raise DataFormatError(f"{where}: {key!r} has the wrong type")
        check_name(record["material"], where)
        check_name(record["model"], where)
        if record["status"] not in STATUSES:
            raise DataFormatError(
                f"{where}: status {record['status']!r} is not one of {', '.join(STATUSES)}"
            )
        for name, value in record["params"].items():
            try:
                _check_number_list(value, f"{where}: parameter {name!r}")
            except ValueError as exc:
                raise DataFormatError(str(exc)) from None
    return records
