"""Fly the paper's experiments (section 4) and keep every flight log, resumably.

A *flight* is one (trajectory, scenario, controller, seed) combination flown in an
:class:`~quadsmc_gym.envs.flight.S500FlightEnv` with :func:`quadsmc_gym.rollout`. Flights are
independent processes' work (a process pool over the 2 cores, :func:`quadsmc_gym._pool.
process_pool`: its workers die with the run); each writes its
:class:`~quadsmc_gym.flightlog.FlightLog` atomically to ``<out>/logs/<name>.npz``.

**Cache.** A re-run loads a finished log instead of flying it again only if the log's cache key
(:func:`cache_key`: everything that changes the flight -- package version, backend, the world
with every parameter of it, task and trajectory settings, scenario parameters, controller,
mixer, the gain values, seed, extra env arguments) equals the key of the flight asked for; any
other log under that name is flown again (a log from before the world was recorded too: its key
has no world). An unreadable log (truncated, corrupted: :class:`~quadsmc_gym.flightlog.
CorruptLogError`) is flown again with a warning. :func:`fly_all` returns the logs with what it
did (:class:`FlightLogs`: loaded, flown, re-flown and why), which the reports print.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import hashlib
import json
import os
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadsmc_gym._io import remove_stale_temp_files
from quadsmc_gym._pool import process_pool
from quadsmc_gym.control.factory import CONTROLLER_NAMES, make_controller
from quadsmc_gym.flightlog import CorruptLogError, FlightLog, world_record
from quadsmc_gym.validation import finite_float
from quadsmc_gym.world.lab import DEFAULT_WORLD, World, get_world
from quadsmc_gym.world.scenarios import Scenario

__all__ = [
    "CONTROLLER_NAMES",
    "OBSERVER_GAIN",
    "OBSERVER_LABEL",
    "REPRODUCTION",
    "TASK_IDS",
    "Flight",
    "FlightLogs",
    "PaperSettings",
    "cache_key",
    "flight_trajectory_kwargs",
    "flight_world",
    "fly_all",
    "fly_one",
    "observer_gains_file",
]

CACHE_FORMAT = 1
"""Version of :func:`cache_key`'s layout (a change re-flies every cached log)."""

MIN_SENSITIVITY_SEEDS = 10
"""Fewest seeds per point of the full sensitivity studies (:attr:`PaperSettings.
sensitivity_seeds`)."""

TASK_IDS = {"hover": "quadsmc_gym/S500Hover-v1", "rectangle": "quadsmc_gym/S500Rectangle-v1",
            "figure8": "quadsmc_gym/S500Figure8-v1", "step": "quadsmc_gym/S500Step-v1"}
MANOEUVRE_PHASE = {"hover": "hover", "rectangle": "rectangle", "figure8": "figure8",
                   "step": "step"}


def _default_gain_set() -> str:
    from quadsmc_gym.control import DEFAULT_GAIN_SET

    return DEFAULT_GAIN_SET


REPRODUCTION = ("paper", "paper")
"""The paper's protocol, as (SMC gain set, PID gain set): the shipped ``paper`` set, the SMC
after both stages (the PSO on the model, then fine-tuning on the vehicle: "followed by onboard
manual fine-tuning", abstract) against the PID as PX4 ships it ("a commercial PID controller",
section 1), never tuned on the vehicle (the paper fine-tunes only the SMC, section 3.3;
``docs/lab/paper-pid.md`` says why PX4's defaults and not a model-only PSO PID)."""
FINETUNE_BEFORE = "pso_paper"
"""The SMC's set before fine-tuning (stage 1), Figure 9's "before"."""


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
        gains: the shipped gain set both controllers fly in the symmetric protocol, the
            ``extension`` of the default :attr:`protocols` (``quadsmc_gym.control.GAIN_SETS``;
            default ``DEFAULT_GAIN_SET``).
        world: the world every flight flies in (:mod:`quadsmc_gym.world.lab`): ``"lab"``
            (``DEFAULT_WORLD``), ``"ideal"`` or a ``World``; a flight's ``env_kwargs["world"]``
            overrides it.
        sensitivity: run the sensitivity studies (:mod:`quadsmc_gym.paper.sensitivity`) after
            the report's flights.
        sensitivity_seeds: seeds per point of the full sensitivity studies, at least
            ``MIN_SENSITIVITY_SEEDS`` (10); quick settings fly :attr:`seeds` seeds instead.
        protocols: the comparisons the report flies, each with its own tables, claims and
            verdicts: name -> (SMC gain set, PID gain set), a mapping or pairs, in report
            order (normalised to a tuple of ``(name, smc, pid)``). Default:
            ``reproduction`` = :data:`REPRODUCTION` (the paper's asymmetric protocol) and
            ``extension`` = (:attr:`gains`, :attr:`gains`) (both fine-tuned: the package's
            own). The first is the report's main protocol: the steps, mixer, observer,
            sensitivity and figure flights fly its sets.
        score_basis: what the tables and claims are scored on
            (:data:`quadsmc_gym.paper.tables.SCORE_BASES`): ``"estimate"`` (default: the
            onboard estimate, as the paper's tables come from its "onboard flight logs",
            section 4.3) or ``"truth"``; the other is shown beside it.
        finetune: Figure 9's (before, after) SMC gain sets, flown on the same hover;
            default (:data:`FINETUNE_BEFORE`, the main protocol's SMC set).
    """

    quick: bool = False
    backend: str = "mujoco"
    seeds: int = 10
    base_seed: int = 0
    workers: int | None = None
    gains: str = field(default_factory=_default_gain_set)
    world: str | World = DEFAULT_WORLD
    sensitivity: bool = True
    sensitivity_seeds: int = 10
    protocols: Any = None
    score_basis: str = "estimate"
    finetune: tuple[str, str] | None = None

    def __post_init__(self) -> None:
        from quadsmc_gym.control import GAIN_SETS
        from quadsmc_gym.paper.tables import SCORE_BASES

        if self.gains not in GAIN_SETS:
            raise ValueError(f"gains = {self.gains!r}; allowed: {', '.join(GAIN_SETS)}")
        if self.score_basis not in SCORE_BASES:
            raise ValueError(f"score_basis = {self.score_basis!r}; allowed: "
                             f"{', '.join(SCORE_BASES)}")
        protocols = (self.protocols if self.protocols is not None else
                     {"reproduction": REPRODUCTION, "extension": (self.gains, self.gains)})
        items = list(protocols.items() if isinstance(protocols, Mapping) else
                     ((p[0], tuple(p[1:])) if len(p) == 3 else (p[0], p[1]) for p in protocols))
        norm = []
        for name, sets in items:
            if not isinstance(name, str) or not name.isidentifier():
                raise ValueError(f"protocols: name {name!r}; allowed: a Python identifier "
                                 "(it names files)")
            if (not isinstance(sets, (tuple, list)) or len(sets) != 2
                    or any(g not in GAIN_SETS for g in sets)):
                raise ValueError(f"protocols[{name!r}] = {sets!r}; allowed: (SMC set, PID set) "
                                 f"of {', '.join(GAIN_SETS)}")
            norm.append((name, str(sets[0]), str(sets[1])))
        if not norm or len({n for n, _, _ in norm}) != len(norm):
            raise ValueError(f"protocols = {protocols!r}; allowed: one or more, names unique")
        object.__setattr__(self, "protocols", tuple(norm))
        ft = (FINETUNE_BEFORE, norm[0][1]) if self.finetune is None else tuple(self.finetune)
        if len(ft) != 2 or any(g not in GAIN_SETS for g in ft):
            raise ValueError(f"finetune = {self.finetune!r}; allowed: (before, after) SMC sets "
                             f"of {', '.join(GAIN_SETS)}")
        object.__setattr__(self, "finetune", (str(ft[0]), str(ft[1])))
        get_world(self.world)  # ValueError naming the allowed worlds
        n = self.sensitivity_seeds
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"sensitivity_seeds = {n!r}; allowed: an integer >= 1 "
                             f"(>= {MIN_SENSITIVITY_SEEDS} for the full studies)")
        if self.sensitivity and not self.quick and n < MIN_SENSITIVITY_SEEDS:
            raise ValueError(f"sensitivity_seeds = {n}: the full sensitivity studies need at "
                             f"least {MIN_SENSITIVITY_SEEDS} seeds per point (a 95 % interval "
                             "from fewer is too wide to read); quick=True (--quick) flies "
                             "one point each, sensitivity=False (--no-sensitivity) none")

    @property
    def main_sets(self) -> dict[str, str]:
        """controller -> gain set of the main (first) protocol."""
        _, smc, pid = self.protocols[0]
        return {"smc": smc, "pid": pid}

    def protocol_sets(self, name: str) -> dict[str, str]:
        """controller -> gain set of protocol ``name``."""
        for n, smc, pid in self.protocols:
            if n == name:
                return {"smc": smc, "pid": pid}
        raise ValueError(f"unknown protocol {name!r}; known: "
                         f"{', '.join(n for n, _, _ in self.protocols)}")

    @property
    def world_name(self) -> str:
        """The name of :attr:`world`."""
        return get_world(self.world).name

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
    """One flight to fly.

    ``trajectory_kwargs`` are trajectory builder arguments over the settings' own
    (:func:`flight_trajectory_kwargs`; e.g. ``{"hold_s": 80.0}`` for a longer hover): give such
    a flight a ``label``, its name does not show them. Its gains: ``gains_file`` if given, else
    the shipped set ``gain_set`` (its name then shows the set's file: ``smc-pso_paper``; two
    sets made of the same file fly one flight), else the settings' :attr:`PaperSettings.gains`.
    ``observer=False`` flies an SMC without its disturbance observer (name ``smc-noobs``)."""

    task: str
    scenario: str | Scenario  # a registered name, or a Scenario (e.g. custom_scenario's)
    controller: str
    seed: int
    axis: str | None = None
    mixer: str = "improved"
    gains_file: str | None = None
    label: str = ""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    policy: str | None = None  # controller "policy": a stable-baselines3 model file (.zip)
    trajectory_kwargs: dict[str, Any] = field(default_factory=dict)
    gain_set: str | None = None
    observer: bool = True

    def __post_init__(self) -> None:
        if (self.controller == POLICY) != (self.policy is not None):
            raise ValueError(f"controller {self.controller!r} with policy={self.policy!r}: "
                             f"the controller {POLICY!r} flies a policy file, and only it")
        if self.gain_set is not None:
            from quadsmc_gym.control import GAIN_SETS

            if self.gain_set not in GAIN_SETS:
                raise ValueError(f"gain_set = {self.gain_set!r}; allowed: "
                                 f"{', '.join(GAIN_SETS)}")
        if not self.observer and self.controller != "smc":
            raise ValueError(f"observer=False with controller {self.controller!r}: only the "
                             "SMC has a disturbance observer")

    @property
    def scenario_name(self) -> str:
        """The scenario's name (its own for a Scenario object)."""
        return self.scenario if isinstance(self.scenario, str) else self.scenario.name

    @property
    def name(self) -> str:
        ctrl = (self.controller + (f"-{_set_file(self.controller, self.gain_set)}"
                                   if self.gain_set else "")
                + ("" if self.observer else "-noobs")
                + ("" if self.mixer == "improved" else f"-{self.mixer}"))
        parts = [self.task + (f"-{self.axis}" if self.axis else ""), self.scenario_name, ctrl,
                 f"s{self.seed}"]
        if self.label:
            parts.insert(3, self.label)
        return "_".join(parts)


def _set_file(kind: str, gain_set: str) -> str:
    """The name of the shipped file that ``kind``'s gains of ``gain_set`` live in (a set made
    of other sets' files names the member's: ``quadsmc_gym.control.gains_path``)."""
    from quadsmc_gym.control import gains_path

    return Path(gains_path(kind, gain_set)).stem[len(kind) + 1:]


def _gain_source(flight: Flight, settings: PaperSettings) -> str:
    """What a flight's gains are: its own gain file, else its shipped set, else the
    settings'."""
    if flight.gains_file is not None:
        return flight.gains_file
    return f"set:{flight.gain_set or settings.gains}"


OBSERVER_GAIN = 5.0
"""The paper's observer gains k_f = k_t, 1/s: "k_f = 5 is selected in the experiments" (after
A35), "we chose k_t = 5" (after A38)."""
OBSERVER_LABEL = "obs5"
"""The label of the report's SMC flights with the paper's observer gains."""


def observer_gains_file(settings: PaperSettings, out: str | Path,
                        gain: float = OBSERVER_GAIN, gain_set: str | None = None) -> Path:
    """The SMC set ``gain_set`` (default the settings' main protocol's,
    :attr:`PaperSettings.main_sets`) with k_f = k_t = ``gain`` (1/s, finite and > 0), written
    to ``<out>/gains/smc_<set>_observer_k<gain>.json`` (the flights' cache key holds the
    values)."""
    import numpy as np

    from quadsmc_gym.control import load_gains

    g = finite_float("observer gain (1/s)", gain, 0.0, low_open=True)
    name = gain_set or settings.main_sets["smc"]
    gains = load_gains("smc", name).replace(k_f=np.full(3, g), k_t=np.full(3, g))
    path = Path(out) / "gains" / f"smc_{name}_observer_k{g:g}.json"
    gains.save(path)
    return path


POLICY = "policy"
"""The controller name of a learned policy (:attr:`Flight.policy`), flown by
:func:`quadsmc_gym.envs.policy_controller` through the package's agent wrappers
(``FlatObservation`` then ``SymmetricAction``, as ``experiments/train_ppo_hover.py`` trains)."""

_SB3_ALGORITHMS = ("PPO", "SAC", "TD3", "A2C", "DDPG")


def load_policy(path: str | os.PathLike) -> Any:
    """The stable-baselines3 model saved at ``path`` (``model.save``; the algorithm, one of
    PPO, SAC, TD3, A2C, DDPG, is found by trying each). Needs the ``rl`` extra."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"policy file {str(path)!r} not found")
    try:
        import stable_baselines3 as sb3
    except ImportError as exc:
        raise ValueError("flying a policy needs stable-baselines3 (pip install torch==2.13.0, "
                         "then the 'rl' extra)") from exc
    errors = []
    for name in _SB3_ALGORITHMS:
        try:
            return getattr(sb3, name).load(str(path), device="cpu")
        except Exception as exc:
            errors.append(f"{name}: {type(exc).__name__}")
    raise ValueError(f"{str(path)!r} is not a stable-baselines3 model of "
                     f"{', '.join(_SB3_ALGORITHMS)} ({'; '.join(errors)})")


def _policy_controller(path: str, env: Any) -> Any:
    from quadsmc_gym.envs import FlatObservation, SymmetricAction, policy_controller

    return policy_controller(load_policy(path), SymmetricAction(FlatObservation(env)))


def _gains(flight: Flight, settings: PaperSettings) -> Any:
    """The gains ``flight`` flies (its gain file, else the settings' shipped set)."""
    from quadsmc_gym.control import PIDGains, SMCGains, load_gains

    if flight.gains_file is not None:
        return (SMCGains if flight.controller == "smc" else PIDGains).load(flight.gains_file)
    return load_gains(flight.controller, flight.gain_set or settings.gains)


def _key_value(obj: Any) -> Any:
    """``obj`` as plain JSON data for a cache key (dataclasses by field, functions by name)."""
    import numpy as np

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _key_value(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): _key_value(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_key_value(v) for v in obj]
    if isinstance(obj, np.ndarray | np.generic):
        return _key_value(obj.tolist())
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if callable(obj) and hasattr(obj, "__qualname__"):
        return f"{obj.__module__}.{obj.__qualname__}"
    raise ValueError(f"cannot make a cache key of {type(obj).__name__} {obj!r}")


def flight_trajectory_kwargs(flight: Flight, settings: PaperSettings) -> dict[str, Any]:
    """The trajectory builder arguments ``flight`` flies: the settings' for its task, updated
    with the flight's own :attr:`Flight.trajectory_kwargs`."""
    return {**settings.trajectory_kwargs(flight.task), **flight.trajectory_kwargs}


def flight_world(flight: Flight, settings: PaperSettings) -> World:
    """The world ``flight`` flies in: its ``env_kwargs["world"]``, else the settings'."""
    return get_world(flight.env_kwargs.get("world", settings.world))


def cache_key(flight: Flight, settings: PaperSettings) -> dict[str, Any]:
    """Everything that changes the log of ``flight`` flown under ``settings``, as JSON data.

    A cached log is reused only if the key it was flown with equals this one. The code of the
    plant, controllers and wind models is covered by the package version.
    """
    from quadsmc_gym._version import __version__
    from quadsmc_gym.world.scenarios import get_scenario

    return _key_value({
        "cache_format": CACHE_FORMAT,
        "quadsmc_gym_version": __version__,
        "backend": settings.backend,
        # every parameter of the world (a changed lab parameter re-flies)
        "world": world_record(flight_world(flight, settings)),
        "task": flight.task,
        "axis": flight.axis,
        "trajectory_kwargs": flight_trajectory_kwargs(flight, settings),
        "scenario": get_scenario(flight.scenario),
        "controller": flight.controller,
        "mixer": flight.mixer,
        "gains": (None if flight.policy is not None
                  else _gains(flight, settings).to_dict(include_vehicle=True)),
        "policy": None if flight.policy is None else hashlib.sha256(
            Path(flight.policy).read_bytes()).hexdigest(),
        "seed": flight.seed,
        "env_kwargs": flight.env_kwargs,
        # only where it is not the default, so that every other flight keeps its key
        **({} if flight.observer else {"observer": False}),
    })


def _digest(key: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical (sorted-key) JSON of a cache key."""
    return hashlib.sha256(json.dumps(key, sort_keys=True, separators=(",", ":"))
                          .encode()).hexdigest()


def _cached(path: Path, key: Mapping[str, Any]) -> tuple[FlightLog | None, str]:
    """The log at ``path`` if it was flown with ``key``, else None and why not.

    Raises:
        CorruptLogError: something is at ``path`` but not a readable log (a directory there,
            which the re-flown log could not replace, is first moved aside to
            ``<name>.corrupt``, the error saying so).
    """
    try:
        log = FlightLog.load(path)
    except FileNotFoundError:
        return None, "no log"
    except CorruptLogError as exc:
        if not path.is_dir() or path.is_symlink():
            raise
        aside = next(q for q in (path.with_name(f"{path.name}.corrupt{i or ''}")
                                 for i in range(1000)) if not os.path.lexists(q))
        os.rename(path, aside)
        raise CorruptLogError(path, f"{exc.reason}; moved aside to {aside.name}") from exc
    if log.meta.get("cache_key") == _digest(key):
        return log, "same key"
    old = log.meta.get("cache_params")
    if not isinstance(old, dict):
        return None, "flown without a cache key (an older version)"
    diff = sorted(k for k in set(key) | set(old) if key.get(k) != old.get(k))
    return None, "flown with another " + ", ".join(diff)


@dataclass
class _Job:
    flight: Flight
    settings: PaperSettings
    key: dict[str, Any]


def _fly(job: _Job) -> FlightLog:
    """Fly one flight (no cache), its cache key in the log's meta."""
    import gymnasium as gym

    from quadsmc_gym.envs.registration import register_envs
    from quadsmc_gym.flightlog import rollout

    register_envs()  # (a spawned worker process has not imported the package face)
    flight, settings = job.flight, job.settings
    kw: dict[str, Any] = dict(scenario=flight.scenario, backend=settings.backend,
                              trajectory_kwargs=flight_trajectory_kwargs(flight, settings),
                              world=settings.world)
    if flight.axis is not None:
        kw["axis"] = flight.axis
    kw.update(flight.env_kwargs)
    with warnings.catch_warnings():
        # a longer flight (Flight.trajectory_kwargs) outlasts the id's TimeLimit; rollout flies
        # the env's own length (its max_steps), never the TimeLimit, so nothing is cut
        warnings.filterwarnings("ignore", message=r".*longer than the id's time limit")
        env = gym.make(TASK_IDS[flight.task], **kw)
    extra = {} if flight.observer else {"observer": False}
    ctrl = (_policy_controller(flight.policy, env) if flight.policy is not None else
            make_controller(flight.controller, mixer=flight.mixer, gains=_gains(flight, settings),
                            **extra))
    log = rollout(env, ctrl, seed=flight.seed)
    traj = env.unwrapped.trajectory
    phase = traj.phase(MANOEUVRE_PHASE[flight.task])
    log.meta.update(flight=flight.name, task=flight.task, scenario=flight.scenario_name,
                    controller_name=flight.controller, mixer=flight.mixer, axis=flight.axis,
                    window=[phase.t_start, phase.t_end], quick=settings.quick,
                    backend=settings.backend, label=flight.label,
                    gain_source=(f"policy:{flight.policy}" if flight.policy is not None
                                 else _gain_source(flight, settings)),
                    step_time=getattr(traj, "step_time", None),
                    cache_key=_digest(job.key), cache_params=job.key)
    env.close()
    return log


def fly_one(flight: Flight, settings: PaperSettings, log_dir: Path | None = None) -> FlightLog:
    """Fly one flight, or load its log from ``log_dir`` if that was flown with the same
    :func:`cache_key`; a flown log is saved there. An unreadable log is flown again with a
    warning."""
    job = _Job(flight, settings, cache_key(flight, settings))
    if log_dir is None:
        return _fly(job)
    path = Path(log_dir) / f"{flight.name}.npz"
    try:
        log, _ = _cached(path, job.key)
    except CorruptLogError as exc:
        warnings.warn(f"{exc}; flying it again", stacklevel=2)
        log = None
    if log is None:
        log = _fly(job)
        log.save(path)
    return log


def _fly_job(job: _Job, path: str) -> str:
    """Worker: fly and save one flight; return its name."""
    _fly(job).save(path)
    return job.flight.name


class FlightLogs(dict[str, FlightLog]):
    """Flight name -> log, and what :func:`fly_all` did to get them.

    Attributes:
        loaded: names of the logs loaded from an earlier run (same cache key).
        flown: names of the flights flown now (including the re-flown ones).
        reflown: name -> why, for each flight flown again over an existing log (unreadable,
            or flown with another cache key).
    """

    def __init__(self, logs: Iterable[tuple[str, FlightLog]] = (), loaded: Sequence[str] = (),
                 flown: Sequence[str] = (), reflown: Mapping[str, str] | None = None) -> None:
        super().__init__(logs)
        self.loaded = list(loaded)
        self.flown = list(flown)
        self.reflown = dict(reflown or {})

    def summary(self) -> str:
        """One sentence: how many flights were loaded, flown, and re-flown (why)."""
        text = f"{len(self)} flights: {len(self.loaded)} loaded from the logs of an earlier run " \
               f"with the same settings, {len(self.flown)} flown"
        if self.reflown:
            bad = sum(v.startswith("unreadable") for v in self.reflown.values())
            text += (f" ({len(self.reflown)} of them over an existing log: {bad} unreadable, "
                     f"{len(self.reflown) - bad} flown with other settings)")
        return text


def fly_all(flights: Sequence[Flight], settings: PaperSettings, log_dir: Path,
            progress: Callable[[int, int, str], None] | None = None) -> FlightLogs:
    """Fly every flight (in parallel processes), loading the logs flown with the same cache key
    (module docstring); return name -> log with what was done (:class:`FlightLogs`).

    An unreadable log is flown again with a warning; so is one flown with another key,
    silently (both are listed in ``reflown``)."""
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(log_dir)  # a killed writer's partial file (never a log)
    loaded: dict[str, FlightLog] = {}
    reflown: dict[str, str] = {}
    todo: list[_Job] = []
    for f in flights:
        job = _Job(f, settings, cache_key(f, settings))
        try:
            log, why = _cached(log_dir / f"{f.name}.npz", job.key)
        except CorruptLogError as exc:
            warnings.warn(f"{exc}; flying it again", stacklevel=2)
            log, why = None, f"unreadable ({exc.reason})"
        if log is not None:
            loaded[f.name] = log
            continue
        if why != "no log":
            reflown[f.name] = why
        todo.append(job)
    workers = settings.workers or os.cpu_count() or 1
    done = len(loaded)
    if progress:
        progress(done, len(flights), "cached")
    if todo:
        paths = {j.flight.name: str(log_dir / f"{j.flight.name}.npz") for j in todo}
        if workers == 1 or len(todo) == 1:
            for j in todo:
                _fly_job(j, paths[j.flight.name])
                done += 1
                if progress:
                    progress(done, len(flights), j.flight.name)
        else:
            with process_pool(min(workers, len(todo))) as pool:
                futs = [pool.submit(_fly_job, j, paths[j.flight.name]) for j in todo]
                for fut in cf.as_completed(futs):
                    name = fut.result()
                    done += 1
                    if progress:
                        progress(done, len(flights), name)
    flown = [j.flight.name for j in todo]
    logs = ((f.name, loaded[f.name] if f.name in loaded else
             FlightLog.load(log_dir / f"{f.name}.npz")) for f in flights)
    return FlightLogs(logs, loaded=list(loaded), flown=flown, reflown=reflown)
