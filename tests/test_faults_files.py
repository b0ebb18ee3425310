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

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import quadsmc_gym
from quadsmc_gym import jit
from quadsmc_gym import warmup as wu

PACKAGE = Path(quadsmc_gym.__file__).resolve().parent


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
