"""Sweeps: grid expansion, the resumable store (SIGKILL, corruption), Dask, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadsmc_gym.jobs.sweep import (
    REQUIRED_KEYS,
    expand_grid,
    job_id,
    load_sweep_file,
    read_job,
    run_job,
    run_sweep,
    write_table,
)

# a job of ~0.3 s: 4 evaluations of a 0.75 s z-step flight, no validation flight
TINY = {"budget": 4, "batch": 4, "hold_s": 0.5, "pre_s": 0.25, "tests": ["z"],
        "trajectory": "none", "optimizer": "random"}


def _tiny_grid(**axes: object) -> dict:
    return {**TINY, **axes}


def test_expand_grid_product_defaults_and_dedup() -> None:
    specs = expand_grid(_tiny_grid(controller=["smc", "pid"], seed=[0, 1, 1],
                                   scenario=["nominal", "wind"]))
    assert len(specs) == 2 * 2 * 2  # the repeated seed runs once
    assert {s["plant"] for s in specs} == {"analytic"}  # default filled in
    assert len({job_id(s) for s in specs}) == 8
    # a list of lists sweeps the list-valued key; a flat list is one value
    assert len(expand_grid(_tiny_grid(tests=[["x"], ["x", "z"]]))) == 2
    assert expand_grid(_tiny_grid(tests=["x", "z"]))[0]["tests"] == ["x", "z"]
    # the id is a content hash: key order does not matter, any value change does
    s = specs[0]
    assert job_id(dict(reversed(list(s.items())))) == job_id(s)
    assert job_id({**s, "seed": 99}) != job_id(s)


@pytest.mark.parametrize("grid,match", [({"optimizer": ["adam"]}, "unknown optimizer"),
                                        ({"budget": 0}, "budget"), ({"colour": "red"}, "unknown"),
                                        ({"scenario": "hurricane"}, "scenario"),
                                        ({"trajectory": "loop"}, "trajectory"),
                                        ({"seed": []}, "empty"), ({"tests": ["q"]}, "tests")])
def test_bad_grids(grid: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        expand_grid(_tiny_grid(**grid))


def test_sweep_files(tmp_path: Path) -> None:
    t = tmp_path / "s.toml"
    t.write_text('[grid]\ncontroller = ["smc", "pid"]\nseed = [0, 1]\nbudget = 4\n'
                 '[options]\nsigma0 = 0.2\n')
    doc = load_sweep_file(t)
    assert doc["grid"]["controller"] == ["smc", "pid"] and doc["options"] == {"sigma0": 0.2}
    j = tmp_path / "s.json"
    j.write_text(json.dumps(doc))
    assert load_sweep_file(j) == doc
    (tmp_path / "bad.toml").write_text("[grid\n")
    with pytest.raises(ValueError, match="invalid TOML"):
        load_sweep_file(tmp_path / "bad.toml")
    (tmp_path / "s.yaml").write_text("grid: {}")
    with pytest.raises(ValueError, match=r"toml or \.json"):
        load_sweep_file(tmp_path / "s.yaml")
    with pytest.raises(ValueError, match="cannot read"):
        load_sweep_file(tmp_path / "missing.toml")


def test_resume_skips_finished_and_redoes_corrupted(tmp_path: Path) -> None:
    specs = expand_grid(_tiny_grid(seed=[0, 1, 2, 3]))
    ids = [job_id(s) for s in specs]
    rep = run_sweep(specs, tmp_path, jobs=1, progress=False)
    assert sorted(rep.computed) == sorted(ids) and not rep.failed
    jobs = tmp_path / "jobs"
    for j in ids:
        rec = read_job(jobs / f"{j}.json", j)
        assert set(REQUIRED_KEYS) <= set(rec)
        assert rec["evaluations"] == 4
    table = (tmp_path / "results.csv").read_text().splitlines()
    assert len(table) == 1 + 4 and "best_cost" in table[0]
    # damage three files three ways: truncated, edited (checksum), a required key missing
    p0, p1, p2 = (jobs / f"{j}.json" for j in ids[:3])
    p0.write_text(p0.read_text()[: len(p0.read_text()) // 2])
    rec1 = json.loads(p1.read_text())
    rec1["best_cost"] = 0.0
    p1.write_text(json.dumps(rec1))
    rec2 = json.loads(p2.read_text())
    del rec2["best_x"]
    p2.write_text(json.dumps(rec2))
    intact = (jobs / f"{ids[3]}.json").read_bytes()
    mtime = (jobs / f"{ids[3]}.json").stat().st_mtime_ns
    rep2 = run_sweep(specs, tmp_path, jobs=1, progress=False)
    assert sorted(rep2.redone) == sorted(ids[:3]) == sorted(rep2.computed)
    assert rep2.skipped == [ids[3]]
    assert (jobs / f"{ids[3]}.json").read_bytes() == intact
    assert (jobs / f"{ids[3]}.json").stat().st_mtime_ns == mtime
    assert (jobs / f"{ids[0]}.json.corrupt").exists()
    for j in ids:
        read_job(jobs / f"{j}.json", j)  # all trusted again
    rep3 = run_sweep(specs, tmp_path, jobs=1, progress=False)
    assert rep3.computed == [] and sorted(rep3.skipped) == sorted(ids)


def test_a_failing_job_leaves_no_result_and_is_retried(tmp_path: Path) -> None:
    specs = expand_grid(_tiny_grid(seed=[0, 1]))
    bad = job_id(specs[1])

    def flaky(spec: dict) -> dict:
        if job_id(spec) == bad:
            raise RuntimeError("boom")
        return run_job(spec)

    rep = run_sweep(specs, tmp_path, jobs=1, progress=False, job_fn=flaky)
    assert list(rep.failed) == [bad] and "boom" in rep.failed[bad]
    assert not (tmp_path / "jobs" / f"{bad}.json").exists()
    rep2 = run_sweep(specs, tmp_path, jobs=1, progress=False)
    assert rep2.computed == [bad]


def test_job_records_validation_and_gains(tmp_path: Path) -> None:
    spec = expand_grid(_tiny_grid(trajectory="hover", controller="pid"))[0]
    rec = run_job(spec)
    v = rec["validation"]
    assert isinstance(v["crashed"], bool)
    # random PID gains often crash; a crashed validation reports the finite CRASH_POS_CM
    from quadsmc_gym.tune.validation import CRASH_POS_CM

    assert (v["pos_total_cm"] == CRASH_POS_CM) if v["crashed"] else (
        0.0 < v["pos_total_cm"] < CRASH_POS_CM)
    assert {"x_cm", "att_total_deg"} <= set(v)
    from quadsmc_gym.control import PIDGains

    PIDGains.from_dict(rec["best_gains"])  # a valid, loadable gain set


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(c) for c in fh.read().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "quadsmc_gym.jobs.cli", "sweep", *args]


@pytest.mark.slow  # real jobs in a killed and a resumed sweep process
def test_sigkill_midway_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "store"
    # enough jobs that the kill lands midway however fast one job is (a job here is ~0.1-0.5 s)
    n_jobs = 40
    flags = ["--out", str(out), "--seed", *map(str, range(n_jobs)), "--budget", "8",
             "--batch", "4", "--hold-s", "1.0", "--tests", "z", "--trajectory", "none",
             "--optimizer", "random", "--no-progress", "--json"]
    proc = subprocess.Popen(_cli(*flags), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    jobs = out / "jobs"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if jobs.exists() and len(list(jobs.glob("*.json"))) >= 3:
            break
        time.sleep(0.02)
    workers = _children(proc.pid)
    assert workers, "the sweep runs its jobs in worker processes by default"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    # the sweep's worker processes do not outlive it (they watch their parent)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers)
    finished = {p.stem: (p.read_bytes(), p.stat().st_mtime_ns) for p in jobs.glob("*.json")}
    assert 3 <= len(finished) < n_jobs, "the sweep should have been killed midway"
    for j in finished:
        read_job(jobs / f"{j}.json", j)  # atomic writes: every file present is complete
    res = subprocess.run(_cli(*flags), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rep = json.loads(res.stdout[res.stdout.index("{"):])
    assert set(rep["skipped"]) == set(finished)
    assert set(rep["computed"]).isdisjoint(finished)
    assert len(rep["computed"]) + len(rep["skipped"]) == n_jobs
    for j, (data, mtime) in finished.items():
        p = jobs / f"{j}.json"
        assert p.read_bytes() == data and p.stat().st_mtime_ns == mtime  # kept, not redone
    assert not list(jobs.glob(".*.tmp"))


@pytest.mark.slow  # a local Dask cluster's workers start and fly
def test_dask_local_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    specs = expand_grid(_tiny_grid(seed=[0, 1, 2], controller=["smc", "pid"]))
    local = run_sweep(specs[:2], tmp_path / "local", jobs=2, progress=False)  # processes
    # one in-process worker thread: no global-state races (PSO's RNG isolation is per process)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        rep = run_sweep(specs, tmp_path / "dask", scheduler=cluster.scheduler_address,
                        progress=False)
    assert len(rep.computed) == 6 and not rep.failed
    for j in local.computed:  # same job, same result, whichever executor ran it
        a = read_job(tmp_path / "local" / "jobs" / f"{j}.json")
        b = read_job(tmp_path / "dask" / "jobs" / f"{j}.json")
        assert a["best_cost"] == b["best_cost"] and a["best_x"] == b["best_x"]


def test_unreachable_scheduler_is_a_clear_error_and_writes_nothing(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    specs = expand_grid(_tiny_grid())
    t0 = time.monotonic()
    with pytest.raises(ConnectionError, match="cannot reach the Dask scheduler"):
        run_sweep(specs, tmp_path / "store", scheduler="tcp://127.0.0.1:9",
                  scheduler_timeout=2.0, progress=False)
    assert time.monotonic() - t0 < 30.0
    assert not (tmp_path / "store").exists()
    with pytest.raises(ValueError, match="tcp://"):
        run_sweep(specs, tmp_path / "store", scheduler="localhost", progress=False)
    assert not (tmp_path / "store").exists()


def test_table_ignores_untrusted_files(tmp_path: Path) -> None:
    specs = expand_grid(_tiny_grid(seed=[0, 1]))
    run_sweep(specs, tmp_path, jobs=1, progress=False)
    ids = [job_id(s) for s in specs]
    (tmp_path / "jobs" / f"{ids[0]}.json").write_text("{")
    write_table(tmp_path, ids)
    rows = (tmp_path / "results.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith(ids[1])
