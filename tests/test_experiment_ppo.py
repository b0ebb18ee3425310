"""experiments/train_ppo_hover.py end to end at a toy size (issue 16: RL on the motors)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow  # trains a policy and flies it: an end-to-end run


def test_ppo_example_trains_writes_its_curve_and_flies_beside_smc_and_pid(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "ppo"
    run = subprocess.run([sys.executable, str(ROOT / "experiments" / "train_ppo_hover.py"),
                          "--steps", "1024", "--n-envs", "2", "--episode-s", "0.4",
                          "--eval-seeds", "1", "--out", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    for name in ("ppo_hover.zip", "learning_curve.csv", "learning_curve.png", "compare.md"):
        assert (out / name).is_file(), name
    table = json.loads((out / "compare.json").read_text())["table"]
    assert set(table) == {"ppo", "smc", "pid"}
    # the tuned controllers hold a 0.4 s hover from the air; every row flew the same flight
    assert table["smc"]["crashes"] == table["pid"]["crashes"] == 0
    assert table["smc"]["flown_s"] == table["pid"]["flown_s"] == pytest.approx(0.4)
    assert table["ppo"]["flown_s"] <= 0.4 + 1e-9
    assert len((out / "learning_curve.csv").read_text().splitlines()) > 1  # episodes logged


def test_compare_flies_a_policy_file_beside_smc_and_pid(tmp_path, capsys):
    """``quadsmc compare --policy model.zip`` (issue 16): a stable-baselines3 model trained on
    FlatObservation + SymmetricAction flies the compare flights beside the SMC and the PID; a
    missing file or a file that is no model is one error line."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3 import PPO

    from quadsmc_gym.cli import main
    from quadsmc_gym.envs import FlatObservation, SymmetricAction

    env = SymmetricAction(FlatObservation(gym.make("quadsmc_gym/S500Hover-v1",
                                                   backend="analytic")))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu")
    model.save(tmp_path / "tiny.zip")
    out = tmp_path / "cmp"
    assert main(["compare", "--quick", "--seeds", "1", "--backend", "analytic",
                 "--policy", str(tmp_path / "tiny.zip"), "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "POLICY" in table and "SMC" in table and "PID" in table
    rows = (out / "hover.csv").read_text()
    assert rows.count("policy") >= 1
    assert main(["compare", "--quick", "--policy", str(tmp_path / "nope.zip")]) == 2
    (tmp_path / "bad.zip").write_bytes(b"not a model")
    assert main(["compare", "--quick", "--policy", str(tmp_path / "bad.zip")]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 2 and "not found" in err and "not a stable-baselines3" in err
