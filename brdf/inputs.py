"""The one boundary for reading input files: every reader opens its files through here.

- Special files (FIFOs, devices, sockets, directories) are refused before they are opened
  for reading (a FIFO would block forever), and files larger than the reader allows are
  refused before they are read.
- JSON is parsed strictly: no NaN / Infinity (nor numbers that overflow to them), nesting at
  most `MAX_JSON_DEPTH` deep, UTF-8 only.
- `.npz` archives are opened without numpy's pickle or lazy loading: every zip, zlib, CRC,
  header, shape or dtype failure becomes one `DataFormatError` line naming the file.
- Names read from file contents (material names in sidecars and npz metadata) are never
  paths: `check_name` rejects them; names derived from a file's own name are sanitised by
  `name_from_filename`.

Every failure is a `DataFormatError` (or the error class a caller names) whose message
starts with the file (or "where") it concerns.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import stat
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from .errors import BRDFError, DataFormatError

if TYPE_CHECKING:
    import numpy as np

MAX_JSON_BYTES = 16 * 1024 * 1024
"""Largest JSON file (sidecar, BSDF JSON) read, in bytes."""
MAX_JSON_DEPTH = 32
"""Deepest nesting of JSON arrays/objects accepted."""
MAX_NPZ_BYTES = 2 * 1024**3
"""Largest `.npz` file, and largest total of its uncompressed members, in bytes."""
MAX_NPZ_MEMBERS = 64
MAX_NAME_LENGTH = 100
"""Longest material name accepted from a file."""

_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")
_NPY_MAGIC = b"\x93NUMPY"
# Everything the zip / zlib / npy-header layers raise for damaged bytes.
_DAMAGE = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    EOFError,
    ValueError,
    TypeError,
    KeyError,
    IndexError,
    OverflowError,
    NotImplementedError,
    RuntimeError,
    SyntaxError,
    UnicodeDecodeError,
    MemoryError,
    OSError,
)


class InputWarning(UserWarning):
    """A caller's explicit choice overrides what an input file records (e.g. bin position)."""


def _kind_of(mode: int) -> str:
    for test, kind in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return kind
    return "not a regular file"


def check_input_file(
    path: str | os.PathLike,
    *,
    max_bytes: int | None = None,
    error: type[BRDFError] = DataFormatError,
) -> int:
    """The size in bytes of `path`, after checking it is a readable regular file.

    Refuses a missing file, a directory, a FIFO, a device or a socket (without opening it)
    and, with `max_bytes`, a larger file. Raises `error` naming the file.
    """
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (ValueError, TypeError) as exc:  # embedded NUL, not a path at all
        raise error(f"{str(path)[:200]!r}: not a usable file path ({exc})") from None
    if not stat.S_ISREG(info.st_mode):
        raise error(f"{path}: is {_kind_of(info.st_mode)}, not a regular file")
    if max_bytes is not None and info.st_size > max_bytes:
        raise error(f"{path}: {info.st_size} bytes, larger than the {max_bytes} allowed")
    return info.st_size


@contextlib.contextmanager
def open_input(
    path: str | os.PathLike,
    *,
    max_bytes: int | None = None,
    error: type[BRDFError] = DataFormatError,
) -> Iterator[BinaryIO]:
    """A binary handle on a regular file (see `check_input_file`); OS errors become `error`.

    The file is opened non-blocking and checked again after opening, so a file swapped for
    a FIFO in between cannot block.
    """
    check_input_file(path, max_bytes=max_bytes, error=error)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise error(f"{path}: is {_kind_of(mode)}, not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as handle:
            yield handle
    except BRDFError:
        raise
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


@contextlib.contextmanager
def captured_native_output() -> Iterator[list[str]]:
    """Inside the block, what native code writes to file descriptors 1 and 2 (OpenEXR's C++
    library prints read errors and warnings there) goes to a temporary file instead of the
    terminal; the yielded list holds those lines once the block ends, for the one error line
    to quote."""
    import sys
    import tempfile

    lines: list[str] = []
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, ValueError, AttributeError):  # no usable descriptors: nothing to capture
        yield lines
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            for fd, copy in zip((1, 2), saved, strict=True):
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            text = sink.read(65536).decode("utf-8", errors="replace")
            lines.extend(line.strip() for line in text.splitlines() if line.strip())


def native_reason(lines: list[str], exc: BaseException) -> str:
    """The line of `captured_native_output` that names the error (else the exception's)."""
    errors = [line for line in lines if "ERR" in line or "rror" in line]
    return (errors or lines or [str(exc)])[0][:300]


def read_input_bytes(
    path: str | os.PathLike, *, max_bytes: int, error: type[BRDFError] = DataFormatError
) -> bytes:
    """The bytes of a regular file of at most `max_bytes` (see `open_input`)."""
    with open_input(path, max_bytes=max_bytes, error=error) as handle:
        data = handle.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise error(f"{path}: larger than the {max_bytes} bytes allowed")
    return data


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:40]} overflows a float")
    return value


def json_depth(value: object) -> int:
    """Nesting depth of a parsed JSON value (a scalar is 0), computed without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            item = list(item.values())
        if isinstance(item, list):
            deepest = max(deepest, depth + 1)
            stack.extend((child, depth + 1) for child in item)
    return deepest


def parse_json_text(
    text: str | bytes,
    where: str,
    *,
    max_depth: int = MAX_JSON_DEPTH,
    error: type[BRDFError] = DataFormatError,
) -> object:
    """Strictly parsed JSON: no NaN/Infinity, no overflowing numbers, at most `max_depth` deep.

    Raises `error` ("WHERE: ...") for anything else.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise error(f"{where}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        value = json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float)
    except RecursionError:
        raise error(f"{where}: JSON nested more than {max_depth} levels deep") from None
    except json.JSONDecodeError as exc:
        raise error(f"{where}: malformed JSON ({exc})") from None
    except ValueError as exc:  # rejected constants, overflowing floats, huge integers
        raise error(f"{where}: malformed JSON ({exc})") from None
    if json_depth(value) > max_depth:
        raise error(f"{where}: JSON nested more than {max_depth} levels deep")
    return value


def read_json_file(
    path: str | os.PathLike,
    *,
    max_bytes: int = MAX_JSON_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
    error: type[BRDFError] = DataFormatError,
) -> object:
    """A strictly parsed JSON file (see `read_input_bytes`, `parse_json_text`)."""
    data = read_input_bytes(path, max_bytes=max_bytes, error=error)
    return parse_json_text(data, str(path), max_depth=max_depth, error=error)


def _read_member(raw: bytes, where: str) -> np.ndarray:
    """One `.npy` member's array; header, dtype and size checked before any allocation."""
    import numpy as np  # here, so that checking a path or a name does not load numpy

    handle = io.BytesIO(raw)
    if not raw.startswith(_NPY_MAGIC):
        raise DataFormatError(f"{where}: not a .npy array")
    version = np.lib.format.read_magic(handle)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
    else:
        raise DataFormatError(f"{where}: unsupported .npy version {version}")
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise DataFormatError(f"{where}: unsupported dtype {dtype}")
    count = math.prod(shape)
    offset = handle.tell()
    if count * dtype.itemsize != len(raw) - offset:
        raise DataFormatError(
            f"{where}: header says {count} x {dtype.itemsize} bytes, member holds "
            f"{len(raw) - offset}"
        )
    array = np.frombuffer(raw, dtype=dtype, count=count, offset=offset)
    return array.reshape(shape, order="F" if fortran else "C")


def read_npz(path: str | os.PathLike, *, max_bytes: int = MAX_NPZ_BYTES) -> dict[str, np.ndarray]:
    """Every array of a `.npz` archive, by name (without ``.npy``), read-only.

    Never unpickles and never reads lazily: every member is read in full (so its CRC is
    checked) and its header validated before its array is built. A `.npy` file renamed to
    `.npz`, a truncated or corrupted archive, a bad CRC, a damaged compressed stream, an
    object or structured dtype, or a header that disagrees with the data is a
    `DataFormatError` naming the file.
    """
    data = read_input_bytes(path, max_bytes=max_bytes)
    if data.startswith(_NPY_MAGIC):
        raise DataFormatError(f"{path}: is a single .npy array, not an .npz archive")
    if not data.startswith(_ZIP_MAGIC):
        raise DataFormatError(f"{path}: not a readable .npz samples file (no zip signature)")
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            members = archive.infolist()
            if len(members) > MAX_NPZ_MEMBERS:
                raise DataFormatError(f"{path}: {len(members)} members, more than allowed")
            if sum(m.file_size for m in members) > max_bytes:
                raise DataFormatError(f"{path}: members expand beyond {max_bytes} bytes")
            for member in members:
                name = member.filename.removesuffix(".npy")
                raw = archive.read(member)
                if len(raw) != member.file_size:
                    raise DataFormatError(f"{path}: member {member.filename!r} has a wrong size")
                arrays[name] = _read_member(raw, f"{path}: member {member.filename!r}")
    except DataFormatError:
        raise
    except _DAMAGE as exc:
        problem = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DataFormatError(f"{path}: not a readable .npz samples file ({problem})") from None
    return arrays


def check_name(value: object, where: str, *, error: type[BRDFError] = DataFormatError) -> str:
    """`value` if it is a safe material name, else `error`.

    A name is 1 to `MAX_NAME_LENGTH` characters, with no '/', '\\', NUL or other control
    character, and no '..': it can never act as a path when used in an output file name.
    """
    if not isinstance(value, str):
        raise error(f"{where}: material name must be a string, got {type(value).__name__}")
    problem = None
    if not value.strip():
        problem = "is empty"
    elif len(value) > MAX_NAME_LENGTH:
        problem = f"has {len(value)} characters, more than {MAX_NAME_LENGTH}"
    elif any(c in value for c in "/\\") or ".." in value or value in (".",):
        problem = "looks like a path (contains '/', '\\' or '..')"
    elif any(ord(c) < 32 or ord(c) == 127 for c in value):
        problem = "contains a control character"
    if problem:
        shown = value[:40] + ("..." if len(value) > 40 else "")
        raise error(f"{where}: material name {shown!r} {problem}")
    return value


def name_from_filename(path: str | os.PathLike, suffix: str) -> str:
    """A material name from a file's own name: its name without `suffix`, sanitised.

    Control characters and '..' become '_', the result is cut to `MAX_NAME_LENGTH`
    characters, and an empty result (or '.') becomes "unnamed".
    """
    stem = Path(path).name
    if stem.lower().endswith(suffix.lower()):
        stem = stem[: len(stem) - len(suffix)]
    cleaned = "".join("_" if ord(c) < 32 or ord(c) == 127 or c == "\\" else c for c in stem)
    cleaned = cleaned.replace("..", "_")[:MAX_NAME_LENGTH]
    return cleaned if cleaned.strip() and cleaned != "." else "unnamed"
