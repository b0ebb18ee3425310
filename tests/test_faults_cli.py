"""Faults of the command line (issue 27, classes 1, 2, 5, 6 and 8): unbounded options, two runs
on one ``--out``, a bad ``--out`` or a full disk, empty lists, Ctrl-C twice. Each test injects
the fault and checks the documented outcome: one ``error:`` line naming the option or the path,
exit status 2 before any work (1 for a write that fails mid-run, 130 for Ctrl-C), nothing
overwritten, no process left behind."""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import alive, wait_until

from quadsmc_gym import _io
from quadsmc_gym.cli import build_parser
from quadsmc_gym.cli import main as quadsmc

HUGE = "99999999999999999999"
QUICK = ["--quick", "--backend", "analytic", "--workers", "1"]
TINY_TUNE = ["--particles", "3", "--iters", "2", "--hold-s", "0.5", "--tests", "z",
             "--no-progress", "--no-plots"]
TINY_SWEEP = ["--budget", "4", "--batch", "4", "--hold-s", "0.5", "--tests", "z",
              "--trajectory", "none", "--optimizer", "random", "--jobs", "1", "--no-progress"]


def _one_error(capsys, argv: list[str], status: int = 2) -> str:
    """Run ``quadsmc argv``: assert the exit status, one ``error:`` line and no traceback;
    return that line."""
    try:
        rc = quadsmc(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == status, (rc, err)
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture()
def no_work(monkeypatch):
    """Make any start of real work (the warm-up, an env, a search) fail the test."""
    import gymnasium

    import quadsmc_gym.tune.pso as pso
    import quadsmc_gym.warmup as warmup

    def started(*a, **k):
        raise AssertionError("the command started working before refusing its input")

    monkeypatch.setattr(warmup, "ensure_warm", started)
    monkeypatch.setattr(gymnasium, "make", started)
    monkeypatch.setattr(pso, "run_pso", started)


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/task/{p}/children") as fh:
                kids = [int(c) for c in fh.read().split()]
        except OSError:
            kids = []
        out += kids
        todo += kids
    return out




# ---------------------------------------------------------------------- 1: unbounded options
EXEMPT = {  # besides the seeds (any integer >= 0 seeds numpy's SeedSequence: not a count)
    "--altitude": "checked against the chamber by the plant",
    "--payload-mass": "a physical value, checked by the scenario",
    "--payload-length": "a physical value, checked by the scenario",
    "--fan-speed": "a physical value, checked by the scenario",
}


def _numeric_options() -> list[tuple[str, str, argparse.Action]]:
    """(command, option, action) for every option of every sub-command whose value is parsed
    as a number by :func:`quadsmc_gym.validation.arg_type` (its type is named int or float)."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found = []
    for cmd, p in sub.choices.items():
        for a in p._actions:
            if a.option_strings and getattr(a.type, "__name__", "") in ("int", "float"):
                found.append((cmd, a.option_strings[0], a))
    return found


@pytest.mark.parametrize("cmd, opt, action", _numeric_options(),
                         ids=lambda v: v if isinstance(v, str) else "")
def test_every_count_length_and_duration_option_is_bounded_and_says_so(
        cmd: str, opt: str, action: argparse.Action, capsys, no_work) -> None:
    """``--seeds 99999999999999999999`` ate 11.8 GB: every count, length and duration option
    refuses a huge value at parse time, naming itself and its bound, and its --help states the
    bound."""
    import quadsmc_gym.cli
    import quadsmc_gym.jobs.cli

    if opt in EXEMPT or action.type in (quadsmc_gym.cli._SEED, quadsmc_gym.jobs.cli._SEED):
        return
    line = _one_error(capsys, [cmd, opt, HUGE])
    # argparse's refusal, or (--scheduler-timeout) the command's own check of the same value
    assert f"argument {opt}:" in line or f"{action.dest} = {float(HUGE)!r}" in line, line
    assert "<= " in line, line
    most = line.split("<= ", 1)[1].split()[0].rstrip(")")
    assert most in (action.help or ""), (opt, most, action.help)


def test_a_sweep_file_cannot_ask_for_more_than_the_bounds() -> None:
    from quadsmc_gym.jobs.sweep import MAX_BUDGET, MAX_JOBS, expand_grid

    with pytest.raises(ValueError, match=rf"budget = {HUGE} must be an integer in \[1, "
                                         rf"{MAX_BUDGET}\]"):
        expand_grid({"budget": int(HUGE)})
    with pytest.raises(ValueError, match=r"hold_s = 1e\+20 must be a number > 0 and <= 60"):
        expand_grid({"hold_s": 1e20})
    # refused from the axes' lengths, before 400 x 400 specs are made
    with pytest.raises(ValueError, match=rf"160000 jobs \(400 x 400\); allowed: at most "
                                         rf"{MAX_JOBS}"):
        expand_grid({"seed": list(range(400)), "objective_seed": list(range(400))})


def test_bounded_int_checker_names_its_range() -> None:
    from quadsmc_gym.validation import positive_int

    assert positive_int("n", 1000, maximum=1000) == 1000
    with pytest.raises(ValueError, match=r"n = 1001; allowed: an integer >= 1 and <= 1000"):
        positive_int("n", 1001, maximum=1000)
    with pytest.raises(ValueError, match=r"n = 15; allowed: an integer >= 16 and <= 64"):
        positive_int("n", 15, minimum=16, maximum=64)


# ---------------------------------------------------------------------- 2: two runs, one --out
_HOLDER = textwrap.dedent("""
    import sys, time
    from quadsmc_gym._io import locked_dir

    with locked_dir(sys.argv[1], "quadsmc compare (the first run)"):
        print("held", flush=True)
        time.sleep(120)
""")


@pytest.fixture()
def holder(tmp_path: Path):
    """A live process holding the lock of ``tmp_path/out``: (process, out)."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        yield proc, out
    finally:
        proc.kill()
        proc.wait(timeout=10)


@pytest.mark.parametrize("argv", [
    ["compare", *QUICK], ["paper", *QUICK], ["sweep", *TINY_SWEEP], ["tune", *TINY_TUNE],
], ids=lambda a: a[0])
def test_a_second_run_on_a_held_out_is_refused_naming_the_first_and_a_kill_frees_it(
        argv: list[str], holder, capsys, no_work) -> None:
    """Each compare/paper/sweep start removed "stale" temp files, including another live
    run's: now a second run on the same --out is refused before any work, naming the first
    one's process id; once the first is killed (SIGKILL: no clean-up) the lock is free."""
    proc, out = holder
    line = _one_error(capsys, [*argv, "--out", str(out)])
    assert f"pid {proc.pid}" in line and "in use by another run" in line, line
    assert "quadsmc compare (the first run)" in line, line
    proc.kill()
    proc.wait(timeout=10)
    with _io.locked_dir(out):  # the dead holder's lock is gone
        pass


def test_a_live_writers_temp_file_survives_another_runs_clean_up(tmp_path: Path, holder) -> None:
    """The temp file of a live writer (another process, even without the lock: a library
    caller) is never removed as stale; a dead writer's is."""
    from quadsmc_gym.paper.runner import PaperSettings, fly_all

    proc, _ = holder
    logs = tmp_path / "logs"
    logs.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    live_tmp = logs / f".hover_nominal_pid_s0.npz.{proc.pid}-0123456789ab.tmp"
    dead_tmp = logs / f".hover_nominal_smc_s0.npz.{int(dead.stdout)}-0123456789ab.tmp"
    for p in (live_tmp, dead_tmp):
        p.write_bytes(b"partial")
    fly_all([], PaperSettings(quick=True, seeds=1, backend="analytic", workers=1), logs)
    assert live_tmp.exists() and not dead_tmp.exists()
    with _io.atomic_write(logs / "x.txt") as fh:  # this process's temp names carry its pid
        names = [p.name for p in logs.glob(".x.txt.*.tmp")]
        fh.write("x")
    assert names and all(f".{os.getpid()}-" in n for n in names), names


# ---------------------------------------------------------------------- 5: a bad --out
def _bad_out(kind: str, tmp_path: Path) -> Path:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    if kind == "file":
        return blocker
    if kind == "under_file":
        return blocker / "sub"
    if kind == "dangling_link":
        (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
        return tmp_path / "dangling"
    if kind == "link_loop":
        (tmp_path / "loop").symlink_to(tmp_path / "loop")
        return tmp_path / "loop" / "sub"
    assert kind == "read_only"  # sysfs takes no new directory, not even from root
    return Path("/sys/quadsmc-test-out")


REASONS = {"file": "is a file, not a directory", "under_file": "is a file, not a directory",
           "dangling_link": "which does not exist", "link_loop": "symbolic link loop",
           "read_only": "cannot write into"}


@pytest.mark.parametrize("kind", list(REASONS))
@pytest.mark.parametrize("argv", [
    ["compare", *QUICK], ["paper", *QUICK], ["sweep", *TINY_SWEEP], ["tune", *TINY_TUNE],
    ["render", "--quick", "--backend", "analytic"],
], ids=lambda a: a[0])
def test_a_bad_out_is_one_error_line_before_any_work(argv: list[str], kind: str,
                                                     tmp_path: Path, capsys, no_work) -> None:
    out = _bad_out(kind, tmp_path)
    line = _one_error(capsys, [*argv, "--out", str(out)])
    assert f"--out: cannot write into {str(out)!r}" in line and REASONS[kind] in line, line


def test_a_file_size_limit_is_refused_before_flying(tmp_path: Path) -> None:
    """``ulimit -f`` (with SIGXFSZ ignored, so that writes fail with EFBIG instead of killing):
    compare is refused before it flies, naming the limit."""
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "quadsmc_gym.cli", "compare", *QUICK,
                        "--out", str(out)], preexec_fn=limit, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "file size limit (ulimit -f) is 100000 bytes" in r.stderr, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and not (out / "logs").exists()


def test_a_disk_full_mid_run_is_one_error_line_naming_the_file(tmp_path: Path, capsys,
                                                               monkeypatch) -> None:
    """The disk fills while the flight logs are written: exit status 1, one line naming the
    log (not its temporary file) and the reason; no temporary file left, no table written."""
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        if ".npz." in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    out = tmp_path / "cmp"
    line = _one_error(capsys, ["compare", *QUICK, "--controllers", "smc", "--seeds", "1",
                               "--out", str(out)], status=1)
    assert f"{str(out / 'logs' / 'hover_nominal_smc_s0.npz')!r}: No space left on device" \
        in line, line
    assert not list((out / "logs").glob(".*.tmp")) and not (out / "hover.csv").exists()


_VIDEO = textwrap.dedent("""
    import sys
    import numpy as np
    from quadsmc_gym._io import os_error_text
    from quadsmc_gym.envs.render import write_video

    frames = (np.random.default_rng(i).integers(0, 255, (240, 320, 3), dtype=np.uint8)
              for i in range(100))
    try:
        write_video(frames, sys.argv[1], fps=25)
    except OSError as exc:
        print("error:", os_error_text(exc))
        sys.exit(1)
    print("wrote", sys.argv[1])
""")


def test_a_video_cut_short_by_the_disk_is_an_error_not_a_broken_mp4(tmp_path: Path) -> None:
    """On a full disk ffmpeg leaves an mp4 without its moov atom and imageio says nothing:
    write_video checks what was written and leaves no file behind."""
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))

    video = tmp_path / "v" / "flight.mp4"
    r = subprocess.run([sys.executable, "-c", _VIDEO, str(video)], preexec_fn=limit,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, (r.stdout, r.stderr[-2000:])
    # ffmpeg either stops on the failed write (broken pipe) or ends without the moov atom
    assert r.stdout.startswith(f"error: {str(video)!r}: "), r.stdout
    assert "incomplete mp4" in r.stdout or "the video encoder (ffmpeg) failed" in r.stdout, \
        r.stdout
    assert "a full disk or a file size limit?" in r.stdout and len(r.stdout.splitlines()) == 1
    assert list(video.parent.iterdir()) == []


def test_check_mp4_accepts_a_whole_video_and_refuses_a_cut_one(tmp_path: Path) -> None:
    from quadsmc_gym.envs.render import check_mp4, write_video

    frames = [np.full((32, 32, 3), 10 * i, np.uint8) for i in range(10)]
    path = write_video(frames, tmp_path / "a.mp4", fps=10)
    assert check_mp4(path) == path
    data = path.read_bytes()
    for name, cut in (("empty", b""), ("half", data[: len(data) // 2]), ("header", data[:6])):
        p = tmp_path / f"{name}.mp4"
        p.write_bytes(cut)
        with pytest.raises(OSError, match="incomplete mp4"):
            check_mp4(p)


# ---------------------------------------------------------------------- 6: empty lists
@pytest.mark.parametrize("argv, option", [
    (["compare", *QUICK, "--scenario", ""], "--scenario"),
    (["compare", *QUICK, "--scenario", ","], "--scenario"),
    (["compare", *QUICK, "--scenario", "nominal,,wind"], "--scenario"),
    (["compare", *QUICK, "--scenario", "nominal,nominal"], "--scenario"),
    (["compare", *QUICK, "--controllers", ""], "--controllers"),
    (["compare", *QUICK, "--controllers", "smc, "], "--controllers"),
    (["tune", *TINY_TUNE, "--quick", "--scenario", ""], "--scenario"),
    (["tune", *TINY_TUNE[:6], "--tests", "", "--no-progress"], "--tests"),
    (["tune", *TINY_TUNE[:6], "--tests", "z", "z", "--no-progress"], "--tests"),
], ids=lambda v: repr(v) if isinstance(v, str) else " ".join(v[:1] + v[-2:]))
def test_an_empty_list_or_item_is_refused_and_overwrites_nothing(
        argv: list[str], option: str, tmp_path: Path, capsys, no_work) -> None:
    out = tmp_path / "out"
    out.mkdir()
    earlier = {name: f"an earlier run's {name}\n" for name in ("hover.csv",
                                                                 "hover_summary.json")}
    for name, text in earlier.items():
        (out / name).write_text(text)
    line = _one_error(capsys, [*argv, "--out", str(out)])
    assert f"{option} = " in line and "allowed: a comma-separated list of" in line, line
    allowed = {"--scenario": "nominal, weight_cm", "--controllers": "smc, pid",
               "--tests": "x, y, z, yaw"}[option]
    assert allowed in line, line
    assert {p.name: p.read_text() for p in out.iterdir() if p.is_file()} == earlier


def test_compare_refuses_empty_lists_from_python_too(tmp_path: Path) -> None:
    from quadsmc_gym.paper.compare import compare
    from quadsmc_gym.paper.runner import PaperSettings

    settings = PaperSettings(quick=True, seeds=1, backend="analytic", workers=1)
    for scenarios, controllers in (([], ["smc"]), (["nominal"], [])):
        with pytest.raises(ValueError, match="allowed: at least one of each"):
            compare("hover", scenarios, controllers, settings, tmp_path / "o")
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------- 8: Ctrl-C twice
_POOL_SCRIPT = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from quadsmc_gym._pool import process_pool

    def task(folder):
        Path(folder, f"{os.getpid()}.pid").touch()
        time.sleep(60)

    if __name__ == "__main__":
        try:
            with process_pool(2) as pool:
                for fut in [pool.submit(task, sys.argv[1]) for _ in range(8)]:
                    fut.result()
        except KeyboardInterrupt:
            sys.exit(130)
""")


def _sigint_default() -> None:
    """``preexec_fn`` of an interrupted child: SIGINT at its default, so that Python installs
    its KeyboardInterrupt handler even when this test runs with SIGINT ignored (a background
    job of a non-interactive shell ignores it, and exec keeps an ignored signal ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt_twice(proc: subprocess.Popen, to_group: bool) -> None:
    for _ in range(2):
        if to_group:  # a terminal's Ctrl-C: the whole foreground process group
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        time.sleep(0.1)


@pytest.mark.slow
@pytest.mark.parametrize("to_group", [True, False], ids=["ctrl_c", "kill_int_parent"])
def test_two_sigints_end_a_pool_and_its_workers_within_seconds(tmp_path: Path,
                                                               to_group: bool) -> None:
    """Two SIGINTs 0.1 s apart while the workers run 60 s tasks with 6 more queued: the parent
    exits (130) and every worker is gone within 5 s."""
    script = tmp_path / "pool_parent.py"
    script.write_text(_POOL_SCRIPT)
    pids = tmp_path / "pids"
    pids.mkdir()
    proc = subprocess.Popen([sys.executable, str(script), str(pids)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=_sigint_default)
    try:
        assert wait_until(lambda: len(list(pids.glob("*.pid"))) == 2, 60), "no workers"
        kids = _descendants(proc.pid)
        _interrupt_twice(proc, to_group)
        t0 = time.monotonic()
        try:
            rc = proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            rc = None
        assert rc == 130, (rc, time.monotonic() - t0)
        assert wait_until(lambda: not any(alive(k) for k in kids), 2.0), kids
    finally:
        with contextlib.suppress(ProcessLookupError):  # the group may be gone already
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


@pytest.mark.slow  # ~15 s: the workers load their flight kernels before the interrupt
def test_ctrl_c_twice_in_compare_exits_130_and_leaves_no_process(tmp_path: Path) -> None:
    """The issue's trial: Ctrl-C twice, 0.1 s apart, in ``compare --quick`` with workers
    flying: the command and all its children are gone within 5 s, exit status 130."""
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "quadsmc_gym.cli", "compare", "--quick", "--backend",
           "analytic", "--workers", "2", "--seeds", "4", "--scenario", "nominal,wind,weight_cm",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_default)
    try:
        assert wait_until(lambda: any((out / "logs").glob("*.npz")), 180), "no flight"
        kids = _descendants(proc.pid)
        assert len(kids) >= 2
        _interrupt_twice(proc, to_group=True)
        try:
            rc = proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            rc = None
        assert rc == 130, rc
        assert wait_until(lambda: not any(alive(k) for k in kids), 2.0), kids
        err = proc.stderr.read()
        assert "interrupted" in err and "Traceback" not in err, err[-2000:]
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
