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

The tick is written once, compiled (:func:`analytic_tick`: per vehicle the motor latch and lag
of :mod:`~quadsmc_gym.plant.motors`, every substep, the floor, the Gram-Schmidt pass and the
State's arrays); :meth:`AnalyticPlant.derivatives` evaluates the same compiled right-hand side
(:func:`_rhs`). ``NUMBA_DISABLE_JIT=1`` runs it as plain Python for debugging.

Everything is batch-first: one :data:`ANALYTIC_STATE` record and one :data:`ANALYTIC_PARAMS`
record per vehicle, (N,) structured arrays, and the compiled tick loops over the vehicles.
There is no randomness inside the plant: a seed only reaches the wind field, and the same seed gives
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
import math
from collections.abc import Sequence

import numpy as np

from quadsmc_gym._threads import SingleThreaded
from quadsmc_gym.contracts import State, state_from_arrays
from quadsmc_gym.frames import euler_rate_matrix, rotmat_from_euler
from quadsmc_gym.jit import Kernel, inline, njit
from quadsmc_gym.plant.base import (
    KernelTicks,
    PlantKernels,
    check_motor_command,
    check_reset_arrays,
    check_state_array,
)
from quadsmc_gym.plant.motors import (
    MotorModel,
    motor_command_ok,
    motor_end_tick,
    motor_substep,
    pwm_latch_new,
)
from quadsmc_gym.validation import bool_flag
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.aero import (
    AIR_DENSITY,
    GROUND_EFFECT_MAX,
    ROTOR_RADIUS,
    drag_scale,
    ground_effect_gain,
)
from quadsmc_gym.world.chamber import CHAMBER
from quadsmc_gym.world.lab import RealVehicle, World, get_world
from quadsmc_gym.world.payload import Payload, payload_from_name
from quadsmc_gym.world.rotors import (
    LOAD_WIDTH,
    check_reals,
    fan_records,
    rotor_thrust,
    rotor_tick,
)
from quadsmc_gym.world.wind import NoWind, WindField, check_ids, reset_field

__all__ = ["ANALYTIC_CONFIG", "ANALYTIC_PARAMS", "ANALYTIC_STATE", "DRAG_MODELS",
           "PAYLOAD_MODELS", "AnalyticPlant", "analytic_derivatives", "analytic_state",
           "analytic_tick"]

DRAG_MODELS = ("airspeed", "paper")
PAYLOAD_MODELS = ("quasistatic", "pendulum")

_F8 = np.float64
ANALYTIC_PARAMS = np.dtype([
    ("m", _F8),                  # mass, kg
    ("g", _F8),                  # gravity, m/s^2
    ("J", _F8, (3,)),            # Jx, Jy, Jz, kg m^2
    ("gyro", _F8, (3,)),         # ((Jy-Jz)/Jx, (Jz-Jx)/Jy, (Jx-Jy)/Jz)
    ("k2_over_j", _F8, (3,)),    # K2 / J, 1/rad
    ("k1_over_m", _F8),          # K1 / m (eq. 1's drag), 1/m
    ("drag_c", _F8),             # 1/2 rho CdA / m, 1/m
    ("rotor_z", _F8),            # rotor-hub z in body FRD, m
    ("h_landed", _F8),           # CM height when landed, m
    ("wrench", _F8, (4, 4)),     # VehicleParams.wrench_matrix: (T, Mx, My, Mz) = W @ u
    ("attach", _F8, (3,)),       # payload attach point, body FRD, m
    ("mp", _F8),                 # payload mass, kg
    ("p_len", _F8),              # string length, m
    ("p_radius", _F8),           # ball radius, m
    ("p_drag_c", _F8),           # 1/2 rho CdA_ball / m_p, 1/m
    ("k_over_mp", _F8),          # string stiffness / ball mass, 1/s^2
    ("c_over_mp", _F8),          # string damping / ball mass, 1/s
    ("ext_force", _F8, (3,)),    # external force, world NED, N
    ("ext_torque", _F8, (3,)),   # external torque, body FRD, N m
], align=True)
"""One vehicle's parameters (and its external-wrench hook) as the compiled tick reads them."""

ANALYTIC_STATE = np.dtype([
    ("pos", _F8, (3,)),          # CM position, world NED, m
    ("vel", _F8, (3,)),          # CM velocity, world NED, m/s
    ("rot", _F8, (3, 3)),        # R[i, j], body FRD -> world NED
    ("rates", _F8, (3,)),        # body rates, FRD, rad/s
    ("ball_pos", _F8, (3,)),     # pendulum ball position, world NED, m
    ("ball_vel", _F8, (3,)),     # pendulum ball velocity, world NED, m/s
    ("landed", np.bool_),        # resting on the floor, held by friction
], align=True)
"""One vehicle's integrated state."""

ANALYTIC_CONFIG = np.dtype([
    ("nsub", np.int64),          # RK4 substeps per control tick
    ("h", _F8),                  # substep, s
    ("dt", _F8),                 # control tick, s
    ("pwm_period", _F8),         # PWM latch period, s (0: no latch)
    ("paper_drag", np.bool_),    # eq. 1's K1 drag on ground velocity (else drag area, airspeed)
    ("payload", np.int64),       # PAYLOAD_NONE / _QUASISTATIC / _PENDULUM
    ("ground_effect", np.bool_),
    ("floor", np.bool_),
    ("lab", np.bool_),           # per-rotor loads of world.rotors (else eq. 2's Tmax u)
], align=True)
"""The plant's configuration, one record (a (1,) array)."""

PAYLOAD_NONE = 0
PAYLOAD_QUASISTATIC = 1
PAYLOAD_PENDULUM = 2
_ORTHO_EVERY = 8  # ticks between Gram-Schmidt passes on R (RK4 drifts ~1e-16 per tick)
_FLOOR_EPS = 1e-9  # m: tolerance on "at or below the floor height"
_NX_BODY = 18  # local integration vector: pos 0-2, vel 3-5, R column-major 6-14, rates 15-17
_NX_PEND = 24  # + ball position 18-20, ball velocity 21-23
_NO_ROWS = np.empty((0, 3))  # the payload outputs without a payload (never read)


def _check_n(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r} must be an integer >= 1")
    return int(n)


# ====================================================================== the compiled tick
@inline
def _maximum(a: float, b: float) -> float:
    """np.maximum of two floats (NaN propagates)."""
    return a if (a >= b or a != a) else b


@inline
def _load(s: np.ndarray, i: int, x: np.ndarray, nx: int) -> None:
    """Vehicle i's state record into the local integration vector x (layout at _NX_BODY)."""
    r = s[i]
    for a in range(3):
        x[a] = r.pos[a]
        x[3 + a] = r.vel[a]
        x[15 + a] = r.rates[a]
        for b in range(3):
            x[6 + 3 * b + a] = r.rot[a, b]
    if nx == _NX_PEND:
        for a in range(3):
            x[18 + a] = r.ball_pos[a]
            x[21 + a] = r.ball_vel[a]


@inline
def _store(x: np.ndarray, nx: int, s: np.ndarray, i: int) -> None:
    """The integration vector x back into vehicle i's state record."""
    r = s[i]
    for a in range(3):
        r.pos[a] = x[a]
        r.vel[a] = x[3 + a]
        r.rates[a] = x[15 + a]
        for b in range(3):
            r.rot[a, b] = x[6 + 3 * b + a]
    if nx == _NX_PEND:
        for a in range(3):
            r.ball_pos[a] = x[18 + a]
            r.ball_vel[a] = x[21 + a]


@inline
def _rot_from_x(x: np.ndarray, rot: np.ndarray) -> None:
    """R (body FRD -> world NED) from the integration vector (column-major at 6-14)."""
    for a in range(3):
        for b in range(3):
            rot[a, b] = x[6 + 3 * b + a]


@inline
def _substep_loads(x: np.ndarray, p: np.ndarray, i: int, u: np.ndarray, ground: bool,
                   quasi: bool, lab: bool, rp: np.ndarray, t: float, lo: np.ndarray,
                   ratio: np.ndarray) -> tuple:
    """Forces and torques held over one substep with motor factors u[i] (4,): returns
    ``(hgt, tom, ac0, ac1, ac2, al0, al1, al2, q1x, q1y, q1z, q2x, q2y, q2z)``: the rotor-hub
    height (m; NaN-checked by the caller), -T/m (m/s^2, along body z), the constant
    acceleration (gravity, external force, quasi-static weight; NED m/s^2), the constant angular
    acceleration (motors, external torque; FRD rad/s^2) and the quasi-static payload's torque
    factors ``a_cyc W / J`` (the torque is ``W a x (R^T e_z)``); then, in the lab world only
    (``lab``; else zeros), the H-forces' body acceleration (hx, hy; FRD m/s^2) and the airframe
    drag's acceleration (dx, dy, dz; NED m/s^2). The lab world's thrusts are ``T_static(u_j,
    t) ratio_j ge`` (``rp``, the episode time ``t``, s) with the tick's ``ratio`` and the rest
    of its loads ``lo`` (:func:`~quadsmc_gym.world.rotors.rotor_tick`, held over the tick)."""
    r = p[i]
    u0, u1, u2, u3 = u[0], u[1], u[2], u[3]
    hgt = 1.0
    ge = 1.0
    if ground:  # thrust and the moments made of it scale; the ideal yaw reaction does not
        hgt = -(x[2] + x[14] * r.rotor_z)
        if math.isfinite(hgt):
            ge = ground_effect_gain(hgt, ROTOR_RADIUS, 1.0 / GROUND_EFFECT_MAX)
    hx = hy = dx = dy = dz = 0.0
    w = r.wrench
    if lab:  # per-rotor thrusts T_j in the allocation in place of Tmax u_j, plus the rest
        t0 = rotor_thrust(rp, i, 0, u0, t) * ratio[i, 0] * ge
        t1 = rotor_thrust(rp, i, 1, u1, t) * ratio[i, 1] * ge
        t2 = rotor_thrust(rp, i, 2, u2, t) * ratio[i, 2] * ge
        t3 = rotor_thrust(rp, i, 3, u3, t) * ratio[i, 3] * ge
        tm = w[0, 0]  # the allocation's rows are Tmax times the thrust's lever and spin
        thrust = ((t0 + t1) + t2) + t3
        mx = (((w[1, 0] * t0 + w[1, 1] * t1) + w[1, 2] * t2) + w[1, 3] * t3) / tm + lo[7]
        my = (((w[2, 0] * t0 + w[2, 1] * t1) + w[2, 2] * t2) + w[2, 3] * t3) / tm + lo[8]
        mz = (((w[3, 0] * t0 + w[3, 1] * t1) + w[3, 2] * t2) + w[3, 3] * t3) / tm + lo[9]
        hx = lo[4] / r.m
        hy = lo[5] / r.m
        dx = lo[10] / r.m
        dy = lo[11] / r.m
        dz = lo[12] / r.m
    else:
        thrust = ((w[0, 0] * u0 + w[0, 1] * u1) + w[0, 2] * u2) + w[0, 3] * u3  # N
        mx = ((w[1, 0] * u0 + w[1, 1] * u1) + w[1, 2] * u2) + w[1, 3] * u3  # N m
        my = ((w[2, 0] * u0 + w[2, 1] * u1) + w[2, 2] * u2) + w[2, 3] * u3
        mz = ((w[3, 0] * u0 + w[3, 1] * u1) + w[3, 2] * u2) + w[3, 3] * u3
        if ground and math.isfinite(hgt):
            thrust = thrust * ge
            mx = mx * ge
            my = my * ge
    m = r.m
    tom = -(thrust / m)
    ac0 = r.ext_force[0] / m
    ac1 = r.ext_force[1] / m
    ac2 = r.ext_force[2] / m + r.g
    al0 = (mx + r.ext_torque[0]) / r.J[0]
    al1 = (my + r.ext_torque[1]) / r.J[1]
    al2 = (mz + r.ext_torque[2]) / r.J[2]
    q1x = q1y = q1z = q2x = q2y = q2z = 0.0
    if quasi:  # the ball hangs while the attach point is higher than the string is long
        at0, at1, at2 = r.attach[0], r.attach[1], r.attach[2]
        a_alt = -(((x[2] + x[8] * at0) + x[11] * at1) + x[14] * at2)
        w_p = r.mp * r.g * (1.0 if a_alt > r.p_len else 0.0)
        ac2 += w_p / m
        wj0, wj1, wj2 = w_p / r.J[0], w_p / r.J[1], w_p / r.J[2]
        q1x, q1y, q1z = at1 * wj0, at2 * wj1, at0 * wj2  # (a1, a2, a0) W / J
        q2x, q2y, q2z = at2 * wj0, at0 * wj1, at1 * wj2  # (a2, a0, a1) W / J
    return (hgt, tom, ac0, ac1, ac2, al0, al1, al2, q1x, q1y, q1z, q2x, q2y, q2z, hx, hy, dx,
            dy, dz)


@inline
def _rhs(xs: np.ndarray, k: np.ndarray, p: np.ndarray, i: int, loads: tuple, wx: float,
         wy: float, wz: float, paper: bool, mode: int, lab: bool) -> None:
    """Eq. 1's right-hand side at the integration vector xs into k (same layout), with the
    substep's ``loads`` (:func:`_substep_loads`) and the wind (wx, wy, wz) NED m/s. Position
    entries of k are written only with the pendulum (else RK4 updates position in closed form).
    """
    r = p[i]
    _, tom, ac0, ac1, ac2, al0, al1, al2, q1x, q1y, q1z, q2x, q2y, q2z, hx, hy, dx, dy, dz = \
        loads
    v0, v1, v2 = xs[3], xs[4], xs[5]
    pr, qr, rr = xs[15], xs[16], xs[17]
    # translation: thrust along -body z (column 2 of R), gravity and constant loads, drag
    a0 = xs[12] * tom + ac0
    a1 = xs[13] * tom + ac1
    a2 = xs[14] * tom + ac2
    if lab:  # the H-forces (body x, y: columns 0 and 1 of R) and the substep's airframe drag
        a0 += (xs[6] * hx + xs[9] * hy) + dx
        a1 += (xs[7] * hx + xs[10] * hy) + dy
        a2 += (xs[8] * hx + xs[11] * hy) + dz
    elif paper:  # eq. 1: -(K1/m) v|v| per axis, ground velocity
        k1m = r.k1_over_m
        a0 -= (abs(v0) * v0) * k1m
        a1 -= (abs(v1) * v1) * k1m
        a2 -= (abs(v2) * v2) * k1m
    else:  # drag area on the airspeed v - wind: opposes the airspeed
        va0, va1, va2 = v0 - wx, v1 - wy, v2 - wz
        b = drag_scale(va0, va1, va2, r.drag_c)
        a0 += va0 * b
        a1 += va1 * b
        a2 += va2 * b
    # attitude: R_dot = R [w]x, column by column
    for a in range(3):
        c0, c1, c2 = xs[6 + a], xs[9 + a], xs[12 + a]
        k[6 + a] = c1 * rr - c2 * qr
        k[9 + a] = c2 * pr - c0 * rr
        k[12 + a] = c0 * qr - c1 * pr
    # rotation: J w_dot = M - w x Jw - K2 w|w|
    d0 = (qr * rr) * r.gyro[0] - (abs(pr) * pr) * r.k2_over_j[0] + al0
    d1 = (rr * pr) * r.gyro[1] - (abs(qr) * qr) * r.k2_over_j[1] + al1
    d2 = (pr * qr) * r.gyro[2] - (abs(rr) * rr) * r.k2_over_j[2] + al2
    if mode == PAYLOAD_QUASISTATIC:  # torque W a x (R^T e_z); row 2 of R is xs[8], xs[11], xs[14]
        d0 = (d0 + xs[14] * q1x) - xs[11] * q2x
        d1 = (d1 + xs[8] * q1y) - xs[14] * q2y
        d2 = (d2 + xs[11] * q1z) - xs[8] * q2z
    elif mode == PAYLOAD_PENDULUM:  # ball on an elastic tension-only string
        at0, at1, at2 = r.attach[0], r.attach[1], r.attach[2]
        m = r.m
        wa0 = qr * at2 - rr * at1  # w x a, body FRD
        wa1 = rr * at0 - pr * at2
        wa2 = pr * at1 - qr * at0
        ap0 = ((xs[0] + xs[6] * at0) + xs[9] * at1) + xs[12] * at2  # attach point, NED
        ap1 = ((xs[1] + xs[7] * at0) + xs[10] * at1) + xs[13] * at2
        ap2 = ((xs[2] + xs[8] * at0) + xs[11] * at1) + xs[14] * at2
        av0 = ((v0 + xs[6] * wa0) + xs[9] * wa1) + xs[12] * wa2  # its velocity, NED
        av1 = ((v1 + xs[7] * wa0) + xs[10] * wa1) + xs[13] * wa2
        av2 = ((v2 + xs[8] * wa0) + xs[11] * wa1) + xs[14] * wa2
        e0, e1, e2 = xs[18] - ap0, xs[19] - ap1, xs[20] - ap2
        dist = math.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
        dm = _maximum(dist, 1e-9)
        e0, e1, e2 = e0 / dm, e1 / dm, e2 / dm  # unit string direction, attach -> ball
        stretch = dist - r.p_len
        bv0, bv1, bv2 = xs[21], xs[22], xs[23]
        sdot = ((bv0 - av0) * e0 + (bv1 - av1) * e1) + (bv2 - av2) * e2
        ten = _maximum(r.k_over_mp * stretch + r.c_over_mp * sdot, 0.0)  # never pushes
        ten = ten * (1.0 if stretch > 0.0 else 0.0)  # zero while slack; per unit ball mass
        k[0], k[1], k[2] = v0, v1, v2
        k[18], k[19], k[20] = bv0, bv1, bv2
        ba0 = e0 * -ten
        ba1 = e1 * -ten
        ba2 = e2 * -ten + r.g
        w0, w1, w2 = bv0 - wx, bv1 - wy, bv2 - wz
        sb = drag_scale(w0, w1, w2, r.p_drag_c)
        k[21] = ba0 + w0 * sb
        k[22] = ba1 + w1 * sb
        k[23] = ba2 + w2 * sb
        tm = ten * r.mp
        f0, f1, f2 = e0 * tm, e1 * tm, e2 * tm  # string force on the vehicle, NED, N
        a0 += f0 / m
        a1 += f1 / m
        a2 += f2 / m
        fb0 = (xs[6] * f0 + xs[7] * f1) + xs[8] * f2  # R^T f, body FRD
        fb1 = (xs[9] * f0 + xs[10] * f1) + xs[11] * f2
        fb2 = (xs[12] * f0 + xs[13] * f1) + xs[14] * f2
        d0 += (at1 * fb2 - at2 * fb1) / r.J[0]
        d1 += (at2 * fb0 - at0 * fb2) / r.J[1]
        d2 += (at0 * fb1 - at1 * fb0) / r.J[2]
    k[3], k[4], k[5] = a0, a1, a2
    k[15], k[16], k[17] = d0, d1, d2


@inline
def _orthonormalise(x: np.ndarray) -> None:
    """Gram-Schmidt on the columns of R (x[6:15], column-major): removes RK4's slow drift."""
    a0, a1, a2 = x[6], x[7], x[8]
    b0, b1, b2 = x[9], x[10], x[11]
    s = math.sqrt((a0 * a0 + a1 * a1) + a2 * a2)
    a0, a1, a2 = a0 / s, a1 / s, a2 / s
    d = (a0 * b0 + a1 * b1) + a2 * b2
    b0, b1, b2 = b0 - a0 * d, b1 - a1 * d, b2 - a2 * d
    s = math.sqrt((b0 * b0 + b1 * b1) + b2 * b2)
    b0, b1, b2 = b0 / s, b1 / s, b2 / s
    x[6], x[7], x[8] = a0, a1, a2
    x[9], x[10], x[11] = b0, b1, b2
    x[12] = a1 * b2 - a2 * b1
    x[13] = a2 * b0 - a0 * b2
    x[14] = a0 * b1 - a1 * b0


@inline
def _write_state(x: np.ndarray, p: np.ndarray, i: int, mode: int, mot: np.ndarray,
                 pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                 ppos: np.ndarray, pvel: np.ndarray, motors: np.ndarray) -> None:
    """Row i of the State's arrays (each (N, 3), motors (N, 4)) from the integration vector."""
    for a in range(3):
        pos[i, a] = x[a]
        vel[i, a] = x[3 + a]
        rates[i, a] = x[15 + a]
    euler[i, 0] = math.atan2(x[11], x[14])  # roll = atan2(R21, R22)
    s = -x[8]  # -R20, clipped to [-1, 1] (NaN passes)
    if s < -1.0:
        s = -1.0
    elif s > 1.0:
        s = 1.0
    euler[i, 1] = math.asin(s)
    euler[i, 2] = math.atan2(x[7], x[6])  # yaw = atan2(R10, R00)
    for j in range(4):
        motors[i, j] = mot[i].u[j]
    if mode == PAYLOAD_PENDULUM:
        for a in range(3):
            ppos[i, a] = x[18 + a]
            pvel[i, a] = x[21 + a]
    elif mode == PAYLOAD_QUASISTATIC:
        # the ball straight below the attach point (on the floor when the string is slack),
        # moving with the attach point
        r = p[i]
        at0, at1, at2 = r.attach[0], r.attach[1], r.attach[2]
        pr, qr, rr = x[15], x[16], x[17]
        wa0 = qr * at2 - rr * at1
        wa1 = rr * at0 - pr * at2
        wa2 = pr * at1 - qr * at0
        for a in range(3):
            aw = (x[6 + a] * at0 + x[9 + a] * at1) + x[12 + a] * at2
            ppos[i, a] = x[a] + aw
            pvel[i, a] = x[3 + a] + ((x[6 + a] * wa0 + x[9 + a] * wa1) + x[12 + a] * wa2)
        z = ppos[i, 2] + r.p_len
        lo = -r.p_radius
        ppos[i, 2] = z if (z <= lo or z != z) else lo


@njit
def analytic_state(s: np.ndarray, p: np.ndarray, mode: int, mot: np.ndarray, pos: np.ndarray,
                   vel: np.ndarray, euler: np.ndarray, rates: np.ndarray, ppos: np.ndarray,
                   pvel: np.ndarray, motors: np.ndarray) -> None:
    """The State's arrays of every vehicle (records s, p, mot) without stepping."""
    nx = _NX_PEND if mode == PAYLOAD_PENDULUM else _NX_BODY
    x = np.empty(_NX_PEND)
    for i in range(s.shape[0]):
        _load(s, i, x, nx)
        _write_state(x, p, i, mode, mot, pos, vel, euler, rates, ppos, pvel, motors)


@njit
def analytic_derivatives(s: np.ndarray, p: np.ndarray, cfg: np.ndarray, rp: np.ndarray,
                         fans: np.ndarray, t: np.ndarray, u: np.ndarray, wind: np.ndarray,
                         acc: np.ndarray, rates_dot: np.ndarray) -> int:
    """Eq. 1's right-hand side at the current states with motor factors u (N, 4) held, the
    floor ignored: acceleration (N, 3) world NED m/s^2 into ``acc`` and body angular
    acceleration (N, 3) FRD rad/s^2 into ``rates_dot``; ``rp``, ``fans`` and the episode times
    ``t`` (N,) s feed the lab world's rotor loads. Returns -1, or the first vehicle whose
    rotor-hub height is not finite (ground effect on)."""
    c = cfg[0]
    mode = c.payload
    lab = c.lab
    nx = _NX_PEND if mode == PAYLOAD_PENDULUM else _NX_BODY
    x = np.empty(_NX_PEND)
    k = np.zeros(_NX_PEND)
    rot = np.empty((3, 3))
    hub = np.empty((4, 3))
    loads_buf = np.empty(LOAD_WIDTH)
    ratio = np.empty((s.shape[0], 4))
    for i in range(s.shape[0]):
        _load(s, i, x, nx)
        wx, wy, wz = wind[i, 0], wind[i, 1], wind[i, 2]
        if lab:
            _rot_from_x(x, rot)
            rotor_tick(rp, fans, i, t[i], x[0:3], rot, x[3], x[4], x[5], x[15], x[16], x[17],
                       wx, wy, wz, u[i], 1.0, hub, loads_buf, ratio)
        loads = _substep_loads(x, p, i, u[i], c.ground_effect, mode == PAYLOAD_QUASISTATIC,
                               lab, rp, t[i], loads_buf, ratio)
        if not math.isfinite(loads[0]):
            return i
        _rhs(x, k, p, i, loads, wx, wy, wz, c.paper_drag, mode, lab)
        for a in range(3):
            acc[i, a] = k[3 + a]
            rates_dot[i, a] = k[15 + a]
    return -1


@njit
def analytic_tick(s: np.ndarray, p: np.ndarray, mot: np.ndarray, cfg: np.ndarray,
                  rp: np.ndarray, fans: np.ndarray, ratio: np.ndarray,
                  cmd: np.ndarray, wind: np.ndarray, ep_tick: np.ndarray, pos: np.ndarray,
                  vel: np.ndarray, euler: np.ndarray, rates: np.ndarray, ppos: np.ndarray,
                  pvel: np.ndarray, motors: np.ndarray) -> int:
    """Advance every vehicle by one control tick and write the State's arrays.

    Args:
        s, p, mot: (N,) :data:`ANALYTIC_STATE`, :data:`ANALYTIC_PARAMS` and motor records
            (``s`` and ``mot`` updated in place).
        cfg: (1,) :data:`ANALYTIC_CONFIG`.
        rp, fans, ratio: (N,) :data:`~quadsmc_gym.world.rotors.ROTOR_PARAMS`, (K,) fan records
            and an (N, 4) scratch (the lab world's rotors, the jets whose gradient the hubs feel
            and the tick's thrust ratios; unread in the ideal world).
        cmd: (N, 4) motor commands in [0, 1]; wind: (N, 3) wind at the CMs, NED m/s.
        ep_tick: (N,) int64 episode tick counters (incremented).
        pos, vel, euler, rates, ppos, pvel: (N, 3) State arrays, filled; motors (N, 4).

    Returns -1, or the first vehicle whose rotor-hub height was not finite with ground effect
    on (its height then in ``pos[0, 0]``; that vehicle and the later ones are not advanced).

    Per vehicle, per substep: PWM latch and motor lag, loads, one RK4 step, floor contact; per
    tick: the latch's held command, the episode clock, Gram-Schmidt every 8 episode ticks.
    """
    c = cfg[0]
    nsub = c.nsub
    h = c.h
    dt = c.dt
    period = c.pwm_period
    paper = c.paper_drag
    mode = c.payload
    quasi = mode == PAYLOAD_QUASISTATIC
    pend = mode == PAYLOAD_PENDULUM
    ground = c.ground_effect
    floor = c.floor
    lab = c.lab
    nx = _NX_PEND if pend else _NX_BODY
    lo = 0 if pend else 3  # without the pendulum, position is updated in closed form
    hh = 0.5 * h
    h6 = h / 6.0
    x = np.empty(_NX_PEND)
    xs = np.zeros(_NX_PEND)  # stage state (position entries unused without the pendulum)
    xb = np.empty(_NX_BODY)  # state before the substep of a landed vehicle
    K = np.empty((4, _NX_PEND))  # stage derivatives
    rot = np.empty((3, 3))
    hub = np.empty((4, 3))  # the lab world's air at the hubs over the tick, NED m/s
    loads_buf = np.empty(LOAD_WIDTH)
    for i in range(s.shape[0]):
        wx, wy, wz = wind[i, 0], wind[i, 1], wind[i, 2]
        _load(s, i, x, nx)
        t_tick = ep_tick[i] * dt
        if lab:  # the lab loads of the tick, from its start (as the MuJoCo plant holds them)
            _rot_from_x(x, rot)
            rotor_tick(rp, fans, i, t_tick, x[0:3], rot, x[3], x[4], x[5], x[15], x[16], x[17],
                       wx, wy, wz, mot[i].u, 1.0, hub, loads_buf, ratio)
        for sub in range(nsub):
            t_sub = t_tick + sub * h
            motor_substep(mot, i, cmd, pwm_latch_new(t_tick, t_sub, period))
            loads = _substep_loads(x, p, i, mot[i].u, ground, quasi, lab, rp, t_sub, loads_buf,
                                   ratio)
            if not math.isfinite(loads[0]):
                pos[0, 0] = loads[0]
                return i
            was_landed = floor and s[i].landed
            if was_landed:
                for a in range(_NX_BODY):
                    xb[a] = x[a]
            # RK4: stage st evaluates the right-hand side at xs into K[st]
            for st in range(4):
                if st == 0:
                    for a in range(lo, nx):
                        xs[a] = x[a]
                elif st == 3:
                    for a in range(lo, nx):
                        xs[a] = K[2, a] * h + x[a]
                else:
                    for a in range(lo, nx):
                        xs[a] = K[st - 1, a] * hh + x[a]
                _rhs(xs, K[st], p, i, loads, wx, wy, wz, paper, mode, lab)
            if lo == 3:  # p += h v0 + h^2/6 (a1 + a2 + a3)
                for a in range(3):
                    b = ((K[0, 3 + a] + K[1, 3 + a]) + K[2, 3 + a]) * h6 + x[3 + a]
                    x[a] += b * h
            for a in range(lo, nx):
                x[a] += ((K[0, a] + (K[1, a] + K[2, a]) * 2.0) + K[3, a]) * h6
            if floor:  # no penetration, no bounce; friction holds a landed vehicle
                if was_landed:
                    stay = K[0, 5] >= 0.0  # net vertical force still points down: stay put
                    if stay:
                        for a in range(_NX_BODY):
                            x[a] = xb[a]
                        for a in range(3):
                            x[3 + a] = 0.0
                            x[15 + a] = 0.0
                    s[i].landed = stay
                floor_z = -p[i].h_landed
                if x[2] > floor_z:
                    x[2] = floor_z
                    for a in range(3):
                        x[3 + a] = 0.0
                        x[15 + a] = 0.0
                    s[i].landed = True
                if pend:
                    bz = -p[i].p_radius
                    if x[20] > bz:
                        x[20] = bz
                        x[21] = 0.0
                        x[22] = 0.0
                        x[23] = 0.0
        motor_end_tick(mot, i, cmd)
        ep_tick[i] += 1
        if ep_tick[i] % _ORTHO_EVERY == 0:
            _orthonormalise(x)
        _store(x, nx, s, i)
        _write_state(x, p, i, mode, mot, pos, vel, euler, rates, ppos, pvel, motors)
    return -1


# ====================================================================== the plant

class AnalyticPlant(KernelTicks):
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
        world: ``"ideal"`` (eq. 1-2 as written), ``"lab"`` or a
            :class:`~quadsmc_gym.world.lab.World` (per-rotor aerodynamics and the real
            vehicle's mismatches, :mod:`quadsmc_gym.world.rotors`).
    """

    def __init__(self, n: int = 1, payload: str | Payload | None = None,
                 vehicle: VehicleParams = S500, wind: WindField | None = None,
                 ground_effect: bool = False, physics_dt: float = 0.002,
                 pwm_rate_hz: float | None = None, *, drag: str = "airspeed",
                 payload_model: str = "quasistatic", string_hz: float = 60.0,
                 string_damping: float = 0.7, floor: bool = True,
                 world: str | World = "ideal") -> None:
        self.n = _check_n(n)
        self.world = get_world(world)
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
        self.ground_effect = bool_flag("ground_effect", ground_effect)
        self.pwm_rate_hz = vehicle.pwm_rate_hz if pwm_rate_hz is None else pwm_rate_hz
        self.drag = drag
        self.payload_model = payload_model
        self.string_hz = float(string_hz)
        self.string_damping = float(string_damping)
        self.floor = bool_flag("floor", floor)
        self._payload_spec = payload
        payload_from_name(payload, vehicle)  # validates the name now, not at the first reset
        self._pendulum = payload is not None and payload_model == "pendulum"
        self._vehicles: list[VehicleParams] = [vehicle] * self.n
        self._reals: list[RealVehicle | None] = [None] * self.n  # None: the world's
        self._pending_vehicles: list[VehicleParams] | None = None
        self._pending_reals: list[RealVehicle | None] = self._reals
        self._busy = SingleThreaded("AnalyticPlant")
        self._par = np.zeros(self.n, dtype=ANALYTIC_PARAMS)
        self._st = np.zeros(self.n, dtype=ANALYTIC_STATE)
        self._wind = np.zeros((self.n, 3))  # wind at the CMs for the tick, NED m/s
        self._ep_tick = np.zeros(self.n, dtype=np.int64)
        self._tick = 0
        self.motors = MotorModel(self.n, vehicle.motor_tau, self.pwm_rate_hz, self.physics_dt)
        cfg = np.zeros(1, dtype=ANALYTIC_CONFIG)
        cfg["nsub"] = self.n_substeps
        cfg["h"] = self.physics_dt
        cfg["dt"] = self.dt
        cfg["pwm_period"] = self.motors.pwm_period
        cfg["paper_drag"] = drag == "paper"
        self._mode = (PAYLOAD_NONE if payload is None else
                      PAYLOAD_PENDULUM if self._pendulum else PAYLOAD_QUASISTATIC)
        cfg["payload"] = self._mode
        cfg["ground_effect"] = self.ground_effect
        cfg["floor"] = self.floor
        cfg["lab"] = self.world.rotors is not None
        self._cfg = cfg
        self._fans = fan_records(wind)
        self._lab_ratio = np.ones((self.n, 4))
        self._apply_vehicles()
        self.reset()

    # ------------------------------------------------------------------ configuration
    def set_vehicles(self, vehicles: Sequence[VehicleParams],
                     real: Sequence[RealVehicle | None] | None = None) -> None:
        """Per-vehicle parameters (domain randomisation): a list of N VehicleParams, and
        optionally N :class:`~quadsmc_gym.world.lab.RealVehicle` flown in place of the world's
        (``real``; None, or a None entry: ``world.vehicle``; read only in a world with rotors,
        :func:`~quadsmc_gym.world.rotors.rotor_params`).

        Takes effect at the next :meth:`reset`. Every vehicle must share ``control_hz`` (the
        plant has one control tick).
        """
        rs = check_reals(real, self.n)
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
        self._pending_reals = rs

    def _apply_vehicles(self) -> None:
        """The parameter records and the motor time constants from the per-vehicle parameters
        (the state records are left alone)."""
        vs = self._vehicles
        par = self._par

        def col(name: str) -> np.ndarray:
            return np.array([getattr(v, name) for v in vs], dtype=float)

        m = col("m")
        J = np.column_stack([col("Jx"), col("Jy"), col("Jz")])  # (N, 3)
        jx, jy, jz = J.T
        par["m"] = m
        par["g"] = col("g")
        par["J"] = J
        par["gyro"] = np.column_stack([(jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz])
        par["k2_over_j"] = col("K2")[:, None] / J
        par["k1_over_m"] = col("K1") / m
        par["drag_c"] = 0.5 * AIR_DENSITY * col("drag_area") / m
        par["rotor_z"] = col("rotor_z")
        par["h_landed"] = col("cm_height_landed")
        par["wrench"] = np.stack([v.wrench_matrix for v in vs])
        self._store_rotor_records(vs)
        self.motors.set_tau(col("motor_tau"))
        self._payload: Payload | None
        if self._payload_spec is None:
            self._payload = None
            return
        pls = [payload_from_name(self._payload_spec, v) for v in vs]
        self._payload = pls[0]
        mp = np.array([pl.mass for pl in pls])
        par["attach"] = np.array([pl.attach for pl in pls])  # body FRD, m
        par["mp"] = mp
        par["p_len"] = [pl.length for pl in pls]
        par["p_radius"] = [pl.radius for pl in pls]
        par["p_drag_c"] = 0.5 * AIR_DENSITY * np.array([pl.drag_area for pl in pls]) / mp
        omega = 2.0 * math.pi * self.string_hz
        par["k_over_mp"] = omega**2  # string stiffness / ball mass, 1/s^2
        par["c_over_mp"] = 2.0 * self.string_damping * omega  # 1/s

    def set_external_wrench(self, force_ned: np.ndarray | None = None,
                            torque_frd: np.ndarray | None = None) -> None:
        """Extra force (N, 3) [N, world NED, at the CM] and torque (N, 3) [N m, body FRD], held
        until changed; None clears that part. A (3,) array applies to every vehicle."""
        f = check_state_array("force_ned", force_ned, self.n, 3, np.zeros(3))
        t = check_state_array("torque_frd", torque_frd, self.n, 3, np.zeros(3))
        self._par["ext_force"] = f
        self._par["ext_torque"] = t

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
                at the floor centre ``(0, 0, -cm_height_landed)``. Below the floor or outside the
                chamber (:meth:`Chamber.require_inside`) is an error (without ``floor``: free
                flight anywhere).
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
        with self._busy:
            return self._reset(seed, pos, euler, motors, ids, vel, rates)

    def _reset(self, seed: int | Sequence[int] | None, pos: np.ndarray | None,
               euler: np.ndarray | None, motors: np.ndarray | None,
               ids: np.ndarray | Sequence[int] | None, vel: np.ndarray | None,
               rates: np.ndarray | None) -> State:
        n = self.n
        rows = np.arange(n) if ids is None else check_ids(ids, n)
        full = ids is None
        self._stale = True  # the records change: the wind is asked at their positions
        if self._pending_vehicles is not None:
            self._take_pending(rows, full)
        h_landed = self._par["h_landed"][rows]
        p0, e0, v0, w0, u0 = check_reset_arrays(h_landed, pos, euler, motors, vel, rates,
                                                floor=self.floor, floor_name="floor height",
                                                check_pos=CHAMBER.require_inside if self.floor
                                                else None)
        st = self._st
        if full:
            st[...] = np.zeros((), dtype=ANALYTIC_STATE)
            self._tick = 0
            self._ep_tick[...] = 0
        else:
            st[rows] = np.zeros((), dtype=ANALYTIC_STATE)
            self._ep_tick[rows] = 0
        landed = (p0[:, 2] >= -h_landed - _FLOOR_EPS) & self.floor
        v0[landed] = 0.0
        w0[landed] = 0.0
        st["pos"][rows] = p0
        st["vel"][rows] = v0
        st["rot"][rows] = rotmat_from_euler(e0)
        st["rates"][rows] = w0
        st["landed"][rows] = landed
        self._same_clock = bool((self._ep_tick == self._ep_tick[0]).all())
        self.motors.reset(u0, None if full else rows)
        if self.wind is not None and rows.size:
            reset_field(self.wind, n, seed, None if full else rows)
        if full:
            self._update_wind()
        elif rows.size:
            # every row is asked (the field's API is all rows); only the reset rows' last_wind
            # changes: the others keep the wind of their last tick. Stateful built-in fields
            # return the others' next-tick value again at the next step (same time, no draw).
            keep = self._wind.copy()
            self._update_wind()
            keep[rows] = self._wind[rows]
            self._wind = keep
        if self._pendulum:
            self._init_ball(rows)
        self._state = self._make_state()
        return self._state

    def _take_pending(self, rows: np.ndarray, full: bool) -> None:
        """Move the pending per-vehicle parameters of ``rows`` into force (all rows on a full
        reset), keeping the other rows' state."""
        pending, pending_r = self._pending_vehicles, self._pending_reals
        assert pending is not None
        if full:
            self._vehicles, self._reals = pending, pending_r
            self._pending_vehicles = None
            self._apply_vehicles()
            return
        new, new_r = list(self._vehicles), list(self._reals)
        for i in rows.tolist():
            new[i] = pending[i]
            new_r[i] = pending_r[i]
        if all(p is v or p == v for p, v in zip(pending, new, strict=True)) \
                and pending_r == new_r:
            self._pending_vehicles = None
        if new == self._vehicles and new_r == self._reals:
            return
        self._vehicles, self._reals = new, new_r
        self._apply_vehicles()

    def _init_ball(self, rows: np.ndarray) -> None:
        """Hang each pendulum ball of ``rows`` at rest in equilibrium under its attach point
        (static stretch m g / k), or on the floor."""
        st, par = self._st[rows], self._par[rows]
        b = st["pos"] + (st["rot"] * par["attach"][:, None, :]).sum(axis=2)
        b[:, 2] += par["p_len"] + par["g"] / par["k_over_mp"]
        b[:, 2] = np.minimum(b[:, 2], -par["p_radius"])
        self._st["ball_pos"][rows] = b
        self._st["ball_vel"][rows] = 0.0

    @property
    def t(self) -> float:
        """Simulation time since the last full reset, s."""
        return self._tick * self.dt

    @property
    def episode_t(self) -> np.ndarray:
        """Each vehicle's time since its own last reset, s, (N,)."""
        return self._ep_tick * self.dt

    def _clock(self) -> float | np.ndarray:
        """The vehicles' episode time for the wind: a float while every vehicle's clock agrees
        (bit-identical to the (N,) array the built-in fields would get), else (N,)."""
        return float(self._ep_tick[0]) * self.dt if self._same_clock else self._ep_tick * self.dt

    @property
    def landed(self) -> np.ndarray:
        """Per-vehicle flag: resting on the floor (held by friction), (N,) bool."""
        return self._st["landed"].copy()

    @property
    def last_wind(self) -> np.ndarray:
        """Wind velocity at each CM used for the last tick, world NED, m/s, (N, 3)."""
        return self._wind.copy()

    @property
    def payload(self) -> Payload | None:
        """The payload (vehicle 0's: its attachment follows each vehicle's geometry), or None;
        as :attr:`MujocoPlant.payload`."""
        return self._payload

    @property
    def vehicles(self) -> list[VehicleParams]:
        """The per-vehicle parameters in use (length N)."""
        return list(self._vehicles)

    def _update_wind(self) -> None:
        if self.wind is None:
            return
        w = self.wind.velocity(self._clock(), self._state_pos())
        if not (type(w) is np.ndarray and w.dtype == np.float64 and w.flags.c_contiguous):
            w = np.ascontiguousarray(w, dtype=float)
        if w.shape != (self.n, 3) or not np.isfinite(w).all():
            raise ValueError(f"wind field returned {w.shape} / non-finite values; need finite "
                             f"(N, 3) = ({self.n}, 3)")
        self._wind = w

    def _state_pos(self) -> np.ndarray:
        """The CM positions (N, 3) NED m of the current state (the last State's, else the
        records')."""
        if getattr(self, "_state", None) is None or self._stale:
            return self._st["pos"].copy()
        return self.state.pos

    def _new_outputs(self) -> tuple[np.ndarray, ...]:
        n = self.n
        pay = self._mode != PAYLOAD_NONE
        return (np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)),
                np.empty((n, 3)) if pay else _NO_ROWS, np.empty((n, 3)) if pay else _NO_ROWS,
                np.empty((n, 4)))

    def _state_from(self, out: tuple[np.ndarray, ...]) -> State:
        pos, vel, euler, rates, ppos, pvel, mot = out
        if self._mode == PAYLOAD_NONE:
            ppos = pvel = None
        return state_from_arrays(self._tick * self.dt, pos, vel, euler, rates, mot, ppos, pvel)

    def _make_state(self) -> State:
        out = self._new_outputs()
        analytic_state(self._st, self._par, self._mode, self.motors.rec, *out)
        self._stale = False
        return self._state_from(out)

    # ------------------------------------------------------------------ stepping
    def step(self, motors: np.ndarray) -> State:
        """Advance one control tick with motor commands (N, 4) in [0, 1]; returns the State."""
        with self._busy:
            n = self.n
            if (type(motors) is np.ndarray and motors.dtype == np.float64
                    and motors.shape == (n, 4) and motors.flags.c_contiguous
                    and motor_command_ok(motors)):
                cmd = motors  # valid as given: check_motor_command would return an equal copy
            else:
                cmd = check_motor_command(motors, n)  # raises, or clips within the tolerance
            if self.wind is not None:
                self._update_wind()
            out = self._new_outputs()
            bad = analytic_tick(self._st, self._par, self.motors.rec, self._cfg, self._rp,
                                self._fans, self._lab_ratio, cmd, self._wind, self._ep_tick,
                                *out)
            if bad >= 0:
                self._stale = True  # the rows before `bad` advanced: the last State is old
                raise ValueError(f"rotor height contains a non-finite value: {out[0][0, 0]!r}")
            self._tick += 1
            self._state = self._state_from(out)
            return self._state

    def kernels(self) -> PlantKernels | None:
        """The compiled tick for the closed-loop driver (:class:`~quadsmc_gym.plant.base.
        PlantKernels`, kind ``"analytic"``: :func:`analytic_tick`), bound to this plant's
        current records (call after :meth:`reset`); None where it does not apply (vehicles on
        different clocks, a wind field without a kernel)."""
        if not self._same_clock or self._stale:
            return None
        wind = (NoWind() if self.wind is None else self.wind).kernel()
        if wind is None:
            return None
        begin = Kernel(analytic_tick, (self._st, self._par, self.motors.rec, self._cfg, self._rp,
                                       self._fans, self._lab_ratio))
        return PlantKernels("analytic", begin, None, None, wind, self._ep_tick, self.dt,
                            self._mode != PAYLOAD_NONE, self._finish_kernel_ticks)

    # ------------------------------------------------------------------ analysis helpers
    def derivatives(self, motor_factors: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Right-hand side of eq. 1 at the current state with motor factors held at
        ``motor_factors`` (N, 4) (default: the applied ones), ignoring the floor.

        Returns ``acc`` (N, 3) world NED m/s^2, ``rates_dot`` (N, 3) body FRD rad/s^2 and
        ``euler_dot`` (N, 3) rad/s (eq. 1's W(euler) w). Does not change the state.
        """
        u = (self.motors.u.copy() if motor_factors is None
             else check_motor_command(motor_factors, self.n))
        acc, rates_dot = np.empty((self.n, 3)), np.empty((self.n, 3))
        bad = analytic_derivatives(self._st, self._par, self._cfg, self._rp, self._fans,
                                   self.episode_t, u, self._wind, acc, rates_dot)
        if bad >= 0:
            raise ValueError("rotor height contains a non-finite value for vehicle "
                             f"{bad}: {self._st['pos'][bad].tolist()}")
        euler = self.state.euler
        return {
            "acc": acc,
            "rates_dot": rates_dot,
            "euler_dot": np.einsum("nij,nj->ni", euler_rate_matrix(euler),
                                   self._st["rates"]),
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
