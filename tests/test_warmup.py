"""quadsmc_gym.warmup: the announced one-time compilation step (issue 16, item 2)."""

from __future__ import annotations

import pytest

from quadsmc_gym import warmup as wu


def test_warmup_covers_every_backend_scenario_and_controller():
    labels = [label for label, _ in wu.warmup_steps()]
    assert len(labels) == len(set(labels)) == 8
    for backend in ("mujoco", "analytic"):
        for scenario in ("nominal", "wind_weight"):
            for ctrl in ("SMC", "PID"):
                assert f"{backend}, {scenario}, {ctrl}" in labels


def test_ensure_warm_announces_and_runs_once_then_stays_quiet(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # the marker lives next to the cache
    ran = []
    monkeypatch.setattr(wu, "warmup_steps", lambda backends=("mujoco", "analytic"): [
        ("a", lambda: ran.append("a")), ("b", lambda: ran.append("b"))])
    assert not wu.is_warm()
    wu.ensure_warm()
    err = capsys.readouterr().err
    assert "compiling the flight kernels once" in err and "quadsmc warmup" in err
    assert ran == ["a", "b"] and wu.is_warm()
    wu.ensure_warm()  # warm: nothing said, nothing run
    assert capsys.readouterr().err == "" and ran == ["a", "b"]


def test_a_partial_warmup_writes_no_marker(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(wu, "warmup_steps", lambda backends=("mujoco", "analytic"): [])
    wu.warmup(progress=False, backends=("analytic",))
    assert not wu.is_warm()

    def boom() -> None:
        raise RuntimeError("compilation failed")

    monkeypatch.setattr(wu, "warmup_steps", lambda backends=("mujoco", "analytic"): [
        ("x", boom)])
    with pytest.raises(RuntimeError, match="compilation failed"):
        wu.warmup(progress=False)
    assert not wu.is_warm()
