"""run_pso: stability of every evaluated particle, reproducibility, isolation, result files."""

from __future__ import annotations

import json
import logging
import os
import random
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from quadsmc_gym.control import PIDGains, SMCGains
from quadsmc_gym.tune.pso import run_pso
from quadsmc_gym.tune.result import TuneResult

# tiny swarms on short step tests: each run is a second or two
FAST = {"hold_s": 0.75, "pre_s": 0.25, "tests": ("x", "z")}


@pytest.fixture(scope="module")
def smc_run() -> TuneResult:
    return run_pso("smc", n_particles=6, iters=4, seed=3, objective_kwargs=FAST)


def test_every_evaluated_particle_satisfies_the_stability_conditions(smc_run: TuneResult) -> None:
    h = smc_run.history
    x = h["x"]
    assert x.shape == (24, SMCGains.free_size())  # 6 particles x 4 iterations, all recorded
    lo, hi = SMCGains.free_bounds()
    assert np.all((x >= lo) & (x <= hi))
    g = SMCGains.from_free(x)  # the very sets that were flown
    v = g.vehicle
    # the equalities A5, A12, A19, A26, recomputed here from Table 1 (not through the class)
    assert np.allclose(g.k2, g.a1, rtol=1e-12, atol=0)
    assert np.allclose(g.k4, g.a2 * v.m / (4 * v.Tmax), rtol=1e-12, atol=0)
    arm = 2 * np.sqrt(2) * v.l * v.Tmax
    assert np.allclose(g.k6, g.a3 * np.array([v.Jx, v.Jy]) / arm, rtol=1e-12, atol=0)
    assert np.allclose(g.k8, g.a4 * v.Jz / (4 * v.Qmax), rtol=1e-12, atol=0)
    # positivity (eq. 8, 9, A5, A12, A19, A26, A35, A38) of every free gain, every particle
    for f in SMCGains.gain_fields():
        assert np.all(np.asarray(getattr(g, f.name)) > 0), f.name
    # and each set survives the file round trip that re-checks the equalities
    for i in (0, 11, 23):
        one = SMCGains.from_free(x[i])
        assert np.allclose(SMCGains.from_dict(one.to_dict()).to_free(), x[i])


def test_history_is_consistent(smc_run: TuneResult) -> None:
    h = smc_run.history
    assert smc_run.evaluations == 24 and smc_run.iterations == 4
    assert smc_run.particle_costs().shape == (4, 6)
    assert smc_run.positions().shape == (4, 6, SMCGains.free_size())
    assert smc_run.best_cost == h["cost"].min() == h["iter_best_cost"][-1]
    assert np.all(np.diff(h["iter_best_cost"]) <= 0)
    assert np.array_equal(h["iter_evaluations"], [6, 12, 18, 24])
    k = int(np.argmin(h["cost"]))
    assert np.array_equal(smc_run.best_x, h["x"][k])
    assert np.array_equal(h["iter_best_x"][-1], smc_run.best_x)
    assert np.allclose(smc_run.best_gains.to_free(), smc_run.best_x)


@pytest.mark.slow  # PSO runs again in fresh worker pools
def test_same_seed_same_result_and_independent_of_workers(smc_run: TuneResult) -> None:
    again = run_pso("smc", n_particles=6, iters=4, seed=3, objective_kwargs=FAST)
    assert again.best_cost == smc_run.best_cost
    assert np.array_equal(again.best_x, smc_run.best_x)
    assert np.array_equal(again.history["x"], smc_run.history["x"])
    two = run_pso("smc", n_particles=6, iters=4, seed=3, objective_kwargs=FAST, workers=2)
    assert two.best_cost == smc_run.best_cost
    assert np.array_equal(two.history["x"], smc_run.history["x"])
    assert np.array_equal(two.history["cost"], smc_run.history["cost"])
    other = run_pso("smc", n_particles=6, iters=4, seed=4, objective_kwargs=FAST)
    assert not np.array_equal(other.history["x"][:6], smc_run.history["x"][:6])


def test_global_rng_state_is_restored() -> None:
    np.random.seed(12345)  # noqa: NPY002 (the caller's legacy global state under test)
    random.seed(7)
    before = np.random.get_state()  # noqa: NPY002
    py_before = random.getstate()
    run_pso("pid", n_particles=3, iters=2, seed=0, objective_kwargs=FAST)
    after = np.random.get_state()  # noqa: NPY002
    assert after[0] == before[0] and np.array_equal(after[1], before[1])
    assert after[2:] == before[2:]
    assert random.getstate() == py_before


@pytest.mark.slow  # a PSO run in a fresh interpreter
def test_no_report_log_and_logging_untouched(tmp_path: Path) -> None:
    # pyswarms' Reporter writes <cwd>/report.log and configures the root logger on import:
    # import and run it in a fresh interpreter, in an empty working directory
    code = textwrap.dedent("""
        import logging, os, json
        root = logging.getLogger()
        before = (list(root.handlers), root.level)
        from quadsmc_gym.tune.pso import run_pso
        run_pso("smc", n_particles=2, iters=1, seed=0,
                objective_kwargs={"hold_s": 0.5, "pre_s": 0.25, "tests": ("z",)})
        import pyswarms  # already imported by run_pso
        after = (list(root.handlers), root.level)
        print(json.dumps({"same": before == after, "files": sorted(os.listdir("."))}))
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["files"] == []
    assert res["same"]
    assert not (tmp_path / "report.log").exists()


def test_in_process_run_writes_nothing_to_the_cwd(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    handlers = list(logging.getLogger().handlers)
    log_cfg = os.environ.get("LOG_CFG")
    run_pso("smc", n_particles=2, iters=1, seed=0, objective_kwargs=FAST)
    assert list(tmp_path.iterdir()) == []
    assert logging.getLogger().handlers == handlers
    assert os.environ.get("LOG_CFG") == log_cfg


def test_save_and_load(tmp_path: Path, smc_run: TuneResult) -> None:
    from quadsmc_gym.tune.objective import StepObjective

    out = tmp_path / "run"
    paths = smc_run.save(out, objective=StepObjective(**FAST))
    for k in ("best_gains", "history_npz", "history_csv", "evaluations_csv", "convergence",
              "step_responses", "result"):
        assert paths[k].exists(), k
    assert not list(out.glob("*.tmp"))  # atomic writes leave no temporary files
    g = SMCGains.load(out / "best_gains.json")
    assert np.allclose(g.to_free(), smc_run.best_x)
    back = TuneResult.load(out)
    assert back.best_cost == smc_run.best_cost
    assert np.array_equal(back.history["x"], smc_run.history["x"])
    assert len((out / "history.csv").read_text().splitlines()) == 1 + 4
    assert len((out / "evaluations.csv").read_text().splitlines()) == 1 + 24
    # a modified file is detected
    (out / "history.csv").write_text("tampered\n")
    with pytest.raises(ValueError, match="checksum"):
        TuneResult.load(out)


def test_pid_and_init_default() -> None:
    from quadsmc_gym.control import default_pid_gains

    res = run_pso("pid", n_particles=3, iters=2, seed=1, init="default", objective_kwargs=FAST)
    assert np.allclose(res.history["x"][0], default_pid_gains().to_free())
    assert isinstance(res.best_gains, PIDGains)
    assert res.best_cost <= res.history["cost"][0]


def test_level_out_iteration() -> None:
    r = TuneResult("smc", "pso", 1.0, np.zeros(1), SMCGains(), {
        "iter_best_cost": np.array([5.0, 2.0, 1.05, 1.009, 1.0])}, 5, 1.0)
    assert r.level_out_iteration(0.01) == 4  # 1.009 <= 1.0 * 1.01
    assert r.level_out_iteration(0.10) == 3


@pytest.mark.parametrize("kw", [{"n_particles": 0}, {"iters": 0}, {"bh_strategy": "periodic"},
                                {"velocity_clamp": 0.0}, {"options": {"c3": 1.0}},
                                {"init": "lhs"}, {"seed": -1}, {"controller": "lqr"},
                                {"init": PIDGains()}])
def test_bad_arguments(kw: dict, tmp_path: Path) -> None:
    args = {"controller": "smc", "n_particles": 2, "iters": 1, "objective_kwargs": FAST,
            "out_dir": tmp_path / "never", **kw}
    with pytest.raises(ValueError):
        run_pso(**args)
    assert not (tmp_path / "never").exists()
