"""Fly a batch of gain sets along a set of trajectories in one plant, with common random numbers.

The tuning objectives (:class:`~quadsmc_gym.tune.objective.StepObjective`, the figure-eight
validation of :mod:`quadsmc_gym.tune.validation`) fly ``P`` gain sets x ``J`` *slots* (a slot is
one trajectory flown under one noise realisation) as ``N = P x J`` vehicles of one batched plant
and one controller; vehicle ``v = p J + j`` flies gain set ``p`` in slot ``j``.

**Common random numbers.** The sensor model and the wind turbulence draw their noise from
per-vehicle streams (:mod:`quadsmc_gym.random_streams`). Seeded with one integer, vehicle i
would get stream i: the same gains would score differently in different slots of a swarm
(measured before this scheme: 0.50 to 0.69 for eight copies of the default SMC gains on the
nominal step tests), an optimiser would compare particles under different disturbances, and the
best cost would not reproduce when the best set is re-flown alone. :func:`slot_seeds` gives
every vehicle of slot j the same per-vehicle seed, whatever its gain set: every gain set meets
exactly the same disturbances, whatever P is and wherever it sits in the batch, so the cost is a
function of the gains alone (tested: a set scores the same alone and in any slot of a batch, bit
for bit, which also needs the plants' per-vehicle arithmetic to be independent of N).

**World.** The tuning flights fly :data:`TUNING_WORLD` (``"ideal"``, the controllers' own
model: the paper tuned on "a purely mathematical model", section 3.4) unless given another
(``world="lab"``, :mod:`quadsmc_gym.world.lab`): the plant's physics, the scenario's air and the
estimate's errors (:func:`~quadsmc_gym.world.lab.estimate_config`) all follow it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsmc_gym.closed_loop import fly
from quadsmc_gym.control.factory import make_controller
from quadsmc_gym.control.gains import PIDGains, SMCGains
from quadsmc_gym.control.mixer import to_pwm
from quadsmc_gym.metrics import pwm_chatter, time_mask
from quadsmc_gym.plant.factory import BACKENDS, make_plant
from quadsmc_gym.task import REASONS, FlightTask
from quadsmc_gym.trajectories import Trajectory
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.lab import World, estimate_config, get_world
from quadsmc_gym.world.scenarios import Scenario, get_scenario
from quadsmc_gym.world.sensors import SensorModel

__all__ = ["PLANTS", "TUNING_WORLD", "BatchFlight", "fly_batch", "make_tuning_plant",
           "make_tuning_sensors", "slot_seeds"]

PLANTS = BACKENDS
TUNING_WORLD = "ideal"
"""The world of the tuning objectives, ``quadsmc tune`` and ``quadsmc sweep`` unless told
otherwise (module docstring); the envs and the paper's runs fly
:data:`~quadsmc_gym.world.lab.DEFAULT_WORLD`."""


def slot_seeds(seed: int, slots: int, reps: int) -> tuple[list[int], list[int]]:
    """Per-vehicle seeds (wind, sensors) of N = reps x slots vehicles: vehicle ``p slots + j``
    gets slot j's seeds, so every gain set meets the same noise (common random numbers).

    The slot seeds are ``SeedSequence(seed)``'s two children (wind, sensors), each expanded to
    ``slots`` 64-bit integers; the plants and the sensor model take a sequence of N per-vehicle
    seeds (:func:`quadsmc_gym.random_streams.seed_keys`: vehicle i's stream from seed i alone).
    """
    ss_wind, ss_sensors = np.random.SeedSequence(int(seed)).spawn(2)
    wind = [int(k) for k in ss_wind.generate_state(slots, np.uint64)]
    sens = [int(k) for k in ss_sensors.generate_state(slots, np.uint64)]
    return wind * reps, sens * reps


def make_tuning_plant(plant: str, n: int, scenario: Scenario, vehicle: VehicleParams,
                      physics_dt: float | None = None, drag: str = "paper",
                      world: str | World = TUNING_WORLD) -> Any:
    """The batched plant of the tuning objectives for n vehicles in ``world``
    (:func:`quadsmc_gym.plant.factory.make_plant`, no ground effect: the step tests fly at 1 m).

    ``analytic``: the paper's K1 drag (``drag="paper"``, its "purely mathematical model") or
    drag on airspeed (``"airspeed"``), and the quasi-static payload; ``mujoco``: the MJCF scene
    (swinging payload, drag on airspeed; ``drag`` is ignored).
    """
    if plant == "analytic":
        return make_plant(plant, n, scenario, vehicle, physics_dt=physics_dt,
                          ground_effect=False, drag=drag, payload_model="quasistatic",
                          world=world)
    return make_plant(plant, n, scenario, vehicle, physics_dt=physics_dt, ground_effect=False,
                      world=world)


def make_tuning_sensors(scenario: Scenario, vehicle: VehicleParams,
                        world: str | World = TUNING_WORLD) -> SensorModel:
    """A fresh sensor model of the tuning flights: the scenario's sensors with ``world``'s
    estimate errors (:func:`~quadsmc_gym.world.lab.estimate_config`); reset it before use."""
    return SensorModel(estimate_config(world, scenario.sensors, vehicle))


@dataclass
class BatchFlight:
    """Time series of a batch flight (N = P x J vehicles, T = ticks + 1 samples).

    Attributes:
        t: sample times, s, (T,).
        pos: truth CM position, NED m, (P, J, T, 3); euler: truth ZYX Euler, rad, (P, J, T, 3).
        ref_pos: reference position, (J, T, 3); ref_yaw: reference yaw, rad, (J, T).
        crashed: (P, J) bool; crash_time: (P, J) s (inf if none).
        cmd: commanded motor factors in [0, 1], (P, J, T, 4) (sample 0: zeros, before the first
            command).
        ticks_flown: control ticks actually simulated (fewer than planned when every vehicle
            crashed early: the remaining samples hold the last value).
        crash_code: (P, J) int, each vehicle's termination as an index into
            :data:`quadsmc_gym.task.REASONS` (0: none; ``"unstable"``: the simulation diverged);
            :attr:`crash_reasons` names them.
    """

    t: np.ndarray
    pos: np.ndarray
    euler: np.ndarray
    ref_pos: np.ndarray
    ref_yaw: np.ndarray
    crashed: np.ndarray
    crash_time: np.ndarray
    cmd: np.ndarray
    ticks_flown: int
    crash_code: np.ndarray | None = None

    @property
    def crash_reasons(self) -> np.ndarray:
        """(P, J) object array of the termination reasons ('' where none; all '' if the
        flight did not record codes)."""
        codes = (np.zeros(self.crashed.shape, np.int64) if self.crash_code is None
                 else self.crash_code)
        return np.array(REASONS, dtype=object)[codes]

    def chatter_us(self, vehicle: VehicleParams = S500,
                   window: tuple[float, float] | None = None) -> np.ndarray:
        """PWM chatter (P, J), us (:func:`quadsmc_gym.metrics.pwm_chatter` of the commanded PWM),
        from the first command on (sample 0 precedes it), within ``window`` (t0, t1) s if
        given. A vehicle with a non-finite command counts 0 (it crashed; its cost says so).

        One batched call: its sums run along time for each row, so a row's value does not depend
        on the batch it flew in (tested, as the objective's ITAE).
        """
        sel = np.arange(self.t.size) >= 1
        if window is not None:
            sel &= time_mask(self.t, *window)
        cmd = np.ascontiguousarray(self.cmd[:, :, sel])
        out = pwm_chatter(to_pwm(cmd, vehicle), float(self.t[1] - self.t[0]))
        return np.where(np.isfinite(cmd).all(axis=(-2, -1)), out, 0.0)


def _reference_rows(trajs: Sequence[Trajectory], t: np.ndarray) -> np.ndarray:
    """Reference rows (T, J, 12) (:data:`~quadsmc_gym.trajectories.REF_COLUMNS`) of every slot's
    trajectory at times t (T,)."""
    out = np.empty((t.size, len(trajs), 12))
    cache: dict[int, np.ndarray] = {}
    for j, tr in enumerate(trajs):
        rows = cache.get(id(tr))
        if rows is None:
            s = tr.sample(t)
            rows = cache[id(tr)] = np.concatenate(
                [s.pos, s.vel, s.acc, s.yaw[:, None], s.yaw_rate[:, None], s.yaw_acc[:, None]],
                axis=1)
        out[:, j] = rows
    return out


def fly_batch(gains: SMCGains | PIDGains, trajectories: Sequence[Trajectory], *,
              controller: str = "smc", plant: str = "analytic",
              scenario: str | Scenario = "nominal", vehicle: VehicleParams = S500,
              seed: int = 0, duration: float | None = None,
              controller_kwargs: dict[str, Any] | None = None,
              physics_dt: float | None = None, start_hover: bool = True,
              drag: str = "paper", world: str | World = TUNING_WORLD) -> BatchFlight:
    """Fly P gain sets (a batched set; a single set is P = 1) in J slots.

    Args:
        gains: the gain sets; row p flies every slot.
        trajectories: J trajectories, one per slot (the same object may appear in several slots,
            e.g. one per noise realisation).
        controller: ``"smc"`` or ``"pid"``; plant: ``"analytic"`` or ``"mujoco"``.
        scenario: payload, wind and sensors (:mod:`quadsmc_gym.world.scenarios`).
        seed: seed of the wind and sensor noise; slot j's noise is the j-th row of a block of J,
            the same for every gain set (module docstring).
        duration: flight time, s; default the longest trajectory.
        controller_kwargs: extra controller arguments (e.g. ``mixer="simple"``).
        physics_dt: the plant's substep, s (None: its default).
        drag: the analytic plant's drag model (:func:`make_tuning_plant`).
        world: ``"ideal"`` (:data:`TUNING_WORLD`), ``"lab"`` or a
            :class:`~quadsmc_gym.world.lab.World`: the plant and the estimate's errors.
        start_hover: start at the reference's first point with the motors at hover throttle
            (True: the step tests and airborne validation flights), else at rest on the floor.

    Returns:
        A :class:`BatchFlight`. A vehicle that crashes (the one crash rule of
        :mod:`quadsmc_gym.task`, as in the envs: a lost simulation -- non-finite state or a CM
        beyond the chamber -- tilt past 60 deg, within 0.30 m of a wall or the ceiling, back on
        the floor while it should fly; :attr:`BatchFlight.crash_code`) gets motors 0
        from then on; the flight stops early once every vehicle has crashed
        (:func:`quadsmc_gym.closed_loop.fly`).
    """
    sc = get_scenario(scenario)
    w = get_world(world)
    trajs = list(trajectories)
    j_slots = len(trajs)
    if j_slots == 0:
        raise ValueError("fly_batch needs at least one trajectory")
    p = 1 if gains.batch_size is None else gains.batch_size
    n = p * j_slots
    hz = vehicle.control_hz
    dur = max(tr.duration for tr in trajs) if duration is None else float(duration)
    ticks = math.ceil(dur * hz - 1e-9)
    t = np.arange(ticks + 1) / hz
    slot_rows = _reference_rows(trajs, t)                # (T, J, 12)
    slot = np.tile(np.arange(j_slots), p)
    rows = slot_rows[:, slot]                            # (T, N, 12)

    ctrl = make_controller(controller, gains.take(np.repeat(np.arange(p), j_slots)),
                           **(controller_kwargs or {}))
    ctrl.reset(n)
    pl = make_tuning_plant(plant, n, sc, vehicle, physics_dt, drag, w)
    sensors = make_tuning_sensors(sc, vehicle, w)
    plant_seeds, sensor_seeds = slot_seeds(seed, j_slots, p)
    if start_hover:
        euler0 = np.zeros((n, 3))
        euler0[:, 2] = rows[0, :, 9]
        state = pl.reset(seed=plant_seeds, pos=rows[0, :, 0:3], euler=euler0,
                         motors=np.full((n, 4), vehicle.hover_throttle))
    else:
        state = pl.reset(seed=plant_seeds)
    sensors.reset(n, sensor_seeds)
    rec = fly(pl, sensors, ctrl, rows, FlightTask(vehicle), state, ticks=ticks, dt=1.0 / hz,
              stop="all")
    shape = (p, j_slots)
    crash_time = np.where(rec.terminated, rec.end_tick / hz, np.inf)

    def by_set(a: np.ndarray) -> np.ndarray:  # (T, N, w) -> (P, J, T, w)
        return a.transpose(1, 0, 2).reshape(*shape, ticks + 1, a.shape[-1])

    return BatchFlight(
        t=t, pos=by_set(rec.truth["pos"]), euler=by_set(rec.truth["euler"]),
        ref_pos=slot_rows[:, :, 0:3].transpose(1, 0, 2), ref_yaw=slot_rows[:, :, 9].T,
        crashed=rec.terminated.reshape(shape), crash_time=crash_time.reshape(shape),
        cmd=by_set(rec.cmd), ticks_flown=rec.ticks,
        crash_code=np.asarray(rec.code, dtype=np.int64).reshape(shape))
