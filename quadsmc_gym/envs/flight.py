"""The S500 flight task as a Gymnasium environment (one vehicle).

See :class:`S500FlightEnv` for the documentation tables (action and observation spaces, reward,
starting state, episode end, arguments, version history).

The env composes, and the native vector env (:mod:`quadsmc_gym.envs.vector`) shares with it:
:class:`FlightSetup` (the validated arguments), the plant of :func:`quadsmc_gym.plant.factory.
make_plant` in the setup's world (:mod:`quadsmc_gym.world.lab`), the scenario's sensor model with
that world's estimate errors, the reference table
(:class:`~quadsmc_gym.trajectories.ReferenceTable`) and the task
(:class:`~quadsmc_gym.task.FlightTask`: crash rule, reward terms, observation bounds).
:func:`quadsmc_gym.rollout` flies the same components with the closed-loop driver
(:mod:`quadsmc_gym.closed_loop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from quadsmc_gym._threads import SingleThreaded
from quadsmc_gym.closed_loop import ENV_RECORD, ENV_SLICES, env_step_program, plant_phases
from quadsmc_gym.contracts import (
    Observation,
    Reference,
    State,
    deferred_observation,
    state_from_arrays,
)
from quadsmc_gym.control.base import LiveInputs
from quadsmc_gym.jit import bundle
from quadsmc_gym.plant.base import MOTOR_CLIP_TOLERANCE
from quadsmc_gym.plant.factory import BACKENDS, make_plant
from quadsmc_gym.plant.motors import motor_command_ok
from quadsmc_gym.task import (
    REASONS,
    REF_HIGH,
    STATE_HIGH,
    TERMS,
    TILT_LIMIT_DEG,
    UNSTABLE_WARNING,
    WALL_MARGIN_M,
    FlightTask,
    RewardWeights,
)
from quadsmc_gym.trajectories import (
    TRAJECTORY_NAMES,
    ReferenceTable,
    Trajectory,
    make_trajectory,
    reference_from_rows,
)
from quadsmc_gym.validation import (
    ArgumentTypeError,
    bool_flag,
    check_options,
    choice,
    finite_float,
    finite_vector,
    positive_int,
)
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.chamber import CHAMBER
from quadsmc_gym.world.lab import DEFAULT_WORLD, World, estimate_config, get_world
from quadsmc_gym.world.randomization import DomainRandomization, RandomDraw
from quadsmc_gym.world.scenarios import Scenario, get_scenario
from quadsmc_gym.world.sensors import SensorConfig, SensorModel

__all__ = ["ACTION_TYPES", "BACKENDS", "CONTROL_HZ_RANGE", "RESET_OPTIONS", "FlightSetup",
           "S500FlightEnv", "action_array", "check_start_positions", "commands_from_actions",
           "default_physics_dt", "flight_setup", "observation_from_dict", "start_pose"]

ACTION_TYPES = ("motors", "pwm")
CONTROL_HZ_RANGE = (10.0, 8000.0)
"""Allowed control rates, Hz: below 10 Hz no multirotor flies (the motors alone respond in
30 ms); 8 kHz is the fastest flight-controller loop in use (Betaflight's gyro loop)."""
_PHYSICS_DT = 0.002  # the default physics step, s, where it divides the control tick
_MIN_PHYSICS_DT = 1e-5  # s: 100 kHz physics; a shorter step only makes a tick take minutes
_RENDER_PIXELS = (16, 8192)  # frame side, pixels: MuJoCo's smallest useful, an 8K frame
_INVALID = REASONS.index("invalid_action")
_F64 = np.dtype(np.float64)
_SINGLE_SHAPES = ((4,), (1, 4))  # the single env's action, or a controller's row


@dataclass(frozen=True)
class FlightSetup:
    """Everything a flight env derives from its arguments (shared by :class:`S500FlightEnv` and
    the vector env, one per scenario).

    Attributes:
        task, axis, scenario, backend, render_mode, action_type: the validated arguments.
        control_hz: control rate, Hz; vehicle: the S500 at that rate.
        trajectory: the reference; max_steps: its length in control ticks.
        reward_weights: the reward terms' weights; tilt_limit: crash tilt, rad.
        wall_margin: crash distance to a wall, m; render_size: (height, width), pixels.
        randomization: the per-episode draws or None; sensor_config: the estimate's model
            (the scenario's sensors with the world's estimate errors, then the ``sensor``
            argument).
        physics_dt (s), ground_effect: plant options.
        world: the :class:`~quadsmc_gym.world.lab.World` the plant flies in.
        world_bias: the estimate's attitude bias is the world's (the ``sensor`` argument is
            None or a dict without ``euler_bias``), so the domain randomisation draws it per
            vehicle; a sensor configuration given whole (or ``"ideal"``) keeps its own.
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
    world: World
    world_bias: bool = False

    def action_space(self) -> spaces.Box:
        """The single env's action space, float32 as Gymnasium's MuJoCo envs and
        stable-baselines3 expect (the env flies any real action widened to float64 exactly,
        :func:`action_array`; a float64 action flies as it is)."""
        if self.action_type == "pwm":
            return spaces.Box(self.vehicle.pwm_min_us, self.vehicle.pwm_max_us, (4,), np.float32)
        return spaces.Box(0.0, 1.0, (4,), np.float32)

    def episode_draw(self, seed: int) -> tuple[RandomDraw, np.ndarray | None]:
        """One vehicle's domain-randomisation draw for an episode (seed: the episode's third
        seed) and the attitude bias its estimate gets (None: the sensor configuration's).
        Needs :attr:`randomization`."""
        assert self.randomization is not None
        draw = self.randomization.sample(1, seed, base=self.vehicle, world=self.world)
        return draw, (draw.euler_bias if self.world_bias else None)

    def make_task(self) -> FlightTask:
        """The crash rule, reward and observation bounds of this setup."""
        return FlightTask(self.vehicle, self.reward_weights, self.tilt_limit, self.wall_margin)

    def make_plant(self, n: int) -> Any:
        """The plant of this setup for ``n`` vehicles (:func:`quadsmc_gym.plant.factory.
        make_plant` in :attr:`world`; the analytic backend flies its payload as a pendulum)."""
        return make_plant(self.backend, n, self.scenario, self.vehicle,
                          physics_dt=self.physics_dt, ground_effect=self.ground_effect,
                          world=self.world)

    @staticmethod
    def observation_space() -> spaces.Dict:
        """The single env's observation space."""
        return spaces.Dict({
            "state": spaces.Box(-STATE_HIGH, STATE_HIGH, dtype=np.float64),
            "reference": spaces.Box(-REF_HIGH, REF_HIGH, dtype=np.float64),
            "motors": spaces.Box(0.0, 1.0, (4,), np.float64),
        })


def default_physics_dt(control_hz: float) -> float:
    """The physics step of a flight at ``control_hz`` when none is given, s: 2 ms where that
    divides the control tick (250 Hz: 2 substeps), else the tick split into the fewest equal
    substeps of at most 2 ms (1 kHz: 1 ms; 300 Hz: 1.67 ms)."""
    tick = 1.0 / control_hz
    k = max(1, math.ceil(tick / _PHYSICS_DT - 1e-9))
    return _PHYSICS_DT if abs(k * _PHYSICS_DT - tick) <= 1e-12 else tick / k


def _trajectory_options(task: str) -> list[str]:
    """The keyword arguments of the trajectory builder of ``task`` (``vehicle`` and, for a
    step, ``axis`` are the env's own)."""
    import inspect

    from quadsmc_gym.trajectories import _REGISTRY

    params = inspect.signature(_REGISTRY[task]).parameters.values()
    return [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
            and p.name not in ("vehicle", "axis")]


def _check_render_mode(render_mode: str | None) -> None:
    """``render_mode="human"`` needs a window: a display (on Linux ``DISPLAY`` or
    ``WAYLAND_DISPLAY``) and matplotlib with an interactive backend. Without them it is
    accepted (Gymnasium's ``check_env`` builds every declared render mode) with a warning at
    construction: ``render()`` would show nothing and return None."""
    if render_mode != "human":
        return
    import os
    import sys

    why = None
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        why = "there is no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    else:
        try:
            import matplotlib
        except ImportError:
            why = "matplotlib is not installed"
        else:
            backend = str(matplotlib.get_backend()).lower()
            if backend in ("agg", "pdf", "ps", "svg", "pgf", "cairo", "template") or \
                    backend.startswith("module://matplotlib_inline"):
                why = f"matplotlib's backend {backend!r} cannot open a window"
    if why is not None:
        import warnings

        warnings.warn(f"render_mode = 'human' shows frames in a window, but {why}: render() "
                      "will show nothing and return None; use render_mode='rgb_array' for "
                      "frames (render() returns them)", RuntimeWarning, stacklevel=4)


def flight_setup(task: str = "hover", scenario: str | Scenario = "nominal",
                 backend: str = "mujoco", render_mode: str | None = None,
                 domain_randomization: bool | DomainRandomization = False,
                 control_hz: float = 250.0, sensor: str | SensorConfig | dict | None = None,
                 action_type: str = "motors", axis: str | None = None,
                 trajectory_kwargs: dict | None = None,
                 reward_weights: RewardWeights | dict | None = None,
                 tilt_limit_deg: float = TILT_LIMIT_DEG,
                 physics_dt: float | None = None, ground_effect: bool = True,
                 render_size: tuple[int, int] = (480, 640),
                 render_modes: tuple[str, ...] = ("rgb_array", "human"),
                 world: str | World = DEFAULT_WORLD) -> FlightSetup:
    """Validate a flight env's arguments (see :class:`S500FlightEnv`) and derive its setup;
    bad values raise ValueError (or :class:`~quadsmc_gym.validation.ArgumentTypeError`)
    naming the argument, the value and the allowed ones."""
    world = get_world(world)
    choice("task", task, TRAJECTORY_NAMES)
    choice("backend", backend, BACKENDS)
    choice("render_mode", render_mode, (None, *render_modes))
    _check_render_mode(render_mode)
    choice("action_type", action_type, ACTION_TYPES)
    control_hz = finite_float("control_hz", control_hz, *CONTROL_HZ_RANGE)
    tilt_limit_deg = finite_float("tilt_limit_deg", tilt_limit_deg, 0.0, 90.0, low_open=True,
                                  high_open=True)
    tick = 1.0 / control_hz
    if physics_dt is None:
        physics_dt = default_physics_dt(control_hz)
    else:
        physics_dt = finite_float("physics_dt", physics_dt, _MIN_PHYSICS_DT, tick)
        k = round(tick / physics_dt)
        if abs(k * physics_dt - tick) > 1e-9 * tick:
            raise ValueError(f"physics_dt = {physics_dt!r} s must divide the control tick "
                             f"1 / control_hz = {tick:.6g} s; allowed: {tick:.6g} / k for an "
                             f"integer k, e.g. {tick:.6g}, {tick / 2:.6g}, {tick / 4:.6g}")
    ground_effect = bool_flag("ground_effect", ground_effect)
    if not isinstance(render_size, (tuple, list)) or len(render_size) != 2:
        raise ValueError(f"render_size = {render_size!r}; allowed: (height, width) in pixels")
    render_size = (positive_int("render_size[0] (height)", render_size[0], *_RENDER_PIXELS),
                   positive_int("render_size[1] (width)", render_size[1], *_RENDER_PIXELS))
    traj_kw = check_options("trajectory_kwargs", trajectory_kwargs, _trajectory_options(task))
    if task == "step":
        traj_kw["axis"] = "x" if axis is None else axis
    elif axis is not None:
        raise ValueError(f"axis = {axis!r} is only for task='step' (got task={task!r})")
    scen = get_scenario(scenario)
    weights = RewardWeights.of(reward_weights)
    vehicle = S500.replace(control_hz=control_hz)
    trajectory = make_trajectory(task, vehicle=vehicle, **traj_kw)
    randomization: DomainRandomization | None
    if isinstance(domain_randomization, np.bool_):
        domain_randomization = bool(domain_randomization)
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
        reward_weights=weights,
        tilt_limit=math.radians(tilt_limit_deg), wall_margin=WALL_MARGIN_M,
        render_size=render_size, randomization=randomization,
        sensor_config=_sensor_config(estimate_config(world, scen.sensors, vehicle), sensor),
        physics_dt=physics_dt, ground_effect=ground_effect,
        max_steps=math.ceil(trajectory.duration * control_hz - 1e-9), world=world,
        world_bias=world.estimate is not None and (
            sensor is None or (isinstance(sensor, dict) and "euler_bias" not in sensor)))


def start_pose(trajectory: Trajectory, vehicle: VehicleParams, pos: np.ndarray | None = None
               ) -> tuple[Reference, np.ndarray, np.ndarray, np.ndarray | None]:
    """Where an episode starts: the reference at t = 0, the pose (pos (M, 3) NED m, euler
    (M, 3) rad: level at the reference yaw) and the initial motor factors ((M, 4), or None for
    0). The position is the trajectory's first point (M = 1) unless ``pos`` (M, 3) is given
    (``reset(options={"pos": ...})``). A start in the air (take-off disabled, or an airborne
    ``pos``) has the motors at the hover throttle, so that the vehicle does not drop while
    they spin up."""
    ref0 = trajectory(0.0)
    p = ref0.pos if pos is None else np.asarray(pos, dtype=float).reshape(-1, 3)
    airborne = -p[:, 2] > vehicle.cm_height_landed + 0.01
    motors = np.where(airborne[:, None], np.full((p.shape[0], 4), vehicle.hover_throttle),
                      0.0) if airborne.any() else None
    euler = np.zeros((p.shape[0], 3))
    euler[:, 2] = float(ref0.yaw[0])
    return ref0, p, euler, motors


RESET_OPTIONS = ("pos",)
"""The keys of ``reset(options=...)`` of the single env (the vector env adds ``reset_mask``)."""


def check_start_positions(name: str, pos: Any, n: int, vehicle: VehicleParams) -> np.ndarray:
    """A start position option: finite, shape (3,) (every vehicle) or (n, 3), inside the
    chamber and not below the landed height; returns it as (n, 3) NED m (ValueError or
    TypeError naming ``name`` and what is allowed)."""
    shape = (3,) if np.ndim(pos) <= 1 else (n, 3)
    p = np.broadcast_to(finite_vector(name, pos, shape), (n, 3)).copy()
    CHAMBER.require_inside(p, name)
    low = p[:, 2] > -vehicle.cm_height_landed + 1e-9
    if low.any():
        k = int(np.argmax(low))
        raise ValueError(f"{name} z = {float(p[k, 2])!r} m is below the landed height; allowed: "
                         f"z <= -cm_height_landed = {-vehicle.cm_height_landed!r} (NED, z down)")
    return p


def action_array(name: str, action: Any, shapes: tuple[tuple[int, ...], ...]) -> np.ndarray:
    """An env step's action(s) as a float64 array, the one check of the single and the vector
    env: a float64 ndarray passes as it is; any other array of real numbers (float32 from an
    agent, float16, integers) is widened with ``astype(np.float64)``, which is exact, so a
    float32 action flies the same in both envs. Its values (finite, inside the space) are the
    task's to judge (:func:`commands_from_actions`: an ``invalid_action`` termination).

    Raises:
        ArgumentTypeError: not an array of real numbers (strings, complex, bools, objects,
            ragged lists).
        ValueError: a shape not in ``shapes``.
    """
    allowed = " or ".join(str(sh) for sh in shapes)
    if type(action) is np.ndarray and action.dtype == _F64:
        a = action
    else:
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):  # a ragged nested list
            raise ArgumentTypeError(f"{name} = {action!r} is not an array of numbers; allowed: "
                                    f"real numbers of shape {allowed}") from None
        if a.dtype.kind not in "iuf":
            raise ArgumentTypeError(f"{name} = {action!r} is not real numbers (dtype {a.dtype}); "
                                    f"allowed: float or integer numbers of shape {allowed}")
        a = a.astype(np.float64)
    if a.shape not in shapes:
        raise ValueError(f"{name} has shape {a.shape}; allowed: {allowed}")
    return a


def commands_from_actions(a: np.ndarray, action_type: str,
                          vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motor commands from float actions (N, 4) of an env's action space: ``(motors (N, 4)
    clipped to [0, 1], finite (N,), outside (N,))``; a row that is not finite or lies farther
    than the clipping tolerance outside the space is invalid (its motors are meaningless)."""
    if action_type == "pwm":
        a = (a - vehicle.pwm_min_us) / (vehicle.pwm_max_us - vehicle.pwm_min_us)
    tol = MOTOR_CLIP_TOLERANCE
    finite = np.isfinite(a).all(axis=1)
    with np.errstate(invalid="ignore"):
        outside = ((a < -tol) | (a > 1 + tol)).any(axis=1)
    return np.clip(a, 0.0, 1.0), finite, outside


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


class S500FlightEnv(gym.Env):
    r"""Fly the paper's S500 along one of its trajectories, in one of its scenarios.

    The "policy" gives the four motor commands every 250 Hz control tick; the paper's SMC + DOB
    (:class:`quadsmc_gym.control.SMCController`), the PX4-style PID or an RL agent can fly it
    (:func:`quadsmc_gym.rollout`). Every flight takes off from the floor to 1 m at 0.1 m/s, flies
    the manoeuvre and lands at 0.1 m/s (:mod:`quadsmc_gym.trajectories`).

    ## Action space

    ``Box(0, 1, (4,), float32)``: normalised motor commands v_i (thrust ``Tmax v_i``, anti-torque
    ``Qmax v_i``), PX4 quad-x order. With ``action_type="pwm"``: ``Box(1000, 2000, (4,),
    float32)`` microseconds, mapped linearly to [0, 1]. The space is float32 (Gymnasium's MuJoCo
    envs, stable-baselines3); ``step`` takes any real array of shape (4,) (or a controller's
    (1, 4)) and flies it widened to float64 exactly (a float64 action as it is; the vector env
    the same, :func:`action_array`). An action of another shape, or not of real numbers
    (strings, complex, bools, objects), is refused with a ValueError / TypeError.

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
    chamber (position 5 m, velocity 30 m/s, angle pi, rate 100 rad/s; see
    :data:`quadsmc_gym.task.STATE_HIGH`, ``REF_HIGH``):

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
    :class:`~quadsmc_gym.world.randomization.DomainRandomization`; in the lab world also the
    real vehicle's motor spread, CM offset, battery sag and thrust curvature, and the
    estimate's attitude bias (unless a ``sensor`` configuration given whole sets its own).

    ``reset(options={"pos": (x, y, z)})`` starts that episode at rest at another CM position
    (NED, m; finite, inside the chamber, not below the landed height; in the air the motors start
    at the hover throttle); the reference is unchanged. Any other option key is refused
    (ValueError listing the allowed ones, :data:`RESET_OPTIONS`).

    ## Episode end

    Termination on a crash (the one crash rule of :mod:`quadsmc_gym.task`, which the tuning
    flights use too): |roll| or |pitch| > ``tilt_limit_deg``, the CM within
    0.30 m of a wall or the ceiling, back on the floor while it should fly; or an invalid action
    (``info["termination"]`` names it). A simulation that became unstable (MuJoCo reset it, or
    the integration diverged) ends with ``"unstable"`` and ``info["warning"]``; until the next
    ``reset()`` further steps return that terminal step again (reward 0, nothing simulated).
    A lost simulation is a non-finite state or a CM outside the chamber by more than one tick's
    possible motion (:data:`quadsmc_gym.task.ESCAPE_SPEED_MPS`), on both plants.
    Truncation at the end of the trajectory (the registered ``max_episode_steps``, and the env
    itself at ``t >= duration``).

    ## Rendering

    ``render_mode="rgb_array"``: ``render()`` returns the chase camera's frame (H, W, 3) uint8.
    ``"human"`` shows it in a matplotlib window and returns None; without a display (or with a
    non-interactive matplotlib backend, or no matplotlib) the env warns at construction,
    naming what is missing, that nothing will be shown (a RuntimeWarning: Gymnasium's
    ``check_env`` builds every declared mode, so it is not refused).

    ## Copies

    ``copy.deepcopy(env)`` and pickling give a fresh env with the same arguments (call
    ``reset``; the simulation state is not carried). ``copy.copy(env)`` is refused (TypeError):
    a shallow copy would share the simulation. A ``gym.make`` env is Gymnasium's wrappers
    around this env: their ``copy.copy`` copies only the wrappers (the copy steps the same
    simulation), so use ``copy.deepcopy``.

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | task | ``"hover"`` | ``hover``, ``rectangle``, ``figure8`` or ``step`` |
    | axis | ``None`` | step axis ``x``, ``y``, ``z``, ``yaw`` (``task="step"`` only) |
    | scenario | ``"nominal"`` | a registered name or a ``Scenario`` (below) |
    | backend | ``"mujoco"`` | ``mujoco`` (MJCF scene, swinging payload) or ``analytic`` (eq. 1) |
    | render_mode | ``None`` | ``rgb_array`` or ``human`` |
    | domain_randomization | ``False`` | True, or a ``DomainRandomization`` |
    | control_hz | 250 | control rate, Hz (10 to 8000, :data:`CONTROL_HZ_RANGE`) |
    | sensor | ``None`` | ``"ideal"``, a ``SensorConfig`` or a dict of its fields (below) |
    | action_type | ``"motors"`` | ``motors`` ([0, 1]) or ``pwm`` (us) |
    | trajectory_kwargs | ``None`` | extra arguments of the trajectory builder (names checked) |
    | reward_weights | ``None`` | a :class:`RewardWeights` or a dict of its fields |
    | tilt_limit_deg | 60 | crash tilt, deg |
    | physics_dt | ``None`` | physics substep, s (None: :func:`default_physics_dt`, 2 ms) |
    | ground_effect | True | thrust gain near the floor |
    | render_size | (480, 640) | frame height, width in pixels (16 to 8192 each) |
    | world | ``DEFAULT_WORLD`` (``"lab"``) | ``lab``, ``ideal`` or a ``World`` (below) |

    Worlds (:mod:`quadsmc_gym.world.lab`): the physics the plant adds to the controllers'
    model. ``"lab"`` is the paper's chamber and real vehicle (per-rotor aerodynamics, a vehicle
    that differs from the model, an estimate with attitude bias and VIO latency, the chamber's
    air); ``"ideal"`` is the controllers' model itself (the plant before the lab world). The
    env's world is ``env.unwrapped.world`` (a ``World``); :func:`quadsmc_gym.rollout` records it
    in the log. The estimate is the scenario's sensors with the world's estimate errors, and
    ``sensor`` overrides it: a dict replaces those fields, a ``SensorConfig`` or ``"ideal"``
    (the truth) replaces it whole.

    Scenarios (:mod:`quadsmc_gym.world.scenarios`): ``nominal``, ``weight_cm``,
    ``weight_offset``, ``wind``, ``wind_weight`` and any registered with ``register_scenario``.

    ## Version history

    * v0: initial release. Fix within v0: ``S500Step-v0``'s time limit covers its longest
      axis (the z step, 36.6 s; the TimeLimit cut it at 33.6 s before); the other axes and ids
      are unchanged. The v0 ids stay registered with ``world="ideal"`` (the physics of v0).
    * v1: the default world is ``"lab"`` (:mod:`quadsmc_gym.world.lab`); with
      ``world="ideal"`` a v1 env flies as v0.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 50}
    def __init__(self, task: str = "hover", scenario: str | Scenario = "nominal",
                 backend: str = "mujoco", render_mode: str | None = None,
                 domain_randomization: bool | DomainRandomization = False,
                 control_hz: float = 250.0, sensor: str | SensorConfig | dict | None = None,
                 action_type: str = "motors", axis: str | None = None,
                 trajectory_kwargs: dict | None = None,
                 reward_weights: RewardWeights | dict | None = None,
                 tilt_limit_deg: float = TILT_LIMIT_DEG,
                 physics_dt: float | None = None, ground_effect: bool = True,
                 render_size: tuple[int, int] = (480, 640),
                 world: str | World = DEFAULT_WORLD, **unknown: Any) -> None:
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
                             render_modes=tuple(self.metadata["render_modes"]), world=world)
        self.setup = setup
        self.world: World = setup.world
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
                                 render_size=render_size, world=world)
        self.plant = setup.make_plant(1)
        self.sensors = SensorModel(self.sensor_config)
        self.task_rules = setup.make_task()
        self.max_steps = setup.max_steps
        self.action_space = setup.action_space()
        self.observation_space = setup.observation_space()
        self._renderer: Any = None
        self._steps = 0
        self._started = False  # reset() was called; the truth is plant.state
        self._lost = False  # the simulation is gone ("unstable") until reset()
        self._estimate: State | None = None
        self._refs = ReferenceTable(self.trajectory, self.control_hz, self.max_steps)
        self._ref_rows = self._refs.row(0)
        self._busy = SingleThreaded("S500FlightEnv")
        self._compiled: _CompiledStep | None = None

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        with self._busy:
            opts = check_options("reset option(s)", options, RESET_OPTIONS)
            start = None if "pos" not in opts else check_start_positions(
                "options['pos']", opts["pos"], 1, self.vehicle)
            super().reset(seed=seed)
            seeds = self.np_random.integers(0, 2**63 - 1, size=3)
            bias = None
            if self.randomization is not None:
                draw, bias = self.setup.episode_draw(int(seeds[2]))
                self.plant.set_vehicles(draw.vehicles, draw.real)
                noise_scale = draw.noise_scale
            else:
                noise_scale = None
            _, pos0, euler0, motors0 = start_pose(self.trajectory, self.vehicle, start)
            truth = self.plant.reset(seed=int(seeds[0]), pos=pos0, euler=euler0,
                                     motors=motors0)
            self._started = True
            self._lost = False
            self.sensors.reset(1, int(seeds[1]), noise_scale=noise_scale, euler_bias=bias)
            self._steps = 0
            self._estimate = self.sensors.measure(truth)
            self._sync_reference_table()
            self._ref_rows = self._refs.row(0)
            self._compiled = _CompiledStep.build(self)
            return self._obs(), self._info(np.zeros(4), {}, "")

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        with self._busy:
            if not self._started:
                raise RuntimeError("call reset() before step()")
            if self._lost:  # nothing left to simulate: the terminal step again, reward 0
                info = self._info(np.zeros(4), {k: 0.0 for k in TERMS}, "unstable")
                info["warning"] = UNSTABLE_WARNING + "; call reset()"
                return self._obs(), 0.0, True, False, info
            fast = self._compiled
            if (fast is not None and type(action) is np.ndarray and action.dtype == _F64
                    and action.shape in _SINGLE_SHAPES and self.action_type == "motors"):
                cmd = action.reshape(1, 4)  # (4,) or a controller's (1, 4)
                if motor_command_ok(cmd):  # in [0, 1]: the command as given
                    return fast.step(self, cmd)
            motors, problem = self._motors_from_action(action)
            if fast is not None and not problem:
                return fast.step(self, motors.reshape(1, 4))
            if problem:
                terms = {k: 0.0 for k in TERMS}
                terms["crash"] = -self.reward_weights.crash
                info = self._info(np.zeros(4), terms, REASONS[_INVALID])
                info["invalid_action"] = problem
                return self._obs(), float(sum(terms.values())), True, False, info
            cmd = motors[None, :]
            truth = self.plant.step(cmd)
            self._steps += 1
            rows = self._ref_rows = self._refs.row(self._steps)
            self._estimate = self.sensors.measure(truth)
            code, vals = self.task_rules.outcome(truth, rows, cmd)
            terms = dict(zip(TERMS, vals[0].tolist(), strict=True))
            reason = REASONS[int(code[0])]
            terminated = reason != ""
            truncated = (not terminated) and self._steps >= self.max_steps
            if self.render_mode == "human":
                self.render()
            info = self._info(motors, terms, reason)
            self._note_unstable(reason, info)
            return self._obs(), float(vals[0].sum()), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make()")
            return None
        from quadsmc_gym.envs.render import SceneRenderer

        if self._renderer is None:
            self._renderer = SceneRenderer(self.plant, self.render_size,
                                           payload=self.scenario.payload)
        frame = self._renderer.render(self.truth, camera="chase")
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

    def __copy__(self) -> S500FlightEnv:
        """Refused: a shallow copy would share the simulation (class docstring, "Copies")."""
        raise TypeError(f"copy.copy({type(self).__name__}) is refused: a shallow copy would "
                        "share this env's simulation; use copy.deepcopy(env) for an independent "
                        "env with the same arguments (then reset it)")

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
    def estimate(self) -> State:
        """The state estimate of the current tick (what the observation shows)."""
        est = self._estimate
        if est is None:
            if not self._started:
                raise RuntimeError("call reset() first")
            est = self._estimate = self._compiled.estimate(self.plant.t)  # type: ignore[union-attr]
        return est

    @property
    def truth(self) -> State:
        """The truth state of the current tick (the plant's)."""
        if not self._started:
            raise RuntimeError("call reset() first")
        return self.plant.state

    @property
    def controller_observation(self) -> Observation:
        """The current observation as a controller's :class:`~quadsmc_gym.contracts.
        Observation` (full precision, not clipped). On the compiled step path its ``state``
        and ``ref`` are built when first read and ``motors`` is None (``state.motors``); the
        package's controllers read this tick's inputs in place instead
        (:class:`~quadsmc_gym.control.base.CompiledAct`)."""
        fast = self._compiled
        if fast is not None:
            return fast.observation(self)
        est = self.estimate
        ref = reference_from_rows(self._steps / self.control_hz, self._ref_rows)
        return Observation(state=est, ref=ref, motors=est.motors)

    def reference_rows(self, ticks: int) -> np.ndarray:
        """The reference rows of ticks 0 ... ``ticks``, (ticks + 1, 1, 12)
        (:data:`~quadsmc_gym.trajectories.REF_COLUMNS`)."""
        self._sync_reference_table()
        return self._refs.rows(np.arange(ticks + 1))[:, None, :]

    def _sync_reference_table(self) -> None:
        """Rebuild the reference table if :attr:`trajectory` was replaced."""
        if self._refs.trajectory is not self.trajectory:
            self._refs = ReferenceTable(self.trajectory, self.control_hz, self.max_steps)

    def _note_unstable(self, reason: str, info: dict[str, Any]) -> None:
        """After a step that ended ``reason``: a lost simulation is remembered until reset and
        gets the warning in ``info``."""
        if reason == "unstable":
            self._lost = True
            info["warning"] = UNSTABLE_WARNING

    def _motors_from_action(self, action: Any) -> tuple[np.ndarray, str]:
        a = action_array("action", action, _SINGLE_SHAPES).reshape(1, 4)
        motors, finite, outside = commands_from_actions(a, self.action_type, self.vehicle)
        if not finite[0]:
            return np.zeros(4), f"non-finite action {np.asarray(action).tolist()}"
        if outside[0]:
            return np.zeros(4), (f"action {np.asarray(action).tolist()} outside the action "
                                 f"space (beyond the clipping tolerance {MOTOR_CLIP_TOLERANCE})")
        return motors[0], ""

    def _obs(self) -> dict[str, np.ndarray]:
        state, ref, motors = self.task_rules.observation(self.estimate, self._ref_rows)
        return {"state": state[0], "reference": ref[0], "motors": motors[0]}

    def _info(self, motors: np.ndarray, terms: dict[str, float], reason: str) -> dict[str, Any]:
        tr = self.truth
        pay = tr.payload_pos is not None
        return _info_dict(self.t, tr.pos[0].copy(), tr.vel[0].copy(), tr.euler[0].copy(),
                         tr.rates[0].copy(), self._ref_rows[0].copy(),
                         np.array(motors, dtype=float), tr.motors[0].copy(),
                         np.asarray(self.plant.last_wind)[0].copy(),
                         tr.payload_pos[0].copy() if pay else None,
                         tr.payload_vel[0].copy() if pay else None, terms, reason)


def _info_dict(t: float, pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
              rows: np.ndarray, cmd: np.ndarray, applied: np.ndarray, wind: np.ndarray,
              payload_pos: np.ndarray | None, payload_vel: np.ndarray | None,
              terms: dict[str, float], reason: str) -> dict[str, Any]:
    """The env's ``info`` (the class docstring) from fresh arrays: the truth (3,) each, the
    reference row (12,), the commanded and applied motors (4,), the wind (3,), the payload
    ((3,) or None), the reward terms and the termination reason."""
    return {
        "t": t,
        "truth": {"pos": pos, "vel": vel, "euler": euler, "rates": rates},
        "reference": {"pos": rows[0:3], "vel": rows[3:6], "acc": rows[6:9], "yaw": rows[9],
                      "yaw_rate": rows[10], "yaw_acc": rows[11]},
        "motors_commanded": cmd,
        "motors_applied": applied,
        "wind": wind,
        "payload_pos": payload_pos,
        "payload_vel": payload_vel,
        "reward_terms": terms,
        "termination": reason,
    }


class _CompiledStep:
    """The env's step through the plant's, wind's and sensors' compiled kernels
    (:func:`quadsmc_gym.closed_loop.env_step_program`): the numbers of ``plant.step``,
    ``sensors.measure`` and the task's outcome and observation, in two compiled calls around
    MuJoCo's ``mj_step``, each on this episode's arrays as one bundle. Built at each reset where
    every component has a kernel.

    Each step's :data:`~quadsmc_gym.closed_loop.ENV_RECORD` is the next record of a block of
    :attr:`BLOCK` (a new block when one is used up): the observation and info arrays are views
    of a record that is never written again."""

    BLOCK = 64
    """Step records allocated at a time (44 KB)."""

    def __init__(self, env: S500FlightEnv, pk: Any, sk: Any) -> None:
        wind = pk.wind
        state_fn = pk.state.fn if pk.state is not None else None
        self.begin, self.finish = env_step_program(*plant_phases(pk.kind, wind.fn, pk.begin.fn,
                                                                  state_fn, sk.fn))
        self.plant = pk
        tr = env.truth
        pw = 3 if pk.payload else 0
        self.pos, self.vel, self.euler, self.rates = (np.empty((2, 1, 3)) for _ in range(4))
        self.ppos, self.pvel = np.empty((2, 1, pw)), np.empty((2, 1, pw))
        self.mot = np.empty((2, 1, 4))
        self.wind = np.empty((2, 1, 3))
        self.wind_rows = tuple(self.wind)  # the (1, 3) rows the plant reports as last_wind
        self.pos[0], self.vel[0], self.euler[0], self.rates[0] = (tr.pos, tr.vel, tr.euler,
                                                                  tr.rates)
        self.mot[0] = tr.motors
        if pw:
            self.ppos[0], self.pvel[0] = tr.payload_pos, tr.payload_vel
        self.cur = 0
        # the controller's inputs, rewritten at each step (the sensors' estimate, the applied
        # motors, the reference row) and handed to a compiled act as one bundle
        est, self.est = env.estimate, np.empty((4, 1, 3))
        self.est[:] = est.pos, est.vel, est.euler, est.rates
        self.ctrl_motors = np.array(est.motors, dtype=float)
        self.ctrl_ref = np.array(env._ref_rows, dtype=float)
        r = self.ctrl_ref
        self.live = LiveInputs(*self.est, self.ctrl_motors, r[:, 0:3], r[:, 3:6], r[:, 6:9],
                               r[:, 9], r[:, 10], r[:, 11])
        self.episode = bundle(self.pos, self.vel, self.euler, self.rates, self.ppos, self.pvel,
                              self.mot, self.wind, self.est, np.empty(0), pk.ep_tick, pk.dt,
                              env.task_rules.cfg, wind.args, pk.begin.args,
                              pk.state.args if pk.state is not None else (), sk.args,
                              self.ctrl_motors, self.ctrl_ref)
        self.block = np.empty(0, ENV_RECORD)
        self.views: list[tuple[np.ndarray, ...]] = []
        self.used = self.BLOCK  # the first step takes a new block
        self.last = np.empty(0)  # the float view of the last step's ENV_RECORD
        self.truth_source = self.truth  # the plant's State after a step, built when read

    @classmethod
    def build(cls, env: S500FlightEnv) -> _CompiledStep | None:
        kernels = getattr(env.plant, "kernels", None)
        pk = kernels() if kernels is not None else None
        sk = getattr(env.sensors, "kernel", None)
        if pk is None or sk is None:
            return None
        return cls(env, pk, sk())

    def step(self, env: S500FlightEnv, cmd: np.ndarray) -> tuple[dict, float, bool, bool,
                                                                 dict]:
        """One env step with the commands ``cmd`` (1, 4) in [0, 1] (a fresh array)."""
        pk = self.plant
        cur = self.cur
        nxt = cur ^ 1
        rc = self.begin(cur, nxt, cmd, self.episode)
        if rc:
            raise ValueError("the wind field refused its input (a non-finite position or time)"
                             if rc == 2 else "rotor height contains a non-finite value (the "
                             "plant's state is not finite)")
        if pk.physics is not None:
            pk.physics()
        k = env._steps = env._steps + 1
        table, j = env._refs.locate(k)
        i = self.used
        if i == self.BLOCK:
            self._new_block()
            i = 0
        self.used = i + 1
        self.finish(cur, nxt, cmd, table, j, self.block, i, self.episode)
        self.live.stamp += 1
        self.cur = nxt
        (f, ref_rows, outcome, state, reference, motors, pos, vel, euler, rates, rows, cmd_,
         applied, wind, ppos, pvel) = self.views[i]
        self.last = f
        env._ref_rows = ref_rows
        pk.finish(1, self.wind_rows[nxt], self.truth_source)
        env._estimate = None  # built from ``last`` when first read (S500FlightEnv.estimate)
        code, p_, a_, e_, c_ = outcome.tolist()  # the crash rule's code, TERMS
        terms = {"position": p_, "attitude": a_, "effort": e_, "crash": c_}
        reason = REASONS[int(code)]
        terminated = code != 0
        truncated = (not terminated) and k >= env.max_steps
        if env.render_mode == "human":
            env.render()
        obs = {"state": state, "reference": reference, "motors": motors}
        pay = pk.payload
        info = _info_dict(k / env.control_hz, pos, vel, euler, rates, rows, cmd_, applied, wind,
                          ppos if pay else None, pvel if pay else None, terms, reason)
        env._note_unstable(reason, info)
        return obs, ((p_ + a_) + e_) + c_, terminated, truncated, info

    def _new_block(self) -> None:
        """A new block of step records and, per record, the views a step hands out (made here
        in bulk: slicing one view per field per step costs more)."""
        self.block = np.empty(self.BLOCK, ENV_RECORD)
        rows = self.block.view(_F64).reshape(self.BLOCK, _RECORD_WIDTH)
        self.views = list(zip(rows, rows[:, None, _ROWS], *(rows[:, sl] for sl in _HANDED_OUT),
                              strict=True))

    def truth(self, t: float) -> State:
        """The truth State (time ``t``, s) of the last step, (1, w) views of its record."""
        g = self.last[None, :]
        pay = self.plant.payload
        return state_from_arrays(t, g[:, _POS], g[:, _VEL], g[:, _EULER], g[:, _RATES],
                                 g[:, _APPLIED], g[:, _PPOS] if pay else None,
                                 g[:, _PVEL] if pay else None)

    def estimate(self, t: float) -> State:
        """The sensors' estimate (time ``t``, s) of the last step."""
        return _estimate_of(self.last, t)

    def observation(self, env: S500FlightEnv) -> Observation:
        """The controller's observation of the current tick: its state and ref built from this
        tick's record (or the reset's estimate) when first read; ``_live`` lets a compiled act
        read this step's inputs from :attr:`live` while they are still this tick's."""
        t = env.plant.t
        live = (self.live, self.live.stamp, t)
        rt = env._steps / env.control_hz
        if self.last.size:
            return deferred_observation(_parts_of_record, self.last, t, rt, _live=live)
        return deferred_observation(_parts_of, env.estimate, env._ref_rows, rt, _live=live)


def _estimate_of(f: np.ndarray, t: float) -> State:
    """The sensors' estimate (time ``t``, s) in the step record ``f`` (its float view): (1, 3)
    views of the record, the motors a copy of the applied ones."""
    pos, vel, euler, rates = f[_EST].reshape(4, 1, 3)  # ENV_RECORD's est (4, 3)
    return state_from_arrays(t, pos, vel, euler, rates, f[None, _APPLIED].copy())


def _parts_of_record(f: np.ndarray, t: float, ref_t: float) -> tuple[State, Reference]:
    """A deferred observation's (estimate, reference) from the step record ``f``."""
    return _estimate_of(f, t), reference_from_rows(ref_t, f[None, _ROWS])


def _parts_of(est: State, rows: np.ndarray, ref_t: float) -> tuple[State, Reference]:
    """A deferred observation's (estimate, reference) from a State and reference rows."""
    return est, reference_from_rows(ref_t, rows)


_F = ENV_SLICES
_OBS_STATE, _OBS_REF, _OBS_MOTORS = _F["state"], _F["reference"], _F["motors"]
_POS, _VEL, _EULER, _RATES = _F["pos"], _F["vel"], _F["euler"], _F["rates"]
_ROWS, _CMD, _APPLIED, _WIND = _F["rows"], _F["cmd"], _F["applied"], _F["wind"]
_PPOS, _PVEL, _EST = _F["payload_pos"], _F["payload_vel"], _F["est"]
_OUTCOME = slice(_F["code"].start, _F["terms"].stop)  # code, then the four terms
_HANDED_OUT = (_OUTCOME, _OBS_STATE, _OBS_REF, _OBS_MOTORS, _POS, _VEL, _EULER, _RATES, _ROWS,
               _CMD, _APPLIED, _WIND, _PPOS, _PVEL)  # the order of _CompiledStep.views' items
_RECORD_WIDTH = ENV_RECORD.itemsize // 8


def _sensor_config(base: SensorConfig, sensor: str | SensorConfig | dict | None) -> SensorConfig:
    import dataclasses

    if sensor is None:
        return base
    if isinstance(sensor, SensorConfig):
        return sensor
    if isinstance(sensor, str) and sensor == "ideal":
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
