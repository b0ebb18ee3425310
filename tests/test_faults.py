"""Faults (issue 17, F1-F5): corrupt outputs, a cache that must not lie, orphaned workers, a
killed sweep worker, a scheduler that is not one. Each test injects the fault and checks the
documented outcome."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import alive, wait_until

from quadsmc_gym.flightlog import CorruptLogError, FlightLog
from quadsmc_gym.jobs.sweep import expand_grid, job_id, read_job, run_job, run_sweep
from quadsmc_gym.paper.runner import Flight, PaperSettings, cache_key, fly_all

PACKAGE = Path(__file__).resolve().parents[1] / "quadsmc_gym"
# a sweep job of ~0.3 s (tests/test_jobs_sweep.py): 4 evaluations of a short z-step flight
TINY = {"budget": 4, "batch": 4, "hold_s": 0.5, "pre_s": 0.25, "tests": ["z"],
        "trajectory": "none", "optimizer": "random"}
# a short paper flight: 1 s settle + 1 s hover, no take-off or landing
SHORT = {"trajectory_kwargs": {"takeoff": False, "landing": False, "settle_s": 1.0,
                               "hold_s": 1.0}}
ANALYTIC = PaperSettings(quick=True, seeds=1, backend="analytic", workers=1)


def _corruptions(data: bytes) -> dict[str, bytes]:
    """Damaged copies of a file's bytes: empty, truncated, flipped bytes in three places."""
    out = {"empty": b"", "truncated": data[: len(data) // 2], "header_only": data[:40]}
    for name, where in (("flip_start", 20), ("flip_middle", len(data) // 2),
                        ("flip_end", len(data) - 30)):
        b = bytearray(data)
        b[where] ^= 0xFF
        out[name] = bytes(b)
    return out




# ---------------------------------------------------------------------- F1: corrupt logs
@pytest.fixture(scope="module")
def log_bytes(tmp_path_factory) -> bytes:
    import gymnasium as gym

    import quadsmc_gym
    from quadsmc_gym.control import SMCController

    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic")
    log = quadsmc_gym.rollout(env, SMCController(), seed=0, max_steps=50)
    return log.save(tmp_path_factory.mktemp("log") / "h.npz").read_bytes()


def test_every_corruption_of_a_log_is_one_clear_error(tmp_path: Path, log_bytes: bytes) -> None:
    good = tmp_path / "good.npz"
    good.write_bytes(log_bytes)
    FlightLog.load(good)
    loaded_intact: list[str] = []
    for kind, data in _corruptions(log_bytes).items():
        p = tmp_path / f"{kind}.npz"
        p.write_bytes(data)
        try:
            back = FlightLog.load(p)
        except CorruptLogError as exc:
            assert exc.path == p and str(p) in str(exc), kind
            assert isinstance(exc, ValueError) and "not a readable FlightLog" in str(exc)
        else:  # a flip in a byte the zip format does not use: the log read is the true one
            assert kind.startswith("flip"), kind
            good_log = FlightLog.load(good)
            assert back.meta == good_log.meta, kind
            for k, v in good_log._arrays().items():
                assert v.tobytes() == getattr(back, k).tobytes(), (kind, k)
            loaded_intact.append(kind)
    assert loaded_intact in ([], ["flip_start"]), loaded_intact  # (a size field zip ignores)
    with pytest.raises(FileNotFoundError):
        FlightLog.load(tmp_path / "absent.npz")


def test_a_log_of_the_wrong_shape_or_meta_is_refused(tmp_path: Path, log_bytes: bytes) -> None:
    src = tmp_path / "good.npz"
    src.write_bytes(log_bytes)
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    cases = {
        "missing_array": {k: v for k, v in arrays.items() if k != "pos"},
        "short_array": {**arrays, "pos": arrays["pos"][:-1]},
        "wrong_columns": {**arrays, "motors": arrays["motors"][:, :3]},
        "meta_not_json": {**arrays, "meta": np.array("{not json")},
        "meta_not_object": {**arrays, "meta": np.array("[1, 2]")},
        "other_format": {**arrays, "meta": np.array(json.dumps({"format_version": 99}))},
    }
    for name, content in cases.items():
        p = tmp_path / f"{name}.npz"
        np.savez(p, **content)
        with pytest.raises(CorruptLogError):
            FlightLog.load(p)


class _Payload:
    """Pickling this writes a marker file when unpickled: proof that a load ran pickle."""

    marker = ""

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_logs_are_read_without_pickle(tmp_path: Path, log_bytes: bytes) -> None:
    src = tmp_path / "good.npz"
    src.write_bytes(log_bytes)
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    _Payload.marker = str(tmp_path / "pickle_ran")
    evil = np.empty(1, dtype=object)
    evil[0] = _Payload()
    p = tmp_path / "evil.npz"
    np.savez(p, **{**arrays, "pos": evil})
    with pytest.raises(CorruptLogError, match="pickle"):
        FlightLog.load(p)
    assert not (tmp_path / "pickle_ran").exists()
    # the package reads no file with pickle anywhere
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        assert "allow_pickle=True" not in text and "pickle.load" not in text, path


def test_fly_all_and_compare_refly_a_corrupt_log_with_a_warning(tmp_path: Path) -> None:
    from quadsmc_gym.paper.compare import compare

    f = Flight("hover", "nominal", "pid", 0, env_kwargs=SHORT)
    first = fly_all([f], ANALYTIC, tmp_path)[f.name]
    path = tmp_path / f"{f.name}.npz"
    stale = tmp_path / f".{f.name}.npz.killed.tmp"  # a writer killed before its rename
    for kind, data in _corruptions(path.read_bytes()).items():
        path.write_bytes(data)
        stale.write_bytes(b"partial")
        try:
            FlightLog.load(path)
        except CorruptLogError:
            with pytest.warns(UserWarning, match=f"{path}.*flying it again"):
                logs = fly_all([f], ANALYTIC, tmp_path)
            assert logs.flown == [f.name] and not logs.loaded, kind
            assert logs.reflown[f.name].startswith("unreadable"), kind
            assert "1 unreadable" in logs.summary()
        else:  # a flip in a byte zip does not read (the test above): intact, loaded
            logs = fly_all([f], ANALYTIC, tmp_path)
            assert logs.loaded == [f.name] and kind == "flip_start"
        for k, v in first._arrays().items():  # the re-flown log is the same flight
            assert v.tobytes() == getattr(logs[f.name], k).tobytes(), (kind, k)
        assert not stale.exists()
    # compare: the same, through its own entry point
    compare("hover", ["nominal"], ["pid"], ANALYTIC, tmp_path / "cmp")
    log = next((tmp_path / "cmp" / "logs").glob("*.npz"))
    log.write_bytes(log.read_bytes()[:100])
    with pytest.warns(UserWarning, match="not a readable FlightLog"):
        res = compare("hover", ["nominal"], ["pid"], ANALYTIC, tmp_path / "cmp")
    assert "0 loaded" in res["flights"] and "1 unreadable" in res["flights"]
    FlightLog.load(log)


# ---------------------------------------------------------------------- F2: the cache key
def test_the_cache_key_holds_everything_that_changes_a_flight(monkeypatch) -> None:
    import quadsmc_gym._version as version

    f = Flight("hover", "nominal", "smc", 0)
    base = cache_key(f, ANALYTIC)
    assert base == cache_key(Flight("hover", "nominal", "smc", 0), ANALYTIC)  # deterministic
    assert "world" in base
    variants = {
        "backend": cache_key(f, PaperSettings(quick=True, backend="mujoco")),
        "gains": cache_key(f, PaperSettings(quick=True, backend="analytic", gains="baseline")),
        "trajectory_kwargs": cache_key(f, PaperSettings(backend="analytic")),
        "scenario": cache_key(Flight("hover", "wind", "smc", 0), ANALYTIC),
        "task": cache_key(Flight("rectangle", "nominal", "smc", 0), ANALYTIC),
        "seed": cache_key(Flight("hover", "nominal", "smc", 1), ANALYTIC),
        "controller": cache_key(Flight("hover", "nominal", "pid", 0), ANALYTIC),
        "mixer": cache_key(Flight("hover", "nominal", "smc", 0, mixer="simple"), ANALYTIC),
        "env_kwargs": cache_key(Flight("hover", "nominal", "smc", 0, env_kwargs=SHORT),
                                ANALYTIC),
        "world": cache_key(f, PaperSettings(quick=True, seeds=1, backend="analytic", workers=1,
                                            world="ideal")),
    }
    for field, key in variants.items():
        assert key[field] != base[field] and key != base, field
    monkeypatch.setattr(version, "__version__", "99.0")
    assert cache_key(f, ANALYTIC)["quadsmc_gym_version"] == "99.0"


def test_an_analytic_run_after_a_mujoco_run_flies_again(tmp_path: Path) -> None:
    # (one controller: each backend x controller pair is compiled once, a few seconds)
    flights = [Flight("hover", "nominal", "pid", seed, env_kwargs=SHORT) for seed in (0, 1)]
    names = [f.name for f in flights]
    mujoco = PaperSettings(quick=True, seeds=1, backend="mujoco", workers=1)
    m = fly_all(flights[:1], mujoco, tmp_path)
    assert m.flown == names[:1] and not m.reflown and m[names[0]].meta["backend"] == "mujoco"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a key mismatch is no warning, it is re-flown
        a = fly_all(flights, ANALYTIC, tmp_path)
    assert a.loaded == [] and a.flown == names
    assert a.reflown == {names[0]: "flown with another backend"}
    for f in flights:
        assert a[f.name].meta["backend"] == "analytic"
        assert FlightLog.load(tmp_path / f"{f.name}.npz").meta["backend"] == "analytic"
    assert not np.array_equal(a[names[0]].pos, m[names[0]].pos)
    # the report's sentence counts the re-flown log as flown, not as loaded
    assert a.summary() == ("2 flights: 0 loaded from the logs of an earlier run with the same "
                           "settings, 2 flown (1 of them over an existing log: 0 unreadable, "
                           "1 flown with other settings)")
    again = fly_all(flights, ANALYTIC, tmp_path)
    assert again.loaded == names and again.flown == [] and not again.reflown
    assert again.summary() == ("2 flights: 2 loaded from the logs of an earlier run with the "
                               "same settings, 0 flown")
    for f in flights:
        assert again[f.name].pos.tobytes() == a[f.name].pos.tobytes()


# ---------------------------------------------------------------------- F3: orphaned workers
_POOL_SCRIPT = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from quadsmc_gym._pool import process_pool

    def task(folder, busy):
        Path(folder, f"{os.getpid()}.pid").touch()
        if busy:
            sum(range(10 ** 11))   # one C call that holds the GIL for minutes
        else:
            time.sleep(600)

    if __name__ == "__main__":
        pool = process_pool(2)
        futs = [pool.submit(task, sys.argv[1], sys.argv[2] == "busy") for _ in range(2)]
        time.sleep(600)
""")


@pytest.mark.parametrize("work", ["sleep", "busy"])
def test_killing_the_parent_of_a_pool_ends_its_workers_within_2_s(tmp_path: Path,
                                                                  work: str) -> None:
    script = tmp_path / "pool_parent.py"
    script.write_text(_POOL_SCRIPT)
    pids_dir = tmp_path / "pids"
    pids_dir.mkdir()
    parent = subprocess.Popen([sys.executable, str(script), str(pids_dir), work])
    try:
        assert wait_until(lambda: len(list(pids_dir.glob("*.pid"))) == 2, 60), \
            "the workers did not start"
        workers = [int(p.stem) for p in pids_dir.glob("*.pid")]
        assert all(alive(w) for w in workers)
        parent.kill()
        parent.wait(timeout=10)
        t0 = time.monotonic()
        assert wait_until(lambda: not any(alive(w) for w in workers), 2.0), \
            f"workers {workers} outlived their killed parent by 2 s"
        assert time.monotonic() - t0 <= 2.0
    finally:
        parent.kill()
        for p in pids_dir.glob("*.pid"):
            if alive(int(p.stem)):
                os.kill(int(p.stem), signal.SIGKILL)


def test_every_process_pool_of_the_package_is_made_by_the_one_helper() -> None:
    makers = ("ProcessPoolExecutor(", "mp.Pool(", "multiprocessing.Pool(", "get_context(",
              "mp.Process(", "multiprocessing.Process(")
    offenders = [f"{p.relative_to(PACKAGE)}: {m}" for p in PACKAGE.rglob("*.py")
                 if p.name != "_pool.py" for m in makers if m in p.read_text()]
    assert not offenders, offenders


@pytest.mark.slow  # ~20 s: two fresh workers compile their flights before the kill
def test_killing_compare_ends_its_flight_workers_within_2_s(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "quadsmc_gym.cli", "compare", "--trajectory", "hover",
           "--scenario", "nominal,wind,weight_cm", "--backend", "analytic", "--quick",
           "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        def children() -> list[int]:
            try:
                with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as fh:
                    return [int(c) for c in fh.read().split()]
            except OSError:
                return []

        # killed mid-run: the first of its 6 flights is written, the others are in flight
        assert wait_until(lambda: any((out / "logs").glob("*.npz")), 120)
        kids = children()
        assert len(kids) >= 2  # the pool's workers (and multiprocessing's resource tracker)
        proc.kill()
        proc.wait(timeout=10)
        assert wait_until(lambda: not any(alive(k) for k in kids), 2.0), \
            [Path(f"/proc/{k}/cmdline").read_bytes()[:200] for k in kids if alive(k)]
        written = sorted(p.name for p in (out / "logs").glob("*.npz"))
        assert 1 <= len(written) < 6
    finally:
        proc.kill()


@pytest.mark.slow  # ~20 s each: 12 flights flown uninterrupted and killed-then-resumed
@pytest.mark.parametrize("kill_after", [1, 4])
def test_a_killed_and_resumed_compare_equals_an_uninterrupted_run(tmp_path: Path,
                                                                  kill_after: int) -> None:
    """Kill the runner (the one behind ``quadsmc paper`` and ``compare``) once ``kill_after``
    of its 12 flight logs (3 scenarios x 2 controllers x 2 seeds) are written, run it again:
    it keeps the finished logs, flies the rest, and the table and every log's arrays equal an
    uninterrupted run's (the CSV byte for byte)."""
    import numpy as np

    from quadsmc_gym.flightlog import FlightLog

    def cmd(out: Path) -> list[str]:
        return [sys.executable, "-m", "quadsmc_gym.cli", "compare", "--trajectory", "hover",
                "--scenario", "nominal,wind,weight_cm", "--backend", "analytic", "--quick",
                "--workers", "2", "--out", str(out)]

    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    subprocess.run(cmd(whole), check=True, capture_output=True, timeout=600)
    proc = subprocess.Popen(cmd(resumed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert wait_until(lambda: len(list((resumed / "logs").glob("*.npz"))) >= kill_after,
                           300)
        proc.kill()
        proc.wait(timeout=10)
    finally:
        proc.kill()
    kept = {p.name for p in (resumed / "logs").glob("*.npz")}
    assert kill_after <= len(kept) < 12 and not (resumed / "hover.csv").exists()
    again = subprocess.run(cmd(resumed), check=True, capture_output=True, text=True,
                           timeout=600)
    assert f"{len(kept)} loaded" in again.stdout, again.stdout
    assert (resumed / "hover.csv").read_bytes() == (whole / "hover.csv").read_bytes()
    names = sorted(p.name for p in (whole / "logs").glob("*.npz"))
    assert names == sorted(p.name for p in (resumed / "logs").glob("*.npz")) and len(names) == 12
    for name in names:
        a, b = FlightLog.load(whole / "logs" / name), FlightLog.load(resumed / "logs" / name)
        for field in ("t", "pos", "vel", "euler", "rates", "motors", "est_pos"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=name)


# ---------------------------------------------------------------------- F4: a dead sweep worker
def _fake_job(spec: dict) -> dict:
    """A job record made at once from the spec (no flight), valid for the store."""
    from quadsmc_gym.jobs.sweep import SWEEP_FORMAT_VERSION, _checksum

    rec = {"format_version": SWEEP_FORMAT_VERSION, "job_id": job_id(spec), "spec": spec,
           "status": "ok", "best_cost": float(spec["seed"]), "evaluations": 0,
           "wall_time_s": 0.0, "best_x": [float(spec["seed"])], "best_gains": {},
           "iter_best_cost": [], "validation": {}}
    rec["checksum"] = _checksum(rec)
    return rec


def _die_in_one_job(spec: dict) -> dict:
    """Sweep job for the tests: the job named by $QUADSMC_TEST_VICTIM kills its worker process
    (on its first attempt only, unless $QUADSMC_TEST_ALWAYS); every attempt is counted in
    $QUADSMC_TEST_DIR. The others run for real (or fake, with $QUADSMC_TEST_FAKE)."""
    j = job_id(spec)
    folder = Path(os.environ["QUADSMC_TEST_DIR"])
    with open(folder / f"{j}.attempts", "a") as fh:
        fh.write("x")
    if j == os.environ["QUADSMC_TEST_VICTIM"]:
        marker = folder / f"{j}.died"
        if not marker.exists() or os.environ.get("QUADSMC_TEST_ALWAYS"):
            marker.touch()
            os._exit(3)
    return _fake_job(spec) if os.environ.get("QUADSMC_TEST_FAKE") else run_job(spec)


def _deterministic(rec: dict) -> dict:
    return {k: rec[k] for k in ("job_id", "spec", "status", "best_cost", "evaluations",
                                "best_x", "best_gains", "iter_best_cost", "validation")}


@pytest.fixture(scope="module")
def reference_sweep(tmp_path_factory) -> tuple[list[dict], Path]:
    specs = expand_grid({**TINY, "seed": list(range(6))})
    out = tmp_path_factory.mktemp("reference")
    rep = run_sweep(specs, out, jobs=1, progress=False)
    assert len(rep.computed) == 6
    return specs, out


def _attempts(folder: Path, j: str) -> int:
    p = folder / f"{j}.attempts"
    return len(p.read_text()) if p.exists() else 0


@pytest.mark.slow  # ~20 s: real jobs in two fresh pools of fresh workers
def test_a_killed_worker_costs_only_its_own_job_which_is_retried(
        tmp_path: Path, monkeypatch, reference_sweep) -> None:
    specs, ref = reference_sweep
    ids = [job_id(s) for s in specs]
    victim = ids[1]
    monkeypatch.setenv("QUADSMC_TEST_DIR", str(tmp_path))
    monkeypatch.setenv("QUADSMC_TEST_VICTIM", victim)
    rep = run_sweep(specs, tmp_path / "store", jobs=2, progress=False, job_fn=_die_in_one_job)
    assert not rep.failed and sorted(rep.computed) == sorted(ids)
    assert (tmp_path / f"{victim}.died").exists()
    assert _attempts(tmp_path, victim) == 2           # killed once, retried once
    assert sum(_attempts(tmp_path, j) for j in ids) <= 6 + 3  # the victim + its one companion
    for j in ids:  # the resumed results equal an uninterrupted run's
        got = read_job(tmp_path / "store" / "jobs" / f"{j}.json", j)
        want = read_job(ref / "jobs" / f"{j}.json", j)
        assert _deterministic(got) == _deterministic(want), j


@pytest.mark.slow
def test_a_job_that_always_kills_its_worker_fails_alone_and_is_rerun_later(
        tmp_path: Path, monkeypatch) -> None:
    specs = expand_grid({**TINY, "seed": list(range(6))})
    ids = [job_id(s) for s in specs]
    victim = ids[2]
    monkeypatch.setenv("QUADSMC_TEST_DIR", str(tmp_path))
    monkeypatch.setenv("QUADSMC_TEST_VICTIM", victim)
    monkeypatch.setenv("QUADSMC_TEST_ALWAYS", "1")
    monkeypatch.setenv("QUADSMC_TEST_FAKE", "1")
    store = tmp_path / "store"
    rep = run_sweep(specs, store, jobs=2, progress=False, job_fn=_die_in_one_job)
    assert list(rep.failed) == [victim] and "died 2 times" in rep.failed[victim]
    assert sorted(rep.computed) == sorted(set(ids) - {victim})
    assert _attempts(tmp_path, victim) == 2          # tried, retried once, reported
    jobs = store / "jobs"
    assert not (jobs / f"{victim}.json").exists() and (jobs / f"{victim}.error.txt").exists()
    # a later good run of that job removes its stale error file, and a killed run's .tmp
    stale_tmp = jobs / f".{victim}.json.abc123.tmp"
    stale_tmp.write_text('{"partial": ')
    (jobs / f"{ids[0]}.error.txt").write_text("an old failure of a job that has a result")
    rep2 = run_sweep(specs, store, jobs=1, progress=False, job_fn=_fake_job)
    assert rep2.computed == [victim] and not rep2.failed
    assert not list(jobs.glob("*.error.txt")) and not list(jobs.glob(".*.tmp"))
    for j, spec in zip(ids, specs, strict=True):
        assert read_job(jobs / f"{j}.json", j) == _fake_job(spec)


def test_a_corrupt_job_file_is_redone_to_the_same_result(tmp_path: Path,
                                                         reference_sweep) -> None:
    specs, ref = reference_sweep
    spec = specs[0]
    j = job_id(spec)
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    good = (ref / "jobs" / f"{j}.json").read_bytes()
    for kind, data in _corruptions(good).items():
        (jobs / f"{j}.json").write_bytes(data)
        with pytest.raises(ValueError):
            read_job(jobs / f"{j}.json", j)
        rep = run_sweep([spec], tmp_path, jobs=1, progress=False)
        assert rep.redone == [j] and rep.computed == [j], kind
        assert _deterministic(read_job(jobs / f"{j}.json", j)) == \
            _deterministic(read_job(ref / "jobs" / f"{j}.json", j))


# ---------------------------------------------------------------------- F5: the scheduler
def _server(reply: bytes) -> socket.socket:
    """A TCP server on localhost that accepts and answers ``reply`` (b"": never answers)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns = []

    def serve() -> None:
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            conns.append(c)
            if reply:
                c.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    return srv


@pytest.mark.parametrize("reply", [b"", b"HTTP/1.1 400 Bad Request\r\n\r\n" * 4],
                         ids=["silent", "http"])
def test_a_scheduler_address_that_is_not_dask_fails_within_the_timeout(
        tmp_path: Path, reply: bytes) -> None:
    pytest.importorskip("distributed")
    srv = _server(reply)
    address = f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    t0 = time.monotonic()
    try:
        with pytest.raises(ConnectionError, match=f"cannot reach the Dask scheduler at "
                                                  f"{address}"):
            run_sweep(expand_grid(TINY), tmp_path / "store", scheduler=address,
                      scheduler_timeout=2.0, progress=False)
    finally:
        srv.close()
    assert time.monotonic() - t0 < 2.0 + 1.5
    assert not (tmp_path / "store").exists()


@pytest.mark.parametrize("timeout", [float("nan"), float("inf"), 0.0, -3.0, "3", True])
def test_the_scheduler_timeout_must_be_finite_and_positive(tmp_path: Path, timeout) -> None:
    with pytest.raises(ValueError, match=r"scheduler_timeout = .* must be a finite number"):
        run_sweep(expand_grid(TINY), tmp_path, scheduler="tcp://127.0.0.1:9",
                  scheduler_timeout=timeout, progress=False)
    assert not any(tmp_path.iterdir())


def test_the_cli_reports_a_bad_scheduler_timeout_in_one_line(tmp_path: Path, capsys) -> None:
    from quadsmc_gym.jobs.cli import main

    code = main(["sweep", "--out", str(tmp_path / "s"), "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "nan", "--no-progress", "--budget", "4", "--batch",
                 "4", "--tests", "z", "--trajectory", "none", "--optimizer", "random"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: scheduler_timeout = nan") and err.count("\n") == 1
