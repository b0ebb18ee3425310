"""Compiled per-tick path of :class:`~quadsmc_gym.plant.analytic.AnalyticPlant` (eq. 1, RK4).

One call of :func:`analytic_tick` advances every vehicle by one control tick: per physics
substep the PWM latch and the motor lag (:class:`~quadsmc_gym.plant.motors.MotorModel`), the
substep constants (allocation, ground effect, external wrench, quasi-static payload), one RK4
step (airspeed or paper drag, rotational drag, gyroscopic term, pendulum ball), the floor
contact; after the tick the latch's command, the episode clock, the every-8-ticks Gram-Schmidt
pass on R and the State arrays (ZYX Euler angles, the payload ball).

The kernel does, per vehicle, *the same IEEE operations in the same order* as the vectorised
numpy reference in ``plant/analytic.py`` (every sum is written left to right as numpy's
in-place updates do it; no fused multiply-add: ``fastmath`` is off), so the integrated state
agrees with the reference bit for bit in practice; only the Euler angles of the State come from
libm's ``atan2``/``asin`` instead of numpy's (a last-bit difference at most, never fed back).
Parameter-only quantities (``-expm1(-dt/tau)`` of the motor lag, ``K2/J``, ...) are computed by
numpy when the parameter block is built, so they are the reference's numbers exactly.

Vehicles are processed one at a time, each through its whole tick, so a vehicle's numbers do
not depend on N or on its place in the batch.

Array layouts (all C-contiguous float64 unless said):

* ``X`` (rows, N): the plant's state block (``rows`` 18, or 24 with the pendulum ball), rows
  0-2 position NED m, 3-5 velocity NED m/s, 6-14 R column-major (R[i, j] at 6 + 3 j + i),
  15-17 body rates FRD rad/s, 18-20 / 21-23 ball position / velocity NED;
* ``P`` (N, N_PARAMS): per-vehicle parameters, columns ``P_*`` below;
* ``cfg`` (N_CFG,): plant configuration, entries ``C_*`` below;
* ``cmd``, ``u``, ``prev`` (N, 4): the tick's command, the motor factors and the command the
  latch holds (both updated in place);
* ``wind`` (3, N): wind at the CM for this tick, NED m/s;
* ``ep_tick`` (N,) int64: episode tick counters (incremented in place);
* ``landed`` (N,) bool (updated in place);
* ``out`` (K, N, 3): the State's arrays pos, vel, euler, rates, then with a payload the ball's
  position and velocity (``OUT_*`` indices; K = 4 or 6); ``out_motors`` (N, 4): the State's
  motor factors.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.kernels import njit
from quadsmc_gym.kernels.motors import motor_command_ok  # re-exported

__all__ = ["C_DRAG_PAPER", "C_DT", "C_EDGE_EPS", "C_FLOOR", "C_GE", "C_GE_INV_MAX", "C_GE_RADIUS",
           "C_H", "C_NSUB", "C_PAYLOAD", "C_PWM_PERIOD", "N_CFG", "N_PARAMS", "OUT_EULER",
           "OUT_POS", "OUT_PPOS", "OUT_PVEL", "OUT_RATES", "OUT_VEL",
           "PAYLOAD_NONE", "PAYLOAD_PENDULUM", "PAYLOAD_QUASISTATIC", "P_ALPHA", "P_ATTACH",
           "P_C_OVER_MP", "P_DRAG_C", "P_EXT_FORCE", "P_EXT_TORQUE", "P_G", "P_GYRO",
           "P_H_LANDED", "P_J", "P_K1_OVER_M", "P_K2_OVER_J", "P_K_OVER_MP", "P_M", "P_MP",
           "P_P_DRAG_C", "P_P_LEN", "P_P_RADIUS", "P_ROTOR_Z", "P_WRENCH", "analytic_state",
           "analytic_tick", "motor_command_ok"]

# ---- per-vehicle parameter columns of P (N, N_PARAMS)
P_M = 0  # mass, kg
P_G = 1  # gravity, m/s^2
P_J = 2  # Jx, Jy, Jz, kg m^2 (3 columns)
P_GYRO = 5  # ((Jy-Jz)/Jx, (Jz-Jx)/Jy, (Jx-Jy)/Jz) (3)
P_K2_OVER_J = 8  # K2 / J, 1/rad (3)
P_K1_OVER_M = 11  # K1 / m, 1/m
P_DRAG_C = 12  # 1/2 rho CdA / m, 1/m
P_ROTOR_Z = 13  # rotor-hub z in body FRD, m
P_H_LANDED = 14  # CM height when landed, m
P_WRENCH = 15  # wrench_matrix[row, j] at P_WRENCH + 4 row + j (16)
P_ATTACH = 31  # payload attach point, body FRD, m (3)
P_MP = 34  # payload mass, kg
P_P_LEN = 35  # string length, m
P_P_RADIUS = 36  # ball radius, m
P_P_DRAG_C = 37  # 1/2 rho CdA_ball / m_p, 1/m
P_K_OVER_MP = 38  # string stiffness / ball mass, 1/s^2
P_C_OVER_MP = 39  # string damping / ball mass, 1/s
P_EXT_FORCE = 40  # external force, NED, N (3)
P_EXT_TORQUE = 43  # external torque, FRD, N m (3)
P_ALPHA = 46  # motor lag factor per substep, -expm1(-physics_dt / tau)
N_PARAMS = 47

# ---- configuration entries of cfg (N_CFG,)
C_NSUB = 0  # substeps per tick
C_H = 1  # physics_dt, s
C_DT = 2  # control tick, s
C_PWM_PERIOD = 3  # PWM latch period, s (0: no latch)
C_EDGE_EPS = 4  # latch edge tolerance, s
C_DRAG_PAPER = 5  # 1.0: eq. 1's K1 drag on ground velocity; 0.0: drag area on airspeed
C_PAYLOAD = 6  # PAYLOAD_* below
C_GE = 7  # 1.0: ground effect on
C_FLOOR = 8  # 1.0: floor contact on
C_GE_RADIUS = 9  # rotor radius of the ground-effect law, m
C_GE_INV_MAX = 10  # 1 / max ground-effect factor
N_CFG = 11

PAYLOAD_NONE = 0
PAYLOAD_QUASISTATIC = 1
PAYLOAD_PENDULUM = 2

# ---- indices of the State arrays in ``out`` (K, N, 3)
OUT_POS = 0
OUT_VEL = 1
OUT_EULER = 2
OUT_RATES = 3
OUT_PPOS = 4
OUT_PVEL = 5

_ORTHO_EVERY = 8  # ticks between Gram-Schmidt passes on R (same as the reference)


@njit
def _maximum(a: float, b: float) -> float:
    """np.maximum of two floats (NaN propagates, as numpy's scalar loop: a >= b or a is NaN)."""
    return a if (a >= b or a != a) else b


@njit
def _minimum(a: float, b: float) -> float:
    """np.minimum of two floats (NaN propagates)."""
    return a if (a <= b or a != a) else b


@njit
def _orthonormalise(x: np.ndarray) -> None:
    """Gram-Schmidt on the columns of R (rows 6-14 of x), as the reference."""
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


@njit
def _write_state(x: np.ndarray, p: np.ndarray, u: np.ndarray, i: int, mode: int,
                 out: np.ndarray, out_motors: np.ndarray) -> None:
    """Vehicle i's State entries into out (K, N, 3) and out_motors (N, 4)."""
    for r in range(3):
        out[OUT_POS, i, r] = x[r]
        out[OUT_VEL, i, r] = x[3 + r]
        out[OUT_RATES, i, r] = x[15 + r]
    out[OUT_EULER, i, 0] = math.atan2(x[11], x[14])  # roll = atan2(R21, R22)
    s = -x[8]  # -R20, clipped to [-1, 1] (NaN passes, as np.clip)
    if s < -1.0:
        s = -1.0
    elif s > 1.0:
        s = 1.0
    out[OUT_EULER, i, 1] = math.asin(s)
    out[OUT_EULER, i, 2] = math.atan2(x[7], x[6])  # yaw = atan2(R10, R00)
    for j in range(4):
        out_motors[i, j] = u[i, j]
    if mode == PAYLOAD_NONE:
        return
    if mode == PAYLOAD_PENDULUM:
        for r in range(3):
            out[OUT_PPOS, i, r] = x[18 + r]
            out[OUT_PVEL, i, r] = x[21 + r]
        return
    # quasi-static ball: straight below the attach point (on the floor when the string is
    # slack), moving with the attach point
    at0, at1, at2 = p[P_ATTACH], p[P_ATTACH + 1], p[P_ATTACH + 2]
    pr, qr, rr = x[15], x[16], x[17]
    wa0 = qr * at2 - rr * at1
    wa1 = rr * at0 - pr * at2
    wa2 = pr * at1 - qr * at0
    for r in range(3):
        aw = (x[6 + r] * at0 + x[9 + r] * at1) + x[12 + r] * at2
        out[OUT_PPOS, i, r] = x[r] + aw
        out[OUT_PVEL, i, r] = x[3 + r] + ((x[6 + r] * wa0 + x[9 + r] * wa1) + x[12 + r] * wa2)
    out[OUT_PPOS, i, 2] = _minimum(out[OUT_PPOS, i, 2] + p[P_P_LEN], -p[P_P_RADIUS])


@njit
def analytic_state(X: np.ndarray, P: np.ndarray, mode: int, u: np.ndarray, out: np.ndarray,
                   out_motors: np.ndarray) -> None:
    """The State arrays of every vehicle into ``out`` and ``out_motors`` without stepping."""
    nx, n = X.shape
    x = np.empty(nx)
    for i in range(n):
        for r in range(nx):
            x[r] = X[r, i]
        _write_state(x, P[i], u, i, mode, out, out_motors)




@njit
def analytic_tick(X: np.ndarray, P: np.ndarray, cfg: np.ndarray, cmd: np.ndarray,
                  u: np.ndarray, prev: np.ndarray, wind: np.ndarray, ep_tick: np.ndarray,
                  landed: np.ndarray, out: np.ndarray, out_motors: np.ndarray) -> int:
    """Advance every vehicle by one control tick (module docstring); fill ``out``.

    Returns -1, or the index of a vehicle whose rotor-hub height was not finite with ground
    effect on (the caller raises; that vehicle's height is then in ``out[0, 0, 0]`` and the rows
    from it on are not advanced).

    The right-hand side is written once, inside the loop over the four RK4 stages, and the
    vehicle's parameters are held in locals (a helper function per right-hand side would be a
    call with four array arguments, not inlined by numba, about five times slower).
    """
    nx, n = X.shape
    nsub = int(cfg[C_NSUB])
    h = cfg[C_H]
    dt = cfg[C_DT]
    period = cfg[C_PWM_PERIOD]
    eps = cfg[C_EDGE_EPS]
    paper = cfg[C_DRAG_PAPER] != 0.0
    mode = int(cfg[C_PAYLOAD])
    quasi = mode == PAYLOAD_QUASISTATIC
    pend = mode == PAYLOAD_PENDULUM
    ground = cfg[C_GE] != 0.0
    floor = cfg[C_FLOOR] != 0.0
    ge_r = cfg[C_GE_RADIUS]
    ge_inv_max = cfg[C_GE_INV_MAX]
    lo = 0 if pend else 3  # without the pendulum, position is updated in closed form
    hh = 0.5 * h
    h6 = h / 6.0
    x = np.empty(24)
    xs = np.zeros(24)  # stage state (position rows unused without the pendulum)
    xb = np.empty(18)  # state before the substep of a landed vehicle
    K = np.empty((4, 24))  # stage derivatives
    wrench = np.empty(4)
    for i in range(n):
        # ---- the vehicle's parameters
        m = P[i, P_M]
        g = P[i, P_G]
        jx, jy, jz = P[i, P_J], P[i, P_J + 1], P[i, P_J + 2]
        gy0, gy1, gy2 = P[i, P_GYRO], P[i, P_GYRO + 1], P[i, P_GYRO + 2]
        kj0, kj1, kj2 = P[i, P_K2_OVER_J], P[i, P_K2_OVER_J + 1], P[i, P_K2_OVER_J + 2]
        k1m = P[i, P_K1_OVER_M]
        dc = P[i, P_DRAG_C]
        at0, at1, at2 = P[i, P_ATTACH], P[i, P_ATTACH + 1], P[i, P_ATTACH + 2]
        mp = P[i, P_MP]
        plen = P[i, P_P_LEN]
        pdc = P[i, P_P_DRAG_C]
        kmp = P[i, P_K_OVER_MP]
        cmp_ = P[i, P_C_OVER_MP]
        alpha = P[i, P_ALPHA]
        wx, wy, wz = wind[0, i], wind[1, i], wind[2, i]
        for r in range(nx):
            x[r] = X[r, i]
        t_tick = ep_tick[i] * dt
        for s in range(nsub):
            # ---- PWM latch (the newest command once an edge has passed since the tick
            # start), then the motor lag over this substep
            new = True
            if period != 0.0:
                t_sub = t_tick + s * h
                new = math.floor((t_sub + eps) / period) * period >= t_tick - eps
            for j in range(4):
                tgt = cmd[i, j] if new else prev[i, j]
                u[i, j] = u[i, j] + (tgt - u[i, j]) * alpha
            u0, u1, u2, u3 = u[i, 0], u[i, 1], u[i, 2], u[i, 3]
            # ---- forces and torques held over the substep
            for row in range(4):  # (thrust N, Mx, My, Mz N m) = wrench_matrix @ u, fixed order
                c = P_WRENCH + 4 * row
                wrench[row] = (((P[i, c] * u0 + P[i, c + 1] * u1) + P[i, c + 2] * u2)
                               + P[i, c + 3] * u3)
            thrust, mx, my, mz = wrench[0], wrench[1], wrench[2], wrench[3]
            if ground:
                hgt = -(x[2] + x[14] * P[i, P_ROTOR_Z])
                if not math.isfinite(hgt):
                    out[0, 0, 0] = hgt
                    return i
                ratio = ge_r / (4.0 * _maximum(hgt, 1e-6))
                ge = 1.0 / _maximum(1.0 - ratio * ratio, ge_inv_max)
                thrust = thrust * ge
                mx = mx * ge
                my = my * ge
            tom = -(thrust / m)
            ac0 = P[i, P_EXT_FORCE] / m
            ac1 = P[i, P_EXT_FORCE + 1] / m
            ac2 = P[i, P_EXT_FORCE + 2] / m + g
            al0 = (mx + P[i, P_EXT_TORQUE]) / jx
            al1 = (my + P[i, P_EXT_TORQUE + 1]) / jy
            al2 = (mz + P[i, P_EXT_TORQUE + 2]) / jz
            q1x = q1y = q1z = q2x = q2y = q2z = 0.0
            if quasi:  # the ball hangs while the attach point is higher than the string
                a_alt = -(((x[2] + x[8] * at0) + x[11] * at1) + x[14] * at2)
                w_p = mp * g * (1.0 if a_alt > plen else 0.0)
                ac2 += w_p / m
                wj0, wj1, wj2 = w_p / jx, w_p / jy, w_p / jz
                q1x, q1y, q1z = at1 * wj0, at2 * wj1, at0 * wj2  # a_cyc1 (a1, a2, a0) W / J
                q2x, q2y, q2z = at2 * wj0, at0 * wj1, at1 * wj2  # a_cyc2 (a2, a0, a1) W / J
            was_landed = floor and landed[i]
            if was_landed:
                for r in range(18):
                    xb[r] = x[r]
            # ---- RK4: stage st evaluates the right-hand side at xs into K[st]
            for st in range(4):
                if st == 0:
                    for r in range(lo, nx):
                        xs[r] = x[r]
                elif st == 3:
                    for r in range(lo, nx):
                        xs[r] = K[2, r] * h + x[r]
                else:
                    for r in range(lo, nx):
                        xs[r] = K[st - 1, r] * hh + x[r]
                v0, v1, v2 = xs[3], xs[4], xs[5]
                pr, qr, rr = xs[15], xs[16], xs[17]
                # translation: thrust along -body z (column 2 of R), drag
                a0 = xs[12] * tom + ac0
                a1 = xs[13] * tom + ac1
                a2 = xs[14] * tom + ac2
                if paper:  # eq. 1: -(K1/m) v|v| per axis, ground velocity
                    a0 -= (abs(v0) * v0) * k1m
                    a1 -= (abs(v1) * v1) * k1m
                    a2 -= (abs(v2) * v2) * k1m
                else:  # drag area on airspeed
                    va0, va1, va2 = v0 - wx, v1 - wy, v2 - wz
                    b = math.sqrt((va0 * va0 + va1 * va1) + va2 * va2) * dc
                    a0 -= va0 * b
                    a1 -= va1 * b
                    a2 -= va2 * b
                # attitude: R_dot = R [w]x, column by column
                for r in range(3):
                    c0, c1, c2 = xs[6 + r], xs[9 + r], xs[12 + r]
                    K[st, 6 + r] = c1 * rr - c2 * qr
                    K[st, 9 + r] = c2 * pr - c0 * rr
                    K[st, 12 + r] = c0 * qr - c1 * pr
                # rotation: J w_dot = M - w x Jw - K2 w|w|
                d0 = (qr * rr) * gy0 - (abs(pr) * pr) * kj0 + al0
                d1 = (rr * pr) * gy1 - (abs(qr) * qr) * kj1 + al1
                d2 = (pr * qr) * gy2 - (abs(rr) * rr) * kj2 + al2
                if quasi:  # torque W a x (R^T e_z); row 2 of R is xs[8], xs[11], xs[14]
                    d0 = (d0 + xs[14] * q1x) - xs[11] * q2x
                    d1 = (d1 + xs[8] * q1y) - xs[14] * q2y
                    d2 = (d2 + xs[11] * q1z) - xs[8] * q2z
                elif pend:  # ball on an elastic tension-only string
                    wa0 = qr * at2 - rr * at1  # w x a, body FRD
                    wa1 = rr * at0 - pr * at2
                    wa2 = pr * at1 - qr * at0
                    ap0 = ((xs[0] + xs[6] * at0) + xs[9] * at1) + xs[12] * at2
                    ap1 = ((xs[1] + xs[7] * at0) + xs[10] * at1) + xs[13] * at2
                    ap2 = ((xs[2] + xs[8] * at0) + xs[11] * at1) + xs[14] * at2
                    av0 = ((v0 + xs[6] * wa0) + xs[9] * wa1) + xs[12] * wa2
                    av1 = ((v1 + xs[7] * wa0) + xs[10] * wa1) + xs[13] * wa2
                    av2 = ((v2 + xs[8] * wa0) + xs[11] * wa1) + xs[14] * wa2
                    e0, e1, e2 = xs[18] - ap0, xs[19] - ap1, xs[20] - ap2
                    dist = math.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
                    dm = _maximum(dist, 1e-9)
                    e0, e1, e2 = e0 / dm, e1 / dm, e2 / dm
                    stretch = dist - plen
                    bv0, bv1, bv2 = xs[21], xs[22], xs[23]
                    sdot = ((bv0 - av0) * e0 + (bv1 - av1) * e1) + (bv2 - av2) * e2
                    ten = _maximum(kmp * stretch + cmp_ * sdot, 0.0)
                    ten = ten * (1.0 if stretch > 0.0 else 0.0)  # zero while slack
                    K[st, 0], K[st, 1], K[st, 2] = v0, v1, v2
                    K[st, 18], K[st, 19], K[st, 20] = bv0, bv1, bv2
                    ba0 = e0 * -ten
                    ba1 = e1 * -ten
                    ba2 = e2 * -ten + g
                    w0, w1, w2 = bv0 - wx, bv1 - wy, bv2 - wz
                    sb = math.sqrt((w0 * w0 + w1 * w1) + w2 * w2) * pdc
                    K[st, 21] = ba0 - w0 * sb
                    K[st, 22] = ba1 - w1 * sb
                    K[st, 23] = ba2 - w2 * sb
                    tm = ten * mp
                    f0, f1, f2 = e0 * tm, e1 * tm, e2 * tm  # string force on the vehicle, NED
                    a0 += f0 / m
                    a1 += f1 / m
                    a2 += f2 / m
                    fb0 = (xs[6] * f0 + xs[7] * f1) + xs[8] * f2  # R^T f, body FRD
                    fb1 = (xs[9] * f0 + xs[10] * f1) + xs[11] * f2
                    fb2 = (xs[12] * f0 + xs[13] * f1) + xs[14] * f2
                    d0 += (at1 * fb2 - at2 * fb1) / jx
                    d1 += (at2 * fb0 - at0 * fb2) / jy
                    d2 += (at0 * fb1 - at1 * fb0) / jz
                K[st, 3], K[st, 4], K[st, 5] = a0, a1, a2
                K[st, 15], K[st, 16], K[st, 17] = d0, d1, d2
            if lo == 3:  # p += h v0 + h^2/6 (a1 + a2 + a3)
                for r in range(3):
                    b = ((K[0, 3 + r] + K[1, 3 + r]) + K[2, 3 + r]) * h6 + x[3 + r]
                    x[r] += b * h
            for r in range(lo, nx):
                x[r] += ((K[0, r] + (K[1, r] + K[2, r]) * 2.0) + K[3, r]) * h6
            # ---- the floor
            if floor:
                if was_landed:
                    stay = K[0, 5] >= 0.0  # net vertical force still points down: stay put
                    if stay:
                        for r in range(18):
                            x[r] = xb[r]
                        for r in range(3):
                            x[3 + r] = 0.0
                            x[15 + r] = 0.0
                    landed[i] = stay
                floor_z = -P[i, P_H_LANDED]
                if x[2] > floor_z:
                    x[2] = floor_z
                    for r in range(3):
                        x[3 + r] = 0.0
                        x[15 + r] = 0.0
                    landed[i] = True
                if pend:
                    bz = -P[i, P_P_RADIUS]
                    if x[20] > bz:
                        x[20] = bz
                        x[21] = 0.0
                        x[22] = 0.0
                        x[23] = 0.0
        # ---- end of the tick
        for j in range(4):
            prev[i, j] = cmd[i, j]
        ep_tick[i] += 1
        if ep_tick[i] % _ORTHO_EVERY == 0:
            _orthonormalise(x)
        for r in range(nx):
            X[r, i] = x[r]
        _write_state(x, P[i], u, i, mode, out, out_motors)
    return -1
