"""``quadsmc tune`` / ``quadsmc sweep`` sub-commands: registration, runs, bad input."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from quadsmc_gym.control import SMCGains, default_smc_gains
from quadsmc_gym.jobs.cli import add_sweep_parser, add_tune_parser, main

TINY_TUNE = ["--particles", "3", "--iters", "2", "--hold-s", "0.5", "--tests", "z",
             "--no-progress", "--no-plots"]


def test_parsers_register_with_help(capsys) -> None:
    ap = argparse.ArgumentParser(prog="quadsmc")
    sub = ap.add_subparsers(dest="command")
    assert add_tune_parser(sub).prog.endswith("tune")
    assert add_sweep_parser(sub).prog.endswith("sweep")
    for cmd, word in (("tune", "--optimizer"), ("sweep", "--dask-local")):
        with pytest.raises(SystemExit) as e:
            ap.parse_args([cmd, "--help"])
        assert e.value.code == 0
        assert word in capsys.readouterr().out
    args = ap.parse_args(["tune", "--optimizer", "cmaes"])
    assert callable(args.func) and args.optimizer == "cmaes"


def test_tune_writes_a_result(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["tune", *TINY_TUNE, "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.split("\nwrote")[0])
    assert summary["evaluations"] == 6
    assert SMCGains.load(out / "best_gains.json").batch_size is None
    assert main(["tune", *TINY_TUNE, "--optimizer", "random", "--budget", "5",
                 "--out", str(tmp_path / "rnd")]) == 0
    assert json.loads((tmp_path / "rnd" / "result.json").read_text())["evaluations"] == 5


@pytest.mark.slow
def test_tune_stage2_fine_tunes_the_best_gains_with_the_observer_fixed(tmp_path: Path,
                                                                       capsys) -> None:
    # the paper's protocol end to end, smoke-sized: stage 1 with k_f = k_t = 5 held, then the
    # axis-by-axis fine-tuning in the lab world's MuJoCo scene (--quick: 4 x 2 per axis)
    out = tmp_path / "hybrid"
    assert main(["tune", "--quick", "--stage2", "--fix", "k_f=5", "--fix", "k_t=5",
                 "--no-progress", "--no-plots", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.split("\nwrote")[0])
    st2 = summary["stage2"]
    assert [b["axis"] for b in st2["blocks"]] == ["attitude", "yaw", "altitude", "horizontal"]
    assert st2["best_cost"] <= st2["start_cost"]
    g = SMCGains.load(out / "stage2" / "best_gains.json")
    assert g.k_f.tolist() == [5.0, 5.0, 5.0] == g.k_t.tolist()
    spec = json.loads((out / "stage2" / "0_attitude" / "result.json").read_text())
    guarded = spec["settings"]["objective"]["objective"]  # the block's space around the guard
    assert guarded["objective"]["components"][0]["world"]["name"] == "lab"
    assert guarded["guard"][0]["world"]["name"] == "ideal"


def _bad_gain_files(tmp_path: Path) -> list[Path]:
    d = default_smc_gains().to_dict()
    neg = json.loads(json.dumps(d))
    neg["gains"]["a1"] = [-1.0, 1.6]          # eq. 8: a1 > 0
    dep = json.loads(json.dumps(d))
    dep["dependent"]["k4"] = dep["dependent"]["k4"] * 1.5   # A12: k4 = a2 m / (4 Tmax)
    paths = []
    for name, doc in (("neg.json", neg), ("dep.json", dep)):
        p = tmp_path / name
        p.write_text(json.dumps(doc))
        paths.append(p)
    return paths


def test_bad_input_exits_2_and_writes_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "never"
    neg, dep = _bad_gain_files(tmp_path)
    cases = [
        (["tune", *TINY_TUNE, "--init-gains", str(neg)], "violates condition eq. 8"),
        (["tune", *TINY_TUNE, "--init-gains", str(dep)], "A12"),
        (["tune", *TINY_TUNE, "--init-gains", str(tmp_path / "nope.json")], "not found"),
        (["tune", *TINY_TUNE, "--optimizer", "adam"], "unknown optimizer"),
        (["tune", *TINY_TUNE, "--budget", "0"], "budget"),
        (["tune", *TINY_TUNE, "--iters", "0"], "argument --iters: value = 0"),
        (["tune", *TINY_TUNE, "--fix", "kf=5"], "fixed gain(s) ['kf'] of SMCGains"),
        (["tune", *TINY_TUNE, "--fix", "k_f"], "must look like NAME=VALUE"),
        (["tune", *TINY_TUNE, "--fix", "k_f=500"], "outside its bounds [0.2, 50.0]"),
        (["tune", *TINY_TUNE, "--chatter-limit-us", "-3"], "argument --chatter-limit-us"),
        (["sweep", "--budget", "0"], "budget"),
        (["sweep", "--optimizer", "adam"], "unknown optimizer"),
        (["sweep", "--config", str(tmp_path / "missing.toml")], "cannot read"),
    ]
    for argv, msg in cases:
        assert main([*argv, "--out", str(out)]) == 2, argv
        assert msg in capsys.readouterr().err, argv
        assert not out.exists(), argv


def test_unreachable_scheduler_exits_2(tmp_path: Path, capsys) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "never"
    rc = main(["sweep", "--out", str(out), "--scheduler", "tcp://127.0.0.1:9",
               "--scheduler-timeout", "2", "--budget", "4", "--no-progress"])
    assert rc == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
    assert not out.exists()


def test_sweep_dry_run_and_run(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "s.toml"
    cfg.write_text('[grid]\ncontroller = ["smc", "pid"]\nbudget = 4\nbatch = 4\nhold_s = 0.5\n'
                   'tests = ["z"]\ntrajectory = "none"\noptimizer = "random"\n')
    assert main(["sweep", "--config", str(cfg), "--seed", "0", "1", "--dry-run"]) == 0
    assert "4 job(s)" in capsys.readouterr().out
    out = tmp_path / "store"
    assert main(["sweep", "--config", str(cfg), "--out", str(out), "--no-progress",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert len(rep["computed"]) == 2
    assert (out / "results.csv").read_text().count("\n") == 3


def test_every_command_spells_the_plant_backend_and_prints_each_default_once(capsys) -> None:
    """Issue 16: ``--backend`` in tune and sweep as in paper/compare/render/hover (``--plant``
    still accepted), and no option's help that states its default gets a second one."""
    import re

    from quadsmc_gym.cli import build_parser

    parser = build_parser()
    for argv in (["tune", "--backend", "mujoco"], ["tune", "--plant", "mujoco"]):
        assert parser.parse_args(argv).plant == "mujoco"
    assert parser.parse_args(["sweep", "--backend", "analytic", "mujoco"]).plant == \
        ["analytic", "mujoco"]
    for cmd in ("tune", "sweep", "paper", "compare", "render", "hover", "warmup"):
        with pytest.raises(SystemExit):
            parser.parse_args([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        for entry in re.split(r"\s(?=--[a-z])", text):
            assert entry.count("default") <= 1, (cmd, entry)
            assert "(default: None)" not in entry and "(default: False)" not in entry


def test_sweep_quick_makes_every_job_smoke_sized(capsys) -> None:
    assert main(["sweep", "--controller", "smc", "pid", "--budget", "5000", "--quick",
                 "--dry-run"]) == 0
    jobs = [json.loads(line.split(" ", 1)[1]) for line in capsys.readouterr().out.splitlines()
            if line.startswith(tuple("0123456789abcdef")) and "{" in line]
    assert len(jobs) == 2
    assert all(j["budget"] == 50 and j["batch"] == 10 and j["hold_s"] == 2.0
               and j["trajectory"] == "none" for j in jobs)
