"""Fuzz the input boundary (issue 16): damaged inputs of every kind we read.

Seeded generators build more than 1000 damaged inputs: MERL ``.binary`` files (truncations,
header corruption, bit flips and in-place damage of one full-size file), ``.binary.json``
sidecars (deep nesting, NaN, wrong types, path-like names, invalid UTF-8, byte damage),
``.npz`` samples files (truncated, byte-flipped, compressed with a bad CRC, a ``.npy``
renamed, wrong keys / shapes / dtypes, NaN, overflowing weights, damaged metadata), BSDF
JSON for `synth` (NaN, out-of-range or wrongly typed parameters, unknown or path-like
types, deep nesting, byte damage), special files (FIFOs, devices, directories, symlink
loops), images as `fit-images` reads them (PNG, JPEG and EXR, masks among them: truncated,
byte-flipped, declaring huge sizes or decompression bombs, grey / alpha / palette / 1-bit /
16-bit / RGBA / luminance-only channels, NaN, inf, negative and all-zero values, one format
under another's suffix) and params.json as `export`, `raster` and `render` read it (unknown
or path-like models, parameters missing, extra, out of range, wrongly shaped or typed, byte
damage). The library readers must raise only our named errors (`BRDFError` subclasses) or
accept the data; a seeded sample of the rejected ones goes through the real CLI (``brdf-fit
fit FILE --models lambert --out-dir D``, ``brdf-fit synth JSON --out F``, ``brdf-fit
fit-images IMAGE --scene grazing``, ``brdf-fit export / raster / render`` of a params.json),
which must exit 2 with exactly one stderr line, no traceback and no output files.

Outcomes per case: clean error (a `BRDFError`), accepted (valid data), crash (any other
exception), hang (longer than `HANG_SECONDS`), partial output (CLI only: files left).
Run with ``-s`` to print the counts; measured on the 2-core machine: see `MEASURED`.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import threading
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from image_files import declared_png, exr_bytes, with_data_window

from brdf import MERLTable, read_merl, read_samples, write_merl
from brdf.errors import BRDFError
from brdf.merl import HEADER_BYTES, MERL_FILE_BYTES, MERL_SHAPE, read_sidecar, sidecar_path

SEED = 16
HANG_SECONDS = 5.0
CLI_SAMPLE = 24
CLI = Path(sys.executable).with_name("brdf-fit")
MEASURED = {
    "merl": "259 tried: 250 clean error, 9 accepted (payload bit flips), 0 crash, 0 hang",
    "sidecar": "205 tried: 201 clean error, 4 accepted (damage that is still valid), 0 crash",
    "npz": "518 tried: 512 clean error, 6 accepted (byte flips outside the data), 0 crash",
    "bsdf": "170 tried: 170 clean error, 0 crash (null used to segfault Mitsuba), 0 hang",
    "special": "24 tried (FIFO, devices, directory, symlinks x 3 readers): 24 clean error",
    "cli": "24 run: 24 clean error (exit 2, one stderr line), 0 traceback, 0 partial output",
    "image": "278 tried: 211 clean error, 67 accepted (valid masks and modes, byte flips "
    "outside the pixels), 0 crash (OpenEXR's own prints used to add stderr lines), 0 hang",
    "params": "180 tried per reader (export / raster / render): 178 / 177 / 178 clean error, "
    "the rest valid, 0 crash (albedos beyond float32 used to warn and write inf), 0 hang",
    "cli-inputs": "7 run: 7 clean error (exit 2, one stderr line), 0 traceback, 0 partial output",
}
"""Counts measured on the 2-core machine (the test prints the current ones with -s)."""


@dataclass(frozen=True)
class Case:
    """One damaged input: `make(folder)` writes it and returns what the reader takes."""

    kind: str
    label: str
    make: Callable[[Path], object]
    must_fail: bool = True


def outcome_of(reader: Callable[[object], object], arg: object) -> tuple[str, str]:
    """(outcome, detail) of one reader call, run in a thread so that a hang is caught."""
    result: list[tuple[str, str]] = []

    def call() -> None:
        try:
            reader(arg)
            result.append(("accepted", ""))
        except BRDFError as exc:
            result.append(("clean error", str(exc)))
        except Exception as exc:  # noqa: BLE001 - any other exception is a crash
            result.append(("crash", f"{type(exc).__name__}: {exc}"[:300]))

    worker = threading.Thread(target=call, daemon=True)
    worker.start()
    worker.join(HANG_SECONDS)
    return result[0] if result else ("hang", "")


# --- valid inputs the damage starts from --------------------------------------------------------


def valid_sample_arrays(rng: np.random.Generator, n: int = 16) -> dict[str, np.ndarray]:
    def unit() -> np.ndarray:
        v = rng.normal(size=(n, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.1
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    return {
        "wi": unit(),
        "wo": unit(),
        "values": rng.uniform(0.01, 0.5, (n, 3)),
        "weights": np.full(n, 39.0 / n),
        "metadata": np.array(json.dumps({"material": "fuzz", "seed": 1})),
    }


def npz_bytes(arrays: dict[str, np.ndarray], compressed: bool = False) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return buffer.getvalue()


VALID_SIDECAR = {"bin_position": "edge", "material": "fuzz", "noise": 0.0, "seed": 3}
VALID_BSDF = {"type": "roughconductor", "material": "Au", "alpha": 0.2, "distribution": "ggx"}


@pytest.fixture(scope="module")
def full_table(tmp_path_factory) -> Path:
    rng = np.random.default_rng(SEED)
    path = tmp_path_factory.mktemp("valid") / "valid.binary"
    write_merl(MERLTable(rng.uniform(0.0, 2.0, (*MERL_SHAPE, 3)), {"material": "v"}), path)
    sidecar_path(path).unlink()
    return path


# --- generators -------------------------------------------------------------------------------


def _write(name: str, data: bytes) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        path = folder / name
        path.write_bytes(data)
        return path

    return make


def merl_cases(rng: np.random.Generator, prefix: bytes) -> list[Case]:
    """Small damaged MERL files (the format has a fixed size: any short file is truncated)."""
    header = np.array(MERL_SHAPE, dtype="<i4").tobytes()
    cases = []
    for i in range(150):
        length = int(rng.integers(0, len(prefix)))
        cases.append(Case("merl", f"truncated-{length}", _write(f"t{i}.binary", prefix[:length])))
    for i in range(80):
        damaged = bytearray(header + prefix[HEADER_BYTES : HEADER_BYTES + 64])
        for _ in range(int(rng.integers(1, 4))):
            damaged[int(rng.integers(0, HEADER_BYTES))] = int(rng.integers(0, 256))
        cases.append(Case("merl", f"header-{i}", _write(f"h{i}.binary", bytes(damaged))))
    for i, dims in enumerate([(0, 0, 0), (-90, 90, 180), (2**31 - 1,) * 3, (90, 90, 179)]):
        data = np.array(dims, dtype="<i4").tobytes() + prefix[HEADER_BYTES:]
        cases.append(Case("merl", f"dims-{dims}", _write(f"d{i}.binary", data)))
    return cases


def full_size_damage(
    rng: np.random.Generator,
) -> list[tuple[str, Callable[[bytearray], None], bool]]:
    """In-place damage of one full-size file: (label, damage, must_fail)."""

    def flip_header(data: bytearray, at: int = 0) -> None:
        data[at] ^= 0x40

    def nan_at(offset: int) -> Callable[[bytearray], None]:
        def damage(data: bytearray) -> None:
            data[offset : offset + 8] = np.array([np.nan]).tobytes()

        return damage

    def inf_at(offset: int) -> Callable[[bytearray], None]:
        def damage(data: bytearray) -> None:
            data[offset : offset + 8] = np.array([-np.inf]).tobytes()

        return damage

    def bit_flip(offset: int, bit: int) -> Callable[[bytearray], None]:
        def damage(data: bytearray) -> None:
            data[offset] ^= 1 << bit

        return damage

    cells = rng.integers(0, 3 * MERL_SHAPE[0] * MERL_SHAPE[1] * MERL_SHAPE[2], 8)
    out = [(f"header-byte-{b}", lambda d, b=b: flip_header(d, b), True) for b in (0, 5, 11)]
    out += [(f"nan-{c}", nan_at(HEADER_BYTES + 8 * int(c)), True) for c in cells[:4]]
    out += [(f"inf-{c}", inf_at(HEADER_BYTES + 8 * int(c)), True) for c in cells[4:]]

    def huge_at(offset: int) -> Callable[[bytearray], None]:
        def damage(data: bytearray) -> None:
            data[offset : offset + 8] = np.array([1e300]).tobytes()

        return damage

    out += [(f"huge-{c}", huge_at(HEADER_BYTES + 8 * int(c)), True) for c in cells[:2]]
    for i in range(9):  # low-order bit flips in the payload: still valid float64 values
        offset = HEADER_BYTES + 8 * int(rng.integers(0, 1000)) + int(rng.integers(0, 6))
        out.append((f"payload-bit-{i}", bit_flip(offset, int(rng.integers(0, 8))), False))
    return out


def sidecar_texts(rng: np.random.Generator) -> list[tuple[str, bytes, bool]]:
    base = json.dumps(VALID_SIDECAR).encode()
    out: list[tuple[str, bytes, bool]] = []
    for depth in (33, 40, 200, 1000, 5000, 100000):
        out.append((f"deep-list-{depth}", b"[" * depth + b"]" * depth, True))
        nested = '{"a": ' * depth + "1" + "}" * depth
        out.append((f"deep-object-{depth}", nested.encode(), True))
    for token in ("NaN", "Infinity", "-Infinity", "1e400", "-1e999"):
        out.append((f"constant-{token}", f'{{"noise": {token}}}'.encode(), True))
        out.append((f"nested-{token}", f'{{"bsdf": {{"alpha": [{token}]}}}}'.encode(), True))
    for value in (1, None, True, [], {}, "middle", "EDGE", "edge ", ["edge"]):
        out.append((f"bin-{value!r}", json.dumps({"bin_position": value}).encode(), True))
    names = [
        "..",
        ".",
        "../x",
        "a/b",
        "/abs",
        "a\\b",
        "a\x00b",
        "n" * 101,
        "",
        " ",
        "a\nb",
        7,
        None,
    ]
    names += [["x"], {"a": 1}, "..hidden", "x" * 1000]
    for name in names:
        out.append((f"name-{name!r}"[:40], json.dumps({"material": name}).encode(), True))
    for top in ("[]", "1", '"x"', "null", "true", ""):
        out.append((f"top-{top}", top.encode(), True))
    out += [("utf8", b'{"material": "\xff\xfe"}', True), ("bom", b"\xef\xbb\xbf{}", True)]
    out.append(("huge-int", b'{"seed": ' + b"9" * 5000 + b"}", True))
    while len(out) < 200:
        out.append((f"damaged-{len(out)}", damaged_text(rng, base, (0, 256)), False))
    return out


def damaged_text(rng: np.random.Generator, base: bytes, byte_range: tuple[int, int]) -> bytes:
    """`base` cut at a random length, or with 1 to 3 bytes replaced from `byte_range`."""
    data = bytearray(base)
    if rng.random() < 0.5:
        return bytes(data[: int(rng.integers(0, len(data)))])
    for _ in range(int(rng.integers(1, 4))):
        data[int(rng.integers(0, len(data)))] = int(rng.integers(*byte_range))
    return bytes(data)


def npz_cases(rng: np.random.Generator) -> list[Case]:
    cases: list[Case] = []

    def add(label: str, data: bytes, must_fail: bool = True) -> None:
        cases.append(Case("npz", label, _write(f"{len(cases)}.npz", data), must_fail))

    valid = valid_sample_arrays(rng)
    plain, packed = npz_bytes(valid), npz_bytes(valid, compressed=True)
    for _ in range(130):
        add(f"truncated-{len(cases)}", plain[: int(rng.integers(0, len(plain)))])
    for source, label in ((plain, "plain"), (packed, "compressed")):
        for _ in range(150):
            data = bytearray(source)
            for _ in range(int(rng.integers(1, 9))):
                data[int(rng.integers(0, len(data)))] ^= int(rng.integers(1, 256))
            add(f"flipped-{label}-{len(cases)}", bytes(data), must_fail=False)
    npy = io.BytesIO()
    np.save(npy, valid["wi"])
    add("npy-renamed", npy.getvalue())
    add("empty", b"")
    add("empty-zip", npz_bytes({}))
    add("not-zip", b"PK\x03\x04" + bytes(rng.integers(0, 256, 200, dtype=np.uint8)))
    for key in ("wi", "wo", "values"):
        add(f"no-{key}", npz_bytes({k: v for k, v in valid.items() if k != key}))
        renamed = {(f"{k}_x" if k == key else k): v for k, v in valid.items()}
        add(f"renamed-{key}", npz_bytes(renamed))
    shapes = [(16,), (16, 2), (16, 4), (3, 16), (0, 3), (16, 3, 1), ()]
    for key in ("wi", "wo", "values", "weights"):
        for shape in shapes:
            if key == "weights" and shape == (16,):
                continue
            array = np.resize(valid[key], shape) if shape else np.array(1.0)
            add(f"shape-{key}-{shape}", npz_bytes({**valid, key: array}))
    dtypes = [object, complex, "U5", "S5", "V8", [("a", "f8"), ("b", "f8"), ("c", "f8")]]
    for key in ("wi", "values", "weights", "metadata"):
        for dtype in dtypes:
            try:
                array = np.zeros(valid[key].shape, dtype=dtype)
            except (TypeError, ValueError):
                continue
            add(f"dtype-{key}-{dtype}", npz_bytes({**valid, key: array}))
    for key in ("wi", "wo"):
        for bad in (np.nan, np.inf, -np.inf, 2.0):
            array = valid[key].copy()
            array[int(rng.integers(0, 16)), int(rng.integers(0, 3))] = bad
            add(f"{key}-{bad}", npz_bytes({**valid, key: array}))
    for bad in (np.inf, -np.inf, 1e300):
        add(f"values-{bad}", npz_bytes({**valid, "values": np.full((16, 3), bad)}))
    add("values-nan", npz_bytes({**valid, "values": np.full((16, 3), np.nan)}), must_fail=False)
    for weights in (1e308, 1e200, 1e15, -1.0, np.nan, np.inf, 0.0):
        add(f"weights-all-{weights}", npz_bytes({**valid, "weights": np.full(16, weights)}))
    add("weights-sum-overflow", npz_bytes({**valid, "weights": np.r_[np.full(15, 1.0), 1.7e308]}))
    for text, label in (
        ("[" * 10000 + "]" * 10000, "deep"),
        ('{"scene": NaN}', "nan"),
        ('{"material": "../up"}', "path-name"),
        ('{"material": "' + "m" * 200 + '"}', "long-name"),
        ("[1, 2]", "not-object"),
        ("{broken", "broken"),
        ('{"x": 1e999}', "overflow"),
    ):
        add(f"metadata-{label}", npz_bytes({**valid, "metadata": np.array(text)}))
    return cases


def bsdf_texts(rng: np.random.Generator) -> list[tuple[str, str, bool]]:
    base = json.dumps(VALID_BSDF)
    out: list[tuple[str, str, bool]] = []
    for value in ("NaN", "Infinity", "-Infinity", "-0.1", "0", "0.0", "1.5", "1e400", "-1e308"):
        out.append((f"alpha-{value}", base.replace('"alpha": 0.2', f'"alpha": {value}'), True))
    for value in ('"x"', "[]", "{}", "null", "true", "[0.1, -1]"):
        out.append((f"alpha-type-{value}", base.replace('"alpha": 0.2', f'"alpha": {value}'), True))
    for kind in ("no-such-plugin", "../../x", "a/b", "", "x" * 100, "sphere", "point", "rgb"):
        out.append((f"type-{kind}"[:40], json.dumps({"type": kind}), True))
    for kind in (1, None, [], {}, True):
        out.append((f"type-{kind!r}", json.dumps({"type": kind}), True))
    for top in ("[]", "1", '"diffuse"', "null", "{}", '{"reflectance": 0.5}'):
        out.append((f"top-{top}", top, True))
    for depth in (40, 1000, 100000):
        out.append(
            (f"deep-{depth}", '{"type": "diffuse", "x": ' + "[" * depth + "]" * depth + "}", True)
        )
    blend = {"type": "blendbsdf", "weight": 0.3, "bsdf_0": VALID_BSDF, "bsdf_1": dict(VALID_BSDF)}
    for weight in (-0.5, 1.5, "NaN"):
        text = json.dumps({**blend, "weight": 0}).replace('"weight": 0', f'"weight": {weight}')
        out.append((f"blend-weight-{weight}", text, True))
    out.append(
        ("blend-inner-alpha", json.dumps({**blend, "bsdf_1": {**VALID_BSDF, "alpha": -1}}), True)
    )
    for value in ("[-0.5, 0.5, 0.5]", "[NaN, 0, 0]", "[1e300, 0, 0]", '"x"'):
        text = '{"type": "diffuse", "reflectance": {"type": "rgb", "value": ' + value + "}}"
        out.append((f"reflectance-{value}", text, True))
    for device in ("/dev/zero", "/dev/null", "/proc/self/mem"):
        text = json.dumps(
            {"type": "diffuse", "reflectance": {"type": "bitmap", "filename": device}}
        )
        out.append((f"bitmap-{device}", text, True))
    while len(out) < 160:
        data = bytearray(base.encode())
        if rng.random() < 0.4:
            data = data[: int(rng.integers(1, len(data)))]
        else:
            for _ in range(int(rng.integers(1, 4))):
                data[int(rng.integers(1, len(data)))] = int(rng.integers(32, 127))
        out.append((f"damaged-{len(out)}", data.decode("ascii", errors="replace"), False))
    return out


def special_files(folder: Path) -> list[tuple[str, Path]]:
    fifo = folder / "fifo.binary"
    os.mkfifo(fifo)
    loop = folder / "loop.npz"
    os.symlink(loop, loop)
    to_fifo = folder / "to-fifo.npz"
    os.symlink(fifo, to_fifo)
    broken = folder / "broken.binary"
    os.symlink(folder / "absent", broken)
    directory = folder / "dir.npz"
    directory.mkdir()
    return [
        ("fifo", fifo),
        ("symlink-to-fifo", to_fifo),
        ("symlink-loop", loop),
        ("broken-symlink", broken),
        ("directory", directory),
        ("dev-zero", Path("/dev/zero")),
        ("dev-null", Path("/dev/null")),
        ("dev-urandom", Path("/dev/urandom")),
    ]


# --- the library readers ----------------------------------------------------------------------


OUTCOMES = ("clean error", "accepted", "crash", "hang", "partial output")


def tally(kind: str, outcomes: list[tuple[object, str, str]]) -> Counter:
    counts = Counter(outcome for _, outcome, _ in outcomes)
    shown = ", ".join(f"{counts[k]} {k}" for k in OUTCOMES)
    print(f"\nfuzz {kind}: {len(outcomes)} tried: {shown}")
    return counts


def check(kind: str, results: list[tuple[object, str, str, bool]], minimum: int) -> None:
    counts = tally(kind, [(c, o, d) for c, o, d, _ in results])
    bad = [(c, o, d) for c, o, d, must_fail in results if o in ("crash", "hang")]
    assert not bad, bad[:5]
    wrongly_accepted = [c for c, o, _, must_fail in results if must_fail and o == "accepted"]
    assert not wrongly_accepted, wrongly_accepted[:5]
    assert sum(counts.values()) >= minimum


def test_fuzz_merl_reader(tmp_path, full_table):
    rng = np.random.default_rng(SEED)
    with open(full_table, "rb") as handle:
        prefix = handle.read(200_000)
    results = []
    for case in merl_cases(rng, prefix):
        outcome, detail = outcome_of(read_merl, case.make(tmp_path))
        results.append((case.label, outcome, detail, case.must_fail))
    original = bytearray(full_table.read_bytes())
    target = tmp_path / "full.binary"
    for label, damage, must_fail in full_size_damage(rng):
        data = bytearray(original)
        damage(data)
        target.write_bytes(bytes(data))
        results.append((label, *outcome_of(read_merl, target), must_fail))
    for label, size in (("cut-1", MERL_FILE_BYTES - 1), ("cut-8", MERL_FILE_BYTES - 8)):
        target.write_bytes(bytes(original[:size]))
        results.append((label, *outcome_of(read_merl, target), True))
    target.write_bytes(bytes(original) + b"\0")
    results.append(("oversized", *outcome_of(read_merl, target), True))
    check("merl", results, 250)


def test_fuzz_sidecar_reader(tmp_path, full_table):
    rng = np.random.default_rng(SEED + 1)
    results = []
    texts = sidecar_texts(rng)
    for i, (label, data, must_fail) in enumerate(texts):
        table = tmp_path / f"s{i}.binary"
        sidecar_path(table).write_bytes(data)
        results.append((label, *outcome_of(read_sidecar, table), must_fail))
    for label, data, must_fail in texts[:: len(texts) // 5][:5]:  # a few through read_merl
        table = tmp_path / f"linked-{len(results)}.binary"
        os.link(full_table, table)
        sidecar_path(table).write_bytes(data)
        results.append((f"read_merl-{label}", *outcome_of(read_merl, table), must_fail))
    check("sidecar", results, 200)


def test_fuzz_npz_reader(tmp_path):
    rng = np.random.default_rng(SEED + 2)
    results = []
    for case in npz_cases(rng):
        results.append((case.label, *outcome_of(read_samples, case.make(tmp_path)), case.must_fail))
    check("npz", results, 500)


def test_fuzz_bsdf_json(tmp_path):
    from scenes.mitsuba.gonio import resolve_bsdf

    rng = np.random.default_rng(SEED + 3)
    results = []
    texts = bsdf_texts(rng)
    for label, text, must_fail in texts:
        results.append((label, *outcome_of(resolve_bsdf, text), must_fail))
    for label, text, must_fail in texts[:10]:  # the same through a .json file
        path = tmp_path / f"{len(results)}.json"
        path.write_text(text, encoding="utf-8")
        results.append((f"file-{label}", *outcome_of(resolve_bsdf, str(path)), must_fail))
    check("bsdf", results, 160)


def test_fuzz_special_files(tmp_path):
    from brdf import read_json_file

    results = []
    for label, path in special_files(tmp_path):
        for reader in (read_merl, read_samples, read_json_file):
            results.append((f"{label}-{reader.__name__}", *outcome_of(reader, path), True))
    check("special", results, 20)


# --- images and params.json -------------------------------------------------------------------


def _png(array: np.ndarray, mode: str | None = None) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    image = Image.fromarray(array)
    (image.convert(mode) if mode else image).save(buffer, format="PNG")
    return buffer.getvalue()


def _jpeg(array: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="JPEG", quality=90)
    return buffer.getvalue()


def _damaged(rng: np.random.Generator, data: bytes, count: int, label: str) -> list:
    """(label, bytes, must_fail) truncations (must fail) and byte flips (may be accepted)."""
    out = []
    for i in range(count):
        if i % 2 == 0:
            out.append((f"{label}-cut-{i}", data[: int(rng.integers(0, len(data)))], True))
        else:
            flipped = bytearray(data)
            for _ in range(int(rng.integers(1, 6))):
                flipped[int(rng.integers(0, len(flipped)))] ^= int(rng.integers(1, 256))
            out.append((f"{label}-flip-{i}", bytes(flipped), False))
    return out


def image_cases(rng: np.random.Generator) -> list[tuple[str, str, bytes, bool]]:
    """(label, suffix, bytes, must_fail) of damaged and odd images."""
    rgb = rng.integers(1, 256, (32, 32, 3), dtype=np.uint8)
    linear = rng.uniform(0.01, 2.0, (32, 32, 3)).astype(np.float32)
    png, jpeg, exr = _png(rgb), _jpeg(rgb), exr_bytes(linear)
    cases = [("valid-png", ".png", png, False), ("valid-jpeg", ".jpg", jpeg, False),
             ("valid-exr", ".exr", exr, False)]  # fmt: skip
    for data, suffix, label in ((png, ".png", "png"), (jpeg, ".jpg", "jpeg"), (exr, ".exr", "exr")):
        cases += [(lab, suffix, d, f) for lab, d, f in _damaged(rng, data, 60, label)]
    for width, height in ((12000, 12000), (20000, 20000), (65535, 1), (1, 65535), (0, 0),
                          (8192, 8192), (4097, 4096), (2**31 - 1, 2**31 - 1)):  # fmt: skip
        for colour in (2, 0, 6):
            cases.append((f"declared-{width}x{height}-c{colour}", ".png",
                          declared_png(width, height, colour_type=colour), True))  # fmt: skip
        cases.append((f"exr-window-{width}x{height}", ".exr",
                      with_data_window(exr, max(width, 1), max(height, 1)), True))  # fmt: skip
    sof = bytearray(jpeg)
    at = sof.index(b"\xff\xc0") + 5  # SOF0: length (2), precision (1), then height, width
    sof[at : at + 4] = (65500).to_bytes(2, "big") * 2
    cases.append(("jpeg-declares-65500x65500", ".jpg", bytes(sof), True))
    mask = np.where(rgb[..., 0] > 128, 255, 0).astype(np.uint8)
    for label, data in (
        ("mask-grey", _png(mask)),
        ("mask-1bit", _png(mask > 0, mode="1")),
        ("mask-grey-alpha", _png(np.stack([mask, mask], axis=-1), mode="LA")),
        ("rgba", _png(np.concatenate([rgb, rgb[..., :1]], axis=-1))),
        ("palette", _palette_png(mask)),
        ("grey-16bit", _png(mask.astype(np.uint16) * 257)),
    ):
        cases.append((label, ".png", data, False))
    cases += [("mask-all-zero", ".png", _png(np.zeros((32, 32), np.uint8)), True),
              ("rgb-all-zero", ".png", _png(np.zeros((8, 8, 3), np.uint8)), True)]  # fmt: skip
    for label, channels in (("exr-y-only", "Y"), ("exr-rg", "RG"), ("exr-rgba", "RGBA"),
                            ("exr-rgbz", "RGBZ")):  # fmt: skip
        data = exr_bytes(np.ones((8, 8, len(channels))), channels)
        cases.append((label, ".exr", data, label in ("exr-y-only", "exr-rg")))
    cases.append(("exr-72-channels", ".exr", exr_bytes(np.ones((2, 2, 72)), _names(72)), True))
    for value in (np.nan, np.inf, -np.inf, -1.0):
        bad = linear.copy()
        bad[int(rng.integers(0, 32)), int(rng.integers(0, 32)), int(rng.integers(0, 3))] = value
        cases.append((f"exr-{value}", ".exr", exr_bytes(bad), True))
    cases.append(("exr-all-nan", ".exr", exr_bytes(np.full((8, 8, 3), np.nan)), True))
    cases.append(("exr-all-zero", ".exr", exr_bytes(np.zeros((8, 8, 3))), True))
    cases += [("png-as-exr", ".exr", png, True), ("exr-as-png", ".png", exr, True),
              ("jpeg-as-png", ".png", jpeg, False), ("gif-as-png", ".png", _gif(mask), True),
              ("empty-png", ".png", b"", True), ("empty-exr", ".exr", b"", True),
              ("text-as-jpeg", ".jpg", b"not an image at all", True),
              ("png-unknown-suffix", ".tiff", png, True)]  # fmt: skip
    return cases


def _names(count: int) -> list[str]:
    return ["R", "G", "B"] + [f"c{i}" for i in range(count - 3)]


def _palette_png(mask: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(mask).convert("P").save(buffer, format="PNG")
    return buffer.getvalue()


def _gif(mask: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(mask).save(buffer, format="GIF")
    return buffer.getvalue()


FIT_KEYS = {"metric": "ngan", "loss": 0.01, "rmse": 0.01, "iterations": 3, "time_s": 0.1,
            "status": "converged"}  # fmt: skip
VALID_PARAMS = [
    {"material": "gold", "model": "lambert", "params": {"kd": [0.4, 0.3, 0.2]}, **FIT_KEYS},
    {"material": "gold", "model": "blinn-phong",
     "params": {"kd": [0.1] * 3, "ks": [0.8, 0.6, 0.3], "exponent": 90.0}, **FIT_KEYS},
    {"material": "gold", "model": "ggx", "params": {"kd": [0.0] * 3, "ks": [1.0] * 3,
     "roughness": 0.05, "f0": [1.0, 0.8, 0.35]}, **FIT_KEYS},
]  # fmt: skip


def params_cases(rng: np.random.Generator) -> list[tuple[str, bytes, bool]]:
    """(label, params.json bytes, must_fail) of damaged fit tables."""

    def text(records) -> bytes:
        return json.dumps(records).encode()

    out = [("valid", text(VALID_PARAMS), False)]

    def record(i: int, **change) -> list:
        records = json.loads(json.dumps(VALID_PARAMS))
        records[i].update(change)
        return records

    def param(i: int, name: str, value) -> list:
        records = json.loads(json.dumps(VALID_PARAMS))
        records[i]["params"][name] = value
        return records

    for model in ("no-such-model", "../lambert", "", "Lambert", "x" * 200, "gltf\u0000", 7, None):
        out.append((f"model-{model!r}"[:40], text(record(0, model=model)), True))
    for params in ([], "kd", None, 1.0, {}, {"kd": [0.4, 0.3, 0.2], "ks": 0.5}):
        out.append((f"params-{params!r}"[:40], text(record(0, params=params)), True))
    # a tiny roughness is a number the models take (floored); albedos beyond float32 are not
    allowed = (1e-30,)
    for name, values in (("kd", [-0.1, [0.1, 0.2], [0.1] * 4, "x", None, [None] * 3, 1e308,
                                 [1e308] * 3, True, [[0.1]] * 3, {"r": 1}]),
                         ("exponent", [0.0, -5.0, 1e308, "90", [90.0] * 3, None, 1e7]),
                         ("ks", [-1.0, [0.1, -0.1, 0.1], 1e300])):  # fmt: skip
        for value in values:
            out.append((f"{name}-{value!r}"[:40], text(param(1, name, value)), True))
    for name, values in (("roughness", [0.0, -0.1, 1.5, 1e-30, [0.05] * 3]),
                         ("f0", [-0.5, 1.5, [1.0, 2.0, 0.3]])):  # fmt: skip
        for value in values:
            label = f"ggx-{name}-{value!r}"[:40]
            out.append((label, text(param(2, name, value)), value not in allowed))
    out.append(("missing-exponent", text([{**VALID_PARAMS[1], "params": {"kd": [0.1] * 3,
                "ks": [0.5] * 3}}]), True))  # fmt: skip
    for key in ("material", "model", "params", "status", "metric"):
        records = json.loads(json.dumps(VALID_PARAMS))
        del records[0][key]
        out.append((f"no-{key}", text(records), True))
    for status in ("done", "", None, 1):
        out.append((f"status-{status!r}", text(record(0, status=status)), True))
    for material in ("../up", "a/b", "", "m" * 101, None, 3):
        out.append((f"material-{material!r}"[:40], text(record(0, material=material)), True))
    out.append(("duplicate-records", text(VALID_PARAMS + VALID_PARAMS[:1]), False))
    for top in (b"", b"[]", b"{}", b"null", b"[1]", b"[[]]", b"NaN", b'[{"params": NaN}]'):
        out.append((f"top-{top!r}", top, True))
    out.append(("deep", b"[" * 5000 + b"]" * 5000, True))
    base = text(VALID_PARAMS)
    while len(out) < 180:
        out.append((f"damaged-{len(out)}", damaged_text(rng, base, (32, 127)), False))
    return out


def read_as_export(path: Path) -> None:
    """What `brdf-fit export --format brdf-explorer` reads and checks, into a scratch folder."""
    import tempfile

    from export import export_records, records_for_format, select_records
    from fitting import read_params

    records, _ = records_for_format(select_records(read_params(path)), "brdf-explorer")
    with tempfile.TemporaryDirectory() as folder:
        export_records(records, "brdf-explorer", folder)


def read_as_raster(path: Path) -> None:
    """What `brdf-fit raster` reads and checks before it draws."""
    from export import select_records
    from fitting import read_params
    from scenes import model_bsdf_dict

    for r in select_records(read_params(path)):
        model_bsdf_dict(r["model"], r["params"])


def read_as_render(path: Path) -> None:
    """What `brdf-fit render --reference gold` reads and checks before it renders."""
    from fitting import read_params
    from scenes.mitsuba.comparison import select_fits

    select_fits(read_params(path), ["gold"])


def test_fuzz_image_readers(tmp_path):
    from scenes.photo.photographs import read_photograph

    rng = np.random.default_rng(SEED + 5)
    results = []
    for i, (label, suffix, data, must_fail) in enumerate(image_cases(rng)):
        path = tmp_path / f"{i}{suffix}"
        path.write_bytes(data)
        results.append((label, *outcome_of(read_photograph, path), must_fail))
        if i % 7 == 0:  # some against a film too
            film = (lambda p: read_photograph(p, film=(32, 32)), path)
            results.append((f"film-{label}", *outcome_of(*film), must_fail))
    check("image", results, 270)


@pytest.mark.parametrize("reader", [read_as_export, read_as_raster, read_as_render])
def test_fuzz_params_json(tmp_path, reader):
    rng = np.random.default_rng(SEED + 6)
    results = []
    for i, (label, data, must_fail) in enumerate(params_cases(rng)):
        path = tmp_path / f"{i}.json"
        path.write_bytes(data)
        results.append((label, *outcome_of(reader, path), must_fail))
    check(f"params ({reader.__name__})", results, 180)


# --- the real CLI -----------------------------------------------------------------------------


def run_cli(args: list[str], out: Path) -> tuple[str, str]:
    """(outcome, detail) of one CLI run: exit 2, one stderr line, no traceback, no files."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "COLUMNS": "200"}
    try:
        done = subprocess.run(
            [str(CLI), *args], capture_output=True, text=True, timeout=60, env=env, check=False
        )
    except subprocess.TimeoutExpired:
        return "hang", " ".join(args)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    left = sorted(str(p) for p in out.rglob("*") if p.is_file()) if out.exists() else []
    if out.suffix and out.parent.exists():  # a file target: its folder must stay clean too
        left += sorted(str(p) for p in out.parent.iterdir() if p.name.startswith((".", out.name)))
    if "Traceback" in done.stderr or done.returncode not in (0, 2):
        return "crash", f"rc={done.returncode} {done.stderr[-400:]}"
    if left:
        return "partial output", ", ".join(left)
    if done.returncode == 0:
        return "accepted", " ".join(args)
    if len(lines) != 1:
        return "crash", f"{len(lines)} stderr lines: {done.stderr[-400:]}"
    return "clean error", lines[0]


def test_fuzz_cli_sample(tmp_path, full_table):
    rng = np.random.default_rng(SEED + 4)
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    npz = [c for c in npz_cases(np.random.default_rng(SEED + 2)) if c.must_fail]
    merl = merl_cases(rng, b"\x5a\x00\x00\x00" * 3 + bytes(4000))
    files = [c.make(inputs) for c in rng.permutation(np.array(npz, dtype=object))[:10]]
    files += [c.make(inputs) for c in rng.permutation(np.array(merl, dtype=object))[:3]]
    sidecars = [t for t in sidecar_texts(np.random.default_rng(SEED + 1)) if t[2]]
    for i in rng.permutation(len(sidecars))[:3]:  # a valid table beside a damaged sidecar
        table = inputs / f"side-{i}.binary"
        os.link(full_table, table)
        sidecar_path(table).write_bytes(sidecars[i][1])
        files.append(table)
    fifo = inputs / "pipe.npz"
    os.mkfifo(fifo)
    files.append(fifo)
    runs = []
    for i, path in enumerate(files):
        out = tmp_path / f"fit-{i}"
        runs.append((["fit", str(path), "--models", "lambert", "--out-dir", str(out)], out))
    bsdf = [t for t in bsdf_texts(np.random.default_rng(SEED + 3)) if t[2]]
    for i in rng.permutation(len(bsdf))[: CLI_SAMPLE - len(runs)]:
        out = tmp_path / f"synth-{i}" / "F.binary"
        out.parent.mkdir()
        runs.append((["synth", bsdf[i][1], "--out", str(out)], out))
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda run: (run[0], *run_cli(*run)), runs))
    counts = tally("cli", [(" ".join(a)[:80], o, d) for a, o, d in results])
    problems = [(a, o, d) for a, o, d in results if o != "clean error"]
    assert not problems, problems[:5]
    assert counts["clean error"] == len(runs) >= CLI_SAMPLE - 1


def test_fuzz_cli_inputs_sample(tmp_path):
    """A seeded sample of refused images through ``fit-images`` and of refused params.json
    through ``export``, ``raster`` and ``render``: exit 2, one line, nothing written."""
    rng = np.random.default_rng(SEED + 7)
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    images = [c for c in image_cases(np.random.default_rng(SEED + 5)) if c[3]]
    runs = []
    for i in rng.permutation(len(images))[:4]:
        label, suffix, data, _ = images[i]
        path = inputs / f"image-{i}{suffix}"
        path.write_bytes(data)
        out = tmp_path / f"fit-images-{i}"
        runs.append((["fit-images", str(path), "--scene", "grazing", "--models", "lambert",
                      "--out-dir", str(out), "--quiet"], out))  # fmt: skip
    params = [c for c in params_cases(np.random.default_rng(SEED + 6)) if c[2]]
    commands = (
        ["export", "{P}", "--format", "brdf-explorer", "--out-dir", "{O}"],
        ["raster", "--fit", "{P}", "--resolution", "8x8", "--supersample", "1", "--out-dir", "{O}"],
        ["render", "--reference", "gold", "--fit", "{P}", "--spp", "1", "--resolution", "8x8",
         "--out-dir", "{O}", "--quiet"],
    )  # fmt: skip
    for command, i in zip(commands, rng.permutation(len(params))[:3], strict=True):
        path = inputs / f"params-{i}.json"
        path.write_bytes(params[i][1])
        out = tmp_path / f"{command[0]}-{i}"
        runs.append(([a.replace("{P}", str(path)).replace("{O}", str(out)) for a in command], out))
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda run: (run[0], *run_cli(*run)), runs))
    counts = tally("cli-inputs", [(" ".join(a)[:80], o, d) for a, o, d in results])
    problems = [(a, o, d) for a, o, d in results if o != "clean error"]
    assert not problems, problems[:5]
    assert counts["clean error"] == len(runs) == 7
