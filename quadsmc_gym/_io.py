"""Atomic file writes, output-directory checks and locks.

* :func:`atomic_write`: results are written to a temporary file and renamed into place. The
  temporary name carries the writer's process id (``.<name>.<pid>-<hex>.tmp``), so that
  :func:`remove_stale_temp_files` removes only the files of writers that are gone, never a
  live run's file being written.
* :func:`check_writable_dir`: before any work, make sure an output directory can hold results
  (a file in the way, a path under a file, a dangling symbolic link or a loop, no permission, a
  read-only file system, a file size limit or a disk too full for them are each one clear
  :class:`OSError`).
* :func:`locked_dir`: one run at a time per output directory (an advisory ``flock`` on
  ``<dir>/.quadsmc.lock``, which the kernel drops when its holder dies, even by SIGKILL); a
  second run is refused with :class:`DirectoryBusyError`, naming the holder's process id.
* :func:`os_error_text`: an OSError as one line naming the path and the operating system's
  reason, for the command line's error exits.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import re
import secrets
import sys
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

__all__ = ["LOCK_NAME", "MIN_SPACE_BYTES", "DirectoryBusyError", "atomic_write",
           "check_writable_dir", "locked_dir", "os_error_text", "remove_stale_temp_files"]


_TMP_SUFFIX = ".tmp"
_TMP_RE = re.compile(r"^\..+\.(\d+)-[0-9a-f]{12}\.tmp$")
"""A temporary file's name; group 1 is its writer's process id."""

MIN_SPACE_BYTES = 1 << 20
"""Fewest bytes an output directory must still take (free space, the file size limit) for
:func:`check_writable_dir` to pass: 1 MiB, the size of a few flight logs."""
_PROBE_BYTES = 64 << 10  # the probe file check_writable_dir writes, fsyncs and removes

LOCK_NAME = ".quadsmc.lock"
"""The lock file :func:`locked_dir` keeps in an output directory (left in place: removing it
would race with a run taking it)."""

_FILE_MODE = 0o666
"""Permission bits asked for when the temporary file is created; the process umask is applied
by the operating system, as for any file opened with ``open(path, "w")`` (e.g. 644 for umask
022). ``tempfile.mkstemp`` would give 600 whatever the umask."""


def _create_temp(directory: Path, name: str) -> tuple[int, Path]:
    """Create a new, unique temporary file next to ``name`` in ``directory``: (fd, path)."""
    flags = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = directory / f".{name}.{os.getpid()}-{secrets.token_hex(6)}{_TMP_SUFFIX}"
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
    the umask). An OSError of the write (a full disk, a file size limit) names ``path``, not
    the temporary file.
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
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno is not None and \
                exc.filename in (None, str(tmp), tmp):
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


def _first_blocker(path: Path) -> str | None:
    """Why ``path`` cannot be a directory, from what is already there (None: nothing found)."""
    for p in (*reversed(path.parents), path):
        if not os.path.lexists(p):
            return None
        name = "it" if p == path else repr(str(p))
        if os.path.islink(p):
            target = os.readlink(p)
            try:
                os.stat(p)
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    return f"{name} is a symbolic link loop (-> {target!r})"
                if exc.errno == errno.ENOENT:
                    return f"{name} is a symbolic link to {target!r}, which does not exist"
                return f"{name} is a symbolic link to {target!r}: {exc.strerror}"
        if not os.path.isdir(p):
            return f"{name} is a file, not a directory"
    return None


def check_writable_dir(path: str | os.PathLike, create: bool = True) -> Path:
    """Make sure results can be written into directory ``path`` before any work starts: create
    it (and its parents), write, fsync and remove a 64 KiB temporary file there, and check
    that the disk's free space and the process's file size limit (``ulimit -f``) leave at least
    :data:`MIN_SPACE_BYTES`. Raises OSError naming the directory and the reason if that fails
    (a file in the way, a path under a file, a dangling symbolic link or a loop, no permission,
    a read-only file system, a full disk, a file size limit).

    ``create=False``: a missing ``path`` is not made; its nearest existing parent is probed
    instead (for a command that must write nothing before a later check passes)."""
    path = Path(path)

    def refuse(reason: str, code: int = errno.EIO) -> OSError:
        return OSError(code, f"cannot write into {str(path)!r}: {reason}")

    blocker = _first_blocker(path)
    if blocker is not None:
        raise refuse(blocker, errno.ENOTDIR)
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        unlimited = soft in (-1, resource.RLIM_INFINITY)
    except (ImportError, OSError, ValueError):  # pragma: no cover - not a POSIX system
        soft, unlimited = -1, True
    if not unlimited and soft < MIN_SPACE_BYTES:  # checked before the probe, which it would kill
        raise refuse(f"the file size limit (ulimit -f) is {soft} bytes; at least "
                     f"{MIN_SPACE_BYTES} needed", errno.EFBIG)
    try:
        probe = path
        if create:
            path.mkdir(parents=True, exist_ok=True)
        else:
            while not probe.exists() and probe != probe.parent:
                probe = probe.parent
        st = os.statvfs(probe)
        free = st.f_bavail * st.f_frsize
        if free < MIN_SPACE_BYTES:
            raise refuse(f"{free} bytes free on its disk; at least {MIN_SPACE_BYTES} needed",
                         errno.ENOSPC)
        fd, tmp = _create_temp(probe, "write-test")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(b"\0" * _PROBE_BYTES)
                fh.flush()
                os.fsync(fh.fileno())
        finally:
            os.unlink(tmp)
    except OSError as exc:
        if str(exc).startswith(f"[Errno {exc.errno}] cannot write into"):
            raise
        raise refuse(exc.strerror or str(exc), exc.errno or errno.EIO) from exc
    return path


def _pid_alive(pid: int) -> bool:
    """True if a process ``pid`` exists (ours or another user's)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OSError:
        return False
    return True


def remove_stale_temp_files(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files :func:`atomic_write` left in ``folder`` whose writer process
    is gone (it was killed before the rename); return their paths. A file whose writer is alive
    (another run writing into the same folder) is left alone, so this is safe at any time.
    Temporary files without a process id in their name (an older version's) count as gone."""
    removed = []
    folder = Path(folder)
    if folder.is_dir():
        for p in folder.glob(f".*{_TMP_SUFFIX}"):
            m = _TMP_RE.match(p.name)
            if m is not None and _pid_alive(int(m.group(1))):
                continue
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                removed.append(p)
    return removed


class DirectoryBusyError(OSError):
    """Another live process holds the lock of an output directory (:func:`locked_dir`).

    Attributes:
        path: the directory.
        holder: what the lock file says of its holder (``pid 1234: quadsmc compare ...``).
    """

    def __init__(self, path: str | os.PathLike, holder: str) -> None:
        super().__init__(errno.EBUSY, "output directory in use", str(path))
        self.path = str(path)
        self.holder = holder
        self.message = (f"{self.path!r} is in use by another run ({holder}); wait for it to "
                        "end or choose another --out")

    def __str__(self) -> str:
        return self.message


_HELD: dict[str, list[int]] = {}  # real path -> [fd, depth]: the locks this process holds
_HELD_GUARD = threading.Lock()


@contextlib.contextmanager
def locked_dir(path: str | os.PathLike, command: str | None = None) -> Iterator[Path]:
    """Hold the lock of output directory ``path`` (created if needed) for the ``with`` block.

    An advisory ``fcntl.flock`` on ``<path>/.quadsmc.lock``, taken without waiting: if another
    process holds it, :class:`DirectoryBusyError` names that process (its id and ``command``,
    by default the program's name and arguments, written into the lock file). The kernel drops
    the lock when the holding process ends in any way (SIGKILL too), so a killed run never
    blocks the next. Re-entrant within a process (``quadsmc paper`` locks its ``--out``, then
    :func:`~quadsmc_gym.paper.run.run_paper` locks it again). Where ``fcntl`` is missing
    (Windows) no lock is taken.
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield path
        return
    key = os.path.realpath(path)
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None:
            held[1] += 1
    if held is None:
        lock = path / LOCK_NAME
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            try:
                text = lock.read_text(errors="replace").strip()
            except OSError:
                text = ""
            raise DirectoryBusyError(path, text or "pid unknown") from None
        os.ftruncate(fd, 0)
        argv = [os.path.basename(sys.argv[0]) or "python", *sys.argv[1:]] if sys.argv else []
        what = (command or " ".join(argv) or "python")[:300]
        os.write(fd, f"pid {os.getpid()}: {what}\n".encode(errors="replace"))
        with _HELD_GUARD:
            _HELD[key] = [fd, 1]
    try:
        yield path
    finally:
        with _HELD_GUARD:
            entry = _HELD[key]
            entry[1] -= 1
            if entry[1] == 0:
                del _HELD[key]
                with contextlib.suppress(OSError):
                    os.ftruncate(entry[0], 0)
                os.close(entry[0])  # closing the file drops the flock


def os_error_text(exc: OSError) -> str:
    """One line for an OSError: the path(s) it names and the operating system's reason
    (``'runs/x/hover.csv': No space left on device``); the message itself where it names no
    path (the messages of :func:`check_writable_dir`, :class:`DirectoryBusyError`)."""
    if isinstance(exc, DirectoryBusyError):
        return str(exc)
    if exc.filename is None:
        return exc.strerror or str(exc)
    where = repr(os.fsdecode(exc.filename))
    if exc.filename2 is not None:
        where += f" -> {os.fsdecode(exc.filename2)!r}"
    return f"{where}: {exc.strerror or exc}"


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
