"""The S500 flight task as a Gymnasium environment (one vehicle).

See :class:`S500FlightEnv` for the documentation tables (action and observation spaces, reward,
starting state, episode end, arguments, version history).

The per-tick pieces the single env and the native vector env (:mod:`quadsmc_gym.envs.vector`)
share live here: :func:`commands_from_actions` (the action check), :class:`ReferenceTable` (the
reference at every control tick, tabulated once instead of a trajectory evaluation per tick) and
:class:`FlightBook` (crash test, reward terms and observation arrays; compiled in
:mod:`quadsmc_gym.kernels.mujoco`, with :func:`crash_reasons`, :func:`reward_terms` and the numpy
clip as the reference, ``QUADSMC_KERNELS=numpy``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from quadsmc_gym.contracts import Observation, Reference, State
from quadsmc_gym.control.base import trusted_observation
from quadsmc_gym.frames import wrap_angle
from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.kernels import mujoco as km
from quadsmc_gym.plant.base import MOTOR_CLIP_TOLERANCE
from quadsmc_gym.trajectories import TRAJECTORY_NAMES, Trajectory, make_trajectory
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.chamber import CHAMBER
from quadsmc_gym.world.randomization import DomainRandomization
from quadsmc_gym.world.scenarios import Scenario, get_scenario
from quadsmc_gym.world.sensors import SensorConfig, SensorModel

__all__ = ["BACKENDS", "REASONS", "FlightBook", "FlightSetup", "ReferenceTable", "RewardWeights",
           "S500FlightEnv", "commands_from_actions", "flight_setup", "make_plant",
           "observation_from_dict", "start_pose"]

BACKENDS = ("mujoco", "analytic")
ACTION_TYPES = ("motors", "pwm")
STATE_KEYS = ("pos", "vel", "euler", "rates")
REF_KEYS = ("pos", "vel", "acc", "yaw", "yaw_rate", "yaw_acc")
TERMS = ("position", "attitude", "effort", "crash")
REASONS = ("", "floor", "wall", "tilt", "nan", "invalid_action")
"""Termination reasons by code (0-4 as :func:`crash_reasons`, 5 an invalid action)."""
_REASON_OBJ = np.array(REASONS, dtype=object)
_REF_BLOCK_TICKS = 256  # single env: reference rows evaluated 256 ticks (1 s) at a time
_F64 = np.dtype(np.float64)
_EST_BLOCK = (4, 1, 3)  # the sensor kernel's estimate block of one vehicle
_MOT_SHAPE = (1, 4)
_ACT_SHAPE = (4,)
_WIND_SHAPE = (1, 3)
_TRUTH_BLOCK = (6, 1, 3)  # the MuJoCo plant kernel's truth block of one vehicle

_FLOOR_MARGIN = 0.02  # m: "back on the floor" is the CM within this of its landed height
_AIRBORNE_REF = 0.3  # m: ... while the reference is above this altitude

# Observation bounds (finite, so that agents can normalise): far outside anything a flight in
# the 2.15 x 2.20 x 2.30 m chamber reaches; observations are clipped into them.
STATE_HIGH = np.array([5.0] * 3 + [30.0] * 3 + [np.pi] * 3 + [100.0] * 3)
REF_HIGH = np.array([5.0] * 3 + [10.0] * 3 + [50.0] * 3 + [4 * np.pi, 20.0, 200.0])


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (per control tick; see :class:`S500FlightEnv`).

    Attributes:
        position: per metre of position error (truth vs reference).
        attitude: per radian of attitude error (roll, pitch vs level; yaw vs reference).
        effort: per unit of sum over motors of (v - hover throttle)^2.
        crash: one-off penalty on the tick the episode terminates.
    """

    position: float = 1.0
    attitude: float = 0.1
    effort: float = 0.01
    crash: float = 100.0

    def __post_init__(self) -> None:
        for k in ("position", "attitude", "effort", "crash"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"RewardWeights.{k} = {v!r} must be finite and >= 0")


def make_plant(backend: str, n: int, scenario: Scenario, vehicle: VehicleParams,
               physics_dt: float, ground_effect: bool) -> Any:
    """The plant of ``backend`` for ``n`` vehicles in ``scenario`` (its payload and a fresh wind
    field)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    kw = dict(n=n, payload=scenario.make_payload(vehicle), vehicle=vehicle,
              wind=scenario.make_wind(), ground_effect=ground_effect, physics_dt=physics_dt)
    if backend == "mujoco":
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant

        return MujocoPlant(**kw)
    from quadsmc_gym.plant.analytic import AnalyticPlant

    return AnalyticPlant(**kw, payload_model="pendulum" if kw["payload"] is not None
                         else "quasistatic")


def observation_from_dict(obs: dict[str, np.ndarray], t: float) -> Observation:
    """The :class:`~quadsmc_gym.control.base.Observation` a controller reads, from an env's
    observation dict (single env: arrays without the vehicle axis; vector env: with it)."""
    st = np.atleast_2d(np.asarray(obs["state"], dtype=float))
    rf = np.atleast_2d(np.asarray(obs["reference"], dtype=float))
    mo = np.atleast_2d(np.asarray(obs["motors"], dtype=float))
    state = State(t=t, pos=st[:, 0:3], vel=st[:, 3:6], euler=st[:, 6:9], rates=st[:, 9:12],
                  motors=mo)
    ref = Reference(t=t, pos=rf[:, 0:3], vel=rf[:, 3:6], acc=rf[:, 6:9], yaw=rf[:, 9],
                    yaw_rate=rf[:, 10], yaw_acc=rf[:, 11])
    return Observation(state=state, ref=ref, motors=mo)


def crash_reasons(truth: State, ref: Reference, vehicle: VehicleParams,
                  tilt_limit: float, wall_margin: float) -> np.ndarray:
    """Per-vehicle termination reason ('' if none), (N,) object array.

    * ``nan``: a non-finite truth state;
    * ``tilt``: |roll| or |pitch| beyond ``tilt_limit`` rad;
    * ``wall``: the CM within ``wall_margin`` m of a wall or the ceiling;
    * ``floor``: back on the floor (CM within 2 cm of its landed height) while the reference
      is above 0.3 m altitude, i.e. while it should be flying.
    """
    n = truth.n
    out = np.full(n, "", dtype=object)
    finite = truth.is_finite()
    pos = np.where(finite[:, None], truth.pos, 0.0)
    eul = np.where(finite[:, None], truth.euler, 0.0)
    altitude_ref = -ref.pos[:, 2]
    floor = ((pos[:, 2] > -(vehicle.cm_height_landed + _FLOOR_MARGIN))
             & (altitude_ref > _AIRBORNE_REF))
    d = CHAMBER.surface_distances(pos)  # walls N, S, E, W, floor, ceiling
    wall = np.delete(d, 4, axis=1).min(axis=1) < wall_margin
    tilt = (np.abs(eul[:, 0]) > tilt_limit) | (np.abs(eul[:, 1]) > tilt_limit)
    out[floor] = "floor"
    out[wall] = "wall"
    out[tilt] = "tilt"
    out[~finite] = "nan"
    return out


def reward_terms(truth: State, ref: Reference, motors: np.ndarray, crashed: np.ndarray,
                 w: RewardWeights, vehicle: VehicleParams) -> dict[str, np.ndarray]:
    """The named reward terms (N,) of one tick; their sum is the reward."""
    finite = truth.is_finite()
    pos = np.where(finite[:, None], truth.pos, ref.pos)
    eul = np.where(finite[:, None], truth.euler, 0.0)
    e_pos = np.linalg.norm(pos - ref.pos, axis=1)
    e_att = np.sqrt(eul[:, 0] ** 2 + eul[:, 1] ** 2 + wrap_angle(eul[:, 2] - ref.yaw) ** 2)
    u = np.nan_to_num(motors, nan=0.0)
    effort = np.sum((u - vehicle.hover_throttle) ** 2, axis=1)
    return {
        "position": -w.position * e_pos,
        "attitude": -w.attitude * e_att,
        "effort": -w.effort * effort,
        "crash": -w.crash * crashed.astype(float),
    }


@dataclass(frozen=True)
class FlightSetup:
    """Everything a flight env derives from its arguments (shared by :class:`S500FlightEnv` and
    the vector env, one per scenario).

    Attributes:
        task, axis, scenario, backend, render_mode, action_type: the validated arguments.
        control_hz: control rate, Hz; vehicle: the S500 at that rate.
        trajectory: the reference; max_steps: its length in control ticks.
        reward_weights, tilt_limit (rad), wall_margin (m), render_size (height, width).
        randomization: the per-episode draws or None; sensor_config: the estimate's model.
        physics_dt (s), ground_effect: plant options.
    """

    task: str
    axis: str | None
    scenario: Scenario
    backend: str
    render_mode: str | None
    action_type: str
    control_hz: float
    vehicle: VehicleParams
    trajectory: Trajectory
    reward_weights: RewardWeights
    tilt_limit: float
    wall_margin: float
    render_size: tuple[int, ...]
    randomization: DomainRandomization | None
    sensor_config: SensorConfig
    physics_dt: float
    ground_effect: bool
    max_steps: int

    def action_space(self) -> spaces.Box:
        """The single env's action space."""
        if self.action_type == "pwm":
            return spaces.Box(self.vehicle.pwm_min_us, self.vehicle.pwm_max_us, (4,), np.float64)
        return spaces.Box(0.0, 1.0, (4,), np.float64)

    @staticmethod
    def observation_space() -> spaces.Dict:
        """The single env's observation space."""
        return spaces.Dict({
            "state": spaces.Box(-STATE_HIGH, STATE_HIGH, dtype=np.float64),
            "reference": spaces.Box(-REF_HIGH, REF_HIGH, dtype=np.float64),
            "motors": spaces.Box(0.0, 1.0, (4,), np.float64),
        })


def flight_setup(task: str = "hover", scenario: str | Scenario = "nominal",
                 backend: str = "mujoco", render_mode: str | None = None,
                 domain_randomization: bool | DomainRandomization = False,
                 control_hz: float = 250.0, sensor: str | SensorConfig | dict | None = None,
                 action_type: str = "motors", axis: str | None = None,
                 trajectory_kwargs: dict | None = None,
                 reward_weights: RewardWeights | None = None, tilt_limit_deg: float = 60.0,
                 physics_dt: float = 0.002, ground_effect: bool = True,
                 render_size: tuple[int, int] = (480, 640),
                 render_modes: tuple[str, ...] = ("rgb_array", "human")) -> FlightSetup:
    """Validate a flight env's arguments (see :class:`S500FlightEnv`) and derive its setup;
    bad values raise ValueError naming the allowed ones."""
    if task not in TRAJECTORY_NAMES:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TRAJECTORY_NAMES)}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"unknown render_mode {render_mode!r}; allowed: None, "
                         f"{', '.join(render_modes)}")
    if action_type not in ACTION_TYPES:
        raise ValueError(f"unknown action_type {action_type!r}; allowed: "
                         f"{', '.join(ACTION_TYPES)}")
    if not (math.isfinite(control_hz) and control_hz > 0):
        raise ValueError(f"control_hz = {control_hz!r} must be finite and > 0")
    if not (math.isfinite(tilt_limit_deg) and 0 < tilt_limit_deg < 90):
        raise ValueError(f"tilt_limit_deg = {tilt_limit_deg!r} must be in (0, 90)")
    traj_kw = dict(trajectory_kwargs or {})
    if task == "step":
        traj_kw["axis"] = "x" if axis is None else axis
    elif axis is not None:
        raise ValueError(f"axis = {axis!r} is only for task='step' (got task={task!r})")
    scen = get_scenario(scenario)
    control_hz = float(control_hz)
    vehicle = S500.replace(control_hz=control_hz)
    trajectory = make_trajectory(task, vehicle=vehicle, **traj_kw)
    randomization: DomainRandomization | None
    if isinstance(domain_randomization, DomainRandomization):
        randomization = domain_randomization
    elif domain_randomization is True:
        randomization = scen.randomization or DomainRandomization()
    elif domain_randomization is False:
        randomization = scen.randomization
    else:
        raise ValueError(f"domain_randomization = {domain_randomization!r}; allowed: True, "
                         "False or a DomainRandomization")
    return FlightSetup(
        task=task, axis=traj_kw.get("axis"), scenario=scen, backend=backend,
        render_mode=render_mode, action_type=action_type, control_hz=control_hz,
        vehicle=vehicle, trajectory=trajectory,
        reward_weights=reward_weights or RewardWeights(),
        tilt_limit=math.radians(tilt_limit_deg), wall_margin=0.30,
        render_size=tuple(int(x) for x in render_size), randomization=randomization,
        sensor_config=_sensor_config(scen.sensors, sensor), physics_dt=physics_dt,
        ground_effect=ground_effect,
        max_steps=math.ceil(trajectory.duration * control_hz - 1e-9))


def start_pose(trajectory: Trajectory,
               vehicle: VehicleParams) -> tuple[Reference, np.ndarray, np.ndarray,
                                                np.ndarray | None]:
    """Where an episode starts: the reference at t = 0, the pose (pos (1, 3) NED m, euler
    (1, 3) rad: level at the reference yaw) and the initial motor factors ((1, 4), or None for
    0). A trajectory that starts airborne (take-off disabled) starts with the motors at the
    hover throttle, so that the vehicle does not drop while they spin up."""
    ref0 = trajectory(0.0)
    airborne = -ref0.pos[0, 2] > vehicle.cm_height_landed + 0.01
    motors = np.full((1, 4), vehicle.hover_throttle) if airborne else None
    euler = np.array([[0.0, 0.0, float(ref0.yaw[0])]])
    return ref0, ref0.pos, euler, motors


def commands_from_actions(a: np.ndarray, action_type: str, vehicle: VehicleParams,
                          kernels: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motor commands from float actions (N, 4) of an env's action space: ``(motors (N, 4)
    clipped to [0, 1], finite (N,), outside (N,))``; a row that is not finite or lies farther
    than the clipping tolerance outside the space is invalid (its motors are meaningless).
    ``kernels``: accept actions already in [0, 1] with one compiled test and return them as they
    are (no copy)."""
    if kernels and action_type == "motors" and km.motor_command_ok(a):
        ok = np.ones(a.shape[0], dtype=bool)
        return a, ok, ~ok
    if action_type == "pwm":
        a = (a - vehicle.pwm_min_us) / (vehicle.pwm_max_us - vehicle.pwm_min_us)
    tol = MOTOR_CLIP_TOLERANCE
    finite = np.isfinite(a).all(axis=1)
    with np.errstate(invalid="ignore"):
        outside = ((a < -tol) | (a > 1 + tol)).any(axis=1)
    return np.clip(a, 0.0, 1.0), finite, outside


class ReferenceTable:
    """A trajectory at the control ticks ``k`` (``t = k / control_hz``) as rows
    ``[pos (3), vel (3), acc (3), yaw, yaw_rate, yaw_acc]``: the numbers ``trajectory(t)`` gives
    (``Trajectory.sample`` runs the same arithmetic elementwise; tested bit for bit), without a
    trajectory evaluation per tick.

    ``block=None`` tabulates the whole flight once (``0 ... max_steps + 1``; later ticks hold the
    final point, as the trajectory does); an int keeps only ``block`` ticks from the last one
    :meth:`row` missed (a single env's sequential ticks, or a flight too long to tabulate:
    small memory), and :meth:`rows` then evaluates the distinct ticks asked for.
    """

    FULL_MAX_TICKS = 1 << 16
    """Longest flight tabulated whole (65536 ticks, 262 s at 250 Hz: 6.3 MB)."""

    def __init__(self, trajectory: Trajectory, control_hz: float, max_steps: int,
                 block: int | None = None) -> None:
        self.trajectory = trajectory
        self.control_hz = float(control_hz)
        self._last = int(max_steps) + 1  # every tick beyond is after the end: the final point
        if block is None and self._last >= self.FULL_MAX_TICKS:
            block = 4096
        self._block = block
        self._k0 = 0
        self._rows = self._sample(np.arange(0, self._last + 1 if block is None else block))

    def _sample(self, ticks: np.ndarray) -> np.ndarray:
        smp = self.trajectory.sample(ticks / self.control_hz)
        return np.concatenate([smp.pos, smp.vel, smp.acc, smp.yaw[:, None],
                               smp.yaw_rate[:, None], smp.yaw_acc[:, None]], axis=1)

    def row(self, k: int) -> np.ndarray:
        """The reference of tick ``k`` as a fresh (1, 12) array."""
        j = k - self._k0
        if self._block is None:
            j = min(j, self._last)
        elif not 0 <= j < self._block:
            self._k0 = k
            self._rows = self._sample(np.arange(k, k + self._block))
            j = 0
        return self._rows[j:j + 1].copy()

    def rows(self, ticks: np.ndarray) -> np.ndarray:
        """The references of ticks ``ticks`` (N,) int as a fresh (N, 12) array."""
        if self._block is None:
            return self._rows[np.minimum(ticks, self._last)]
        uniq, inv = np.unique(ticks, return_inverse=True)
        return self._sample(uniq)[inv]


def reference_from_rows(t: float, rows: np.ndarray) -> Reference:
    """The :class:`~quadsmc_gym.trajectories.Reference` of (N, 12) reference rows (views for one
    vehicle, contiguous copies for several)."""
    if rows.shape[0] == 1:
        if _REF_PLAIN:  # the frozen dataclass without its field-by-field object.__setattr__
            r = _new_object(Reference)
            r.__dict__.update(t=t, pos=rows[:, 0:3], vel=rows[:, 3:6], acc=rows[:, 6:9],
                              yaw=rows[:, 9], yaw_rate=rows[:, 10], yaw_acc=rows[:, 11])
            return r
        return Reference(t, rows[:, 0:3], rows[:, 3:6], rows[:, 6:9], rows[:, 9], rows[:, 10],
                         rows[:, 11])
    c = np.ascontiguousarray
    return Reference(t, c(rows[:, 0:3]), c(rows[:, 3:6]), c(rows[:, 6:9]), c(rows[:, 9]),
                     c(rows[:, 10]), c(rows[:, 11]))


_new_object = object.__new__
_REF_PLAIN = ("__post_init__" not in vars(Reference) and "__slots__" not in vars(Reference)
              and [f.name for f in dataclasses.fields(Reference)] == ["t", *REF_KEYS])


class FlightBook:
    """The per-tick bookkeeping of N flights of one :class:`FlightSetup`, shared by the single
    env and the vector env: the crash test and reward terms (:func:`crash_reasons`,
    :func:`reward_terms`) and the observation arrays (the estimate clipped to its bounds, NaN ->
    0; the reference clipped).

    The compiled versions (:mod:`quadsmc_gym.kernels.mujoco`, the same numbers) run unless
    ``QUADSMC_KERNELS=numpy`` was set when the env was built.
    """

    def __init__(self, setup: FlightSetup) -> None:
        self.setup = setup
        self.kernels = kernels_enabled()
        w, v = setup.reward_weights, setup.vehicle
        cfg = np.zeros(km.N_OUTCOME_CFG)
        cfg[km.O_W_POSITION] = w.position
        cfg[km.O_W_ATTITUDE] = w.attitude
        cfg[km.O_W_EFFORT] = w.effort
        cfg[km.O_W_CRASH] = w.crash
        cfg[km.O_HOVER] = v.hover_throttle
        cfg[km.O_FLOOR_Z] = -(v.cm_height_landed + _FLOOR_MARGIN)
        cfg[km.O_TILT] = setup.tilt_limit
        cfg[km.O_WALL_MARGIN] = setup.wall_margin
        cfg[km.O_HALF_X], cfg[km.O_HALF_Y] = (float(h) for h in CHAMBER.half_extents)
        cfg[km.O_HEIGHT] = CHAMBER.height
        cfg[km.O_AIRBORNE_REF] = _AIRBORNE_REF
        self._cfg = cfg
        self._high = np.stack([STATE_HIGH, REF_HIGH])

    def outcome(self, truth: State, rows: np.ndarray, motors: np.ndarray) -> np.ndarray:
        """Reason codes and reward terms (5, N): row 0 the index into :data:`REASONS` (as float),
        rows 1-4 the terms of :data:`TERMS`. ``rows``: the reference rows (N, 12); ``motors``:
        the commanded motors (N, 4)."""
        n = truth.n
        out = np.empty((5, n))
        if self.kernels:
            km.flight_outcome(truth.pos, truth.vel, truth.euler, truth.rates, truth.motors, rows,
                              motors, self._cfg, out)
            return out
        s = self.setup
        ref = reference_from_rows(0.0, rows)
        reasons = crash_reasons(truth, ref, s.vehicle, s.tilt_limit, s.wall_margin)
        for code, name in enumerate(REASONS[1:5], start=1):
            out[0, reasons == name] = code
        out[0, reasons == ""] = 0
        terms = reward_terms(truth, ref, motors, reasons != "", s.reward_weights, s.vehicle)
        for j, k in enumerate(TERMS):
            out[1 + j] = terms[k]
        return out

    def observation(self, pos: np.ndarray, vel: np.ndarray, euler: np.ndarray,
                    rates: np.ndarray, motors: np.ndarray, rows: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observation's ``state`` (N, 12), ``reference`` (N, 12) and ``motors`` (N, 4), fresh
        arrays, from the estimate's arrays and the reference rows."""
        n = pos.shape[0]
        if self.kernels:
            state, ref, mot = np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 4))
            km.flight_observation(pos, vel, euler, rates, motors, rows, self._high, state, ref,
                                  mot)
            return state, ref, mot
        state = np.clip(np.nan_to_num(np.concatenate([pos, vel, euler, rates], axis=1),
                                      nan=0.0), -STATE_HIGH, STATE_HIGH)
        return (state, np.clip(rows, -REF_HIGH, REF_HIGH),
                np.clip(np.nan_to_num(motors, nan=0.0), 0.0, 1.0))


class S500FlightEnv(gym.Env):
    r"""Fly the paper's S500 along one of its trajectories, in one of its scenarios.

    The "policy" gives the four motor commands every 250 Hz control tick; the paper's SMC + DOB
    (:class:`quadsmc_gym.control.SMCController`), the PX4-style PID or an RL agent can fly it
    (:func:`quadsmc_gym.rollout`). Every flight takes off from the floor to 1 m at 0.1 m/s, flies
    the manoeuvre and lands at 0.1 m/s (:mod:`quadsmc_gym.trajectories`).

    ## Action space

    ``Box(0, 1, (4,), float64)``: normalised motor commands v_i (thrust ``Tmax v_i``, anti-torque
    ``Qmax v_i``), PX4 quad-x order. With ``action_type="pwm"``: ``Box(1000, 2000, (4,))``
    microseconds, mapped linearly to [0, 1].

    | index | motor | position (body FRD) | spin (seen from above) |
    |---|---|---|---|
    | 0 | 1 | front-right | CCW |
    | 1 | 2 | rear-left | CCW |
    | 2 | 3 | front-left | CW |
    | 3 | 4 | rear-right | CW |

    Commands within 0.05 of [0, 1] are clipped; a NaN/inf command or one farther outside ends
    the episode (``terminated``, ``info["termination"] = "invalid_action"``) without stepping.

    ## Observation space

    ``Dict`` of three ``Box`` (float64), clipped to finite bounds far outside any flight in the
    chamber (position 5 m, velocity 30 m/s, angle pi, rate 100 rad/s; see ``STATE_HIGH``,
    ``REF_HIGH``):

    | key | index | meaning | frame | unit |
    |---|---|---|---|---|
    | state (estimate) | 0-2 | position x, y, z | world NED | m |
    | | 3-5 | velocity | world NED | m/s |
    | | 6-8 | roll, pitch, yaw (ZYX) | | rad |
    | | 9-11 | body rates p, q, r | body FRD | rad/s |
    | reference | 0-2 | position | world NED | m |
    | | 3-5 | velocity | world NED | m/s |
    | | 6-8 | acceleration | world NED | m/s^2 |
    | | 9, 10, 11 | yaw, yaw rate, yaw acceleration | | rad, rad/s, rad/s^2 |
    | motors | 0-3 | measured motor factors (what the ESCs apply) | PX4 order | [0, 1] |

    The state is the *estimate* of the scenario's sensor model (VIO + IMU noise, 30 Hz
    low-pass, latency); the truth is in ``info["truth"]``. :class:`FlatObservation` flattens the
    dict to a vector of 28 for agents that want one.

    ## Rewards

    Per tick, the sum of the named terms (each in ``info["reward_terms"]``), weights
    :class:`RewardWeights`: ``position = -1.0 |p - p_ref|`` (m), ``attitude = -0.1 |(roll,
    pitch, yaw - yaw_ref)|`` (rad), ``effort = -0.01 sum_i (v_i - v_hover)^2``, ``crash = -100``
    on the terminating tick.

    ## Starting state

    At rest on the landing gear at the floor centre, ``(0, 0, -0.12)`` NED, level, yaw 0, motors
    0 (the trajectory's start). A trajectory built with ``takeoff=False`` starts at rest in the
    air at its first point with the motors at the hover throttle. With ``domain_randomization``
    the vehicle parameters and noise levels are drawn per episode from
    :class:`~quadsmc_gym.world.randomization.DomainRandomization`.

    ## Episode end

    Termination on a crash: non-finite state, |roll| or |pitch| > ``tilt_limit_deg``, the CM
    within 0.30 m of a wall or the ceiling, back on the floor while it should fly, or an invalid
    action (``info["termination"]`` names it). Truncation at the end of the trajectory (the
    registered ``max_episode_steps``, and the env itself at ``t >= duration``).

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | task | ``"hover"`` | ``hover``, ``rectangle``, ``figure8`` or ``step`` |
    | axis | ``None`` | step axis ``x``, ``y``, ``z``, ``yaw`` (``task="step"`` only) |
    | scenario | ``"nominal"`` | a registered name or a ``Scenario`` (below) |
    | backend | ``"mujoco"`` | ``mujoco`` (MJCF scene, swinging payload) or ``analytic`` (eq. 1) |
    | render_mode | ``None`` | ``rgb_array`` or ``human`` |
    | domain_randomization | ``False`` | True, or a ``DomainRandomization`` |
    | control_hz | 250 | control rate, Hz |
    | sensor | ``None`` | ``"ideal"``, a ``SensorConfig`` or a dict of its fields |
    | action_type | ``"motors"`` | ``motors`` ([0, 1]) or ``pwm`` (us) |
    | trajectory_kwargs | ``None`` | extra arguments of the trajectory builder |
    | reward_weights | ``None`` | a :class:`RewardWeights` |
    | tilt_limit_deg | 60 | crash tilt, deg |
    | physics_dt | 0.002 | physics substep, s |
    | ground_effect | True | thrust gain near the floor |
    | render_size | (480, 640) | frame height, width in pixels |

    Scenarios (:mod:`quadsmc_gym.world.scenarios`): ``nominal``, ``weight_cm``,
    ``weight_offset``, ``wind``, ``wind_weight`` and any registered with ``register_scenario``.

    ## Version history

    * v0: initial release.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 50}

    def __init__(self, task: str = "hover", scenario: str | Scenario = "nominal",
                 backend: str = "mujoco", render_mode: str | None = None,
                 domain_randomization: bool | DomainRandomization = False,
                 control_hz: float = 250.0, sensor: str | SensorConfig | dict | None = None,
                 action_type: str = "motors", axis: str | None = None,
                 trajectory_kwargs: dict | None = None,
                 reward_weights: RewardWeights | None = None, tilt_limit_deg: float = 60.0,
                 physics_dt: float = 0.002, ground_effect: bool = True,
                 render_size: tuple[int, int] = (480, 640), **unknown: Any) -> None:
        super().__init__()
        if unknown:
            import inspect

            allowed = [p for p in inspect.signature(S500FlightEnv.__init__).parameters
                       if p not in ("self", "unknown")]
            raise ValueError(f"unknown argument(s) {sorted(unknown)}; allowed: "
                             f"{', '.join(allowed)}")
        setup = flight_setup(task=task, scenario=scenario, backend=backend,
                             render_mode=render_mode,
                             domain_randomization=domain_randomization, control_hz=control_hz,
                             sensor=sensor, action_type=action_type, axis=axis,
                             trajectory_kwargs=trajectory_kwargs, reward_weights=reward_weights,
                             tilt_limit_deg=tilt_limit_deg, physics_dt=physics_dt,
                             ground_effect=ground_effect, render_size=render_size,
                             render_modes=tuple(self.metadata["render_modes"]))
        self.setup = setup
        self.task = setup.task
        self.axis = setup.axis
        self.scenario = setup.scenario
        self.backend = setup.backend
        self.render_mode = setup.render_mode
        self.action_type = setup.action_type
        self.control_hz = setup.control_hz
        self.vehicle = setup.vehicle
        self.trajectory: Trajectory = setup.trajectory
        self.reward_weights = setup.reward_weights
        self.tilt_limit = setup.tilt_limit
        self.wall_margin = setup.wall_margin
        self.render_size = setup.render_size
        self.randomization: DomainRandomization | None = setup.randomization
        self.sensor_config = setup.sensor_config
        self._init_kwargs = dict(task=task, scenario=scenario, backend=backend,
                                 render_mode=render_mode,
                                 domain_randomization=domain_randomization,
                                 control_hz=control_hz, sensor=sensor, action_type=action_type,
                                 axis=axis, trajectory_kwargs=trajectory_kwargs,
                                 reward_weights=reward_weights, tilt_limit_deg=tilt_limit_deg,
                                 physics_dt=physics_dt, ground_effect=ground_effect,
                                 render_size=render_size)
        self.plant = make_plant(backend, 1, self.scenario, self.vehicle, physics_dt,
                                ground_effect)
        self.sensors = SensorModel(self.sensor_config)
        self.max_steps = setup.max_steps
        self.action_space = setup.action_space()
        self.observation_space = setup.observation_space()
        self._renderer: Any = None
        self._steps = 0
        self._truth: State | None = None
        self._estimate: State | None = None
        self._ref: Reference | None = None
        self._book = FlightBook(setup)
        self._fast_actions = self._book.kernels and self.action_type == "motors"
        self._trust_obs = False  # set at reset: the sensors' path is chosen there
        self._refs = ReferenceTable(self.trajectory, self.control_hz, self.max_steps,
                                    block=_REF_BLOCK_TICKS)
        self._ref_rows = self._refs.row(0)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        seeds = self.np_random.integers(0, 2**63 - 1, size=3)
        if self.randomization is not None:
            draw = self.randomization.sample(1, int(seeds[2]), base=self.vehicle)
            self.plant.set_vehicles(draw.vehicles)
            noise_scale = draw.noise_scale
        else:
            noise_scale = None
        ref0, pos0, euler0, motors0 = start_pose(self.trajectory, self.vehicle)
        self._truth = self.plant.reset(seed=int(seeds[0]), pos=pos0, euler=euler0,
                                       motors=motors0)
        self.sensors.reset(1, int(seeds[1]), noise_scale=noise_scale)
        self._trust_obs = self._book.kernels and bool(getattr(self.sensors, "_kern", False))
        self._steps = 0
        self._estimate = self.sensors.measure(self._truth)
        self._ref = ref0
        self._ref_rows = self._reference_rows(0)
        info = self._info(np.zeros(4), {}, "")
        return self._obs(), info

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        if self._truth is None:
            raise RuntimeError("call reset() before step()")
        motors, problem = self._motors_from_action(action)
        if problem:
            terms = {k: 0.0 for k in ("position", "attitude", "effort")}
            terms["crash"] = -self.reward_weights.crash
            info = self._info(np.zeros(4), terms, "invalid_action")
            info["invalid_action"] = problem
            return self._obs(), float(sum(terms.values())), True, False, info
        cmd = motors[None, :]
        truth = self._truth = self.plant.step(cmd)
        self._steps += 1
        rows = self._ref_rows = self._reference_rows(self._steps)
        self._ref = None  # the Reference object is built when asked for (controller_observation)
        est = self._estimate = self.sensors.measure(truth)
        if self._trust_obs:
            rec = self._tick_record(truth, est, rows, cmd)
            if rec is not None:
                return self._step_record(rec, truth)
        code, *vals = self._book.outcome(truth, rows, cmd)[:, 0].tolist()
        terms = dict(zip(TERMS, vals, strict=True))
        reason = REASONS[int(code)]
        reward = float(sum(vals))
        terminated = reason != ""
        truncated = (not terminated) and self._steps >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return self._obs(), reward, terminated, truncated, self._info(motors, terms, reason)

    def _tick_record(self, truth: State, est: State, rows: np.ndarray,
                     cmd: np.ndarray) -> np.ndarray | None:
        """The compiled bookkeeping of a tick (:func:`~quadsmc_gym.kernels.mujoco.flight_tick_
        record`: outcome, observation and info arrays in one fresh (74,) row), or None where the
        plant's or the sensors' arrays are not the kernels' blocks (then :meth:`step` takes the
        general path: the same numbers)."""
        tb = truth.pos.base
        eb = est.pos.base
        if (type(tb) is not np.ndarray or type(eb) is not np.ndarray
                or tb.shape != _TRUTH_BLOCK or eb.shape != _EST_BLOCK
                or truth.vel.base is not tb or truth.rates.base is not tb
                or est.rates.base is not eb or tb.dtype is not _F64 or eb.dtype is not _F64
                or (truth.payload_pos is not None and truth.payload_vel.base is not tb)):
            return None  # (any strides: a non-contiguous array gets the kernel's 'A' version)
        tm, em = truth.motors, est.motors
        wind = self.plant.last_wind
        if not (type(tm) is np.ndarray and type(em) is np.ndarray and type(wind) is np.ndarray
                and tm.dtype is _F64 and em.dtype is _F64 and cmd.dtype is _F64
                and wind.dtype is _F64 and tm.shape == _MOT_SHAPE and em.shape == _MOT_SHAPE
                and wind.shape == _WIND_SHAPE):
            return None
        out = np.empty((1, km.TICK_COLS))
        km.flight_tick_record(tb, tm, eb, em, rows, cmd, wind, self._book._cfg,
                              self._book._high, out)
        return out[0]

    def _step_record(self, o: np.ndarray, truth: State) -> tuple[dict, float, bool, bool,
                                                                 dict]:
        """:meth:`step`'s return from the tick record ``o`` (the views are of one fresh array:
        nothing aliases the env's state)."""
        code, p, a, e, c = o[0:5].tolist()
        terms = {"position": p, "attitude": a, "effort": e, "crash": c}  # TERMS
        reason = REASONS[int(code)]
        terminated = reason != ""
        truncated = (not terminated) and self._steps >= self.max_steps
        if self.render_mode == "human":
            self.render()
        obs = {"state": o[5:17], "reference": o[17:29], "motors": o[29:33]}
        has_payload = truth.payload_pos is not None
        info: dict[str, Any] = {
            "t": self._steps / self.control_hz,
            "truth": {"pos": o[33:36], "vel": o[36:39], "euler": o[39:42], "rates": o[42:45]},
            "reference": {"pos": o[45:48], "vel": o[48:51], "acc": o[51:54], "yaw": o[54],
                          "yaw_rate": o[55], "yaw_acc": o[56]},
            "motors_commanded": o[57:61],
            "motors_applied": o[61:65],
            "wind": o[65:68],
            "payload_pos": o[68:71] if has_payload else None,
            "payload_vel": o[71:74] if has_payload else None,
            "reward_terms": terms,
            "termination": reason,
        }
        return obs, float(sum((p, a, e, c))), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make()")
            return None
        from quadsmc_gym.envs.render import SceneRenderer

        if self._renderer is None:
            self._renderer = SceneRenderer(self.plant, self.render_size,
                                           payload=self.scenario.payload)
        frame = self._renderer.render(self._truth, camera="chase")
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        """Pickle (and ``copy.deepcopy``) by constructor arguments: the copy is a fresh env
        with every kwarg of this one; call ``reset(seed=...)`` on it (the simulation state,
        renderer and RNG are not carried)."""
        return {"init_kwargs": self._init_kwargs}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["init_kwargs"])  # type: ignore[misc]

    # ------------------------------------------------------------------ helpers
    @property
    def dt_control(self) -> float:
        """Control tick, s."""
        return 1.0 / self.control_hz

    @property
    def t(self) -> float:
        """Time since reset, s."""
        return self._steps / self.control_hz

    @property
    def controller_observation(self) -> Observation:
        """The current observation as a controller's :class:`Observation` (full precision)."""
        assert self._estimate is not None and self._truth is not None
        ref = self._ref
        est = self._estimate
        if ref is None:
            ref = self._ref = reference_from_rows(self._steps / self.control_hz, self._ref_rows)
        if self._trust_obs:
            # the sensor kernel's estimate: four (1, 3) views of one fresh (4, 1, 3) block and
            # a fresh (1, 4) motor array (checked here, cheaply); the reference views of the
            # fresh (1, 12) rows: a compiled controller needs no field checks
            blk = est.pos.base
            mot = est.motors
            if (blk is not None and blk is est.rates.base and blk.shape == _EST_BLOCK
                    and blk.dtype is _F64 and type(mot) is np.ndarray and mot.dtype is _F64
                    and mot.shape == _MOT_SHAPE and type(est.t) is float):
                return trusted_observation(est, ref, mot, est.t, self._ref_rows)
        return Observation(state=est, ref=ref, motors=est.motors)

    def _reference_rows(self, k: int) -> np.ndarray:
        """Reference rows (1, 12) of tick ``k`` (from the table of :attr:`trajectory`, rebuilt if
        the attribute was replaced)."""
        if self._refs.trajectory is not self.trajectory:
            self._refs = ReferenceTable(self.trajectory, self.control_hz, self.max_steps,
                                        block=_REF_BLOCK_TICKS)
        return self._refs.row(k)

    def _motors_from_action(self, action: Any) -> tuple[np.ndarray, str]:
        if (self._fast_actions and type(action) is np.ndarray and action.dtype is _F64
                and action.shape == _ACT_SHAPE and km.motor_command_ok(action[None, :])):
            return action, ""  # (np.asarray(action, float).reshape(-1): the same numbers)
        try:
            a = np.asarray(action, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return np.zeros(4), f"action {action!r} is not numeric"
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {np.shape(action)}")
        if self._fast_actions and km.motor_command_ok(a[None, :]):
            return a, ""
        motors, finite, outside = commands_from_actions(a[None, :], self.action_type,
                                                        self.vehicle, self._book.kernels)
        if not finite[0]:
            return np.zeros(4), f"non-finite action {np.asarray(action).tolist()}"
        if outside[0]:
            return np.zeros(4), (f"action {np.asarray(action).tolist()} outside the action "
                                 f"space (beyond the clipping tolerance {MOTOR_CLIP_TOLERANCE})")
        return motors[0], ""

    def _obs(self) -> dict[str, np.ndarray]:
        assert self._estimate is not None
        est = self._estimate
        state, ref, motors = self._book.observation(est.pos, est.vel, est.euler, est.rates,
                                                    est.motors, self._ref_rows)
        return {"state": state[0], "reference": ref[0], "motors": motors[0]}

    def _info(self, motors: np.ndarray, terms: dict[str, float], reason: str) -> dict[str, Any]:
        assert self._truth is not None
        tr = self._truth
        rows = self._ref_rows.copy()[0]
        info: dict[str, Any] = {
            "t": self.t,
            "truth": {"pos": tr.pos[0].copy(), "vel": tr.vel[0].copy(),
                      "euler": tr.euler[0].copy(), "rates": tr.rates[0].copy()},
            "reference": {"pos": rows[0:3], "vel": rows[3:6], "acc": rows[6:9], "yaw": rows[9],
                          "yaw_rate": rows[10], "yaw_acc": rows[11]},
            "motors_commanded": np.array(motors, dtype=float),
            "motors_applied": tr.motors[0].copy(),
            "wind": np.asarray(self.plant.last_wind)[0].copy(),
            "payload_pos": None if tr.payload_pos is None else tr.payload_pos[0].copy(),
            "payload_vel": None if tr.payload_vel is None else tr.payload_vel[0].copy(),
            "reward_terms": terms,
            "termination": reason,
        }
        return info


def _sensor_config(base: SensorConfig, sensor: str | SensorConfig | dict | None) -> SensorConfig:
    import dataclasses

    if sensor is None:
        return base
    if isinstance(sensor, SensorConfig):
        return sensor
    if sensor == "ideal":
        from quadsmc_gym.world.sensors import IDEAL

        return IDEAL
    if isinstance(sensor, dict):
        names = {f.name for f in dataclasses.fields(SensorConfig)}
        unknown = set(sensor) - names
        if unknown:
            raise ValueError(f"unknown sensor option(s) {sorted(unknown)}; allowed: "
                             f"{sorted(names)}")
        return dataclasses.replace(base, **sensor)
    raise ValueError(f"sensor = {sensor!r}; allowed: None, 'ideal', a SensorConfig or a dict of "
                     "SensorConfig fields")
