"""The flight task: when a flight ends (one crash rule), what a tick earns, what an agent sees.

One module, used by the single env, the vector env and the tuning flights (dm_control keeps
physics, task and environment apart in the same way):

* **Termination** (:data:`REASONS`, checked in this order, the last that applies wins):
  ``floor`` -- the CM back within ``FLOOR_MARGIN_M`` (2 cm) of its landed height while the
  reference is above ``AIRBORNE_REF_M`` (0.3 m) altitude, i.e. while it should be flying;
  ``wall`` -- the CM within ``wall_margin`` (0.30 m) of a chamber wall or the ceiling;
  ``tilt`` -- |roll| or |pitch| beyond ``tilt_limit`` (60 deg); ``unstable`` -- the simulation
  was lost: a non-finite truth state (the analytic integration overflowed, or MuJoCo found it
  unstable and reset it, which the MuJoCo plant reports as a NaN State), or a CM outside the
  chamber (walls, ceiling or floor) by more than one tick's possible motion,
  ``ESCAPE_SPEED_MPS`` / ``control_hz`` (0.12 m at 250 Hz): a vehicle is at least
  ``wall_margin`` inside the room on the tick before it crashes, so a CM that far outside was
  not flown there, the integration diverged. (``invalid_action`` is the env's: an action it
  cannot fly.)
* **Reward** per tick, the sum of :data:`TERMS`: ``position`` = -w_p |p - p_ref| (m),
  ``attitude`` = -w_a |(roll, pitch, wrap(yaw - yaw_ref))| (rad, roll and pitch against level),
  ``effort`` = -w_e sum_i (v_i - v_hover)^2 over the commanded motor factors, ``crash`` =
  -w_c on the tick that terminates. A lost vehicle (``unstable``) counts as on its reference
  and level for these terms, so that the reward stays finite and of the size of a crash.
* **Observation bounds**: the estimate (pos, vel, euler, rates) and the reference rows are
  clipped into :data:`STATE_HIGH` / :data:`REF_HIGH` (finite, so that agents can normalise),
  NaN -> 0; the measured motor factors into [0, 1].

The per-tick arithmetic is one compiled function each (:func:`task_outcome`,
:func:`task_observation`), batch-first over N vehicles. The task's constants travel as one
record of :data:`TASK_DTYPE`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from quadsmc_gym.contracts import State
from quadsmc_gym.jit import njit
from quadsmc_gym.trajectories import REF_COLUMNS
from quadsmc_gym.validation import ArgumentTypeError, check_options, finite_float
from quadsmc_gym.vehicle import VehicleParams
from quadsmc_gym.world.chamber import CHAMBER, Chamber

__all__ = ["AIRBORNE_REF_M", "ESCAPE_SPEED_MPS", "FLOOR_MARGIN_M", "REASONS", "REF_HIGH",
           "STATE_HIGH", "TASK_DTYPE", "TERMS", "TILT_LIMIT_DEG", "UNSTABLE_WARNING",
           "WALL_MARGIN_M", "FlightTask", "RewardWeights", "task_observation", "task_outcome"]

REASONS = ("", "floor", "wall", "tilt", "unstable", "invalid_action")
"""Termination reasons by code (0: none; 1-4 the crash rule, 4 a lost simulation: a non-finite
state or a CM beyond the chamber; 5 an invalid action)."""
UNSTABLE_WARNING = ("the physics simulation became unstable and diverged (MuJoCo reset it, the "
                    "integration overflowed, or the vehicle left the chamber faster than it can "
                    "fly): the state is meaningless until reset; the commands, the start state "
                    "or the scenario's forces were beyond what the simulator can integrate")
"""The env's ``info["warning"]`` on an ``"unstable"`` termination."""
TERMS = ("position", "attitude", "effort", "crash")
"""The reward terms, in the order of :meth:`FlightTask.outcome`'s columns."""
TILT_LIMIT_DEG = 60.0
"""Default crash tilt, deg."""
WALL_MARGIN_M = 0.30
"""A CM closer than this to a wall or the ceiling is a crash, m."""
FLOOR_MARGIN_M = 0.02
"""'Back on the floor': the CM within this of its landed height, m."""
AIRBORNE_REF_M = 0.3
"""... while the reference is above this altitude, m."""
ESCAPE_SPEED_MPS = 30.0
"""A speed no flight in the chamber reaches, m/s (the observation's velocity bound,
:data:`STATE_HIGH`; the S500 at full thrust reaches about 12 m/s across the 2.3 m room, the fan
adds at most its 40 m/s bound in the jet's core only for a moment): a CM farther outside the
chamber than this times one control tick is ``"unstable"`` (module docstring)."""

STATE_HIGH = np.array([5.0] * 3 + [30.0] * 3 + [np.pi] * 3 + [100.0] * 3)
"""Bounds of the observation's state (pos m, vel m/s, euler rad, rates rad/s), (12,)."""
REF_HIGH = np.array([5.0] * 3 + [10.0] * 3 + [50.0] * 3 + [4 * np.pi, 20.0, 200.0])
"""Bounds of the observation's reference rows (:data:`~quadsmc_gym.trajectories.REF_COLUMNS`)."""

TASK_DTYPE = np.dtype([
    ("w_position", np.float64), ("w_attitude", np.float64), ("w_effort", np.float64),
    ("w_crash", np.float64),
    ("hover_throttle", np.float64),   # motor factor of the effort term's zero
    ("floor_z", np.float64),          # NED z below which (z larger) the CM is on the floor, m
    ("airborne_ref", np.float64),     # reference altitude above which it should fly, m
    ("tilt_limit", np.float64),       # rad
    ("wall_margin", np.float64),      # m
    ("half_x", np.float64), ("half_y", np.float64),  # chamber half extents, m
    ("height", np.float64),           # chamber height, m
    ("escape", np.float64),           # a CM this far outside the chamber is lost, m
    ("state_high", np.float64, (12,)),
    ("ref_high", np.float64, (12,)),
], align=True)
"""The task's constants as one record (:func:`task_outcome`, :func:`task_observation`)."""

# reason codes inside the kernels (REASONS' indices)
_NONE, _FLOOR, _WALL, _TILT, _UNSTABLE = 0, 1, 2, 3, 4
_TWO_PI = 2.0 * math.pi
_YAW = REF_COLUMNS["yaw"]
assert REASONS[_FLOOR] == "floor" and REASONS[_UNSTABLE] == "unstable"


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (per control tick; module docstring).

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
            object.__setattr__(self, k, finite_float(f"RewardWeights.{k}", getattr(self, k), 0.0))

    @classmethod
    def of(cls, value: RewardWeights | Mapping[str, float] | None,
           name: str = "reward_weights") -> RewardWeights:
        """``value`` as weights: a :class:`RewardWeights` as it is, None the defaults, a dict
        of some of its fields (the others default); anything else, or an unknown key, is
        refused naming ``name`` and the allowed fields."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        fields = [f.name for f in dataclasses.fields(cls)]
        if not isinstance(value, Mapping):
            raise ArgumentTypeError(f"{name} = {value!r} is not a RewardWeights; allowed: None, "
                                    f"a RewardWeights or a dict of {', '.join(fields)}")
        return cls(**check_options(name, value, fields))


@njit
def task_outcome(pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                 motors: np.ndarray, ref: np.ndarray, cmd: np.ndarray, cfg: np.ndarray,
                 code: np.ndarray, terms: np.ndarray) -> None:
    """The crash rule and the reward terms of N vehicles (module docstring).

    Args:
        pos, vel, euler, rates: the truth, NED m, m/s, ZYX rad, FRD rad/s, (N, 3).
        motors: the applied motor factors (N, 4) (only their finiteness matters).
        ref: the reference rows (N, 12), :data:`~quadsmc_gym.trajectories.REF_COLUMNS`.
        cmd: the commanded motor factors (N, 4) (the effort term; NaN counts as 0).
        cfg: the task record, (1,) of :data:`TASK_DTYPE`.
        code: out, (N,) int64, the index into :data:`REASONS`.
        terms: out, (N, 4), the reward terms of :data:`TERMS`.
    """
    c = cfg[0]
    for i in range(pos.shape[0]):
        flown = True
        for j in range(3):
            if not (math.isfinite(pos[i, j]) and math.isfinite(vel[i, j])
                    and math.isfinite(euler[i, j]) and math.isfinite(rates[i, j])):
                flown = False
        for j in range(4):
            if not math.isfinite(motors[i, j]):
                flown = False
        if flown:  # inside the chamber, or outside by less than one tick's motion
            px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
            inside = min(c.half_x - px, c.half_x + px, c.half_y - py, c.half_y + py,
                         c.height + pz, -pz)
            flown = inside >= -c.escape
        if flown:
            x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
            roll, pitch, yaw = euler[i, 0], euler[i, 1], euler[i, 2]
        else:  # a lost vehicle counts as on the reference, level, for the reward terms
            x, y, z = ref[i, 0], ref[i, 1], ref[i, 2]
            roll = pitch = yaw = 0.0
        k = _NONE
        if flown:
            if z > c.floor_z and -ref[i, 2] > c.airborne_ref:
                k = _FLOOR
            d = min(c.half_x - x, c.half_x + x, c.half_y - y, c.half_y + y, c.height + z)
            if d < c.wall_margin:
                k = _WALL
            if abs(roll) > c.tilt_limit or abs(pitch) > c.tilt_limit:
                k = _TILT
        else:
            k = _UNSTABLE
        dx, dy, dz = x - ref[i, 0], y - ref[i, 1], z - ref[i, 2]
        e_pos = math.sqrt(dx * dx + dy * dy + dz * dz)
        wy = (yaw - ref[i, _YAW] + math.pi) % _TWO_PI - math.pi
        e_att = math.sqrt(roll * roll + pitch * pitch + wy * wy)
        effort = 0.0
        for j in range(4):
            u = cmd[i, j]
            if u == u:
                effort += (u - c.hover_throttle) ** 2
            else:
                effort += c.hover_throttle ** 2
        code[i] = k
        terms[i, 0] = -c.w_position * e_pos
        terms[i, 1] = -c.w_attitude * e_att
        terms[i, 2] = -c.w_effort * effort
        terms[i, 3] = -c.w_crash if k != _NONE else 0.0


@njit
def task_observation(pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                     motors: np.ndarray, ref: np.ndarray, cfg: np.ndarray,
                     state_out: np.ndarray, ref_out: np.ndarray, motors_out: np.ndarray) -> None:
    """An agent's observation of N vehicles: the estimate (pos, vel, euler, rates (N, 3)) into
    ``state_out`` (N, 12) and the reference rows (N, 12) into ``ref_out``, each clipped to the
    task's bounds (NaN -> 0); the measured motor factors (N, 4) into ``motors_out``, clipped to
    [0, 1] (NaN -> 0)."""
    c = cfg[0]
    for i in range(pos.shape[0]):
        for j in range(3):
            for g, src in enumerate((pos, vel, euler, rates)):
                v = src[i, j]
                hi = c.state_high[3 * g + j]
                state_out[i, 3 * g + j] = 0.0 if v != v else min(max(v, -hi), hi)
        for j in range(12):
            r = ref[i, j]
            hr = c.ref_high[j]
            ref_out[i, j] = 0.0 if r != r else min(max(r, -hr), hr)
        for j in range(4):
            m = motors[i, j]
            motors_out[i, j] = 0.0 if m != m else min(max(m, 0.0), 1.0)


class FlightTask:
    """The crash rule, reward and observation of a flight (module docstring).

    Args:
        vehicle: the flown vehicle (landed CM height, hover throttle).
        reward_weights: the reward's weights (default :class:`RewardWeights`; a dict of its
            fields is accepted, :meth:`RewardWeights.of`).
        tilt_limit: crash tilt, rad (default 60 deg).
        wall_margin: crash distance to a wall or the ceiling, m.
        chamber: the room (default the paper's chamber).
    """

    def __init__(self, vehicle: VehicleParams,
                 reward_weights: RewardWeights | Mapping[str, float] | None = None,
                 tilt_limit: float = math.radians(TILT_LIMIT_DEG),
                 wall_margin: float = WALL_MARGIN_M, chamber: Chamber = CHAMBER) -> None:
        if not isinstance(vehicle, VehicleParams):
            raise ArgumentTypeError(f"vehicle = {vehicle!r} is not a VehicleParams")
        if not isinstance(chamber, Chamber):
            raise ArgumentTypeError(f"chamber = {chamber!r} is not a Chamber")
        self.vehicle = vehicle
        self.reward_weights = RewardWeights.of(reward_weights)
        self.tilt_limit = finite_float("tilt_limit (rad)", tilt_limit, 0.0, math.pi / 2,
                                       low_open=True, high_open=True)
        self.wall_margin = finite_float("wall_margin (m)", wall_margin, 0.0)
        w = self.reward_weights
        cfg = np.zeros(1, TASK_DTYPE)
        c = cfg[0]
        c["w_position"], c["w_attitude"] = w.position, w.attitude
        c["w_effort"], c["w_crash"] = w.effort, w.crash
        c["hover_throttle"] = vehicle.hover_throttle
        c["floor_z"] = -(vehicle.cm_height_landed + FLOOR_MARGIN_M)
        c["airborne_ref"] = AIRBORNE_REF_M
        c["tilt_limit"] = self.tilt_limit
        c["wall_margin"] = self.wall_margin
        c["half_x"], c["half_y"] = (float(h) for h in chamber.half_extents)
        c["height"] = chamber.height
        c["escape"] = ESCAPE_SPEED_MPS / vehicle.control_hz
        c["state_high"] = STATE_HIGH
        c["ref_high"] = REF_HIGH
        self.cfg = cfg

    def outcome(self, truth: State, ref_rows: np.ndarray,
                cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(code (N,) int64, terms (N, 4))`` of one tick: the index into :data:`REASONS` and
        the reward terms of :data:`TERMS` (fresh arrays)."""
        n = truth.pos.shape[0]
        code = np.empty(n, np.int64)
        terms = np.empty((n, 4))
        task_outcome(truth.pos, truth.vel, truth.euler, truth.rates, truth.motors, ref_rows,
                     cmd, self.cfg, code, terms)
        return code, terms

    def observation(self, est: State,
                    ref_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observation's ``state`` (N, 12), ``reference`` (N, 12) and ``motors`` (N, 4),
        fresh arrays, from the estimate and the reference rows."""
        n = est.pos.shape[0]
        state, ref, mot = np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 4))
        task_observation(est.pos, est.vel, est.euler, est.rates, est.motors, ref_rows, self.cfg,
                         state, ref, mot)
        return state, ref, mot
