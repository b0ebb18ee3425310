"""The analytic plant: the paper's eq. 1 for N vehicles at once, fixed-step RK4.

This is the fast twin of the MuJoCo plant and the plant the PSO tuning flies (the paper tuned on
"a purely mathematical model", section 3.4). It implements the rigid body of eq. 1:

* translation (world NED): ``m a = -T R e_z + m g e_z + F_drag + F_ext + F_payload``;
* rotation (body FRD): ``J w_dot = M - w x (J w) - K2 w|w| + M_ext + M_payload``; the
  ``w x (J w)`` term is eq. 1's ``q r (Jz - Jy)``, ``p r (Jx - Jz)``, ``p q (Jy - Jx)`` with
  Table 1 inertia;
* attitude: eq. 1 writes the ZYX Euler kinematics ``d(euler)/dt = W(euler) w``, singular at 90 deg
  pitch. Internally this plant integrates the rotation matrix ``R`` (body FRD -> world NED) with
  ``R_dot = R [w]x`` instead, which is singularity-free and mathematically the same motion;
  ``R`` is re-orthonormalised (Gram-Schmidt) every 8 control ticks and the State reports ZYX
  Euler angles via :func:`quadsmc_gym.frames.euler_from_rotmat`.

Forces and torques per physics substep (``physics_dt``, default 2 ms: 2 substeps per 250 Hz tick):

* motors: the shared :class:`~quadsmc_gym.plant.motors.MotorModel` (400 Hz PWM latch + first-order
  lag): ``target = latched(cmd, t_tick, t_sub)``, ``u = advance(target, physics_dt)``, then ``u``
  is held over the RK4 substep. Thrust ``T = Tmax u`` and anti-torque ``Q = Qmax u`` through
  :attr:`VehicleParams.wrench_matrix` (the one allocation matrix);
* ``drag="airspeed"`` (default, same model as the MuJoCo plant): quadratic drag on the airspeed
  ``v - wind`` with ``VehicleParams.drag_area`` (:func:`quadsmc_gym.world.aero.drag_force`), the
  wind evaluated once per tick at the CM (:attr:`AnalyticPlant.last_wind`);
  ``drag="paper"``: eq. 1's ``-K1 v|v|`` per world axis on *ground* velocity (the paper's purely
  mathematical model; the wind field is then still evaluated and reported, but exerts no force);
* rotational drag ``-K2 w|w|`` per body axis (both modes);
* optional ground effect: thrust (and the roll/pitch moments made of it) times
  :func:`~quadsmc_gym.world.aero.ground_effect_factor` of the rotor-hub height, evaluated at the
  start of each substep (the yaw reaction torque is not scaled);
* external force (world NED, at the CM) and torque (body FRD) hooks;
* payload (section 4.1's ball on a string), two models:

  - ``payload_model="quasistatic"`` (default): a hanging weight, force ``m_p g`` along world +z at
    the attach point (so a torque ``a x R^T (0, 0, m_p g)`` about the CM), applied only while the
    ball is lifted off the floor, i.e. while the attach-point altitude exceeds the string length
    (checked at the start of each substep). Quasi-static means **no swing**: the ball's inertia
    and pendulum dynamics are ignored; the vehicle mass stays ``m``.
  - ``payload_model="pendulum"``: the ball is a point mass with its own position/velocity states,
    hung on an elastic, tension-only string (a stiff spring-damper of natural frequency
    ``string_hz`` that goes slack when compressed), with gravity, drag on airspeed and a floor.
    The string force acts on the vehicle at the attach point. Swings freely, can go slack.

* the floor (``z = 0`` NED): the vehicle rests with its CM at ``z = -cm_height_landed``. Contact
  is deliberately simple: no penetration (a vehicle that reaches the floor height is put on it with
  zero velocity and rates: no bounce), friction holds it completely (position, attitude) while it
  is landed, and it takes off at the first substep whose net vertical force points up (thrust
  exceeds weight and loads). The landing gear geometry is not modelled beyond the CM height: a
  tilted vehicle rests tilted.

Two implementations of the tick, picked once at construction with
:func:`quadsmc_gym.kernels.kernels_enabled`: the compiled kernel
:func:`quadsmc_gym.kernels.analytic.analytic_tick` (default: one call per tick does the motor
latch and lag, every substep, the floor, the Gram-Schmidt pass and the State's arrays, vehicle by
vehicle), and the vectorised numpy code of this module (``QUADSMC_KERNELS=numpy``), the readable
reference. The kernel repeats the reference's IEEE operations in the same order, so both
integrate the same numbers (``tests/test_kernels_analytic.py``); :meth:`AnalyticPlant.derivatives`
always uses the numpy code.

Everything is batch-first: the state is a structure-of-arrays ``(rows, N)`` float64 block so every
numpy call works on contiguous rows of N vehicles; there is no per-vehicle Python loop. There is no
randomness inside the plant: a seed only reaches the wind field, and the same seed gives
bit-identical states. Vehicle i of a batch flies bit-identically to the same vehicle alone
(fixed-order sums, no BLAS).

Clocks and partial resets: :attr:`t` is the plant time since the last full reset;
:attr:`episode_t` (N,) is each vehicle's time since its own last reset. ``reset(..., ids=rows)``
restarts only those rows (state, motor model and PWM latch, pendulum ball, landed flag, their
wind rows and random streams); the others are untouched. Everything time-dependent per vehicle
(the wind field's time argument, the PWM latch phase, the every-8-ticks re-orthonormalisation)
runs on the vehicle's episode clock, so a vehicle reset in the middle of a batch flies exactly
as a vehicle alone from the same reset.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Sequence

import numpy as np

from quadsmc_gym import kernels
from quadsmc_gym.contracts import State, state_from_arrays
from quadsmc_gym.frames import euler_from_rotmat, euler_rate_matrix, rotmat_from_euler
from quadsmc_gym.kernels import analytic as _ka
from quadsmc_gym.plant.base import (
    check_motor_command,
    check_reset_arrays,
    check_state_array,
)
from quadsmc_gym.plant.motors import _EDGE_EPS, MotorModel
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.aero import AIR_DENSITY, ground_effect_factor
from quadsmc_gym.world.payload import Payload, payload_from_name
from quadsmc_gym.world.wind import WindField, check_ids, reset_field

__all__ = ["DRAG_MODELS", "PAYLOAD_MODELS", "AnalyticPlant"]

DRAG_MODELS = ("airspeed", "paper")
PAYLOAD_MODELS = ("quasistatic", "pendulum")

# Row layout of the state block X (rows, N).
_POS = slice(0, 3)
_VEL = slice(3, 6)
_ROT = slice(6, 15)  # R[i, j] at row 6 + 3 j + i: column j of R is the contiguous block C[j]
_W = slice(15, 18)
_BPOS = slice(18, 21)  # pendulum ball position, world NED, m
_BVEL = slice(21, 24)  # pendulum ball velocity, world NED, m/s
_NX_BODY = 18
_NX_PEND = 24

_CYC1 = np.array([1, 2, 0])  # (y, z, x): used for cross products component-wise
_CYC2 = np.array([2, 0, 1])  # (z, x, y)
_ROW2_CYC1 = np.array([11, 14, 8])  # rows of (R21, R22, R20) in the state block
_ROW2_CYC2 = np.array([14, 8, 11])  # rows of (R22, R20, R21)
_ORTHO_EVERY = 8  # ticks between Gram-Schmidt passes on R (RK4 drifts ~1e-16 per tick)
_FLOOR_EPS = 1e-9  # m: tolerance on "at or below the floor height"
# ground_effect_factor's defaults (the plant calls it with them; the kernel needs the numbers)
_GE_DEFAULTS = inspect.signature(ground_effect_factor).parameters
_GE_ROTOR_RADIUS = float(_GE_DEFAULTS["rotor_radius"].default)  # m
_GE_MAX_FACTOR = float(_GE_DEFAULTS["max_factor"].default)


def _check_n(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r} must be an integer >= 1")
    return int(n)


def _dot3(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None,
          tmp: np.ndarray | None = None) -> np.ndarray:
    """Column-wise dot product of two (3, N) blocks, (N,), summed in a fixed order.

    Used instead of ``einsum("in,in->n")``, whose SIMD kernel sums a contiguous (3, 1) block
    in another order than a strided (3, N) one: vehicle i's result must not depend on N.
    ``tmp`` (N,) is an optional scratch buffer (no allocation in the hot path).
    """
    out = np.multiply(a[0], b[0], out=out)
    tmp = np.multiply(a[1], b[1], out=tmp)
    out += tmp
    np.multiply(a[2], b[2], out=tmp)
    out += tmp
    return out


def _matvec3(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Per-vehicle ``m @ v`` for m (3, 3, N) [i, j, n] and v (3, N): (3, N), fixed order."""
    return m[:, 0] * v[0] + m[:, 1] * v[1] + m[:, 2] * v[2]


class AnalyticPlant:
    """N quadcopters under eq. 1, advanced one 250 Hz control tick per :meth:`step`.

    Args:
        n: number of vehicles.
        payload: None, ``"cm"``, ``"offset"`` or a :class:`~quadsmc_gym.world.payload.Payload`.
        vehicle: parameters shared by all vehicles (see :meth:`set_vehicles` for per-vehicle ones).
        wind: a :class:`~quadsmc_gym.world.wind.WindField` or None (still air).
        ground_effect: scale thrust by the ground-effect factor of the rotor-hub height.
        physics_dt: RK4 substep, s; must divide the control tick ``1 / vehicle.control_hz``.
            0.004 (one substep per tick) is about twice as fast and still accurate (RK4 error
            ~1e-8 over 0.5 s of tumbling flight), but samples the 400 Hz PWM latch only at the
            tick start, so a new command then waits a whole tick instead of 0-2.5 ms.
        pwm_rate_hz: ESC latch rate, Hz (default ``vehicle.pwm_rate_hz``; 0 or None: no latch).
        drag: ``"airspeed"`` (drag area on vel - wind) or ``"paper"`` (eq. 1's K1 on ground vel).
        payload_model: ``"quasistatic"`` (hanging weight, no swing) or ``"pendulum"``.
        string_hz: natural frequency of the pendulum string's stretch mode with the ball, Hz
            (stiffness ``k = m_p (2 pi string_hz)^2``); RK4 needs ``2 pi string_hz physics_dt``
            well below 2.8.
        string_damping: damping ratio of that stretch mode (acts only while the string is taut).
        floor: model the floor contact (False: free flight through z = 0, for analysis).
    """

    def __init__(self, n: int = 1, payload: str | Payload | None = None,
                 vehicle: VehicleParams = S500, wind: WindField | None = None,
                 ground_effect: bool = False, physics_dt: float = 0.002,
                 pwm_rate_hz: float | None = None, *, drag: str = "airspeed",
                 payload_model: str = "quasistatic", string_hz: float = 60.0,
                 string_damping: float = 0.7, floor: bool = True) -> None:
        self.n = _check_n(n)
        if not isinstance(vehicle, VehicleParams):
            raise ValueError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
        if wind is not None and not isinstance(wind, WindField):
            raise ValueError(f"wind must be a WindField or None, got {type(wind).__name__}")
        if drag not in DRAG_MODELS:
            raise ValueError(f"unknown drag model {drag!r}; allowed: {', '.join(DRAG_MODELS)}")
        if payload_model not in PAYLOAD_MODELS:
            raise ValueError(f"unknown payload_model {payload_model!r}; allowed: "
                             f"{', '.join(PAYLOAD_MODELS)}")
        self.dt = 1.0 / vehicle.control_hz
        if not (isinstance(physics_dt, (int, float)) and math.isfinite(physics_dt)
                and 0.0 < physics_dt <= self.dt):
            raise ValueError(f"physics_dt = {physics_dt!r} must be in (0, {self.dt}] s")
        n_sub = round(self.dt / physics_dt)
        if abs(n_sub * physics_dt - self.dt) > 1e-9 * self.dt:
            raise ValueError(f"physics_dt = {physics_dt!r} s must divide the control tick "
                             f"{self.dt} s (e.g. 0.004, 0.002, 0.001)")
        self.physics_dt = float(physics_dt)
        self.n_substeps = int(n_sub)
        if not (math.isfinite(string_hz) and string_hz > 0):
            raise ValueError(f"string_hz = {string_hz!r} must be finite and > 0")
        if 2.0 * math.pi * string_hz * self.physics_dt > 2.0:
            raise ValueError(
                f"string_hz = {string_hz} Hz is too stiff for physics_dt = {self.physics_dt} s "
                f"(need 2 pi string_hz physics_dt <= 2 for RK4; lower string_hz or physics_dt)")
        if not (math.isfinite(string_damping) and string_damping >= 0):
            raise ValueError(f"string_damping = {string_damping!r} must be finite and >= 0")
        self.vehicle = vehicle
        self.wind = wind
        self.ground_effect = bool(ground_effect)
        self.pwm_rate_hz = vehicle.pwm_rate_hz if pwm_rate_hz is None else pwm_rate_hz
        self.drag = drag
        self.payload_model = payload_model
        self.string_hz = float(string_hz)
        self.string_damping = float(string_damping)
        self.floor = bool(floor)
        self._payload_spec = payload
        payload_from_name(payload, vehicle)  # validates the name now, not at the first reset
        self._pendulum = payload is not None and payload_model == "pendulum"
        self._vehicles: list[VehicleParams] = [vehicle] * self.n
        self._pending_vehicles: list[VehicleParams] | None = None
        self._ext_force = np.zeros((3, self.n))
        self._ext_torque = np.zeros((3, self.n))
        # compiled per-tick path (quadsmc_gym.kernels.analytic) or the numpy reference below
        self._use_kernels = kernels.kernels_enabled()
        self._apply_vehicles()
        self.reset()

    # ------------------------------------------------------------------ configuration
    def set_vehicles(self, vehicles: Sequence[VehicleParams]) -> None:
        """Per-vehicle parameters (domain randomisation): a list of N VehicleParams.

        Takes effect at the next :meth:`reset`. Every vehicle must share ``control_hz`` (the
        plant has one control tick).
        """
        vs = list(vehicles)
        if len(vs) != self.n:
            raise ValueError(f"set_vehicles needs {self.n} VehicleParams, got {len(vs)}")
        for i, v in enumerate(vs):
            if not isinstance(v, VehicleParams):
                raise ValueError(f"vehicles[{i}] must be a VehicleParams, got {type(v).__name__}")
            if v.control_hz != self.vehicle.control_hz:
                raise ValueError(f"vehicles[{i}].control_hz = {v.control_hz} differs from the "
                                 f"plant's {self.vehicle.control_hz} Hz")
        self._pending_vehicles = vs

    def _apply_vehicles(self) -> None:
        """Stack the per-vehicle parameters into (N,) / (3, N) arrays."""
        vs = self._vehicles
        n = self.n

        def col(name: str) -> np.ndarray:
            return np.array([getattr(v, name) for v in vs], dtype=float)

        self._m = col("m")
        self._g = col("g")
        self._J = np.array([col("Jx"), col("Jy"), col("Jz")])  # (3, N)
        jx, jy, jz = self._J
        self._gyro = np.array([(jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz])  # (3, N)
        self._k2_over_j = col("K2") / self._J  # (3, N)
        self._k1_over_m = col("K1") / self._m  # (N,)
        self._drag_c = 0.5 * AIR_DENSITY * col("drag_area") / self._m  # (N,), 1/m
        self._rotor_z = col("rotor_z")
        self._h_landed = col("cm_height_landed")
        self._uniform = all(v == vs[0] for v in vs)
        # allocation columns: wrench (4, N) = sum_j cols[j] * u[:, j], cols (4, 4, N or 1).
        # An explicit elementwise sum (no BLAS): vehicle i's wrench is bit-identical for any N.
        if self._uniform:
            self._wrench_cols = np.ascontiguousarray(vs[0].wrench_matrix.T[:, :, None])
        else:
            self._wrench_cols = np.ascontiguousarray(
                np.stack([v.wrench_matrix for v in vs]).transpose(2, 1, 0))  # [j, row, n]
        self._wr = np.empty((4, n))
        self._wr_tmp = np.empty((4, n))
        self.motors = MotorModel(n, col("motor_tau"), self.pwm_rate_hz)
        # payload
        self._payload: Payload | None
        if self._payload_spec is None:
            self._payload = None
            self._attach = np.zeros((3, n))
            self._mp = np.zeros(n)
        else:
            pls = [payload_from_name(self._payload_spec, v) for v in vs]
            self._payload = pls[0]
            self._attach = np.array([p.attach for p in pls]).T.copy()  # (3, N) body FRD, m
            self._mp = np.array([p.mass for p in pls])
            self._p_len = np.array([p.length for p in pls])
            self._p_radius = np.array([p.radius for p in pls])
            self._p_drag_c = 0.5 * AIR_DENSITY * np.array([p.drag_area for p in pls]) / self._mp
            omega = 2.0 * math.pi * self.string_hz
            self._k_over_mp = np.full(n, omega**2)  # string stiffness / ball mass, 1/s^2
            self._c_over_mp = np.full(n, 2.0 * self.string_damping * omega)  # 1/s
        self._a_cyc1 = self._attach[_CYC1]
        self._a_cyc2 = self._attach[_CYC2]
        nx = _NX_PEND if self._pendulum else _NX_BODY
        # preallocated work buffers (the RK4 loop allocates as little as numpy allows)
        self._X = np.zeros((nx, n))
        self._Xs = np.empty((nx, n))
        self._k = [np.empty((nx, n)) for _ in range(4)]
        self._b3a = np.empty((3, n))
        self._b3b = np.empty((3, n))
        self._b9 = np.empty((3, 3, n))
        self._c5 = np.empty((15, n))
        self._w5 = np.empty((5, n))
        self._build_view_cache()
        self._b1 = np.empty(n)
        self._b1t = np.empty(n)
        self._acc_z_start = np.zeros(n)  # d(vz)/dt at the start of the last substep, m/s^2
        self._thrust_over_m = np.zeros(n)  # -T/m, m/s^2 (negative: along -body z)
        self._alpha_const = np.zeros((3, n))  # rad/s^2 held over a substep
        self._acc_const = np.zeros((3, n))  # m/s^2 held over a substep
        self._lifted = np.zeros(n)  # 1.0 where the quasi-static payload hangs
        self._wind_t = np.zeros((3, n))  # wind at the CM this tick, (3, N)
        if self._use_kernels:
            self._build_kernel_params()

    def _build_kernel_params(self) -> None:
        """The compiled path's parameter block P (N, N_PARAMS), vehicle-major, and its
        configuration vector (layouts in quadsmc_gym.kernels.analytic). Every entry is the
        reference path's own number (same numpy expressions), so both paths integrate with the
        same constants."""
        n = self.n
        P = np.zeros((n, _ka.N_PARAMS))
        P[:, _ka.P_M] = self._m
        P[:, _ka.P_G] = self._g
        P[:, _ka.P_J:_ka.P_J + 3] = self._J.T
        P[:, _ka.P_GYRO:_ka.P_GYRO + 3] = self._gyro.T
        P[:, _ka.P_K2_OVER_J:_ka.P_K2_OVER_J + 3] = self._k2_over_j.T
        P[:, _ka.P_K1_OVER_M] = self._k1_over_m
        P[:, _ka.P_DRAG_C] = self._drag_c
        P[:, _ka.P_ROTOR_Z] = self._rotor_z
        P[:, _ka.P_H_LANDED] = self._h_landed
        # wrench_cols[j, row, n] = wrench_matrix[row, j] -> P[n, P_WRENCH + 4 row + j]
        cols = np.broadcast_to(self._wrench_cols, (4, 4, n))
        P[:, _ka.P_WRENCH:_ka.P_WRENCH + 16] = cols.transpose(2, 1, 0).reshape(n, 16)
        P[:, _ka.P_ATTACH:_ka.P_ATTACH + 3] = self._attach.T
        if self._payload is not None:
            P[:, _ka.P_MP] = self._mp
            P[:, _ka.P_P_LEN] = self._p_len
            P[:, _ka.P_P_RADIUS] = self._p_radius
            P[:, _ka.P_P_DRAG_C] = self._p_drag_c
            P[:, _ka.P_K_OVER_MP] = self._k_over_mp
            P[:, _ka.P_C_OVER_MP] = self._c_over_mp
        P[:, _ka.P_EXT_FORCE:_ka.P_EXT_FORCE + 3] = self._ext_force.T
        P[:, _ka.P_EXT_TORQUE:_ka.P_EXT_TORQUE + 3] = self._ext_torque.T
        P[:, _ka.P_ALPHA] = self.motors.lag_factor(self.physics_dt)
        self._kP = P
        cfg = np.zeros(_ka.N_CFG)
        cfg[_ka.C_NSUB] = self.n_substeps
        cfg[_ka.C_H] = self.physics_dt
        cfg[_ka.C_DT] = self.dt
        cfg[_ka.C_PWM_PERIOD] = self.motors.pwm_period
        cfg[_ka.C_EDGE_EPS] = _EDGE_EPS
        cfg[_ka.C_DRAG_PAPER] = float(self.drag == "paper")
        if self._payload is None:
            self._kmode = _ka.PAYLOAD_NONE
        elif self._pendulum:
            self._kmode = _ka.PAYLOAD_PENDULUM
        else:
            self._kmode = _ka.PAYLOAD_QUASISTATIC
        cfg[_ka.C_PAYLOAD] = self._kmode
        cfg[_ka.C_GE] = float(self.ground_effect)
        cfg[_ka.C_FLOOR] = float(self.floor)
        cfg[_ka.C_GE_RADIUS] = _GE_ROTOR_RADIUS
        cfg[_ka.C_GE_INV_MAX] = 1.0 / _GE_MAX_FACTOR
        self._kcfg = cfg
        self._kout_rows = _ka.OUT_PPOS + (2 if self._payload is not None else 0)

    def set_external_wrench(self, force_ned: np.ndarray | None = None,
                            torque_frd: np.ndarray | None = None) -> None:
        """Extra force (N, 3) [N, world NED, at the CM] and torque (N, 3) [N m, body FRD], held
        until changed; None clears that part. A (3,) array applies to every vehicle."""
        self._ext_force = check_state_array("force_ned", force_ned, self.n, 3, np.zeros(3)).T.copy()
        self._ext_torque = check_state_array("torque_frd", torque_frd, self.n, 3,
                                             np.zeros(3)).T.copy()
        if self._use_kernels:
            self._kP[:, _ka.P_EXT_FORCE:_ka.P_EXT_FORCE + 3] = self._ext_force.T
            self._kP[:, _ka.P_EXT_TORQUE:_ka.P_EXT_TORQUE + 3] = self._ext_torque.T

    # ------------------------------------------------------------------ reset / state
    def reset(self, seed: int | Sequence[int] | None = None, pos: np.ndarray | None = None,
              euler: np.ndarray | None = None, motors: np.ndarray | None = None,
              ids: np.ndarray | Sequence[int] | None = None, *, vel: np.ndarray | None = None,
              rates: np.ndarray | None = None) -> State:
        """Restart every vehicle (``ids=None``) or only rows ``ids``; returns the State (all N).

        Args:
            seed: seeds the wind field (the plant itself draws nothing): an int, a Generator, or
                one seed per reset row (a sequence; row i's wind then depends on its seed only).
            pos: CM positions (M, 3) or (3,), world NED, m, for the M reset rows; default landed
                at the floor centre ``(0, 0, -cm_height_landed)``. Below the floor is an error.
            euler: ZYX Euler angles (M, 3) or (3,), rad; default level, yaw 0.
            motors: initial motor factors (M, 4) or (4,) in [0, 1] (the motor lag and the PWM
                latch start there); default 0.
            ids: rows to restart (indices or an (N,) bool mask); None: all. The other rows keep
                their state, motor model, latch, wind state and clock; vehicle parameters given
                by :meth:`set_vehicles` take effect for the reset rows only (the others' stay
                pending for their next reset).
            vel: initial CM velocities (M, 3), world NED, m/s (plant-specific extra; default 0).
            rates: initial body rates (M, 3), FRD, rad/s (plant-specific extra; default 0).
        """
        n = self.n
        rows = np.arange(n) if ids is None else check_ids(ids, n)
        full = ids is None
        m = rows.size
        if self._pending_vehicles is not None:
            self._take_pending(rows, full)
        h_landed = self._h_landed[rows]
        p0, e0, v0, w0, u0 = check_reset_arrays(h_landed, pos, euler, motors, vel, rates,
                                                floor=self.floor, floor_name="floor height")
        X = self._X
        if full:
            X[...] = 0.0
            self._tick = 0
            self._ep_tick = np.zeros(n, dtype=np.int64)
        else:
            X[:, rows] = 0.0
            self._ep_tick[rows] = 0
        X[_POS, rows] = p0.T
        X[_VEL, rows] = v0.T
        X[_ROT, rows] = rotmat_from_euler(e0).transpose(0, 2, 1).reshape(m, 9).T
        X[_W, rows] = w0.T
        self._same_clock = bool((self._ep_tick == self._ep_tick[0]).all())
        self.motors.reset(u0, None if full else rows)
        landed = (p0[:, 2] >= -h_landed - _FLOOR_EPS) & self.floor
        if full:
            self._landed = landed
        else:
            self._landed[rows] = landed
        lr = rows[landed]
        if lr.size:
            X[_VEL, lr] = 0.0
            X[_W, lr] = 0.0
        if self.wind is not None and m:
            reset_field(self.wind, n, seed, None if full else rows)
        if full:
            self._update_wind()
        elif m:
            # every row is asked (the field's API is all rows); only the reset rows' last_wind
            # changes: the others keep the wind of their last tick. Stateful built-in fields
            # return the others' next-tick value again at the next step (same time, no draw).
            keep = self._wind_t.copy()
            self._update_wind()
            keep[:, rows] = self._wind_t[:, rows]
            self._wind_t[...] = keep
        if self._pendulum:
            self._init_ball(rows)
        self._state = self._make_state()
        return self._state

    def _take_pending(self, rows: np.ndarray, full: bool) -> None:
        """Move the pending per-vehicle parameters of ``rows`` into force (all rows on a full
        reset), rebuilding the parameter arrays but keeping the other rows' state."""
        pending = self._pending_vehicles
        assert pending is not None
        if full:
            self._vehicles = pending
            self._pending_vehicles = None
            self._apply_vehicles()
            return
        new = list(self._vehicles)
        for i in rows.tolist():
            new[i] = pending[i]
        if all(p is v or p == v for p, v in zip(pending, new, strict=True)):
            self._pending_vehicles = None
        if new == self._vehicles:
            return
        saved = (self._X.copy(), self.motors.u.copy(), self.motors._prev_cmd.copy(),
                 self._landed.copy(), self._wind_t.copy())
        self._vehicles = new
        self._apply_vehicles()
        x, u, prev, landed, wind = saved
        self._X[...] = x
        self.motors.u[...] = u
        self.motors._prev_cmd[...] = prev
        self._landed = landed
        self._wind_t[...] = wind

    def _init_ball(self, rows: np.ndarray) -> None:
        """Hang each ball of ``rows`` at rest in equilibrium under its attach point (or on the
        floor)."""
        X = self._X
        a_world = _matvec3(self._rot(X), self._attach)
        b = X[_POS] + a_world
        b[2] += self._p_len + self._g / self._k_over_mp  # static stretch m g / k
        b[2] = np.minimum(b[2], -self._p_radius)
        X[_BPOS, rows] = b[:, rows]
        X[_BVEL, rows] = 0.0

    @property
    def t(self) -> float:
        """Simulation time since the last full reset, s."""
        return self._tick * self.dt

    @property
    def episode_t(self) -> np.ndarray:
        """Each vehicle's time since its own last reset, s, (N,)."""
        return self._ep_tick * self.dt

    def _clock(self) -> float | np.ndarray:
        """The vehicles' episode time for the wind and the PWM latch: a float while every
        vehicle's clock agrees (bit-identical to the (N,) array the built-in fields would get),
        else (N,)."""
        return float(self._ep_tick[0]) * self.dt if self._same_clock else self._ep_tick * self.dt

    @property
    def state(self) -> State:
        """The current truth State."""
        return self._state

    @property
    def landed(self) -> np.ndarray:
        """Per-vehicle flag: resting on the floor (held by friction), (N,) bool."""
        return self._landed.copy()

    @property
    def last_wind(self) -> np.ndarray:
        """Wind velocity at each CM used for the last tick, world NED, m/s, (N, 3)."""
        return self._wind_t.T.copy()

    @property
    def vehicles(self) -> list[VehicleParams]:
        """The per-vehicle parameters in use (length N)."""
        return list(self._vehicles)

    def _update_wind(self) -> None:
        if self.wind is None:
            self._wind_t[...] = 0.0
            return
        w = np.asarray(self.wind.velocity(self._clock(), self._X[_POS].T), dtype=float)
        if w.shape != (self.n, 3) or not np.isfinite(w).all():
            raise ValueError(f"wind field returned {w.shape} / non-finite values; need finite "
                             f"(N, 3) = ({self.n}, 3)")
        self._wind_t[...] = w.T

    def _make_state(self) -> State:
        if self._use_kernels:
            out, mot = np.empty((self._kout_rows, self.n, 3)), np.empty((self.n, 4))
            _ka.analytic_state(self._X, self._kP, self._kmode, self.motors.u, out, mot)
            return self._state_from_out(out, mot)
        X = self._X
        n = self.n
        rot = X[_ROT].reshape(3, 3, n).transpose(2, 1, 0)  # (N, 3, 3) R[n, i, j]
        if self._payload is None:
            ppos = pvel = None
        elif self._pendulum:
            ppos, pvel = X[_BPOS].T.copy(), X[_BVEL].T.copy()
        else:
            ppos, pvel = self._quasistatic_ball()
        return State(
            t=self.t,
            pos=X[_POS].T.copy(),
            vel=X[_VEL].T.copy(),
            euler=euler_from_rotmat(rot),
            rates=X[_W].T.copy(),
            motors=self.motors.u.copy(),
            payload_pos=ppos,
            payload_vel=pvel,
        )

    def _state_from_out(self, out: np.ndarray, mot: np.ndarray) -> State:
        """The State made of the kernel's fresh output arrays ``out`` (K, N, 3) and ``mot``
        (N, 4) (allocated per tick; nothing in them is shared with the plant). Its (N, 3)
        arrays are C-contiguous views of ``out``."""
        if self._kmode == _ka.PAYLOAD_NONE:
            ppos = pvel = None
        else:
            ppos, pvel = out[_ka.OUT_PPOS], out[_ka.OUT_PVEL]
        return state_from_arrays(self.t, out[_ka.OUT_POS], out[_ka.OUT_VEL], out[_ka.OUT_EULER],
                                 out[_ka.OUT_RATES], mot, ppos, pvel)

    def _quasistatic_ball(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the quasi-static ball is drawn: straight below the attach point (on the floor
        when the string is slack); velocity of the attach point. (N, 3) each."""
        X = self._X
        R = self._rot(X)
        a_world = _matvec3(R, self._attach)
        w_x_a = np.cross(X[_W].T, self._attach.T).T
        a_vel = X[_VEL] + _matvec3(R, w_x_a)
        b = X[_POS] + a_world
        b[2] = np.minimum(b[2] + self._p_len, -self._p_radius)
        return b.T.copy(), a_vel.T.copy()

    # ------------------------------------------------------------------ dynamics
    def _prepare_substep(self, u: np.ndarray) -> None:
        """Forces and torques held over one RK4 substep with motor factors ``u`` (N, 4)."""
        X = self._X
        cols, uT = self._wrench_cols, u.T
        wr, tmp = self._wr, self._wr_tmp  # (4, N): thrust N, Mx, My, Mz N m
        np.multiply(cols[0], uT[0], out=wr)
        for j in (1, 2, 3):
            np.multiply(cols[j], uT[j], out=tmp)
            wr += tmp
        thrust = wr[0]
        torque = wr[1:4]
        if self.ground_effect:
            # rotor-hub height above the floor: -(z + (R (0, 0, rotor_z))_z)
            h = -(X[2] + X[14] * self._rotor_z)
            ge = ground_effect_factor(h)
            thrust = thrust * ge
            torque = torque.copy()
            torque[0:2] *= ge
        np.divide(thrust, self._m, out=self._thrust_over_m)
        np.negative(self._thrust_over_m, out=self._thrust_over_m)
        np.add(torque, self._ext_torque, out=self._alpha_const)
        self._alpha_const /= self._J
        np.divide(self._ext_force, self._m, out=self._acc_const)
        self._acc_const[2] += self._g
        if self._payload is not None and not self._pendulum:
            # attach-point altitude > string length: the ball hangs (quasi-static weight)
            a_alt = -(X[2] + X[8] * self._attach[0] + X[11] * self._attach[1]
                      + X[14] * self._attach[2])
            self._lifted = (a_alt > self._p_len).astype(float)
            w_p = self._mp * self._g * self._lifted  # N
            self._acc_const[2] += w_p / self._m
            # torque a x (R^T (0, 0, W)) = W a x R[2, :]; fold W / J into the constants
            self._qs_c1 = self._a_cyc1 * (w_p / self._J)
            self._qs_c2 = self._a_cyc2 * (w_p / self._J)

    @staticmethod
    def _state_views(X: np.ndarray) -> tuple[np.ndarray, ...]:
        """Views of a state block used by _rhs: vel, rates, R e_z (column 2 of R), R (9 rows),
        columns 0-1 of R (6 rows), rates p and q."""
        return X[_VEL], X[_W], X[12:15], X[_ROT], X[6:12], X[15:17]

    @staticmethod
    def _deriv_views(K: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
        """Views of a derivative block written by _rhs: acceleration, R_dot as (3, 3, N), w_dot."""
        return K[_VEL], K[_ROT].reshape(3, 3, n), K[_W]

    def _build_view_cache(self) -> None:
        """Precompute the views of the persistent buffers (numpy view creation is ~0.2 us each,
        which adds up over 8 right-hand sides per tick)."""
        n = self.n
        self._xv = {id(a): self._state_views(a) for a in (self._X, self._Xs)}
        self._kv = {id(a): self._deriv_views(a, n) for a in self._k}
        c5, w5 = self._c5, self._w5
        self._cyc_views = (c5[0:9], c5[9:15], c5[3:12].reshape(3, 3, n),
                           c5[6:15].reshape(3, 3, n), w5[0:3], w5[3:5], w5[2:5, None, :],
                           w5[1:4, None, :], w5[1:4], w5[2:5])

    def _rhs(self, X: np.ndarray, K: np.ndarray) -> None:
        """Write dX/dt into K for the state block X (both (rows, N)), forces from
        _prepare_substep. Position rows are neither read nor written (the fast RK4 path updates
        position in closed form); the pendulum path handles them itself."""
        xv = self._xv.get(id(X))
        v, w, rez, rot, rot01, pq = xv if xv is not None else self._state_views(X)
        kv = self._kv.get(id(K))
        acc, Cd, wd = kv if kv is not None else self._deriv_views(K, self.n)
        b3a, b1 = self._b3a, self._b1
        # --- translation
        np.multiply(rez, self._thrust_over_m, out=acc)  # thrust along -body z (R e_z)
        acc += self._acc_const
        if self.drag == "airspeed":
            if self.wind is None:
                va = v
            else:
                va = np.subtract(v, self._wind_t, out=self._b3b)
            _dot3(va, va, out=b1, tmp=self._b1t)
            np.sqrt(b1, out=b1)
            b1 *= self._drag_c
            np.multiply(va, b1, out=b3a)
            acc -= b3a
        else:  # eq. 1: -(K1/m) v|v| per axis, ground velocity
            np.abs(v, out=b3a)
            b3a *= v
            b3a *= self._k1_over_m
            acc -= b3a
        # --- attitude: R_dot = R [w]x; column j of R_dot is C[j+1] w[j+2] - C[j+2] w[j+1],
        # using cyclic copies (c0, c1, c2, c0, c1) and (p, q, r, p, q) so all are plain views
        c5a, c5b, c_1, c_2, w5a, w5b, w_2b, w_1b, w_1, w_2 = self._cyc_views
        np.copyto(c5a, rot)
        np.copyto(c5b, rot01)
        np.copyto(w5a, w)
        np.copyto(w5b, pq)
        np.multiply(c_1, w_2b, out=Cd)
        np.multiply(c_2, w_1b, out=self._b9)
        Cd -= self._b9
        # --- rotation: J w_dot = M - w x Jw - K2 w|w|
        np.multiply(w_1, w_2, out=wd)  # (q r, r p, p q)
        wd *= self._gyro
        np.abs(w, out=b3a)
        b3a *= w
        b3a *= self._k2_over_j
        wd -= b3a
        wd += self._alpha_const
        if self._payload is not None:
            if self._pendulum:
                self._rhs_pendulum(X, K)
            else:
                # R^T e_z (row 2 of R) in body FRD is X[8], X[11], X[14]; torque W a x (R^T e_z)
                np.take(X, _ROW2_CYC2, axis=0, out=b3a)  # (r22, r20, r21)
                b3a *= self._qs_c1
                wd += b3a
                np.take(X, _ROW2_CYC1, axis=0, out=b3a)  # (r21, r22, r20)
                b3a *= self._qs_c2
                wd -= b3a

    def _rhs_pendulum(self, X: np.ndarray, K: np.ndarray) -> None:
        """Ball on an elastic tension-only string: ball states and the reaction on the body."""
        C = X[_ROT].reshape(3, 3, self.n)  # C[j] = column j of R
        a = self._attach
        wxa = self._attach_cross(X[_W])  # w x a, body FRD
        a_pos = X[_POS] + C[0] * a[0] + C[1] * a[1] + C[2] * a[2]
        a_vel = X[_VEL] + C[0] * wxa[0] + C[1] * wxa[1] + C[2] * wxa[2]
        d = X[_BPOS] - a_pos
        dist = np.sqrt(_dot3(d, d))
        e = d / np.maximum(dist, 1e-9)
        stretch = dist - self._p_len
        sdot = _dot3(X[_BVEL] - a_vel, e)
        # tension per unit ball mass, m/s^2; zero while slack, never pushes
        ten = np.maximum(self._k_over_mp * stretch + self._c_over_mp * sdot, 0.0)
        ten *= stretch > 0.0
        np.copyto(K[_BPOS], X[_BVEL])
        bacc = K[_BVEL]
        np.multiply(e, -ten, out=bacc)
        bacc[2] += self._g
        va = X[_BVEL] - self._wind_t
        bacc -= va * (np.sqrt(_dot3(va, va)) * self._p_drag_c)
        # reaction on the vehicle: + m_p ten e (world NED) at the attach point
        f = e * (ten * self._mp)
        K[_VEL] += f / self._m
        fb = np.stack([_dot3(C[0], f), _dot3(C[1], f), _dot3(C[2], f)])  # R^T f, body FRD
        K[_W] += (self._a_cyc1 * fb[_CYC2] - self._a_cyc2 * fb[_CYC1]) / self._J

    def _attach_cross(self, w: np.ndarray) -> np.ndarray:
        """w x a (3, N), body FRD."""
        return w[_CYC1] * self._a_cyc2 - w[_CYC2] * self._a_cyc1

    def _rk4(self, h: float) -> None:
        """One RK4 substep of length h (s) with the substep constants already prepared.

        Without a pendulum the right-hand side does not depend on position, so RK4's position
        update is exact in closed form: p += h v0 + h^2/6 (a1 + a2 + a3) (a_i: stage
        accelerations); only velocity, attitude and rates (rows 3:18) go through the stages.
        """
        X, Xs = self._X, self._Xs
        k1, k2, k3, k4 = self._k
        if self._pendulum:
            lo = 0
        else:
            lo = 3
        Y, Ys = X[lo:], Xs[lo:]
        K1, K2, K3, K4 = k1[lo:], k2[lo:], k3[lo:], k4[lo:]
        if self._pendulum:
            np.copyto(k1[_POS], X[_VEL])
        self._rhs(X, k1)
        np.copyto(self._acc_z_start, k1[5])  # for the take-off test of landed vehicles
        np.multiply(K1, 0.5 * h, out=Ys)
        Ys += Y
        if self._pendulum:
            np.copyto(k2[_POS], Xs[_VEL])
        self._rhs(Xs, k2)
        np.multiply(K2, 0.5 * h, out=Ys)
        Ys += Y
        if self._pendulum:
            np.copyto(k3[_POS], Xs[_VEL])
        self._rhs(Xs, k3)
        np.multiply(K3, h, out=Ys)
        Ys += Y
        if self._pendulum:
            np.copyto(k4[_POS], Xs[_VEL])
        self._rhs(Xs, k4)
        if not self._pendulum:
            b = self._b3a
            np.add(k1[_VEL], k2[_VEL], out=b)
            b += k3[_VEL]
            b *= h / 6.0
            b += X[_VEL]
            b *= h  # h v0 + (h^2 / 6)(a1 + a2 + a3)
            X[_POS] += b
        K2 += K3
        K2 *= 2.0
        K1 += K2
        K1 += K4
        K1 *= h / 6.0
        Y += K1

    def _floor_contact(self, x_before: np.ndarray | None, acc_z_start: np.ndarray) -> None:
        """Apply the floor after a substep (see the module docstring)."""
        X = self._X
        if x_before is not None:
            # landed vehicles whose net vertical force still points down stay put
            stay = self._landed & (acc_z_start >= 0.0)
            if stay.any():
                X[:_NX_BODY, stay] = x_before[:_NX_BODY, stay]
                X[_VEL][:, stay] = 0.0
                X[_W][:, stay] = 0.0
            self._landed &= stay
        floor_z = -self._h_landed
        hit = X[2] > floor_z
        if hit.any():
            X[2, hit] = floor_z[hit]
            X[_VEL][:, hit] = 0.0
            X[_W][:, hit] = 0.0
            self._landed |= hit
        if self._pendulum:
            bz = -self._p_radius
            bh = X[20] > bz
            if bh.any():
                X[20, bh] = bz[bh]
                X[_BVEL][:, bh] = 0.0

    def _orthonormalise(self, rows: np.ndarray | None = None) -> None:
        """Gram-Schmidt on the columns of R (removes RK4's slow drift off SO(3)), for all
        vehicles or the bool mask ``rows``."""
        C = self._X[_ROT].reshape(3, 3, self.n)  # C[j] = column j
        if rows is not None:
            C = C[:, :, rows]
        c0 = C[0] / np.sqrt(_dot3(C[0], C[0]))
        c1 = C[1] - c0 * _dot3(c0, C[1])
        c1 /= np.sqrt(_dot3(c1, c1))
        c2 = c0[_CYC1] * c1[_CYC2] - c0[_CYC2] * c1[_CYC1]
        if rows is None:
            C[0] = c0
            C[1] = c1
            C[2] = c2
        else:
            self._X[_ROT, :][:, rows] = np.concatenate([c0, c1, c2])

    def _rot(self, X: np.ndarray) -> np.ndarray:
        """View of R (3, 3, N), R[i, j], body FRD -> world NED, from a state block."""
        return X[_ROT].reshape(3, 3, self.n).transpose(1, 0, 2)

    def step(self, motors: np.ndarray) -> State:
        """Advance one control tick with motor commands (N, 4) in [0, 1]; returns the State."""
        if self._use_kernels:
            return self._step_kernel(motors)
        cmd = check_motor_command(motors, self.n)
        t_tick = self._clock()  # per-vehicle episode time: the PWM latch phase is the vehicle's
        self._update_wind()
        h = self.physics_dt
        for i in range(self.n_substeps):
            t_sub = t_tick + i * h
            target = self.motors.latched(cmd, t_tick, t_sub)
            u = self.motors.advance(target, h)
            self._prepare_substep(u)
            if self.floor and self._landed.any():
                x_before = self._X.copy()
                self._rk4(h)
                self._floor_contact(x_before, self._acc_z_start)
            else:
                self._rk4(h)
                if self.floor:
                    self._floor_contact(None, self._acc_z_start)
        self.motors.end_tick(cmd)
        self._tick += 1
        self._ep_tick += 1
        if self._same_clock:
            if self._ep_tick[0] % _ORTHO_EVERY == 0:
                self._orthonormalise()
        else:
            due = self._ep_tick % _ORTHO_EVERY == 0
            if due.any():
                self._orthonormalise(None if due.all() else due)
        self._state = self._make_state()
        return self._state

    def _step_kernel(self, motors: np.ndarray) -> State:
        """:meth:`step` through the compiled kernel (same behaviour as the numpy path)."""
        n = self.n
        if (type(motors) is np.ndarray and motors.dtype == np.float64
                and motors.shape == (n, 4) and motors.flags.c_contiguous
                and _ka.motor_command_ok(motors)):
            cmd = motors  # valid as given: check_motor_command would return an equal copy
        else:
            cmd = check_motor_command(motors, n)  # raises, or clips within the tolerance
        self._update_wind()
        out, mot = np.empty((self._kout_rows, n, 3)), np.empty((n, 4))
        bad = _ka.analytic_tick(self._X, self._kP, self._kcfg, cmd, self.motors.u,
                                self.motors._prev_cmd, self._wind_t, self._ep_tick,
                                self._landed, out, mot)
        if bad >= 0:
            # the message ground_effect_factor gives on the reference path
            raise ValueError(f"rotor height contains a non-finite value: {out[0, 0, 0]!r}")
        self._tick += 1
        self._state = self._state_from_out(out, mot)
        return self._state

    # ------------------------------------------------------------------ analysis helpers
    def derivatives(self, motor_factors: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Right-hand side of eq. 1 at the current state with motor factors held at
        ``motor_factors`` (N, 4) (default: the applied ones), ignoring the floor.

        Returns ``acc`` (N, 3) world NED m/s^2, ``rates_dot`` (N, 3) body FRD rad/s^2 and
        ``euler_dot`` (N, 3) rad/s (eq. 1's W(euler) w). Does not change the state.
        """
        u = self.motors.u if motor_factors is None else check_motor_command(motor_factors, self.n)
        self._prepare_substep(u)
        k = np.empty_like(self._X)
        self._rhs(self._X, k)
        euler = self._state.euler
        return {
            "acc": k[_VEL].T.copy(),
            "rates_dot": k[_W].T.copy(),
            "euler_dot": np.einsum("nij,nj->ni", euler_rate_matrix(euler), self._X[_W].T),
        }

    def describe(self) -> dict[str, object]:
        """Configuration summary (for logs and benchmark JSON)."""
        return {
            "plant": "analytic",
            "n": self.n,
            "dt_s": self.dt,
            "physics_dt_s": self.physics_dt,
            "substeps": self.n_substeps,
            "drag": self.drag,
            "payload": None if self._payload is None else dataclasses.asdict(self._payload),
            "payload_model": self.payload_model if self._payload is not None else None,
            "ground_effect": self.ground_effect,
            "floor": self.floor,
            "wind": None if self.wind is None else type(self.wind).__name__,
            "pwm_rate_hz": self.pwm_rate_hz,
        }
