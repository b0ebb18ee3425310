"""Faults in the files the package reads and writes (issue 27, classes 4 and 7).

Class 4, a read-only install: the package chooses a writable cache for its compiled kernels
(or compiles without one, announced), the warm-up marker never fails a command, and the cache
is keyed on the package's compiled sources, so an edit of a called module is never answered
with a stale kernel. Class 7, hostile files under a log's (or a sweep job's) name: a directory,
a FIFO, a file declaring more data than it holds, deeply nested JSON -- each one clear error
naming the file, before anything hangs or is allocated; the paper runner flies such a log
again.

The read-only tests run a copy of the package in a subprocess whose every cache candidate is a
path below a regular file: no one, root included, can create a folder there.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

import quadsmc_gym
from quadsmc_gym import jit
from quadsmc_gym import warmup as wu
from quadsmc_gym.flightlog import _COLUMNS, MAX_META_DEPTH, MAX_ROWS, CorruptLogError, FlightLog
from quadsmc_gym.jobs.sweep import read_job
from quadsmc_gym.paper.runner import Flight, PaperSettings, fly_all

PACKAGE = Path(quadsmc_gym.__file__).resolve().parent
ANALYTIC = PaperSettings(quick=True, seeds=1, backend="analytic", workers=1)
SHORT = {"trajectory_kwargs": {"takeoff": False, "landing": False, "settle_s": 1.0,
                               "hold_s": 1.0}}


# ---------------------------------------------------------------------- class 4: the cache
def _copy_package(dest: Path) -> Path:
    """The package's sources (no caches) and the repository's assets copied below ``dest``:
    the folder to put first on ``sys.path``."""
    shutil.copytree(PACKAGE, dest / "quadsmc_gym",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    assets = PACKAGE.parent / "assets"
    if assets.is_dir():
        shutil.copytree(assets, dest / "assets")
    return dest


def _run(root: Path, code: str, *args: str, timeout: float = 120.0,
         **env: str) -> subprocess.CompletedProcess[str]:
    """``code`` in a fresh interpreter that imports the package copy at ``root``."""
    base = {k: v for k, v in os.environ.items()
            if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH", "NUMBA_DISABLE_JIT")}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], cwd=root,
                          env={**base, "PYTHONPATH": str(root), **env}, capture_output=True,
                          text=True, timeout=timeout)


def _read_only(tmp: Path) -> tuple[Path, dict[str, str], str]:
    """A package copy whose every cache candidate cannot be created: (root, environment, the
    temporary folder to set in the subprocess). ``__pycache__`` of the copy is a regular file,
    and NUMBA_CACHE_DIR, XDG_CACHE_HOME, HOME and the temporary folder lie below another."""
    root = _copy_package(tmp / "site")
    (root / "quadsmc_gym" / "__pycache__").write_text("a file, not a folder\n")
    blocker = tmp / "blocker"
    blocker.write_text("a file, not a folder\n")
    env = {"NUMBA_CACHE_DIR": str(blocker / "numba"), "XDG_CACHE_HOME": str(blocker / "xdg"),
           "HOME": str(blocker), "PYTHONDONTWRITEBYTECODE": "1"}
    return root, env, str(blocker / "tmp")


_NO_CACHE_PRELUDE = """
    import sys, tempfile
    tempfile.tempdir = sys.argv[1]  # the last candidate, below a file as well
    import warnings
    warnings.simplefilter("always")
    import numpy as np
    import quadsmc_gym
    from quadsmc_gym import jit
"""


def _cache_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.suffix in (".nbi", ".nbc")]


def test_a_read_only_install_imports_and_compiles_without_a_cache(tmp_path: Path) -> None:
    """Nowhere to cache: the import works, one warning says where the package looked and that
    every process compiles again, compiled code runs, the warm-up is skipped (announced, not
    failed), and no cache file is written anywhere."""
    root, env, tmpdir = _read_only(tmp_path)
    out = _run(root, _NO_CACHE_PRELUDE + """
    from quadsmc_gym.random_streams import _mix_array, mix64
    from quadsmc_gym.warmup import ensure_warm, is_warm
    assert isinstance(jit.bundle(np.arange(3.0), 2.0), jit.Bundle)  # compiled
    words = mix64(np.arange(4, dtype=np.uint64))  # a kernel inlining another
    assert _mix_array.stats.cache_path is None  # (numba's NullCache: compiled, not cached)
    ensure_warm()
    print(jit.cache_dir(), is_warm(), *words)
    """, tmpdir, **env)
    assert out.returncode == 0, out.stderr[-3000:]
    from quadsmc_gym.random_streams import mix64

    want = [str(w) for w in mix64(np.arange(4, dtype=np.uint64))]  # (this process's cache)
    assert out.stdout.split() == ["None", "False", *want]
    warned = [line for line in out.stderr.splitlines() if "no writable folder" in line]
    assert len(warned) == 1, out.stderr  # announced once, not per kernel
    for where in ("NUMBA_CACHE_DIR", "next to the sources", "the user's cache",
                  "the temporary folder", "every process compiles them again"):
        assert where in warned[0], where
    assert "cannot be cached here" in out.stderr and "first run" not in out.stderr
    assert _cache_files(tmp_path) == []


@pytest.mark.slow
def test_a_read_only_install_flies_a_rollout(tmp_path: Path) -> None:
    """The same install flies a short rollout (every kernel of it compiled in the process:
    about a minute on two cores)."""
    root, env, tmpdir = _read_only(tmp_path)
    out = _run(root, _NO_CACHE_PRELUDE + """
    import gymnasium as gym
    from quadsmc_gym.control import SMCController
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic")
    log = quadsmc_gym.rollout(env, SMCController(), seed=0, max_steps=3)
    assert log.pos.shape == (4, 3) and np.isfinite(log.pos).all()
    print(log.pos[-1, 2])
    """, tmpdir, timeout=600, **env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert abs(float(out.stdout)) < 5.0  # 12 ms after the start, near the start position
    assert _cache_files(tmp_path) == []


def test_an_unwritable_numba_cache_dir_falls_back_and_records_the_warmup(
        tmp_path: Path) -> None:
    """NUMBA_CACHE_DIR cannot be written: the kernels go to the next candidate (the copy's
    ``__pycache__``), announced; the warm-up is recorded there, so the next process does not
    warm up again."""
    root = _copy_package(tmp_path / "site")
    blocker = tmp_path / "blocker"
    blocker.write_text("a file\n")
    env = {"NUMBA_CACHE_DIR": str(blocker / "numba")}
    code = """
    import warnings
    warnings.simplefilter("always")
    from quadsmc_gym import jit, warmup as wu
    if not wu.is_warm():
        wu.warmup_steps = lambda backends=wu._BACKENDS: []  # the marker, not the compilation
        wu.warmup(progress=False)
    print(jit.cache_dir(), wu.is_warm())
    """
    first, second = _run(root, code, **env), _run(root, code, **env)
    for out in (first, second):
        assert out.returncode == 0, out.stderr[-3000:]
    folder, warm = first.stdout.split()
    assert Path(folder).parent == root / "quadsmc_gym" / "__pycache__" / "numba"
    assert warm == "True" and second.stdout == first.stdout
    assert "NUMBA_CACHE_DIR=" in first.stderr and "cannot be written" in first.stderr
    assert str(folder) in first.stderr  # says where the kernels went instead


def test_an_unwritable_warmup_marker_is_announced_not_raised(tmp_path: Path, monkeypatch,
                                                             recwarn) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("a file\n")
    monkeypatch.setattr(jit, "cache_dir", lambda: blocker / "src-x")
    monkeypatch.setattr(wu, "warmup_steps", lambda backends=wu._BACKENDS: [])
    wu.warmup(progress=False)  # does not raise
    assert not wu.is_warm()
    said = [str(w.message) for w in recwarn.list]
    assert any("warm-up not recorded" in m and str(blocker) in m for m in said), said


_CALLEE = """
from quadsmc_gym.jit import inline

SCALE = {scale}


@inline
def scaled(x):
    return 2.0 * x
"""
_CALLER = """
from quadsmc_gym._probe_callee import SCALE, scaled
from quadsmc_gym.jit import njit


@njit
def probe(x):
    return scaled(x) + SCALE
"""


@pytest.mark.slow
def test_editing_a_called_module_recompiles_its_callers(tmp_path: Path) -> None:
    """A kernel inlines a function of another module and reads its constant; editing that
    module (not the caller's file) must give the new numbers in a new process, not the cached
    kernel of the old sources; the unchanged sources are loaded from the cache."""
    root = _copy_package(tmp_path / "site")
    callee = root / "quadsmc_gym" / "_probe_callee.py"
    (root / "quadsmc_gym" / "_probe_caller.py").write_text(_CALLER)
    code = """
    from quadsmc_gym._probe_caller import probe
    print(probe(1.0), sum(probe.stats.cache_hits.values()))
    """
    runs = []
    for scale in (1.0, 1.0, 5.0):
        callee.write_text(_CALLEE.format(scale=scale))
        out = _run(root, code)
        assert out.returncode == 0, out.stderr[-3000:]
        value, hits = out.stdout.split()
        runs.append((float(value), int(hits)))
    assert runs == [(3.0, 0), (3.0, 1), (7.0, 0)], runs  # compiled, loaded, compiled anew


def test_the_source_key_covers_the_modules_kernels_use(tmp_path: Path, monkeypatch) -> None:
    """The key is made of the files that define compiled code and the package files they
    import (CONTRIBUTING's list of called modules among them), not the commands; editing one
    of them changes it, editing a command does not. It costs milliseconds."""
    files = jit._compiled_sources()
    for rel in ("jit.py", "random_streams.py", "world/aero.py", "plant/motors.py",
                "plant/base.py", "vehicle.py", "closed_loop.py", "control/smc.py", "task.py"):
        assert rel in files, rel
    for rel in ("cli.py", "paper/runner.py", "jobs/sweep.py", "warmup.py"):
        assert rel not in files, rel
    root = _copy_package(tmp_path / "site")
    monkeypatch.setattr(jit, "_PKG_DIR", root / "quadsmc_gym")
    key = jit.source_key.__wrapped__
    before = key()
    t0 = time.perf_counter()
    assert key() == before  # (deterministic)
    took = time.perf_counter() - t0
    assert took < 1.0, took  # (measured: about 7 ms; a bound against a runaway scan only)
    with (root / "quadsmc_gym" / "cli.py").open("a") as fh:
        fh.write("\n# a comment\n")
    assert key() == before
    with (root / "quadsmc_gym" / "world" / "aero.py").open("a") as fh:
        fh.write("\n# a comment\n")
    assert key() != before


def test_a_cache_root_keeps_the_recent_source_states_and_prunes_the_old(tmp_path: Path) -> None:
    """Each edit of the compiled sources starts a new cache folder; a root keeps the 8 most
    recently used (the current one among them) and removes older ones unused for an hour."""
    root = tmp_path / "root"
    current = root / "src-current"
    current.mkdir(parents=True)
    long_ago = time.time() - 2 * jit._UNUSED_S
    for i in range(12):
        d = root / f"src-{i:02d}"
        d.mkdir()
        (d / "k.nbi").write_text("x")
        os.utime(d, (long_ago + i, long_ago + i))
    (root / "src-recent").mkdir()  # used a moment ago
    (root / "other").mkdir()  # not a source state: never touched
    jit._prune(root, current)
    kept = {"src-current", "src-recent", "other", *(f"src-{i:02d}" for i in range(6, 12))}
    assert {p.name for p in root.iterdir()} == kept


# ---------------------------------------------------------------------- class 7: hostile logs
def _log(rows: int = 5) -> FlightLog:
    """A log of ``rows`` zero rows (no flight)."""
    arrays = {f.name: np.zeros((rows,) if _COLUMNS.get(f.name, 3) == 0
                               else (rows, _COLUMNS.get(f.name, 3)))
              for f in dataclasses.fields(FlightLog) if f.name != "meta"}
    return FlightLog(**arrays, meta={"controller": "none"})


def _npy(shape: tuple[int, ...], data: bytes = b"", descr: str = "<f8") -> bytes:
    """An ``.npy`` member: a header declaring ``shape`` followed by ``data``."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue() + data


def _members(log: FlightLog) -> dict[str, bytes]:
    out = {}
    for name, a in {**log._arrays(), "meta": np.array(json.dumps(
            dict(log.meta, format_version=1)))}.items():
        buf = io.BytesIO()
        np.save(buf, a)
        out[name] = buf.getvalue()
    return out


def _write_npz(path: Path, members: dict[str, bytes],
               method: int = zipfile.ZIP_DEFLATED) -> Path:
    with zipfile.ZipFile(path, "w", method) as zf:
        for name, data in members.items():
            zf.writestr(f"{name}.npy", data)
    return path


def _refused(path: Path, *words: str) -> CorruptLogError:
    with pytest.raises(CorruptLogError) as info:
        FlightLog.load(path)
    assert info.value.path == path and str(path) in str(info.value)
    for w in words:
        assert w in info.value.reason, (w, info.value.reason)
    return info.value


def _with_watchdog(fifo: Path, call, timeout: float = 15.0):
    """``call()``; if it is still blocked after ``timeout`` s (a reader waiting on ``fifo``),
    open the FIFO for writing once so that the reader sees its end. Returns (result, whether
    the watchdog had to release it)."""
    done = threading.Event()
    fired = []

    def watch() -> None:
        if not done.wait(timeout):
            fired.append(True)
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                pass

    threading.Thread(target=watch, daemon=True).start()
    try:
        return call(), bool(fired)
    finally:
        done.set()


def test_a_directory_or_fifo_under_a_logs_name_is_a_corrupt_log(tmp_path: Path) -> None:
    folder = tmp_path / "hover_nominal_pid_s0.npz"
    folder.mkdir()
    _refused(folder, "a directory, not a regular file")
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)
    t0 = time.monotonic()

    def load() -> str:
        try:
            FlightLog.load(fifo)
        except CorruptLogError as exc:
            return exc.reason
        return "loaded"

    reason, released = _with_watchdog(fifo, load)
    assert not released and time.monotonic() - t0 < 5.0  # refused at once, not waited on
    assert "FIFO" in reason and "not a regular file" in reason
    with pytest.raises(FileNotFoundError):
        FlightLog.load(tmp_path / "absent.npz")


def test_deeply_nested_or_oversized_meta_is_a_corrupt_log(tmp_path: Path) -> None:
    members = _members(_log())
    deep = "[" * 100_000 + "]" * 100_000  # json.loads: RecursionError
    path = _write_npz(tmp_path / "deep.npz", {**members, "meta": _members_meta(deep)})
    _refused(path, "meta is not JSON", "levels deep")
    ok = "[" * MAX_META_DEPTH + "]" * MAX_META_DEPTH  # as deep as allowed: parsed (a list)
    path = _write_npz(tmp_path / "ok_depth.npz", {**members, "meta": _members_meta(ok)})
    _refused(path, "not a JSON object")
    long = json.dumps({"format_version": 1, "pad": "x" * (1 << 21)})
    path = _write_npz(tmp_path / "long.npz", {**members, "meta": _members_meta(long)})
    _refused(path, "meta is a () <U")


def _members_meta(text: str) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.array(text))
    return buf.getvalue()


def test_a_declared_size_the_file_cannot_hold_is_refused_before_allocating(
        tmp_path: Path) -> None:
    """The issue's file: 1.2 MB declaring a (5e7, 3) array (1.2 GB). Refused from the headers,
    with less than 50 MB allocated in all (the log itself is a few kB), as are consistent
    shapes beyond MAX_ROWS, a header declaring more than its member holds, and a zip entry
    declaring more than deflate can expand its stored bytes to."""
    members = _members(_log())
    rng = np.random.default_rng(0)
    cases = {
        "one_array": ({**members, "pos": _npy((50_000_000, 3), rng.bytes(1_200_000))},
                      "pos has shape (50000000, 3)"),
        "every_array": ({**{n: _npy((MAX_ROWS + 1,) if _COLUMNS.get(n, 3) == 0 else
                                    (MAX_ROWS + 1, _COLUMNS.get(n, 3)), b"\0" * 64)
                            for n in members if n != "meta"}, "meta": members["meta"]},
                        "more than MAX_ROWS"),
        "short_data": ({**{n: _npy((100_000,) if _COLUMNS.get(n, 3) == 0 else
                                   (100_000, _COLUMNS.get(n, 3)), b"\0" * 64)
                           for n in members if n != "meta"}, "meta": members["meta"]},
                       "its archive member holds"),
    }
    tracemalloc.start()
    try:
        for name, (content, why) in cases.items():
            path = _write_npz(tmp_path / f"{name}.npz", content, zipfile.ZIP_STORED)
            assert path.stat().st_size < 2_000_000
            tracemalloc.reset_peak()
            with pytest.raises(CorruptLogError) as info:
                FlightLog.load(path)
            peak = tracemalloc.get_traced_memory()[1]
            assert peak < 50e6, (name, peak)
            assert why in info.value.reason and str(path) in str(info.value), info.value
        # a zip entry whose declared size is a lie: 2 GB from a few hundred stored bytes
        path = _write_npz(tmp_path / "zip_lie.npz", members)
        raw = bytearray(path.read_bytes())
        with zipfile.ZipFile(path) as zf:
            info = zf.getinfo("pos.npy")
        at = raw.find(b"PK\x01\x02")
        while at >= 0:  # the central directory entry of pos.npy: its uncompressed size
            name_len = int.from_bytes(raw[at + 28:at + 30], "little")
            if raw[at + 46:at + 46 + name_len] == b"pos.npy":
                raw[at + 24:at + 28] = (2_000_000_000).to_bytes(4, "little")
                break
            at = raw.find(b"PK\x01\x02", at + 4)
        assert at >= 0 and info.compress_size < 10_000
        path.write_bytes(bytes(raw))
        tracemalloc.reset_peak()
        with pytest.raises(CorruptLogError) as info:
            FlightLog.load(path)
        assert tracemalloc.get_traced_memory()[1] < 50e6
        assert "more than deflate can expand them to" in info.value.reason, info.value
    finally:
        tracemalloc.stop()
    FlightLog.load(_write_npz(tmp_path / "good.npz", members))  # the members themselves load


def test_save_refuses_a_log_longer_than_a_log_holds(tmp_path: Path) -> None:
    log = _log(1)
    log.t = np.zeros(MAX_ROWS + 1)  # (only t is looked at; nothing else of this size exists)
    with pytest.raises(ValueError, match="MAX_ROWS"):
        log.save(tmp_path / "long.npz")
    assert not (tmp_path / "long.npz").exists()


def test_fly_all_reflies_a_directory_or_fifo_under_a_logs_name(tmp_path: Path) -> None:
    f = Flight("hover", "nominal", "pid", 0, env_kwargs=SHORT)
    first = fly_all([f], ANALYTIC, tmp_path)[f.name]
    path = tmp_path / f"{f.name}.npz"
    for kind in ("directory", "fifo"):
        path.unlink()
        if kind == "directory":
            path.mkdir()
            (path / "inside").write_text("x")
        else:
            os.mkfifo(path)

        def fly():
            with pytest.warns(UserWarning, match=f"{path}.*flying it again"):
                return fly_all([f], ANALYTIC, tmp_path)

        logs, released = _with_watchdog(path, fly)
        assert not released, kind  # a FIFO is never waited on
        assert logs.flown == [f.name] and logs.reflown[f.name].startswith("unreadable"), kind
        assert path.is_file(), kind  # the re-flown log took the name
        for k, v in first._arrays().items():
            assert v.tobytes() == getattr(logs[f.name], k).tobytes(), (kind, k)
    assert (tmp_path / f"{f.name}.npz.corrupt" / "inside").is_file()  # the folder, kept aside


# ---------------------------------------------------------------------- class 7: job files
def test_a_hostile_file_under_a_jobs_name_is_refused_by_read_job(tmp_path: Path) -> None:
    """read_job: a directory, a FIFO (never waited on), a file over MAX_JOB_FILE_BYTES (refused
    from its size: a sparse file, nothing read) and deeply nested JSON are each a ValueError
    naming the file."""
    from quadsmc_gym.jobs.sweep import MAX_JOB_FILE_BYTES

    folder = tmp_path / "a.json"
    folder.mkdir()
    fifo = tmp_path / "b.json"
    os.mkfifo(fifo)
    huge = tmp_path / "c.json"
    with huge.open("wb") as fh:
        fh.truncate(MAX_JOB_FILE_BYTES + 1)
    deep = tmp_path / "d.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    for path, why in ((folder, "a directory"), (fifo, "FIFO"), (huge, "bytes, more than"),
                      (deep, "levels deep")):
        def read(path: Path = path) -> str:
            try:
                read_job(path)
            except ValueError as exc:
                return str(exc)
            return "read"

        with warnings.catch_warnings():
            warnings.simplefilter("error")
            said, released = _with_watchdog(path, read) if path == fifo else (read(), False)
        assert not released and said.startswith(f"{path.name}: unreadable"), (path, said)
        assert why in said, (why, said)
