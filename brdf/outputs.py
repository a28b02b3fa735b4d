"""Output locations and atomic file output: a failed or interrupted write leaves no file behind.

- `prepare_output_dir`: make (or check) a folder that outputs go into; every way it can be
  wrong (a file, under a file, under /proc, in a read-only folder) is one `OutputError` line.
- `check_output_file`: check one output file's location before any work is done.
- `atomic_output` / `write_text_atomic`: write beside the target, rename on success.
- `replace_together`: several files (a MERL table and its sidecar) written and renamed so
  that either all are replaced or none is.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from .errors import OutputError


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _probe_writable(folder: Path, shown: Path) -> None:
    """`OutputError` unless a file can be created (and removed) in `folder`."""
    try:
        fd, name = tempfile.mkstemp(prefix=".brdf-fit-probe.", dir=folder)
    except OSError as exc:
        raise OutputError(f"{shown}: cannot write into this folder ({_reason(exc)})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)


def prepare_output_dir(path: str | os.PathLike) -> Path:
    """`path` as a folder that files can be written into, created (with parents) if needed.

    Raises `OutputError` with one line when `path` is an existing file, lies under a file,
    cannot be created (read-only or special file system such as /proc, no permission) or
    is a folder nothing can be written into. Nothing is left behind on failure except
    folders already created.
    """
    folder = Path(path)
    if str(path).strip() == "" or "\0" in str(path):
        raise OutputError(f"output folder {str(path)[:200]!r}: not a usable path")
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{folder}: exists and is not a folder")
    if not folder.exists():
        for parent in folder.parents:
            if parent.exists() and not parent.is_dir():
                raise OutputError(f"{folder}: lies under {parent}, which is not a folder")
            if parent.exists():
                break
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{folder}: cannot create this folder ({_reason(exc)})") from None
    _probe_writable(folder, folder)
    return folder


def check_output_dir(path: str | os.PathLike) -> Path:
    """`path` if `prepare_output_dir` can make it a folder to write into, checked without
    creating anything (so a command can refuse a bad --out-dir before any work): an existing
    folder must be writable; otherwise its nearest existing ancestor must be a writable
    folder on an ordinary file system. `OutputError` with one line otherwise."""
    folder = Path(path)
    if str(path).strip() == "" or "\0" in str(path):
        raise OutputError(f"output folder {str(path)[:200]!r}: not a usable path")
    existing = next((p for p in (folder, *folder.absolute().parents) if p.exists()), Path("/"))
    if not existing.is_dir():
        where = "exists and is not a folder" if existing == folder else f"lies under {existing}"
        raise OutputError(f"{folder}: {where}, which is not a folder")
    if existing.resolve().parts[1:2] in (("proc",), ("sys",)):
        raise OutputError(f"{folder}: cannot write under {existing} (a special file system)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"{folder}: {existing} is not writable")
    return folder


def check_output_file(path: str | os.PathLike, *, force: bool = True) -> Path:
    """`path` if a file can be written there: its folder exists, it is not a folder, and it
    does not exist unless `force`. Otherwise `OutputError` with one line."""
    target = Path(path)
    if str(path).strip() == "" or "\0" in str(path):
        raise OutputError(f"output file {str(path)[:200]!r}: not a usable path")
    if target.is_dir():
        raise OutputError(f"{target}: is a folder, not a file")
    if os.path.lexists(target) and not force:
        raise OutputError(f"{target}: already exists (use --force to replace it)")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        if any(p.exists() and not p.is_dir() for p in target.parents):
            raise OutputError(f"{target}: lies under a file, not a folder")
        raise OutputError(f"{target}: directory {parent} does not exist")
    return target


def _temporary_beside(target: Path) -> Path:
    parent = target.parent if str(target.parent) else Path(".")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix, dir=parent)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write ({_reason(exc)})") from None
    os.close(fd)
    return Path(tmp_name)


def _publish(tmp: Path, target: Path) -> None:
    """Rename `tmp` onto `target` with the usual file mode; `OutputError` on failure."""
    try:
        os.chmod(tmp, 0o666 & ~_current_umask())  # mkstemp creates 0600; use the usual mode
        os.replace(tmp, target)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write ({_reason(exc)})") from None


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, force: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it onto `path`.

    With ``force=False`` an existing `path` is an `OutputError`, as is a folder at `path`
    or a missing parent folder. On any exception the temporary file is removed and `path`
    is left untouched.
    """
    target = check_output_file(path, force=force)
    tmp = _temporary_beside(target)
    try:
        yield tmp
        _publish(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


PNG_COMPRESS_LEVEL = 3
"""zlib level of every PNG the toolkit writes: about half the encoding time of the default
6 for the report's figures and renders, at sizes within 10 % of it."""


def write_figure_png(
    fig, path: str | os.PathLike, *, dpi: int | None = None, force: bool = True
) -> None:
    """Save matplotlib figure `fig` as a PNG at `path` (at `dpi`, default the figure's own),
    atomically; no "Software" entry, so the bytes depend on the figure alone."""
    with atomic_output(path, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi or "figure", metadata={"Software": None},
                    pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})  # fmt: skip


def write_image_png(path: str | os.PathLike, pixels, *, force: bool = True) -> None:
    """Save an 8-bit (H, W) or (H, W, 3|4) array as a PNG at `path`, atomically."""
    import matplotlib.image

    with atomic_output(path, force=force) as tmp:
        matplotlib.image.imsave(tmp, pixels, format="png", metadata={"Software": None},
                                pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})  # fmt: skip


def replace_together(writers: Sequence[tuple[Path, Callable[[Path], None]]]) -> None:
    """Write several files so that either every target is replaced or none is.

    Each (target, write) pair: `write(tmp)` fills a temporary file beside `target`. When
    every write succeeded the files are renamed in order; if a rename fails, the targets
    already renamed are put back as they were (earlier contents restored, new files
    removed) and the error is raised. Temporary files never stay behind.
    """
    temps: list[Path] = []
    backups: list[tuple[Path, Path | None]] = []
    try:
        for target, write in writers:
            temps.append(_temporary_beside(Path(target)))
            write(temps[-1])
        for (target, _), tmp in zip(writers, temps, strict=True):
            target = Path(target)
            backup = None
            if os.path.lexists(target):
                backup = _temporary_beside(target)
                try:
                    os.replace(target, backup)
                except OSError as exc:
                    backup.unlink(missing_ok=True)
                    raise OutputError(f"{target}: cannot replace ({_reason(exc)})") from None
            backups.append((target, backup))
            _publish(tmp, target)
    except BaseException:
        for target, backup in reversed(backups):
            with contextlib.suppress(OSError):
                if backup is not None:
                    os.replace(backup, target)
                elif os.path.lexists(target) and not target.is_dir():
                    target.unlink()
        for tmp in temps:
            tmp.unlink(missing_ok=True)
        raise
    for _, backup in backups:
        if backup is not None:
            backup.unlink(missing_ok=True)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike, text: str, *, force: bool = True) -> None:
    """Write `text` to `path` atomically."""
    with atomic_output(path, force=force) as tmp:
        tmp.write_text(text, encoding="utf-8")


def safe_file_name(name: object) -> str:
    """`name` with every character other than letters, digits, '-', '_' and '.' replaced by
    '_', for use inside an output file name."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))


def json_number(x: float) -> float | None:
    """`x` as a JSON number: non-finite values (which JSON cannot hold) become None."""
    x = float(x)
    return x if math.isfinite(x) else None
