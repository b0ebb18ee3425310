"""Fly the paper's experiments (section 4) and keep every flight log, resumably.

A *flight* is one (trajectory, scenario, controller, seed) combination flown in an
:class:`~quadsmc_gym.envs.flight.S500FlightEnv` with :func:`quadsmc_gym.rollout`. Flights are
independent processes' work (a process pool over the 2 cores); each writes its
:class:`~quadsmc_gym.flightlog.FlightLog` atomically to ``<out>/logs/<name>.npz``. A re-run loads
the finished logs instead of flying them again; an unreadable (partial) file is flown again.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadsmc_gym.control.factory import CONTROLLER_NAMES, make_controller
from quadsmc_gym.flightlog import FlightLog

__all__ = ["CONTROLLER_NAMES", "TASK_IDS", "Flight", "PaperSettings", "fly_all", "fly_one"]

TASK_IDS = {"hover": "quadsmc_gym/S500Hover-v0", "rectangle": "quadsmc_gym/S500Rectangle-v0",
            "figure8": "quadsmc_gym/S500Figure8-v0", "step": "quadsmc_gym/S500Step-v0"}
MANOEUVRE_PHASE = {"hover": "hover", "rectangle": "rectangle", "figure8": "figure8",
                   "step": "step"}


@dataclass(frozen=True)
class PaperSettings:
    """How long and how often the experiments fly.

    Attributes:
        quick: shorter flights without take-off and landing (hover 8 s, one rectangle lap,
            one figure-eight loop, 5 s step holds), for the README's main job and CI.
        backend: ``"mujoco"`` (the embedded scene, default) or ``"analytic"``.
        seeds: seeds per (trajectory, scenario, controller); seed k is ``base_seed + k``.
        base_seed: first seed.
        workers: processes (default: the CPU count).
        gains: the shipped gain set both controllers fly (``quadsmc_gym.control.GAIN_SETS``):
            ``"pso_paper"`` (default: the paper's protocol, both controllers PSO-tuned on the
            analytic model in the nominal step tests), ``"pso"`` (the package defaults, tuned
            with the wind and payload) or ``"baseline"`` (untuned).
    """

    quick: bool = False
    backend: str = "mujoco"
    seeds: int = 3
    base_seed: int = 0
    workers: int | None = None
    gains: str = "pso_paper"

    def __post_init__(self) -> None:
        from quadsmc_gym.control import GAIN_SETS

        if self.gains not in GAIN_SETS:
            raise ValueError(f"gains = {self.gains!r}; allowed: {', '.join(GAIN_SETS)}")

    def trajectory_kwargs(self, task: str, axis: str | None = None) -> dict[str, Any]:
        """Trajectory builder arguments of ``task`` under these settings."""
        if not self.quick:
            return {}
        short = {"takeoff": False, "landing": False, "settle_s": 1.0}
        extra = {"hover": {"hold_s": 8.0}, "rectangle": {"laps": 1},
                 "figure8": {"loops": 1}, "step": {"hold_s": 5.0}}[task]
        return {**short, **extra}

    def seed_list(self) -> list[int]:
        return [self.base_seed + k for k in range(self.seeds)]


@dataclass(frozen=True)
class Flight:
    """One flight to fly."""

    task: str
    scenario: str
    controller: str
    seed: int
    axis: str | None = None
    mixer: str = "improved"
    gains_file: str | None = None
    label: str = ""
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        parts = [self.task + (f"-{self.axis}" if self.axis else ""), self.scenario,
                 self.controller + ("" if self.mixer == "improved" else f"-{self.mixer}"),
                 f"s{self.seed}"]
        if self.label:
            parts.insert(3, self.label)
        return "_".join(parts)


def _gain_source(flight: Flight, settings: PaperSettings) -> str:
    """What a flight's gains are: its own gain file, else the settings' shipped set."""
    return flight.gains_file if flight.gains_file is not None else f"set:{settings.gains}"


def _cached(path: Path, flight: Flight, settings: PaperSettings) -> FlightLog | None:
    """The finished log of ``flight`` at ``path`` if it is complete and flew the same gains."""
    try:
        log = FlightLog.load(path)
    except ValueError:
        return None  # missing, partial or foreign
    if log.meta.get("gain_source") != _gain_source(flight, settings):
        return None  # flown with other gains (another --gains into the same --out)
    return log


def fly_one(flight: Flight, settings: PaperSettings, log_dir: Path | None = None) -> FlightLog:
    """Fly one flight (or load its finished log from ``log_dir``)."""
    import gymnasium as gym

    from quadsmc_gym.control import load_gains
    from quadsmc_gym.envs.registration import register_envs
    from quadsmc_gym.flightlog import rollout

    register_envs()  # (a spawned worker process has not imported the package face)

    path = None if log_dir is None else Path(log_dir) / f"{flight.name}.npz"
    if path is not None and path.exists():
        log = _cached(path, flight, settings)
        if log is not None:
            return log
        path.unlink()  # partial, foreign or other gains: fly it again
    kw: dict[str, Any] = dict(scenario=flight.scenario, backend=settings.backend,
                              trajectory_kwargs=settings.trajectory_kwargs(flight.task))
    if flight.axis is not None:
        kw["axis"] = flight.axis
    kw.update(flight.env_kwargs)
    env = gym.make(TASK_IDS[flight.task], **kw)
    gains = load_gains(flight.controller, settings.gains)
    if flight.gains_file is not None:
        from quadsmc_gym.control import PIDGains, SMCGains

        gains = (SMCGains if flight.controller == "smc" else PIDGains).load(flight.gains_file)
    ctrl = make_controller(flight.controller, mixer=flight.mixer, gains=gains)
    log = rollout(env, ctrl, seed=flight.seed)
    traj = env.unwrapped.trajectory
    phase = traj.phase(MANOEUVRE_PHASE[flight.task])
    log.meta.update(flight=flight.name, task=flight.task, scenario=flight.scenario,
                    controller_name=flight.controller, mixer=flight.mixer, axis=flight.axis,
                    window=[phase.t_start, phase.t_end], quick=settings.quick,
                    backend=settings.backend, label=flight.label,
                    gain_source=_gain_source(flight, settings),
                    step_time=getattr(traj, "step_time", None))
    env.close()
    if path is not None:
        log.save(path)
    return log


def _fly_job(args: tuple[Flight, PaperSettings, str | None]) -> tuple[str, str]:
    flight, settings, log_dir = args
    fly_one(flight, settings, None if log_dir is None else Path(log_dir))
    return flight.name, "ok"


def fly_all(flights: Sequence[Flight], settings: PaperSettings, log_dir: Path,
            progress: Callable[[int, int, str], None] | None = None) -> dict[str, FlightLog]:
    """Fly every flight (in parallel processes), skipping finished logs; return name -> log."""
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    todo = [f for f in flights if _cached(log_dir / f"{f.name}.npz", f, settings) is None]
    workers = settings.workers or os.cpu_count() or 1
    done = len(flights) - len(todo)
    if progress:
        progress(done, len(flights), "cached")
    if todo:
        if workers == 1 or len(todo) == 1:
            for f in todo:
                fly_one(f, settings, log_dir)
                done += 1
                if progress:
                    progress(done, len(flights), f.name)
        else:
            ctx = mp.get_context("spawn")
            with cf.ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                        mp_context=ctx) as pool:
                futs = [pool.submit(_fly_job, (f, settings, str(log_dir))) for f in todo]
                for fut in cf.as_completed(futs):
                    name, _ = fut.result()
                    done += 1
                    if progress:
                        progress(done, len(flights), name)
    return {f.name: FlightLog.load(log_dir / f"{f.name}.npz") for f in flights}
