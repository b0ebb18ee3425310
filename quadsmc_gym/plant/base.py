"""The interface both plants share: :class:`State`, :class:`Plant` and input validation.

A plant advances N vehicles by one control tick (1 / control_hz s, internal physics substeps)
per :meth:`Plant.step`. Positions are world NED [m], velocities world NED [m/s], Euler angles ZYX
[rad], body rates FRD [rad/s], motor factors in [0, 1] in PX4 quad-x order.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from quadsmc_gym.contracts import State
from quadsmc_gym.jit import Kernel
from quadsmc_gym.vehicle import VehicleParams
from quadsmc_gym.world.rotors import rotor_params

if TYPE_CHECKING:
    from quadsmc_gym.world.lab import RealVehicle, World

__all__ = [
    "MOTOR_CLIP_TOLERANCE",
    "KernelTicks",
    "Plant",
    "PlantKernels",
    "check_motor_command",
    "check_reset_arrays",
    "check_state_array",
]

MOTOR_CLIP_TOLERANCE = 0.05
"""Motor commands within this distance outside [0, 1] are clipped; farther ones are an error."""
_FLOOR_EPS = 1e-9  # m: tolerance on "at or above the landed height"


class PlantKernels(NamedTuple):
    """A plant's compiled tick, in parts, for the closed-loop driver (``plant.kernels()``).

    Attributes:
        kind: ``"mujoco"``: ``begin.fn(cmd, wind, vel, euler, rates, pos, pvel, *begin.args)
            -> int`` (0: ok) writes the tick's loads and motor inputs into MuJoCo, ``physics()``
            runs the tick's ``mj_step`` substeps, ``state.fn(*state.args, pos, vel, euler,
            rates, ppos, pvel, motors)`` reads the new State; ``"analytic"``: ``begin.fn(
            *begin.args, cmd, wind, pos, vel, euler, rates, ppos, pvel, motors) -> int`` (-1:
            ok) is the whole tick (``physics`` and ``state`` None).
        wind: the wind field's kernel (:meth:`~quadsmc_gym.world.wind.WindField.kernel`;
            :class:`~quadsmc_gym.world.wind.NoWind`'s for a plant without a wind field).
        ep_tick: the episode tick counters (N,) int64 the kernels advance (the wind's clock is
            ``ep_tick[0] * dt``: every vehicle's clock agrees).
        dt: the control tick, s; payload: the State has payload arrays.
        finish: ``finish(ticks, wind, source)`` after the driver has flown ``ticks`` ticks:
            the plant's Python state (its tick count, ``last_wind`` = ``wind`` (N, 3) and
            ``state``) as that many ``step`` calls would have left it. ``source(t) -> State``
            builds the last tick's State (t the plant's time, s); the plant calls it once, when
            ``state`` is first read (a driver that never reads it pays nothing).
    """

    kind: str
    begin: Kernel
    physics: Any
    state: Kernel | None
    wind: Kernel
    ep_tick: np.ndarray
    dt: float
    payload: bool
    finish: Callable[..., None]


class KernelTicks:
    """What both plants share: the :attr:`state` property, ``PlantKernels.finish``
    (``_finish_kernel_ticks``) after the closed-loop driver flew their compiled tick, and the
    lab world's per-vehicle records (:attr:`real_vehicles`, :attr:`rotor_records`). A plant sets
    ``_tick`` (ticks since its reset), ``dt`` (s), ``_wind`` and ``_state`` (a State, or the
    driver's source of one, built on first read)."""

    _tick: int
    dt: float
    _wind: np.ndarray
    _state: State | Callable[[float], State]
    world: World
    _reals: list[RealVehicle | None]
    _rp: np.ndarray

    @property
    def state(self) -> State:
        """The current truth State."""
        s = self._state
        if type(s) is not State:  # a compiled driver's source (PlantKernels.finish)
            s = self._state = s(self._tick * self.dt)
        return s

    def _store_rotor_records(self, vehicles: list[VehicleParams]) -> None:
        """The lab world's rotor records of ``vehicles`` (and ``_reals``) into ``_rp``, in place
        once it exists: compiled kernels handed out hold that array."""
        rp = rotor_params(self.world, vehicles, self._reals)
        if getattr(self, "_rp", None) is None:
            self._rp = rp
        else:
            self._rp[...] = rp

    @property
    def real_vehicles(self) -> list[RealVehicle | None]:
        """The per-vehicle real vehicles in force (list of N; None: the world's)."""
        return list(self._reals)

    @property
    def rotor_records(self) -> np.ndarray:
        """The (N,) :data:`~quadsmc_gym.world.rotors.ROTOR_PARAMS` in force (a copy)."""
        return self._rp.copy()

    def _finish_kernel_ticks(self, ticks: int, wind: np.ndarray,
                             source: Callable[[float], State]) -> None:
        self._tick += ticks
        self._wind = wind
        self._state = source  # built by the state property when first read


@runtime_checkable
class Plant(Protocol):
    """N simulated vehicles advanced one control tick at a time."""

    n: int
    dt: float  # control tick, s

    def reset(self, seed: int | None = None, pos: np.ndarray | None = None,
              euler: np.ndarray | None = None, motors: np.ndarray | None = None, *,
              ids: np.ndarray | None = None) -> State:
        """Restart vehicles at rest: pos (N,3) NED m, euler (N,3) rad, motors (N,4) initial
        motor factors (default 0). Default pose: landed at the chamber centre.

        ``ids`` (K,) restarts only those rows (pos/euler/motors then (K, ...)); the others are
        left bit-identical. Every vehicle has its own episode clock (``episode_t`` (N,), s),
        at which the wind field is evaluated and the PWM latch runs, so a vehicle restarted in a
        batch flies exactly like a fresh single vehicle."""
        ...

    def step(self, motors: np.ndarray) -> State:
        """Advance one control tick with motor commands (N, 4) in [0, 1]."""
        ...

    @property
    def state(self) -> State:
        """The current truth state."""
        ...

    def set_external_wrench(self, force_ned: np.ndarray | None = None,
                            torque_frd: np.ndarray | None = None) -> None:
        """Apply an extra force (N, 3) [N, world NED, at the CM] and torque (N, 3) [N m, body
        FRD] from now on, until changed; None clears it."""
        ...


def check_motor_command(motors: np.ndarray, n: int) -> np.ndarray:
    """Validate motor commands; return them as a float (n, 4) array clipped to [0, 1].

    Raises ValueError on a wrong shape, a NaN or infinite entry, or an entry farther than
    MOTOR_CLIP_TOLERANCE outside [0, 1] (never silently wrapped or clipped from far away).
    """
    arr = np.asarray(motors, dtype=float)
    if arr.shape == (4,) and n == 1:
        arr = arr[None, :]
    if arr.shape != (n, 4):
        raise ValueError(f"motor commands must have shape ({n}, 4), got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"motor command [{bad[0]}, {bad[1]}] = {arr[tuple(bad)]!r} is not finite; "
            "allowed: finite values in [0, 1]"
        )
    lo, hi = -MOTOR_CLIP_TOLERANCE, 1.0 + MOTOR_CLIP_TOLERANCE
    out = (arr < lo) | (arr > hi)
    if out.any():
        bad = np.argwhere(out)[0]
        raise ValueError(
            f"motor command [{bad[0]}, {bad[1]}] = {arr[tuple(bad)]!r} is outside [0, 1] "
            f"(values within {MOTOR_CLIP_TOLERANCE} of the range are clipped)"
        )
    return np.clip(arr, 0.0, 1.0)


def check_state_array(name: str, value: np.ndarray | None, n: int, width: int,
                      default: np.ndarray) -> np.ndarray:
    """Broadcast ``value`` (None, (width,) or (n, width)) to a finite float (n, width) array."""
    if value is None:
        return np.broadcast_to(np.asarray(default, dtype=float), (n, width)).copy()
    arr = np.asarray(value, dtype=float)
    if arr.shape == (width,):
        arr = np.broadcast_to(arr, (n, width))
    if arr.shape != (n, width):
        raise ValueError(f"{name} must have shape ({width},) or ({n}, {width}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains a non-finite value: {arr[~np.isfinite(arr)][0]!r}")
    return arr.copy()


def check_reset_arrays(h_landed: np.ndarray, pos: np.ndarray | None, euler: np.ndarray | None,
                       motors: np.ndarray | None, vel: np.ndarray | None,
                       rates: np.ndarray | None, *, floor: bool = True,
                       floor_name: str = "landed height",
                       check_pos: Callable[[np.ndarray], None] | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The start arrays of the M vehicles a plant's ``reset`` restarts, validated (both plants).

    Args:
        h_landed: CM height when landed of the M reset rows, m, (M,).
        pos, euler, vel, rates: None, (3,) or (M, 3) (NED m, rad, NED m/s, FRD rad/s); the
            default position is landed at the floor centre ``(0, 0, -h_landed)``, the others 0.
        motors: None (0) or (4,) / (M, 4) motor factors (:func:`check_motor_command`).
        floor: refuse positions below the landed height (``z > -h_landed``, NED).
        floor_name: how the error message calls that height.
        check_pos: a plant's own test of the (M, 3) positions (e.g. inside its chamber), run
            after the floor test and before the other arrays are checked.

    Returns:
        ``(pos, euler, vel, rates, motors)``, fresh float arrays (M, 3) x 4 and (M, 4).
    """
    m = h_landed.shape[0]
    p0 = check_state_array("pos", pos, m, 3, np.zeros(3))
    if pos is None:
        p0[:, 2] = -h_landed
    below = p0[:, 2] > -h_landed + _FLOOR_EPS
    if floor and below.any():
        k = int(np.argmax(below))
        raise ValueError(f"pos[{k}] z = {p0[k, 2]!r} m is below the {floor_name}; allowed: "
                         f"z <= -cm_height_landed = {-h_landed[k]!r} (NED, z down)")
    if check_pos is not None:
        check_pos(p0)
    e0 = check_state_array("euler", euler, m, 3, np.zeros(3))
    v0 = check_state_array("vel", vel, m, 3, np.zeros(3))
    w0 = check_state_array("rates", rates, m, 3, np.zeros(3))
    u0 = np.zeros((m, 4)) if motors is None else check_motor_command(motors, m)
    return p0, e0, v0, w0, u0
