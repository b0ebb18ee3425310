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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsmc_gym.contracts import Observation, Reference
from quadsmc_gym.control import PIDController, PIDGains, SMCController, SMCGains
from quadsmc_gym.trajectories import Trajectory
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.scenarios import Scenario, get_scenario

__all__ = ["PLANTS", "BatchFlight", "fly_batch", "make_controller", "make_plant", "slot_seeds"]

PLANTS = ("analytic", "mujoco")
TILT_CRASH_RAD = math.radians(80.0)
"""|roll| or |pitch| beyond this is a crash (the vehicle is lost)."""
FAR_CRASH_M = 3.0
"""Farther than this from the trajectory's end point is a crash (diverged; the chamber is 2.2 m)."""
FLOOR_MARGIN_M = 0.02
"""Back within this of the landed CM height while flying is a crash."""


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


def make_plant(plant: str, n: int, scenario: Scenario, vehicle: VehicleParams,
               physics_dt: float | None = None, drag: str = "paper") -> Any:
    """The batched plant of the tuning objectives for n vehicles.

    ``analytic``: :class:`~quadsmc_gym.plant.analytic.AnalyticPlant` with the paper's K1 drag
    (``drag="paper"``, its "purely mathematical model") and the quasi-static payload;
    ``mujoco``: :class:`~quadsmc_gym.plant.mujoco_plant.MujocoPlant` (swinging payload, drag on
    airspeed). ``physics_dt`` None: the plant's default substep. ``drag`` (analytic only):
    ``"paper"`` (K1 on the ground velocity: the wind does not push the vehicle) or
    ``"airspeed"`` (drag on the air-relative velocity, as the MuJoCo plant).
    """
    kw: dict[str, Any] = dict(n=n, payload=scenario.make_payload(vehicle), vehicle=vehicle,
                              wind=scenario.make_wind())
    if physics_dt is not None:
        kw["physics_dt"] = float(physics_dt)
    if plant == "analytic":
        from quadsmc_gym.plant.analytic import AnalyticPlant

        return AnalyticPlant(**kw, drag=drag)
    if plant == "mujoco":
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant

        return MujocoPlant(**kw)
    raise ValueError(f"unknown plant {plant!r}; allowed: {', '.join(PLANTS)}")


def make_controller(controller: str, gains: SMCGains | PIDGains, **kwargs: Any) -> Any:
    """SMCController or PIDController driven by ``gains`` (a batch: one row per vehicle)."""
    if controller == "smc":
        return SMCController(gains=gains, **kwargs)
    if controller == "pid":
        return PIDController(gains=gains, **kwargs)
    raise ValueError(f"unknown controller {controller!r}; allowed: smc, pid")


@dataclass
class BatchFlight:
    """Time series of a batch flight (N = P x J vehicles, T = ticks + 1 samples).

    Attributes:
        t: sample times, s, (T,).
        pos: truth CM position, NED m, (P, J, T, 3); euler: truth ZYX Euler, rad, (P, J, T, 3).
        ref_pos: reference position, (J, T, 3); ref_yaw: reference yaw, rad, (J, T).
        crashed: (P, J) bool; crash_time: (P, J) s (inf if none).
        ticks_flown: control ticks actually simulated (fewer than planned when every vehicle
            crashed early: the remaining samples hold the last value).
    """

    t: np.ndarray
    pos: np.ndarray
    euler: np.ndarray
    ref_pos: np.ndarray
    ref_yaw: np.ndarray
    crashed: np.ndarray
    crash_time: np.ndarray
    ticks_flown: int


def _sample_reference(trajs: Sequence[Trajectory], t: np.ndarray) -> dict[str, np.ndarray]:
    """Reference arrays (T, J, ...) of every slot's trajectory at times t (T,)."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in
                                         ("pos", "vel", "acc", "yaw", "yaw_rate", "yaw_acc")}
    cache: dict[int, Any] = {}
    for tr in trajs:
        s = cache.get(id(tr))
        if s is None:
            s = cache[id(tr)] = tr.sample(t)
        for k in cols:
            cols[k].append(np.asarray(getattr(s, k), dtype=float))
    return {k: np.stack(v, axis=1) for k, v in cols.items()}


def fly_batch(gains: SMCGains | PIDGains, trajectories: Sequence[Trajectory], *,
              controller: str = "smc", plant: str = "analytic",
              scenario: str | Scenario = "nominal", vehicle: VehicleParams = S500,
              seed: int = 0, duration: float | None = None,
              controller_kwargs: dict[str, Any] | None = None,
              physics_dt: float | None = None, start_hover: bool = True,
              drag: str = "paper") -> BatchFlight:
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
        drag: the analytic plant's drag model (:func:`make_plant`).
        start_hover: start at the reference's first point with the motors at hover throttle
            (True: the step tests and airborne validation flights), else at rest on the floor.

    Returns:
        A :class:`BatchFlight`. A vehicle that crashes (non-finite state, tilt past 80 deg,
        more than 3 m from its trajectory's end point, back on the floor) gets motors 0 from
        then on; the flight stops early once every vehicle has crashed.
    """
    sc = get_scenario(scenario)
    trajs = list(trajectories)
    j_slots = len(trajs)
    if j_slots == 0:
        raise ValueError("fly_batch needs at least one trajectory")
    p = 1 if gains.batch_size is None else gains.batch_size
    if p * j_slots == 1:
        # A lone vehicle would make the controllers' (N, 4) @ (4, 4) products take BLAS's
        # matrix-vector path, which rounds differently from the matrix-matrix path of N >= 2
        # (1e-16, then amplified by the closed loop): fly it twice and keep one, so that a set
        # scores bit-identically alone and in a batch.
        two = fly_batch(gains.take([0, 0]), trajs, controller=controller, plant=plant,
                        scenario=scenario, vehicle=vehicle, seed=seed, duration=duration,
                        controller_kwargs=controller_kwargs, physics_dt=physics_dt,
                        start_hover=start_hover, drag=drag)
        return BatchFlight(t=two.t, pos=two.pos[:1], euler=two.euler[:1], ref_pos=two.ref_pos,
                           ref_yaw=two.ref_yaw, crashed=two.crashed[:1],
                           crash_time=two.crash_time[:1], ticks_flown=two.ticks_flown)
    n = p * j_slots
    hz = vehicle.control_hz
    dur = max(tr.duration for tr in trajs) if duration is None else float(duration)
    ticks = math.ceil(dur * hz - 1e-9)
    t = np.arange(ticks + 1) / hz
    ref = _sample_reference(trajs, t)
    slot = np.tile(np.arange(j_slots), p)

    ctrl = make_controller(controller, gains.take(np.repeat(np.arange(p), j_slots)),
                           **(controller_kwargs or {}))
    ctrl.reset(n)
    pl = make_plant(plant, n, sc, vehicle, physics_dt, drag)
    sensors = sc.make_sensors()
    pos0 = ref["pos"][0][slot]
    plant_seeds, sensor_seeds = slot_seeds(seed, j_slots, p)
    if start_hover:
        euler0 = np.zeros((n, 3))
        euler0[:, 2] = ref["yaw"][0][slot]
        state = pl.reset(seed=plant_seeds, pos=pos0, euler=euler0,
                         motors=np.full((n, 4), vehicle.hover_throttle))
    else:
        state = pl.reset(seed=plant_seeds)
    sensors.reset(n, sensor_seeds)

    pos = np.empty((ticks + 1, n, 3))
    eul = np.empty((ticks + 1, n, 3))
    crashed = np.zeros(n, dtype=bool)
    crash_time = np.full(n, np.inf)
    end_pos = np.stack([tr(dur).pos[0] for tr in trajs])[slot]
    floor_z = -(vehicle.cm_height_landed + FLOOR_MARGIN_M)
    airborne_ref = -ref["pos"][:, :, 2] > 0.3  # (T, J): the reference is flying

    def record(i: int, st: Any) -> None:
        pos[i] = st.pos
        eul[i] = st.euler
        fin = np.isfinite(st.pos).all(axis=1) & np.isfinite(st.euler).all(axis=1)
        tilt = np.maximum(np.abs(st.euler[:, 0]), np.abs(st.euler[:, 1]))
        far = np.linalg.norm(st.pos - end_pos, axis=1) > FAR_CRASH_M
        floor = (st.pos[:, 2] > floor_z) & airborne_ref[i][slot]
        bad = ~fin | (tilt > TILT_CRASH_RAD) | far | floor
        new = bad & ~crashed
        if new.any():
            crash_time[new] = t[i]
            crashed[new] = True

    record(0, state)
    flown = ticks
    for i in range(1, ticks + 1):
        k = i - 1
        r = Reference(t[k], ref["pos"][k][slot], ref["vel"][k][slot], ref["acc"][k][slot],
                      ref["yaw"][k][slot], ref["yaw_rate"][k][slot], ref["yaw_acc"][k][slot])
        est = sensors.measure(state)
        motors = ctrl.act(Observation(state=est, ref=r, motors=est.motors))
        if crashed.any():
            motors = np.where(crashed[:, None], 0.0, motors)
        state = pl.step(motors)
        record(i, state)
        if crashed.all():
            pos[i + 1:] = pos[i]
            eul[i + 1:] = eul[i]
            flown = i
            break
    shape = (p, j_slots)
    return BatchFlight(
        t=t,
        pos=pos.transpose(1, 0, 2).reshape(*shape, ticks + 1, 3),
        euler=eul.transpose(1, 0, 2).reshape(*shape, ticks + 1, 3),
        ref_pos=ref["pos"].transpose(1, 0, 2), ref_yaw=ref["yaw"].T,
        crashed=crashed.reshape(shape), crash_time=crash_time.reshape(shape),
        ticks_flown=flown)
