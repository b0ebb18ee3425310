"""Atomic file writes: results are written to a temporary file and renamed into place."""

from __future__ import annotations

import contextlib
import math
import os
import secrets
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "check_writable_dir", "remove_stale_temp_files"]


_TMP_SUFFIX = ".tmp"

_FILE_MODE = 0o666
"""Permission bits asked for when the temporary file is created; the process umask is applied
by the operating system, as for any file opened with ``open(path, "w")`` (e.g. 644 for umask
022). ``tempfile.mkstemp`` would give 600 whatever the umask."""


def _create_temp(directory: Path, name: str) -> tuple[int, Path]:
    """Create a new, unique temporary file next to ``name`` in ``directory``: (fd, path)."""
    flags = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = directory / f".{name}.{secrets.token_hex(6)}{_TMP_SUFFIX}"
        try:
            return os.open(tmp, flags, _FILE_MODE), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name for {name!r} in {directory}")


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w") -> Iterator[Any]:
    """Open a temporary file next to ``path``; on success rename it onto ``path``.

    On any exception the temporary file is removed and ``path`` is untouched, so a reader never
    sees a partial file. The file gets the permissions of a normally created one (0o666 less
    the umask).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temp(path.parent, path.name)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def check_writable_dir(path: str | os.PathLike) -> Path:
    """Make sure results can be written into directory ``path`` before any work starts: create
    it (and its parents), write and remove a temporary file there. Raises OSError naming the
    directory if that fails (a file in the way, no permission, a read-only disk)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, tmp = _create_temp(path, "write-test")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write("ok\n")
        finally:
            os.unlink(tmp)
    except OSError as exc:
        raise OSError(f"cannot write into {str(path)!r}: {exc.strerror or exc}") from exc
    return path


def remove_stale_temp_files(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files :func:`atomic_write` left in ``folder`` (its writer was killed
    before the rename); return their paths. Call it only while no writer uses ``folder``."""
    removed = []
    folder = Path(folder)
    if folder.is_dir():
        for p in folder.glob(f".*{_TMP_SUFFIX}"):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                removed.append(p)
    return removed


def json_safe(obj: Any) -> Any:
    """``obj`` (nested mappings, lists, tuples) with every non-finite float as None, the keys as
    strings: strict JSON, which has no NaN."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
