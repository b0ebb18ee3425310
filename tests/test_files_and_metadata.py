"""Files the package writes and the metadata it ships: result files get the permissions of a
normal file (umask applied), ``FlightLog.metrics()["crashed"]`` is a bool, the LICENSE matches
the declared licence, and the installed MuJoCo lies inside the tested, bounded range."""

from __future__ import annotations

import os
import stat
import sys
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from packaging.requirements import Requirement

import quadsmc_gym
from quadsmc_gym._io import atomic_write

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def umask() -> Iterator[None]:
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX permission bits")
@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002], ids=["022", "077", "002"])
def test_atomic_write_respects_umask(tmp_path: Path, umask: None, mask: int) -> None:
    os.umask(mask)
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    with atomic_write(tmp_path / "atomic.txt") as fh:
        fh.write("x")
    with atomic_write(tmp_path / "atomic.bin", "wb") as fh:
        fh.write(b"x")
    assert _mode(tmp_path / "atomic.txt") == _mode(plain) == 0o666 & ~mask
    assert _mode(tmp_path / "atomic.bin") == 0o666 & ~mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["atomic.bin", "atomic.txt",
                                                          "plain.txt"]  # no temp file left


def test_atomic_write_failure_leaves_target_untouched(tmp_path: Path) -> None:
    target = tmp_path / "r.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(target) as fh:
        fh.write("new, partial")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.txt"]


def _hover_air(hold_s: float) -> gym.Env:
    return gym.make("quadsmc_gym/S500Hover-v1", backend="analytic",
                    trajectory_kwargs={"takeoff": False, "landing": False, "hold_s": hold_s})


class _MotorsOff:
    """Motors at 0: the vehicle falls from the hover point and crashes into the floor."""

    def reset(self, n: int = 1) -> None:
        self.n = n

    def act(self, obs: object) -> np.ndarray:
        return np.zeros((self.n, 4))

    def status(self) -> dict:
        return {}


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX permission bits")
def test_flight_log_file_mode_and_crashed_bool(tmp_path: Path, umask: None) -> None:
    from quadsmc_gym.control import SMCController

    env = _hover_air(1.0)
    ok = quadsmc_gym.rollout(env, SMCController(), seed=0)
    crashed = quadsmc_gym.rollout(env, _MotorsOff(), seed=0)
    env.close()
    assert ok.metrics()["crashed"] is False
    assert crashed.metrics()["crashed"] is True, crashed.meta
    assert crashed.meta["termination"]
    path = ok.save(tmp_path / "log.npz")
    assert _mode(path) == 0o644
    assert quadsmc_gym.FlightLog.load(path).metrics() == ok.metrics()


def test_license_file_is_the_declared_mit() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    text = (ROOT / "LICENSE").read_text()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == {"text": "MIT"}
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 the quadsmc_gym authors" in text


def test_mujoco_requirement_is_bounded_and_met() -> None:
    """Every mujoco requirement has an upper bound (a new major release is not taken untested),
    and the installed mujoco satisfies the one for this Python."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    reqs = [Requirement(d) for d in deps if Requirement(d).name == "mujoco"]
    assert reqs, "no mujoco requirement in pyproject.toml"
    for r in reqs:
        assert any(s.operator in ("<", "<=", "~=", "==") for s in r.specifier), str(r)
    here = [r for r in reqs if r.marker is None or r.marker.evaluate()]
    assert len(here) == 1, [str(r) for r in here]
    installed = metadata.version("mujoco")
    assert here[0].specifier.contains(installed, prereleases=True), (installed, str(here[0]))
