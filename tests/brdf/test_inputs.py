"""The input boundary (issue 16): damaged files, special files, strict JSON, names, weights,
the sidecar's bin position, and output locations. Each case failed (traceback, hang or a
silent wrong answer) before the boundary existed."""

from __future__ import annotations

import io
import json
import os
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest

import brdf.outputs
from brdf import (
    InputWarning,
    MERLTable,
    Samples,
    grid_directions,
    prepare_output_dir,
    read_json_file,
    read_merl,
    read_npz,
    read_samples,
    write_merl,
    write_samples,
)
from brdf.errors import BRDFError, DataFormatError, InvalidParameterError, OutputError
from brdf.inputs import MAX_JSON_DEPTH, check_name, name_from_filename, parse_json_text
from brdf.merl import MERL_SHAPE, read_sidecar, sidecar_path
from brdf.outputs import atomic_output, replace_together

N = 12


def unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.1
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "wi": unit(rng, N),
        "wo": unit(rng, N),
        "values": rng.uniform(0.05, 0.5, (N, 3)),
        "weights": np.full(N, 39.0 / N),
        "metadata": np.array(json.dumps({"material": "grey"})),
    }


@pytest.fixture
def good_npz(tmp_path) -> Path:
    path = tmp_path / "good.npz"
    np.savez(path, **sample_arrays())
    return path


@pytest.fixture(scope="module")
def edge_table(tmp_path_factory) -> Path:
    """A full-size MERL file whose sidecar records bin position "edge"."""
    rng = np.random.default_rng(3)
    values = rng.uniform(0.01, 1.0, (*MERL_SHAPE, 3))
    path = tmp_path_factory.mktemp("merl") / "edgy.binary"
    write_merl(MERLTable(values, {"material": "edgy", "bin_position": "edge"}), path)
    return path


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --- corrupt .npz files --------------------------------------------------------------------


def test_read_samples_truncated_npz_one_error(good_npz, tmp_path):
    data = good_npz.read_bytes()
    for length in (0, 3, 30, len(data) // 2, len(data) - 1):
        path = tmp_path / f"cut{length}.npz"
        path.write_bytes(data[:length])
        with pytest.raises(DataFormatError, match=str(path)):
            read_samples(path)


def test_read_samples_bad_crc_compressed_one_error(tmp_path):
    path = tmp_path / "packed.npz"
    arrays = sample_arrays()
    arrays["values"] = np.tile(np.linspace(0.1, 0.4, 3), (N, 1))
    np.savez_compressed(path, **arrays)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(io.BytesIO(bytes(data))) as archive:
        info = archive.getinfo("values.npy")
    name_len, extra_len = np.frombuffer(data, "<u2", 2, info.header_offset + 26)
    start = info.header_offset + 30 + int(name_len) + int(extra_len)  # local header's own sizes
    for offset in (5, info.compress_size // 2, info.compress_size - 3):
        damaged = bytearray(data)
        damaged[start + offset] ^= 0x55
        path.write_bytes(bytes(damaged))
        with pytest.raises(DataFormatError, match="not a readable .npz"):
            read_samples(path)


def test_read_samples_crc_checked_even_for_stored_members(good_npz):
    data = bytearray(good_npz.read_bytes())
    index = data.index(b"values.npy") + 200  # inside the stored member's array bytes
    data[index] ^= 0x01
    good_npz.write_bytes(bytes(data))
    with pytest.raises(DataFormatError, match="CRC"):
        read_samples(good_npz)


def test_read_samples_npy_renamed_npz(tmp_path):
    path = tmp_path / "single.npz"
    with open(path, "wb") as handle:
        np.save(handle, np.zeros((N, 3)))
    with pytest.raises(DataFormatError, match="single .npy array, not an .npz"):
        read_samples(path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"values": np.array([object()] * N, dtype=object)}, "unsupported dtype"),
        ({"values": np.zeros((N, 3), dtype=complex)}, "non-numeric dtype"),
        ({"values": np.zeros(N, dtype=[("a", "f8"), ("b", "f8")])}, "unsupported dtype"),
        ({"wi": np.zeros((N, 3, 1))}, "has shape"),
        ({"metadata": np.array([1.0, 2.0])}, "0-d string array"),
        ({"metadata": np.array("[" * 5000 + "]" * 5000)}, "nested more than"),
        ({"metadata": np.array('{"scene": NaN}')}, "NaN is not a JSON number"),
        ({"metadata": np.array('{"material": "../../etc"}')}, "looks like a path"),
    ],
)
def test_read_samples_bad_members_one_error(tmp_path, change, message):
    path = tmp_path / "bad.npz"
    np.savez(path, **{**sample_arrays(), **change})  # object arrays are pickled by savez
    with pytest.raises(DataFormatError, match=message):
        read_samples(path)


def test_read_npz_header_larger_than_data_no_allocation(good_npz):
    data = bytearray(good_npz.read_bytes())
    header = data.index(b"(12, 3)")
    data[header : header + 7] = b"(10**9)"[:7].ljust(7)  # keeps the member's size, breaks it
    good_npz.write_bytes(bytes(data))
    with pytest.raises(DataFormatError):
        read_npz(good_npz)


# --- special files ---------------------------------------------------------------------------


@pytest.mark.parametrize("reader", [read_merl, read_samples, read_json_file])
def test_readers_refuse_fifo_without_blocking(tmp_path, reader):
    fifo = tmp_path / "pipe.binary"
    os.mkfifo(fifo)
    outcome = []
    worker = threading.Thread(target=lambda: outcome.append(_error_of(reader, fifo)), daemon=True)
    worker.start()
    worker.join(timeout=10)
    assert not worker.is_alive(), "reading a FIFO blocked"
    assert isinstance(outcome[0], DataFormatError) and "FIFO" in str(outcome[0])


def _error_of(reader, path):
    try:
        reader(path)
    except Exception as exc:  # noqa: BLE001 - the test inspects the class
        return exc
    return None


@pytest.mark.parametrize("reader", [read_merl, read_samples])
def test_readers_refuse_directories_and_devices(tmp_path, reader):
    with pytest.raises(DataFormatError, match="is a directory"):
        reader(tmp_path)
    with pytest.raises(DataFormatError, match="character device"):
        reader("/dev/null")


# --- strict JSON -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[" * 100000 + "]" * 100000, "nested more than"),
        ("[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1), "nested more than"),
        ('{"scene": NaN}', "NaN is not a JSON number"),
        ('{"a": -Infinity}', "Infinity is not a JSON number"),
        ('{"a": 1e400}', "overflows a float"),
        ('{"a": ' + "9" * 5000 + "}", "malformed JSON"),
        ("{bad", "malformed JSON"),
        (b"\xff\xfe{}", "not UTF-8"),
    ],
)
def test_parse_json_text_strict(text, message):
    with pytest.raises(DataFormatError, match=message):
        parse_json_text(text, "where")


def test_parse_json_text_accepts_plain_json():
    value = parse_json_text('{"a": [1, 2.5, "x", null, true], "b": {"c": -1e-3}}', "where")
    assert value == {"a": [1, 2.5, "x", None, True], "b": {"c": -1e-3}}


@pytest.mark.parametrize(
    ("sidecar", "message"),
    [
        ("[" * 3000 + "]" * 3000, "nested more than"),
        ('{"scene": NaN}', "NaN is not a JSON number"),
        ('{"material": ".."}', "looks like a path"),
        ('{"material": "a/b"}', "looks like a path"),
        ('{"material": "a\\u0000b"}', "control character"),
        ('{"material": "' + "m" * 101 + '"}', "more than 100"),
        ('{"material": 7}', "must be a string"),
        ('{"bin_position": ["edge"]}', "bin_position"),
        ("[]", "not a JSON object"),
    ],
)
def test_read_sidecar_rejects_bad_metadata(tmp_path, sidecar, message):
    table = tmp_path / "t.binary"
    sidecar_path(table).write_text(sidecar, encoding="utf-8")
    with pytest.raises(DataFormatError, match=message) as info:
        read_sidecar(table)
    assert "t.binary.json" in str(info.value)


def test_name_from_filename_never_a_path():
    assert name_from_filename("/x/gold.binary", ".binary") == "gold"
    assert name_from_filename("/x/..binary", ".binary") == "unnamed"
    assert name_from_filename("/x/a..b.npz", ".npz") == "a_b"
    assert len(name_from_filename("/x/" + "n" * 200 + ".npz", ".npz")) == 100
    for bad in ("..", "a/b", "a\\b", "", "x" * 101, "a\nb"):
        with pytest.raises(DataFormatError):
            check_name(bad, "where")
    assert check_name("gold-metallic-paint 2", "where") == "gold-metallic-paint 2"


# --- the sidecar's bin position is honoured ---------------------------------------------------


def test_load_reflectance_uses_sidecar_bin_position(edge_table):
    from scenes.sources import load_reflectance

    _, samples = load_reflectance(str(edge_table), stride=9)
    wi, _ = grid_directions("edge")
    assert samples.metadata["bin_position"] == "edge"
    assert np.array_equal(samples.wi, wi[::9, ::9, ::9].reshape(-1, 3))


def test_load_reflectance_explicit_override_warns_and_is_recorded(edge_table):
    from scenes.sources import load_reflectance

    with pytest.warns(InputWarning, match="recorded with bin position 'edge', read as 'centre'"):
        _, samples = load_reflectance(str(edge_table), bin_position="centre", stride=9)
    wi, _ = grid_directions("centre")
    assert np.array_equal(samples.wi, wi[::9, ::9, ::9].reshape(-1, 3))
    assert samples.metadata["bin_position"] == "centre"
    assert samples.metadata["recorded_bin_position"] == "edge"


def test_read_merl_reports_the_bin_position_it_used(edge_table):
    table = read_merl(edge_table)
    assert table.bin_position == "edge"
    assert table.to_samples(stride=30).metadata["bin_position"] == "edge"


# --- weights -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        (np.full(N, 1e308), "must total at most"),
        (np.full(N, 1e307), "must total at most"),
        (np.full(N, 1e12), "must total at most"),
        (np.r_[np.full(N - 1, 1.0), -1.0], "finite and >= 0"),
        (np.r_[np.full(N - 1, 1.0), np.nan], "finite and >= 0"),
        (np.zeros(N), "all 0"),
    ],
)
def test_read_samples_rejects_unusable_weights(tmp_path, weights, message):
    path = tmp_path / "w.npz"
    np.savez(path, **{**sample_arrays(), "weights": weights})
    with pytest.raises(DataFormatError, match=message):
        read_samples(path)


def test_samples_value_rejects_overflowing_weights():
    arrays = sample_arrays()
    with pytest.raises(InvalidParameterError, match="weights"):
        Samples(arrays["wi"], arrays["wo"], arrays["values"], np.full(N, 1e308))


def test_read_samples_rejects_huge_values(tmp_path):
    path = tmp_path / "v.npz"
    np.savez(path, **{**sample_arrays(), "values": np.full((N, 3), 1e300)})
    with pytest.raises(DataFormatError, match="above"):
        read_samples(path)


# --- output locations --------------------------------------------------------------------------


def test_prepare_output_dir_creates_and_checks(tmp_path):
    made = prepare_output_dir(tmp_path / "a" / "b")
    assert made.is_dir() and leftovers(made) == []
    assert prepare_output_dir(made) == made


@pytest.mark.parametrize("case", ["file", "under-file", "proc", "read-only"])
def test_prepare_output_dir_one_line_errors(tmp_path, monkeypatch, case):
    target = tmp_path / "out"
    if case == "file":
        target.write_text("x")
        message = "exists and is not a folder"
    elif case == "under-file":
        (tmp_path / "f").write_text("x")
        target = tmp_path / "f" / "g" / "out"
        message = "lies under"
    elif case == "proc":
        target = Path("/proc/brdf-fit-no-such/out")
        message = "cannot create this folder"
    else:

        def refuse(self, *args, **kwargs):
            raise PermissionError(13, "Permission denied", str(self))

        monkeypatch.setattr(Path, "mkdir", refuse)
        message = "Permission denied"
    with pytest.raises(OutputError, match=message) as info:
        prepare_output_dir(target)
    assert "\n" not in str(info.value)


def test_prepare_output_dir_unwritable_existing_folder(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(brdf.outputs.tempfile, "mkstemp", refuse)
    with pytest.raises(OutputError, match="cannot write into this folder"):
        prepare_output_dir(tmp_path)


def test_write_merl_onto_directory_leaves_nothing(tmp_path):
    table = MERLTable(np.zeros((*MERL_SHAPE, 3)), {"material": "m"})
    target = tmp_path / "EXISTING.binary"
    target.mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_merl(table, target, force=True)
    assert leftovers(tmp_path) == ["EXISTING.binary"]
    sidecar_path(tmp_path / "t.binary").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_merl(table, tmp_path / "t.binary", force=True)
    assert leftovers(tmp_path) == ["EXISTING.binary", "t.binary.json"]


def test_write_merl_failed_rename_restores_both(tmp_path, monkeypatch):
    path = tmp_path / "t.binary"
    old = MERLTable(np.zeros((*MERL_SHAPE, 3)), {"material": "old"})
    write_merl(old, path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real_replace = os.replace
    calls = []

    def flaky(src, dst):  # the new table's rename fails, every other rename works
        if Path(dst) == path and not calls:
            calls.append(dst)
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(brdf.outputs.os, "replace", flaky)
    new = MERLTable(np.ones((*MERL_SHAPE, 3)), {"material": "new"})
    with pytest.raises(OutputError, match="No space left"):
        write_merl(new, path, force=True)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before  # old table and its old sidecar, no temporary files


def test_replace_together_failed_write_leaves_nothing(tmp_path):
    def good(tmp):
        tmp.write_text("ok")

    def bad(tmp):
        raise OSError(5, "Input/output error")

    with pytest.raises(OSError):
        replace_together([(tmp_path / "a", good), (tmp_path / "b", bad)])
    assert leftovers(tmp_path) == []


def test_atomic_output_directory_target(tmp_path):
    with pytest.raises(OutputError, match="is a folder"), atomic_output(tmp_path):
        pass
    with pytest.raises(OutputError, match="lies under a file"):
        (tmp_path / "f").write_text("x")
        with atomic_output(tmp_path / "f" / "g.json"):
            pass


def test_write_samples_round_trip_still_exact(tmp_path):
    arrays = sample_arrays()
    samples = Samples(arrays["wi"], arrays["wo"], arrays["values"], arrays["weights"], {})
    write_samples(samples, tmp_path / "s.npz")
    back = read_samples(tmp_path / "s.npz")
    assert np.array_equal(back.values, samples.values)
    assert back.metadata["material"] == "s"
    assert issubclass(DataFormatError, BRDFError)


# --- BSDF JSON for synth ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ('{"type": "roughconductor", "alpha": NaN}', "NaN is not a JSON number"),
        ('{"type": "roughconductor", "alpha": -0.1}', r"alpha: -0.1 is outside \(0, 1\]"),
        ('{"type": "roughconductor", "alpha": 0}', "alpha: 0 is outside"),
        ('{"type": "roughconductor", "alpha": null}', "null is not a BSDF parameter"),
        ('{"type": "../../x"}', "is not a plugin name"),
        ('{"type": "diffuse", "x": ' + "[" * 5000 + "]" * 5000 + "}", "nested more than"),
        (
            '{"type": "blendbsdf", "weight": 1.5, "bsdf_0": {"type": "diffuse"}, '
            '"bsdf_1": {"type": "diffuse"}}',
            r"weight: 1.5 is outside \[0, 1\]",
        ),
        (
            '{"type": "blendbsdf", "weight": 0.5, "bsdf_0": {"type": "diffuse"}, '
            '"bsdf_1": {"type": "roughconductor", "alpha": -1}}',
            r"bsdf_1.alpha: -1 is outside",
        ),
        (
            '{"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, -0.2, 0.5]}}',
            r"reflectance.value\[1\]: -0.2 is outside",
        ),
    ],
)
def test_resolve_bsdf_validates_where_json_enters(spec, message):
    from scenes.mitsuba.gonio import resolve_bsdf

    with pytest.raises(InvalidParameterError, match=message):
        resolve_bsdf(spec)


def test_resolve_bsdf_mapping_with_nan_and_fifo_texture(tmp_path):
    from scenes.mitsuba.gonio import resolve_bsdf

    with pytest.raises(InvalidParameterError, match="not plain JSON"):
        resolve_bsdf({"type": "roughconductor", "alpha": float("nan")})
    fifo = tmp_path / "texture.exr"
    os.mkfifo(fifo)
    texture = {"type": "bitmap", "filename": str(fifo)}
    with pytest.raises(InvalidParameterError, match="FIFO"):
        resolve_bsdf({"type": "diffuse", "reflectance": texture})
    assert resolve_bsdf({"type": "roughconductor", "alpha": 0.2})[0] == "custom-roughconductor"


def test_bsdf_json_file_name_is_sanitised(tmp_path):
    from scenes.mitsuba.gonio import resolve_bsdf

    path = tmp_path / "..json"
    path.write_text('{"type": "diffuse"}')
    assert resolve_bsdf(str(path))[0] == "unnamed"


def test_paths_with_nul_are_one_line_errors():
    with pytest.raises(DataFormatError, match="not a usable file path"):
        read_merl("a\0b.binary")
    with pytest.raises(OutputError, match="not a usable path"):
        prepare_output_dir("a\0b")
    with pytest.raises(OutputError, match="not a usable path"):
        write_samples(Samples(np.ones((1, 3)) / 3**0.5, np.ones((1, 3)) / 3**0.5,
                              np.ones((1, 3)), np.ones(1)), "a\0b.npz")  # fmt: skip
