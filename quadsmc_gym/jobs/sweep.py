"""Sweeps: a grid of tuning jobs, a resumable results store, local processes or Dask.

**Grid.** A sweep file (TOML, or JSON with the same structure) holds a ``[grid]`` table; every
list value is one axis and the jobs are the cartesian product of the axes (a scalar is a fixed
setting). An optional ``[options]`` table holds optimiser options (not crossed)::

    [grid]
    controller = ["smc", "pid"]
    scenario   = ["nominal", "wind_weight"]
    trajectory = ["figure8"]          # validation flight after the search ("none": skip)
    seed       = [0, 1, 2]            # optimiser seed
    optimizer  = ["pso", "cmaes"]
    budget     = 500                  # evaluations per job
    batch      = 25
    plant      = "analytic"
    hold_s     = 5.0                  # StepObjective settings: hold_s, pre_s, tests, n_noise,
                                      # objective_seed
    world      = "ideal"              # the world of search and validation: ideal, lab
    [options]                         # passed to run_optimizer(options=...)
    velocity_clamp = 0.2

Keys and defaults: :data:`JOB_DEFAULTS` (``world``: ``"ideal"``,
:data:`~quadsmc_gym.tune.batchflight.TUNING_WORLD`; ``"lab"``: :mod:`quadsmc_gym.world.lab`).
``tests`` is itself a list (the step axes): give a list of lists to sweep over it. The same
grid can be given by command-line flags (:func:`~quadsmc_gym.jobs.cli.add_sweep_parser`).

**Store.** ``<out>/jobs/<job_id>.json``, one file per finished job, named by the first 16 hex
digits of the SHA-256 of the job's canonical spec (sorted-key JSON), written atomically by the
driver as each job completes; ``<out>/results.csv``, the tidy table (one row per job: the spec
columns and the scalar results), rebuilt atomically from the job files; ``<out>/sweep.json``, the
grid and the job list. A job file is trusted only if it parses, carries every key of
:data:`REQUIRED_KEYS`, its ``job_id`` matches both its name and its spec's hash, and its
``checksum`` (SHA-256 of the record without the checksum) matches; anything else -- a truncated
write, a hand edit, another version -- is moved aside to ``<job_id>.json.corrupt`` and the job is
run again. Re-running a sweep therefore skips every finished job and redoes the rest: killing it
(even with SIGKILL) loses at most the jobs in flight.

**Execution.** By default a process pool of one spawned process per CPU (``jobs=N``: N processes;
``jobs=1``: in this process, one after another), made by :func:`quadsmc_gym._pool.process_pool`:
killing the sweep ends its workers within 2 s. A worker that dies (a crash, ``os._exit``, a kill,
out of memory) costs only its own job: the pool is made anew and the jobs that were not finished
are submitted again. The jobs that were in flight beside others when it died are each rerun alone,
to find the one that killed it; a job fails (is reported, with no result file) once its worker has
died twice, at least once while it ran alone -- so a job that kills its worker is retried once, and
the rest of the sweep goes on. A job that raises is reported failed at once (its traceback in
``<job_id>.error.txt``, removed once the job has run well). Temporary files of a killed run are
removed on the next (only those whose writer process is gone). One sweep at a time per store:
the driver holds ``<out>/.quadsmc.lock`` (:func:`quadsmc_gym._io.locked_dir`); a second one is
refused with :class:`~quadsmc_gym._io.DirectoryBusyError` naming the first one's process id.
``dask_local=N``: a ``distributed.LocalCluster`` of N single-threaded worker
processes, its scheduler listening on 127.0.0.1 only. ``scheduler="tcp://host:port"``: an existing
Dask cluster; connecting must succeed within ``scheduler_timeout`` seconds (a finite number > 0),
else -- no answer, a refused connection, a server that is not a Dask scheduler -- it is a
``ConnectionError`` naming the address, before anything is written. Share a scheduler only with
trusted machines: Dask sends pickled functions and results, so whoever can reach it can run code on
its workers and the driver. Dask runs the very same job function; workers return the record and the
driver writes it, so remote workers need no shared file system. Every job runs its optimiser
single-process (the parallelism is across jobs). A tqdm bar shows the progress with an ETA.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import math
import os
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym._io import check_writable_dir, locked_dir, remove_stale_temp_files
from quadsmc_gym._pool import process_pool
from quadsmc_gym.flightlog import loads_json, open_regular_file
from quadsmc_gym.tune.batchflight import TUNING_WORLD
from quadsmc_gym.tune.result import _jsonable, atomic_write, provenance

__all__ = ["JOB_DEFAULTS", "MAX_BATCH", "MAX_BUDGET", "MAX_HOLD_S", "MAX_JOBS", "MAX_N_NOISE",
           "MAX_TIMEOUT_S", "REQUIRED_KEYS", "SWEEP_FORMAT_VERSION", "SweepReport",
           "check_timeout", "expand_grid", "job_id", "load_sweep_file", "read_job", "run_job",
           "run_sweep"]

SWEEP_FORMAT_VERSION = 1
JOB_DEFAULTS: dict[str, Any] = {
    "controller": "smc",
    "scenario": "nominal",
    "trajectory": "figure8",
    "seed": 0,
    "optimizer": "pso",
    "budget": 5000,
    "batch": 50,
    "plant": "analytic",
    "hold_s": 5.0,
    "pre_s": 0.5,
    "tests": ["x", "y", "z", "yaw"],
    "n_noise": 1,
    "objective_seed": 0,
    "world": TUNING_WORLD,
}
"""Every job key and its default (a job spec holds all of them, plus ``options``)."""
MAX_BUDGET = 1_000_000
"""Most evaluations of one search (the paper's: 5000); its history is kept in memory."""
MAX_BATCH = 1000
"""Largest batch / swarm of one search."""
MAX_N_NOISE = 100
"""Most noise realisations per step test."""
MAX_HOLD_S = 60.0
"""Longest step-test hold and pre-step time, s (the paper's hold: 5 s)."""
MAX_JOBS = 100_000
"""Most jobs of one sweep (the grid's product is checked before it is expanded)."""
MAX_JOB_FILE_BYTES = 128 << 20
"""Largest job record read, bytes (the longest search's, 1M iterations, is under 40 MB)."""
MAX_JOB_DEPTH = 64
"""Deepest nesting of lists and objects in a job record (a record's is about 5)."""
LIST_VALUED = {"tests"}
REQUIRED_KEYS = ("format_version", "job_id", "spec", "status", "best_cost", "evaluations",
                 "wall_time_s", "best_x", "best_gains", "validation", "checksum")
"""Keys a job file must hold to be trusted."""
CSV_RESULT_KEYS = ("best_cost", "evaluations", "wall_time_s")


# ---------------------------------------------------------------------- grid
def load_sweep_file(path: str | os.PathLike) -> dict[str, Any]:
    """Read a sweep file (``.toml`` or ``.json``) -> ``{"grid": {...}, "options": {...}}``."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read sweep file {p}: {exc}") from exc
    if p.suffix == ".json":
        try:
            doc = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: invalid JSON ({exc})") from exc
    elif p.suffix == ".toml":
        try:
            import tomllib  # Python >= 3.11
        except ModuleNotFoundError:  # pragma: no cover - Python 3.10
            try:
                import tomli as tomllib  # type: ignore[no-redef]
            except ModuleNotFoundError as exc:
                raise ValueError("TOML sweep files need Python >= 3.11 or the 'tomli' "
                                 "package; or write the same structure as .json") from exc
        try:
            doc = tomllib.loads(raw.decode())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{p}: invalid TOML ({exc})") from exc
    else:
        raise ValueError(f"sweep file {p.name!r} must end in .toml or .json")
    if not isinstance(doc, dict):
        raise ValueError(f"{p}: top level must be a table")
    unknown = set(doc) - {"grid", "options", "sweep"}
    if unknown:
        raise ValueError(f"{p}: unknown table(s) {sorted(unknown)}; allowed: grid, options, "
                         "sweep")
    grid = doc.get("grid", {})
    options = doc.get("options", {})
    if not isinstance(grid, dict) or not isinstance(options, dict):
        raise ValueError(f"{p}: [grid] and [options] must be tables")
    return {"grid": grid, "options": options}


def _axis_values(key: str, value: Any) -> list[Any]:
    if key in LIST_VALUED:
        if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
            return value
        return [value]
    if isinstance(value, list):
        if not value:
            raise ValueError(f"grid axis {key!r} is an empty list")
        return value
    return [value]


def _validate_spec(spec: dict[str, Any]) -> None:
    from quadsmc_gym.tune.objective import CONTROLLERS, PLANTS, TEST_AXES
    from quadsmc_gym.tune.optimizers import OPTIMIZERS
    from quadsmc_gym.world.lab import WORLD_NAMES
    from quadsmc_gym.world.scenarios import get_scenario

    if spec["controller"] not in CONTROLLERS:
        raise ValueError(f"controller {spec['controller']!r}; allowed: {', '.join(CONTROLLERS)}")
    if spec["optimizer"] not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {spec['optimizer']!r}; allowed: "
                         f"{', '.join(OPTIMIZERS)}")
    if spec["plant"] not in PLANTS:
        raise ValueError(f"plant {spec['plant']!r}; allowed: {', '.join(PLANTS)}")
    get_scenario(spec["scenario"])
    if spec["world"] not in WORLD_NAMES:
        raise ValueError(f"world {spec['world']!r}; allowed: {', '.join(WORLD_NAMES)}")
    if spec["trajectory"] not in ("figure8", "rectangle", "hover", "none"):
        raise ValueError(f"trajectory {spec['trajectory']!r}; allowed: figure8, rectangle, "
                         "hover, none")
    for k, most in (("budget", MAX_BUDGET), ("batch", MAX_BATCH), ("n_noise", MAX_N_NOISE)):
        v = spec[k]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= most:
            raise ValueError(f"{k} = {v!r} must be an integer in [1, {most}]")
    for k in ("seed", "objective_seed"):
        v = spec[k]
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{k} = {v!r} must be an integer >= 0")
    for k in ("hold_s", "pre_s"):
        v = spec[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= MAX_HOLD_S:
            raise ValueError(f"{k} = {v!r} must be a number > 0 and <= {MAX_HOLD_S:g} (s)")
    t = spec["tests"]
    if not (isinstance(t, list) and t and all(a in TEST_AXES for a in t)):
        raise ValueError(f"tests = {t!r}; allowed: a non-empty list from {TEST_AXES}")


def expand_grid(grid: Mapping[str, Any], options: Mapping[str, Any] | None = None,
                ) -> list[dict[str, Any]]:
    """The job specs (complete, validated dicts) of a grid, in a deterministic order."""
    unknown = set(grid) - set(JOB_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown grid key(s) {sorted(unknown)}; allowed: "
                         f"{', '.join(JOB_DEFAULTS)}")
    keys = list(JOB_DEFAULTS)
    axes = [_axis_values(k, grid.get(k, JOB_DEFAULTS[k])) for k in keys]
    total = math.prod(len(a) for a in axes)
    if total > MAX_JOBS:
        raise ValueError(f"the grid has {total} jobs ("
                         + " x ".join(str(len(a)) for a in axes if len(a) > 1)
                         + f"); allowed: at most {MAX_JOBS}")
    specs = []
    for combo in itertools.product(*axes):
        spec = dict(zip(keys, combo, strict=True))
        if isinstance(spec["hold_s"], int):
            spec["hold_s"] = float(spec["hold_s"])
        if isinstance(spec["pre_s"], int):
            spec["pre_s"] = float(spec["pre_s"])
        spec["options"] = dict(options or {})
        _validate_spec(spec)
        specs.append(spec)
    seen: set[str] = set()
    out = []
    for s in specs:  # duplicates (e.g. a repeated axis value) run once
        j = job_id(s)
        if j not in seen:
            seen.add(j)
            out.append(s)
    return out


def _canonical(obj: Any) -> str:
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"))


def job_id(spec: Mapping[str, Any]) -> str:
    """First 16 hex digits of the SHA-256 of the canonical JSON of ``spec``."""
    return hashlib.sha256(_canonical(dict(spec)).encode()).hexdigest()[:16]


def _checksum(record: Mapping[str, Any]) -> str:
    body = {k: v for k, v in record.items() if k != "checksum"}
    return hashlib.sha256(_canonical(body).encode()).hexdigest()


# ---------------------------------------------------------------------- one job
def run_job(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one job (search + validation) and return its record (JSON-ready, with checksum).

    This is the function worker processes and Dask workers execute; it writes nothing.
    """
    from quadsmc_gym.tune.optimizers import run_optimizer
    from quadsmc_gym.tune.validation import TrackingValidation

    t0 = time.perf_counter()
    okw = {"hold_s": spec["hold_s"], "pre_s": spec["pre_s"], "tests": tuple(spec["tests"]),
           "n_noise": spec["n_noise"], "seed": spec["objective_seed"], "world": spec["world"]}
    res = run_optimizer(spec["optimizer"], spec["controller"], budget=spec["budget"],
                        seed=spec["seed"], plant=spec["plant"], scenario=spec["scenario"],
                        batch=spec["batch"], objective_kwargs=okw,
                        options=dict(spec.get("options", {})), command="quadsmc sweep")
    validation: dict[str, Any] = {}
    if spec["trajectory"] != "none":
        val = TrackingValidation(spec["controller"], plant=spec["plant"],
                                 scenario=spec["scenario"], trajectory=spec["trajectory"],
                                 seed=spec["objective_seed"], world=spec["world"])
        m = val.evaluate_gains(res.best_gains)
        validation = {k: (bool(v[0]) if k == "crashed" else float(v[0])) for k, v in m.items()}
    record: dict[str, Any] = {
        "format_version": SWEEP_FORMAT_VERSION, "job_id": job_id(spec), "spec": spec,
        "status": "ok", "best_cost": float(res.best_cost), "evaluations": int(res.evaluations),
        "wall_time_s": time.perf_counter() - t0, "search_wall_time_s": res.wall_time_s,
        "best_x": res.best_x.tolist(), "best_gains": res.best_gains.to_dict(False),
        "iter_best_cost": res.history["iter_best_cost"].tolist(),
        "iter_evaluations": res.history["iter_evaluations"].tolist(),
        "validation": validation, "extra": res.extra,
        "provenance": {k: v for k, v in res.provenance.items() if k != "command"},
    }
    record = _jsonable(record)
    record["checksum"] = _checksum(record)
    return record


def read_job(path: str | os.PathLike, expected_id: str | None = None) -> dict[str, Any]:
    """A trusted job record, or ValueError saying why the file is not trusted (also for a
    directory, FIFO or device under its name, a file over :data:`MAX_JOB_FILE_BYTES` and JSON
    nested deeper than :data:`MAX_JOB_DEPTH`: each refused before it is read or parsed)."""
    p = Path(path)
    try:
        with open_regular_file(p, MAX_JOB_FILE_BYTES) as fh:
            rec = loads_json(fh.read().decode("utf-8"), MAX_JOB_FILE_BYTES, MAX_JOB_DEPTH)
    except (OSError, ValueError) as exc:  # (UnicodeDecodeError and JSONDecodeError are too)
        raise ValueError(f"{p.name}: unreadable ({exc})") from exc
    if not isinstance(rec, dict):
        raise ValueError(f"{p.name}: not a JSON object")
    missing = [k for k in REQUIRED_KEYS if k not in rec]
    if missing:
        raise ValueError(f"{p.name}: missing key(s) {missing}")
    if rec["format_version"] != SWEEP_FORMAT_VERSION:
        raise ValueError(f"{p.name}: format_version {rec['format_version']!r}")
    if rec["checksum"] != _checksum(rec):
        raise ValueError(f"{p.name}: checksum mismatch")
    if not isinstance(rec["spec"], dict) or job_id(rec["spec"]) != rec["job_id"]:
        raise ValueError(f"{p.name}: job_id does not match its spec")
    if expected_id is not None and rec["job_id"] != expected_id:
        raise ValueError(f"{p.name}: holds job {rec['job_id']}, expected {expected_id}")
    if rec["status"] != "ok":
        raise ValueError(f"{p.name}: status {rec['status']!r}")
    return rec


# ---------------------------------------------------------------------- the sweep
@dataclass
class SweepReport:
    """What :func:`run_sweep` did: job ids computed now, skipped (already finished), redone
    (an untrusted file was moved aside), failed (id -> error text); the output directory."""

    out_dir: Path
    total: int = 0
    computed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    redone: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"out_dir": str(self.out_dir), "total": self.total, "computed": self.computed,
                "skipped": self.skipped, "redone": self.redone, "failed": self.failed,
                "wall_time_s": self.wall_time_s}


def _write_job(jobs_dir: Path, rec: dict[str, Any]) -> None:
    with atomic_write(jobs_dir / f"{rec['job_id']}.json") as fh:
        json.dump(rec, fh, indent=1)
        fh.write("\n")


def _flat_row(rec: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"job_id": rec["job_id"]}
    for k, v in rec["spec"].items():
        if k == "options":
            row["options"] = _canonical(v)
        elif isinstance(v, list):
            row[k] = "+".join(map(str, v))
        else:
            row[k] = v
    for k in CSV_RESULT_KEYS:
        row[k] = rec[k]
    for k, v in rec.get("validation", {}).items():
        row[f"val_{k}"] = v
    return row


def write_table(out_dir: Path, ids: Iterable[str]) -> Path:
    """Rebuild ``results.csv`` (atomically) from the trusted job files among ``ids``."""
    rows = []
    for j in ids:
        p = out_dir / "jobs" / f"{j}.json"
        if p.exists():
            with contextlib.suppress(ValueError):
                rows.append(_flat_row(read_job(p, j)))
    cols: list[str] = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)
    with atomic_write(out_dir / "results.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=cols or ["job_id"])
        w.writeheader()
        for r in rows:
            w.writerow(r)
    return out_dir / "results.csv"


MAX_TIMEOUT_S = 3600.0
"""Longest wait for a Dask scheduler, s."""


def check_timeout(timeout: Any, name: str = "scheduler_timeout") -> float:
    """``timeout`` (s) as a float, else ValueError: it must be a finite number > 0 and at most
    :data:`MAX_TIMEOUT_S`."""
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float, np.floating, np.integer)) \
            or not math.isfinite(timeout) or not 0 < timeout <= MAX_TIMEOUT_S:
        raise ValueError(f"{name} = {timeout!r} must be a finite number of seconds > 0 and <= "
                         f"{MAX_TIMEOUT_S:g}")
    return float(timeout)


def _client_within(address: str, timeout: float) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address``, connected within ``timeout`` s.

    Dask's own timeout does not bound every way a connection can stall (a server that accepts
    and never answers), so the client is made in a helper thread that is given up after
    ``timeout``; a client that connects after that is closed. Any failure -- refused, no answer,
    an answer that is not Dask's (read as a message of absurd length) -- is a ConnectionError
    naming the address.
    """
    import asyncio

    from distributed import Client
    from distributed.comm import connect as dask_connect

    box: dict[str, Any] = {}
    lock = threading.Lock()
    given_up = False

    async def probe() -> None:
        # A Dask handshake and an identity call first: a Client whose own connection fails
        # leaves a half-made object that stalls the interpreter's exit.
        comm = await dask_connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            answer = await comm.read()
        finally:
            comm.abort()
        if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
            raise ConnectionError(f"the server there is not a Dask scheduler (it answered "
                                  f"{str(answer)[:100]!r})")

    def connect() -> None:
        try:
            asyncio.run(asyncio.wait_for(probe(), timeout))
            client = Client(address, timeout=f"{timeout}s")
        except BaseException as exc:  # reported to the caller below
            box["error"] = exc
            return
        with lock:
            late = given_up
            if not late:
                box["client"] = client
        if late:
            with contextlib.suppress(Exception):
                client.close()

    t = threading.Thread(target=connect, name="dask-connect", daemon=True)
    t.start()
    t.join(timeout)
    with lock:
        if "client" in box:
            return box["client"]
        given_up = True
    exc = box.get("error")
    if exc is None:
        why = f"no Dask answer within {timeout:g} s"
    elif isinstance(exc, MemoryError):  # a length prefix read from a foreign protocol
        why = f"the server there does not speak Dask's protocol ({str(exc)[:200]})"
    else:
        why = f"{type(exc).__name__}: {str(exc)[:300]}"
    raise ConnectionError(f"cannot reach the Dask scheduler at {address} ({why}); nothing was run "
                          "or written") from exc


def _connect_dask(scheduler: str | None, dask_local: int | None, timeout: float) -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ImportError("Dask execution needs the 'dist' extra: pip install "
                          "'quadsmc_gym[dist]'") from exc
    if scheduler is not None:
        if not isinstance(scheduler, str) or "://" not in scheduler:
            raise ValueError(f"scheduler = {scheduler!r} must be an address like "
                             "tcp://host:port")
        return _client_within(scheduler, timeout)
    assert dask_local is not None
    cluster = distributed.LocalCluster(n_workers=int(dask_local), threads_per_worker=1,
                                       processes=True, host="127.0.0.1", dashboard_address=None)
    client = distributed.Client(cluster)
    client._quadsmc_cluster = cluster  # closed with the client
    return client


def _run_in_pool(todo: Iterable[str], by_id: Mapping[str, dict[str, Any]], jobs: int,
                 job_fn: Callable[[dict[str, Any]], dict[str, Any]],
                 done: Callable[[str, dict[str, Any] | None, str | None], None]) -> None:
    """Run the jobs ``todo`` in ``jobs`` worker processes; a dead worker costs only its own job
    (module docstring). ``done(job_id, record, error)`` is called once per job."""
    shared = deque(todo)            # run beside others
    alone: deque[str] = deque()     # in flight when a worker died: run with nothing beside
    deaths: dict[str, int] = {}
    died_alone: set[str] = set()
    idle_breaks = 0
    while shared or alone:
        pool = process_pool(jobs)
        pending: dict[Future, str] = {}
        broken = False
        try:
            while (shared or alone or pending) and not broken:
                queue = alone if alone else shared
                try:
                    if queue is shared:
                        while shared and len(pending) < jobs:
                            j = shared.popleft()
                            pending[pool.submit(job_fn, by_id[j])] = j
                    elif not pending:
                        j = alone.popleft()
                        pending[pool.submit(job_fn, by_id[j])] = j
                except BrokenProcessPool:  # a worker died between two jobs
                    queue.appendleft(j)
                    broken = True
                if not broken:
                    finished = wait(list(pending), return_when=FIRST_COMPLETED).done
                    broken = any(isinstance(f.exception(), BrokenProcessPool) for f in finished)
                if broken:  # every job in flight ends with the pool
                    finished = wait(list(pending)).done
                in_flight = []
                for fut in [f for f in pending if f in finished]:  # in submission order
                    j = pending.pop(fut)
                    exc = fut.exception()
                    if exc is None:
                        done(j, fut.result(), None)
                    elif isinstance(exc, BrokenProcessPool):
                        in_flight.append(j)
                    else:
                        done(j, None, "".join(traceback.format_exception(exc)))
                idle_breaks = idle_breaks + 1 if broken and not in_flight else 0
                if idle_breaks > 3:
                    raise RuntimeError("the worker pool broke 4 times without running a job")
                for j in in_flight:
                    deaths[j] = deaths.get(j, 0) + 1
                    if len(in_flight) == 1:
                        died_alone.add(j)
                    if j in died_alone and deaths[j] >= 2:
                        done(j, None, f"the worker process running this job died {deaths[j]} "
                                      "times, at least once while it ran alone (a crash, "
                                      "os._exit, a kill or out of memory); not retried again")
                    else:
                        alone.append(j)
        finally:
            pool.shutdown(wait=not pending, cancel_futures=True)


def run_sweep(specs: list[dict[str, Any]], out_dir: str | os.PathLike, *,
              jobs: int | None = None,
              dask_local: int | None = None, scheduler: str | None = None,
              scheduler_timeout: float = 10.0, progress: bool = True,
              grid: Mapping[str, Any] | None = None,
              job_fn: Callable[[dict[str, Any]], dict[str, Any]] = run_job) -> SweepReport:
    """Run every job of ``specs`` that has no trusted result in ``out_dir`` (module docstring).

    Args:
        specs: job specs from :func:`expand_grid`.
        out_dir: the results store.
        jobs: local worker processes (None: one per CPU; 1: in this process, no pool).
        dask_local: run on a Dask LocalCluster of this many worker processes instead.
        scheduler: run on the Dask cluster at this address (``tcp://host:port``) instead.
        scheduler_timeout: seconds (finite, > 0) to wait for the scheduler before a
            ConnectionError.
        progress: tqdm bar with ETA.
        grid: the grid as given (recorded in ``sweep.json``).
        job_fn: the job function (tests substitute one).

    Returns:
        A :class:`SweepReport`. Failed jobs are listed, not raised; a failed job leaves no
        result file (its error in ``<job_id>.error.txt``) and runs again on the next call.
    """
    scheduler_timeout = check_timeout(scheduler_timeout)
    if not specs:
        raise ValueError("the sweep has no jobs")
    if dask_local is not None and scheduler is not None:
        raise ValueError("give either dask_local or scheduler, not both")
    if dask_local is not None and (isinstance(dask_local, bool) or int(dask_local) < 1):
        raise ValueError(f"dask_local = {dask_local!r} must be an integer >= 1")
    if jobs is None:
        jobs = os.cpu_count() or 1
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs = {jobs!r} must be an integer >= 1")
    t0 = time.perf_counter()
    out = Path(out_dir)
    ids = [job_id(s) for s in specs]
    by_id = dict(zip(ids, specs, strict=True))
    report = SweepReport(out_dir=out, total=len(ids))

    jobs_dir = out / "jobs"
    todo, corrupt = [], []
    for j in ids:  # read-only scan: nothing is written before the cluster is reachable
        p = jobs_dir / f"{j}.json"
        if p.exists():
            try:
                read_job(p, j)
                report.skipped.append(j)
                continue
            except ValueError:
                corrupt.append(j)
        todo.append(j)

    client = None
    if todo and (dask_local is not None or scheduler is not None):
        client = _connect_dask(scheduler, dask_local, scheduler_timeout)  # before any write

    lock = contextlib.ExitStack()
    try:
        check_writable_dir(out)
        lock.enter_context(locked_dir(out))  # one sweep per store at a time
        jobs_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_temp_files(jobs_dir)  # a killed run's unfinished writes
        remove_stale_temp_files(out)
        for j in report.skipped:  # an old failure's error file beside a good result
            with contextlib.suppress(FileNotFoundError):
                (jobs_dir / f"{j}.error.txt").unlink()
        for j in corrupt:
            p = jobs_dir / f"{j}.json"
            os.replace(p, p.with_name(p.name + ".corrupt"))
            report.redone.append(j)
        with atomic_write(out / "sweep.json") as fh:
            json.dump(_jsonable({"format_version": SWEEP_FORMAT_VERSION,
                                 "grid": dict(grid or {}), "jobs": ids,
                                 "specs": {j: by_id[j] for j in ids},
                                 "provenance": provenance()}), fh, indent=1)

        bar: Any = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(ids), initial=len(report.skipped), desc="sweep", unit="job")

        def done(j: str, rec: dict[str, Any] | None, err: str | None) -> None:
            if rec is not None:
                _write_job(jobs_dir, rec)
                report.computed.append(j)
                with contextlib.suppress(FileNotFoundError):
                    (jobs_dir / f"{j}.error.txt").unlink()
            else:
                report.failed[j] = err or "unknown error"
                with contextlib.suppress(OSError), atomic_write(jobs_dir / f"{j}.error.txt") \
                        as fh:
                    fh.write(err or "")
            if bar is not None:
                bar.update(1)
                bar.set_postfix(done=len(report.computed), failed=len(report.failed))

        try:
            if client is not None:
                from distributed import as_completed

                futs = {client.submit(job_fn, by_id[j], key=f"quadsmc-job-{j}", pure=False): j
                        for j in todo}
                for fut in as_completed(list(futs)):
                    j = futs[fut]
                    try:
                        done(j, fut.result(), None)
                    except Exception:
                        done(j, None, traceback.format_exc())
            elif jobs == 1 or len(todo) <= 1:
                for j in todo:
                    try:
                        rec = job_fn(by_id[j])
                    except Exception:
                        done(j, None, traceback.format_exc())
                    else:
                        done(j, rec, None)
            else:
                _run_in_pool(todo, by_id, jobs, job_fn, done)
        finally:
            if bar is not None:
                bar.close()
            write_table(out, ids)
    finally:
        lock.close()
        if client is not None:
            cluster = getattr(client, "_quadsmc_cluster", None)
            client.close()
            if cluster is not None:
                cluster.close()
    report.wall_time_s = time.perf_counter() - t0
    return report


def results_frame(out_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    """The tidy table ``results.csv`` as columns (name -> array of str)."""
    with open(Path(out_dir) / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}
