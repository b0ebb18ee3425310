"""A PX4-style multicopter PID cascade, batched: the paper's industry baseline.

Same tick (250 Hz), same mixer, same protocol as the SMC. The structure follows PX4's
multicopter position, attitude and rate controllers (v1.14 documentation), written for this
package:

1. **Position P** (MPC_XY_P, MPC_Z_P): v_sp = K_p (p_ref - p) + v_ref, limited to the velocity
   limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN).
2. **Velocity PID** (MPC_*_VEL_P/I/D_ACC): a_sp = K_p e_v + I - K_d d(v)/dt + a_ref, with the D
   term on the *measured* velocity (low-passed derivative), the integrator clamped to
   ``vel_int_lim`` and frozen (anti-windup) on an axis whose output is saturated in the
   direction the error pushes (thrust clip vertically, tilt limit horizontally).
3. **Acceleration -> thrust vector**: the specific force a_sp - g e_z sets the body z axis
   z_b = -(a_sp - g e_z) / |.|, tilted at most ``tilt_max`` (35 deg, as the SMC) from vertical,
   and the collective tau_T = hover (g - a_z) / (g cos tilt) (PX4: vertical priority;
   MPC_THR_HOVER = :attr:`VehicleParams.hover_throttle`), clipped to [0.12, 1] (MPC_THR_MIN).
   The attitude setpoint is built from z_b and the reference yaw (PX4 bodyzToAttitude).
4. **Attitude P** (MC_ROLL_P, MC_PITCH_P, MC_YAW_P) on the quaternion error, with PX4's yaw
   weighting: the tilt (reduced attitude) is corrected first and only MC_YAW_WEIGHT of the yaw
   error is mixed in; rate setpoint = K_att * 2 imag(q_e) + the reference yaw rate about the
   world z axis; clipped to MC_*RATE_MAX.
5. **Rate PID** (MC_*RATE_P/I/D) with D on the measured rates (derivative of the rates,
   low-passed at ``D_CUTOFF_HZ``), the integrator clamped to MC_*_INT_LIM and frozen on an axis
   that the mixer saturated in the direction of the error (PX4's saturation feedback), and
   integrators held while the vehicle sits on the ground (PX4 land detector).

Gains: :class:`~quadsmc_gym.control.gains.PIDGains`, PX4 defaults with the rate gains scaled to
the S500 by the ratio of control authority to inertia (documented there).

Compiled: :func:`pid_tick` is the whole tick, one call per :meth:`PIDController.act`; constants
(:data:`PID_CONST`), gains (:data:`PID_GAINS`), state (:data:`PID_STATE`) and status
(:data:`PID_STATUS`) are named records.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control.base import (
    OBS_RECORD,
    CompiledAct,
    as_records,
    gather_rows,
    record_dtype,
)
from quadsmc_gym.control.filters import LowPass, lowpass_step
from quadsmc_gym.control.gains import PIDGains
from quadsmc_gym.control.mixer import (
    MIX_STATUS_FIELDS,
    MIXER_FIELDS,
    Mixer,
    mix_vehicle,
    mixer_constants,
)
from quadsmc_gym.control.smc import GATE_H0, _Status
from quadsmc_gym.jit import Kernel, inline, njit
from quadsmc_gym.validation import ArgumentTypeError, finite_float, positive_int
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["D_CUTOFF_HZ", "PID_CONST", "PID_GAINS", "PID_STATE", "PID_STATUS", "THR_MIN",
           "PIDController", "attitude_from_bodyz", "pid_tick", "quat_between",
           "quat_from_euler", "quat_from_rotmat", "quat_mul"]

D_CUTOFF_HZ = 30.0
"""Low-pass cutoff of the derivative terms (rates and velocity), Hz (paper: 30 Hz filtering)."""
THR_MIN = 0.12
"""MPC_THR_MIN: the smallest collective thrust the position controller commands."""

_F8 = np.float64
_B = np.bool_
PID_CONST = record_dtype(MIXER_FIELDS, [
    ("g", _F8),                  # gravity, m/s^2
    ("hover", _F8),              # hover throttle (MPC_THR_HOVER)
    ("cm_height", _F8),          # CM height when landed, m
    ("land_h0", _F8),            # height below which the vehicle counts as landed, m
    ("thr_min", _F8),            # THR_MIN
    ("dt", _F8),                 # control period, s
    ("alpha", _F8),              # LowPass factor of the D terms
    ("tilt_max", _F8),           # rad
    ("vel_max", _F8, (3,)), ("vel_int_lim", _F8, (3,)),      # m/s, m/s^2
    ("rate_int_lim", _F8, (3,)), ("rate_max", _F8, (3,)),    # signal, rad/s
    ("yaw_weight", _F8),
    ("clean_motor", _F8),        # motor factor of a sanitised (bad) row
])
"""The PID's constants: one (1,) record built at reset."""
PID_GAINS = record_dtype([
    ("kp", _F8, (3,)), ("kvp", _F8, (3,)), ("kvi", _F8, (3,)), ("kvd", _F8, (3,)),
    ("att", _F8, (3,)),          # att_p, the yaw gain divided by the yaw weight (PX4)
    ("rp", _F8, (3,)), ("ri", _F8, (3,)), ("rd", _F8, (3,)),
])
"""One vehicle's PID gains (x, y, z or roll, pitch, yaw)."""
PID_STATE = record_dtype([
    ("vel_int", _F8, (3,)), ("rate_int", _F8, (3,)),         # integrators
    ("prev_vel", _F8, (3,)), ("prev_rate", _F8, (3,)),       # last measurements
    ("vel_d", _F8, (3,)), ("rate_d", _F8, (3,)),             # low-passed derivatives
    ("sat_pos", np.uint8, (4,)), ("sat_neg", np.uint8, (4,)),  # last mixer saturation flags
])
"""One vehicle's PID state."""
PID_STATUS = record_dtype([
    ("vel_sp", _F8, (3,)), ("acc_sp", _F8, (3,)), ("rate_sp", _F8, (3,)),
    ("att_err", _F8, (3,)), ("vel_int", _F8, (3,)), ("rate_int", _F8, (3,)),
    ("tilt_limited", _B), ("body_z_sp", _F8, (3,)),
], MIX_STATUS_FIELDS)
"""One vehicle's status after a tick."""
_STATUS_KEYS = tuple(k for k in PID_STATUS.names if k != "bad_obs")
_STATUS_KEYS = (*_STATUS_KEYS[:_STATUS_KEYS.index("pwm")], "motors",
                *_STATUS_KEYS[_STATUS_KEYS.index("pwm"):], "bad_obs")


# ----------------------------------------------------------------------------- quaternions
@inline
def quat_mul(aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float,
             bz: float) -> tuple[float, float, float, float]:
    """Hamilton product a b of quaternions (w, x, y, z)."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@inline
def _qnorm(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    s = math.sqrt(w * w + x * x + y * y + z * z)
    return w / s, x / s, y / s, z / s


@inline
def _cross(a0: float, a1: float, a2: float, b0: float, b1: float,
           b2: float) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit
def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> the unit quaternion (w, x, y, z) of R = Rz Ry Rx (FRD -> NED)."""
    hr, hp, hy = 0.5 * roll, 0.5 * pitch, 0.5 * yaw
    chr_, shr = math.cos(hr), math.sin(hr)
    chp, shp = math.cos(hp), math.sin(hp)
    chy, shy = math.cos(hy), math.sin(hy)
    return (chr_ * chp * chy + shr * shp * shy, shr * chp * chy - chr_ * shp * shy,
            chr_ * shp * chy + shr * chp * shy, chr_ * chp * shy - shr * shp * chy)


@njit
def quat_from_rotmat(xb0: float, xb1: float, xb2: float, yb0: float, yb1: float, yb2: float,
                     zb0: float, zb1: float, zb2: float) -> tuple[float, float, float, float]:
    """R = [x_b y_b z_b] (its columns, NED) -> unit quaternion (w, x, y, z), w >= 0 (Shepperd:
    the largest of |w|, |x|, |y|, |z| from the diagonal, the rest from the off-diagonals)."""
    d0, d1, d2 = xb0, yb1, zb2
    tr = d0 + d1 + d2
    s21, s12 = yb2, zb1
    s02, s20 = zb0, xb2
    s10, s01 = xb1, yb0
    kk = 0
    best = tr
    if d0 > best:
        kk, best = 1, d0
    if d1 > best:
        kk, best = 2, d1
    if d2 > best:
        kk = 3
    if kk == 0:
        big = math.sqrt(max(1.0 + tr, 1e-12)) * 2.0
        inv = 1.0 / big
        q0, q1, q2, q3 = 0.25 * big, (s21 - s12) * inv, (s02 - s20) * inv, (s10 - s01) * inv
    elif kk == 1:
        big = math.sqrt(max(1.0 + d0 - d1 - d2, 1e-12)) * 2.0
        inv = 1.0 / big
        q0, q1, q2, q3 = (s21 - s12) * inv, 0.25 * big, (s01 + s10) * inv, (s02 + s20) * inv
    elif kk == 2:
        big = math.sqrt(max(1.0 - d0 + d1 - d2, 1e-12)) * 2.0
        inv = 1.0 / big
        q0, q1, q2, q3 = (s02 - s20) * inv, (s01 + s10) * inv, 0.25 * big, (s12 + s21) * inv
    else:
        big = math.sqrt(max(1.0 - d0 - d1 + d2, 1e-12)) * 2.0
        inv = 1.0 / big
        q0, q1, q2, q3 = (s10 - s01) * inv, (s02 + s20) * inv, (s12 + s21) * inv, 0.25 * big
    q0, q1, q2, q3 = _qnorm(q0, q1, q2, q3)
    if q0 < 0.0:
        return -q0, -q1, -q2, -q3
    return q0, q1, q2, q3


@njit
def quat_between(u0: float, u1: float, u2: float, v0: float, v1: float,
                 v2: float) -> tuple[float, float, float, float]:
    """The shortest rotation taking unit u to unit v (antiparallel: a half turn about an axis
    orthogonal to u)."""
    bw = 1.0 + (u0 * v0 + u1 * v1 + u2 * v2)
    bx, by, bz = _cross(u0, u1, u2, v0, v1, v2)
    if bw < 1e-9:
        if abs(u0) < 0.9:
            a0, a1, a2 = _cross(u0, u1, u2, 1.0, 0.0, 0.0)
        else:
            a0, a1, a2 = _cross(u0, u1, u2, 0.0, 1.0, 0.0)
        an = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        bw, bx, by, bz = 0.0, a0 / an, a1 / an, a2 / an
    return _qnorm(bw, bx, by, bz)


@njit
def attitude_from_bodyz(zb0: float, zb1: float, zb2: float,
                        yaw: float) -> tuple[float, float, float, float, float, float]:
    """Body x and y axes (NED) of the attitude with body z axis z_b (unit, NED) and heading yaw
    (rad), PX4's bodyzToAttitude: (x_b, y_b) as six floats; R = [x_b y_b z_b]."""
    cyr, syr = math.cos(yaw), math.sin(yaw)
    xb0, xb1, xb2 = _cross(-syr, cyr, 0.0, zb0, zb1, zb2)
    nx = math.sqrt(xb0 * xb0 + xb1 * xb1 + xb2 * xb2)
    if nx > 1e-6:
        dn = max(nx, 1e-12)
        xb0, xb1, xb2 = xb0 / dn, xb1 / dn, xb2 / dn
    else:   # z_b horizontal and along the heading's y: a level x axis
        xb0, xb1, xb2 = cyr, syr, 0.0
    yb0, yb1, yb2 = _cross(zb0, zb1, zb2, xb0, xb1, xb2)
    return xb0, xb1, xb2, yb0, yb1, yb2


@inline
def _d_on_measurement(prev: np.ndarray, ydot: np.ndarray, k: int, value: float,
                      dt: float, alpha: float, first: bool, ok: bool) -> None:
    """The low-passed derivative of a measurement (D on measurement), channel k, in place."""
    if first:
        prev[k] = value
    du = (value - prev[k]) / dt
    if first:
        ydot[k] = du
    elif ok:
        ydot[k] = lowpass_step(ydot[k], du, alpha)
    if ok:
        prev[k] = value


# ----------------------------------------------------------------------------- the tick
@njit
def pid_tick(t: float, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray, rates: np.ndarray,
             mot: np.ndarray, rpos: np.ndarray, rvel: np.ndarray, racc: np.ndarray,
             ryaw: np.ndarray, ryr: np.ndarray, rya: np.ndarray, const: np.ndarray,
             gains: np.ndarray, state: np.ndarray, first_tick: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, int]:
    """One PID tick of N vehicles (module docstring), one vehicle at a time.

    const (1,) :data:`PID_CONST`; gains (N,) :data:`PID_GAINS`; state (N,) :data:`PID_STATE`,
    updated in place (held for a bad vehicle); ``first_tick`` (1,) bool: True on the first tick
    after reset (the derivative filters start there), cleared here. Returns fresh motors
    (N, 4), status (N,) :data:`PID_STATUS` and the number of good vehicles whose mixer request
    was not finite."""
    n = pos.shape[0]
    first = first_tick[0]
    first_tick[0] = False
    x = as_records(np.empty(n, dtype=OBS_RECORD))
    motors = np.empty((n, 4))
    status = as_records(np.empty(n, dtype=PID_STATUS))
    c = const[0]
    gather_rows(t, pos, vel, eul, rates, mot, rpos, rvel, racc, ryaw, ryr, rya, c.clean_motor, x)
    gz, dt, alpha, tmax, thr_min, wy = c.g, c.dt, c.alpha, c.tilt_max, c.thr_min, c.yaw_weight
    nonfinite = 0
    for i in range(n):
        o, g, ps, st = x[i], gains[i], state[i], status[i]
        ok = o.ok
        height = -o.pos[2] - c.cm_height
        landed = height < c.land_h0

        # 1. position P, velocity limits
        vs0 = g.kp[0] * (o.ref_pos[0] - o.pos[0]) + o.ref_vel[0]
        vs1 = g.kp[1] * (o.ref_pos[1] - o.pos[1]) + o.ref_vel[1]
        vs2 = g.kp[2] * (o.ref_pos[2] - o.pos[2]) + o.ref_vel[2]
        vxy = math.sqrt(vs0 * vs0 + vs1 * vs1)
        f = min(1.0, c.vel_max[0] / max(vxy, 1e-12))
        vs0 = vs0 * f
        vs1 = vs1 * f
        vs2 = min(max(vs2, -c.vel_max[2]), 1.5)   # MPC_Z_VEL_MAX_UP / _DN

        # 2. velocity PID, D on measurement (low-passed derivative of the velocity)
        for k in range(3):
            _d_on_measurement(ps.prev_vel, ps.vel_d, k, o.vel[k], dt, alpha, first, ok)
        ev0 = vs0 - o.vel[0]
        ev1 = vs1 - o.vel[1]
        ev2 = vs2 - o.vel[2]
        as0 = g.kvp[0] * ev0 + ps.vel_int[0] - g.kvd[0] * ps.vel_d[0] + o.ref_acc[0]
        as1 = g.kvp[1] * ev1 + ps.vel_int[1] - g.kvd[1] * ps.vel_d[1] + o.ref_acc[1]
        as2 = g.kvp[2] * ev2 + ps.vel_int[2] - g.kvd[2] * ps.vel_d[2] + o.ref_acc[2]

        # 3. acceleration -> body z axis (tilt-limited) and collective thrust
        up = max(gz - as2, 0.1 * gz)              # vertical specific force, > 0
        h0 = -as0
        h1 = -as1
        hn = math.sqrt(h0 * h0 + h1 * h1)
        tilt_raw = math.atan2(hn, up)
        tilt_lim = tilt_raw > tmax
        tilt = min(tilt_raw, tmax)
        hd = max(hn, 1e-12)
        stl = math.sin(tilt)
        ctl = math.cos(tilt)
        zb0 = h0 / hd * stl
        zb1 = h1 / hd * stl
        zb2 = ctl
        thr_raw = c.hover * up / (gz * ctl)
        thr = min(max(thr_raw, thr_min), 1.0)

        # velocity integrator with anti-windup (thrust clip, tilt limit, mixer saturation);
        # NED z: a positive z error asks for less thrust
        di0 = g.kvi[0] * ev0 * dt
        di1 = g.kvi[1] * ev1 * dt
        di2 = g.kvi[2] * ev2 * dt
        thr_hi = (thr_raw >= 1.0) or ps.sat_pos[0] != 0
        thr_lo = (thr_raw <= thr_min) or ps.sat_neg[0] != 0
        if (thr_hi and di2 < 0) or (thr_lo and di2 > 0):
            di2 = 0.0
        push_out = di0 * as0 + di1 * as1 > 0
        if (tilt_lim and push_out) or landed:
            di0 = 0.0
            di1 = 0.0
        if ok:
            lim = c.vel_int_lim
            ps.vel_int[0] = min(max(ps.vel_int[0] + di0, -lim[0]), lim[0])
            ps.vel_int[1] = min(max(ps.vel_int[1] + di1, -lim[1]), lim[1])
            ps.vel_int[2] = min(max(ps.vel_int[2] + di2, -lim[2]), lim[2])

        # 4. attitude P on the quaternion error with yaw weighting
        sr, cr = o.sin[0], o.cos[0]
        sp, cp = o.sin[1], o.cos[1]
        sy, cy = o.sin[2], o.cos[2]
        ez0 = cr * sp * cy + sr * sy          # body z in NED: third column of R
        ez1 = cr * sp * sy - sr * cy
        ez2 = cr * cp
        qw, qx, qy, qz = quat_from_euler(o.euler[0], o.euler[1], o.euler[2])
        xb0, xb1, xb2, yb0, yb1, yb2 = attitude_from_bodyz(zb0, zb1, zb2, o.ref_yaw)
        q0, q1, q2, q3 = quat_from_rotmat(xb0, xb1, xb2, yb0, yb1, yb2, zb0, zb1, zb2)
        # reduced attitude (tilt first), then the yaw share of the remaining error
        bw, bx, by, bz = quat_between(ez0, ez1, ez2, zb0, zb1, zb2)
        rw, rx, ry, rz = quat_mul(bw, bx, by, bz, qw, qx, qy, qz)
        mw, mx, my, mz = quat_mul(rw, -rx, -ry, -rz, q0, q1, q2, q3)
        if mw < 0.0:
            mw, mx, my, mz = -mw, -mx, -my, -mz
        cw = min(max(mw, -1.0), 1.0)
        cz = min(max(mz, -1.0), 1.0)
        yw = math.cos(wy * math.acos(cw))
        yz = math.sin(wy * math.asin(cz))
        dw, dx, dy, dz = quat_mul(rw, rx, ry, rz, yw, 0.0, 0.0, yz)
        ew, ex, ey, ez = quat_mul(qw, -qx, -qy, -qz, dw, dx, dy, dz)
        if ew < 0.0:
            ex, ey, ez = -ex, -ey, -ez
        eq0, eq1, eq2 = 2.0 * ex, 2.0 * ey, 2.0 * ez
        # rate setpoint: P on the error + the reference yaw rate about world z (R^T e_z)
        yr = o.ref_yaw_rate
        rm = c.rate_max
        rs0 = min(max(g.att[0] * eq0 + -sp * yr, -rm[0]), rm[0])
        rs1 = min(max(g.att[1] * eq1 + sr * cp * yr, -rm[1]), rm[1])
        rs2 = min(max(g.att[2] * eq2 + cr * cp * yr, -rm[2]), rm[2])

        # 5. rate PID, D on measurement; rate integrator with anti-windup
        for k in range(3):
            wk = o.rates[k]
            _d_on_measurement(ps.prev_rate, ps.rate_d, k, wk, dt, alpha, first, ok)
            rsk = rs0 if k == 0 else (rs1 if k == 1 else rs2)
            e_w = rsk - wk
            st.tau_cmd[1 + k] = g.rp[k] * e_w + ps.rate_int[k] - g.rd[k] * ps.rate_d[k]
            rdint = g.ri[k] * e_w * dt
            frz = ((ps.sat_pos[1 + k] != 0 and rdint > 0) or (ps.sat_neg[1 + k] != 0 and rdint < 0)
                   or landed)
            if ok:
                rlim = c.rate_int_lim[k]
                ri = ps.rate_int[k] + (0.0 if frz else rdint)
                ps.rate_int[k] = min(max(ri, -rlim), rlim)

        # status, then the mixer; its saturation flags feed the next tick's anti-windup
        st.vel_sp[0], st.vel_sp[1], st.vel_sp[2] = vs0, vs1, vs2
        st.acc_sp[0], st.acc_sp[1], st.acc_sp[2] = as0, as1, as2
        st.rate_sp[0], st.rate_sp[1], st.rate_sp[2] = rs0, rs1, rs2
        st.att_err[0], st.att_err[1], st.att_err[2] = eq0, eq1, eq2
        for k in range(3):
            st.vel_int[k] = ps.vel_int[k]
            st.rate_int[k] = ps.rate_int[k]
        st.tilt_limited = tilt_lim
        st.body_z_sp[0], st.body_z_sp[1], st.body_z_sp[2] = zb0, zb1, zb2
        st.tau_cmd[0] = thr
        nonfinite += mix_vehicle(c, status, motors, i, ok)
        if ok:
            for j in range(4):
                ps.sat_pos[j] = st.sat_pos[j]
                ps.sat_neg[j] = st.sat_neg[j]
    return motors, status, nonfinite


def _as_pid_gains(gains: PIDGains | Sequence[PIDGains] | None) -> PIDGains:
    if gains is None:
        from quadsmc_gym.control.gain_sets import default_pid_gains

        return default_pid_gains()
    if isinstance(gains, PIDGains):
        return gains
    allowed = "None, a PIDGains, a batched PIDGains or a non-empty list of PIDGains"
    if isinstance(gains, (str, bytes, Mapping)) or not isinstance(gains, Iterable):
        raise ArgumentTypeError(f"gains = {gains!r} is not a PIDGains; allowed: {allowed}")
    gl = list(gains)
    if not gl or not all(isinstance(g, PIDGains) for g in gl):
        bad = next((g for g in gl if not isinstance(g, PIDGains)), None)
        raise ArgumentTypeError(f"gains = {gains!r}: "
                                + ("empty" if not gl else f"{bad!r} is not a PIDGains")
                                + f"; allowed: {allowed}")
    return PIDGains.stack(gl)


class PIDController:
    """PX4-style cascade (module docstring), N vehicles, one gain set per vehicle or shared.

    Args:
        gains: a :class:`PIDGains`, a batched set (B = N) or a list of N sets; None: defaults.
        mixer: ``"improved"`` or ``"simple"`` (the same mixers as the SMC).
        tilt_max_deg: tilt limit, deg.
        vehicle: the controller's vehicle model (hover throttle, mixer); default the gains'.

    A tick is one compiled call, :func:`pid_tick`.
    """

    status_dtype = PID_STATUS
    """The dtype of one vehicle's status record (:meth:`kernel`'s status output)."""

    def __init__(self, gains: PIDGains | Sequence[PIDGains] | None = None,
                 mixer: str = "improved", tilt_max_deg: float = 35.0,
                 vehicle: VehicleParams | None = None) -> None:
        tilt_max_deg = finite_float("tilt_max_deg", tilt_max_deg, 0.0, 80.0, low_open=True,
                                    high_open=True)
        if vehicle is not None and not isinstance(vehicle, VehicleParams):
            raise ArgumentTypeError(f"vehicle = {vehicle!r}; allowed: None or a VehicleParams")
        self.gains = _as_pid_gains(gains)
        self.vehicle = vehicle if vehicle is not None else self.gains.vehicle
        self.mixer = Mixer(mixer, self.vehicle)
        self.tilt_max = math.radians(tilt_max_deg)
        self.dt = 1.0 / self.vehicle.control_hz
        self.n: int | None = None
        self._status: _Status | None = None
        b = self.gains.batch_size
        self.reset(1 if b is None else b)

    def reset(self, n: int = 1) -> None:
        """Forget integrators, filters and saturation history; prepare for n vehicles."""
        n = positive_int("n", n)
        self.n = n
        g = self.gains.broadcast(n)
        r = as_records(np.zeros(n, dtype=PID_GAINS))
        r["kp"] = np.stack([g["xy_p"], g["xy_p"], g["z_p"]], axis=1)
        r["kvp"] = np.stack([g["xy_vel_p"], g["xy_vel_p"], g["z_vel_p"]], axis=1)
        r["kvi"] = np.stack([g["xy_vel_i"], g["xy_vel_i"], g["z_vel_i"]], axis=1)
        r["kvd"] = np.stack([g["xy_vel_d"], g["xy_vel_d"], g["z_vel_d"]], axis=1)
        # PX4 divides the yaw gain by the yaw weight, so that a small yaw error sees MC_YAW_P
        wy = float(self.gains.yaw_weight)
        r["att"] = g["att_p"] * np.array([1.0, 1.0, 1.0 / max(wy, 1e-4)])
        r["rp"], r["ri"], r["rd"] = g["rate_p"], g["rate_i"], g["rate_d"]
        self._gains = r
        self._c = self._constants()
        self._state = as_records(np.zeros(n, dtype=PID_STATE))
        self._first = np.ones(1, dtype=np.bool_)  # pid_tick clears it
        self._status = None
        self._act = CompiledAct(pid_tick, (self._c, self._gains, self._state, self._first), n,
                                self.status_dtype)

    def _constants(self) -> np.ndarray:
        """The (1,) :data:`PID_CONST` record."""
        veh, gains = self.vehicle, self.gains
        c = mixer_constants(veh, self.mixer.kind, self.mixer.lower, PID_CONST)
        c["g"] = veh.g
        c["hover"] = veh.hover_throttle
        c["cm_height"] = veh.cm_height_landed
        c["land_h0"] = GATE_H0
        c["thr_min"] = THR_MIN
        c["dt"] = self.dt
        c["alpha"] = LowPass(D_CUTOFF_HZ, self.dt).alpha
        c["tilt_max"] = self.tilt_max
        c["vel_max"] = np.asarray(gains.vel_max, dtype=float)
        c["vel_int_lim"] = np.asarray(gains.vel_int_lim, dtype=float)
        c["rate_int_lim"] = np.asarray(gains.rate_int_lim, dtype=float)
        c["rate_max"] = np.asarray(gains.rate_max, dtype=float)
        c["yaw_weight"] = float(gains.yaw_weight)
        c["clean_motor"] = S500.hover_throttle   # a sanitised row: a clean hover
        return c

    def act(self, obs: Observation) -> np.ndarray:
        """One tick: motor factors (N, 4) in [idle, 1] (idle for vehicles with bad input)."""
        motors, st, bad = self._act(obs)
        if bad:
            raise ValueError("tau contains a non-finite value")
        self._status = _Status(st, motors)
        return motors

    def kernel(self) -> Kernel:
        """The compiled tick for the closed-loop driver: :func:`pid_tick` on this controller's
        records (bound after :meth:`reset`); ``finish(status, motors)`` keeps the last tick's
        status for :meth:`status`."""
        return Kernel(pid_tick, (self._c, self._gains, self._state, self._first), self._finish)

    def _finish(self, status: np.ndarray, motors: np.ndarray) -> None:
        self._status = _Status(status, motors)

    def status(self) -> dict[str, np.ndarray]:
        """The last tick's internals (keys: vel_sp, acc_sp, rate_sp, att_err, vel_int,
        rate_int, tilt_limited, body_z_sp and the mixer's, as the SMC's), leading axis N."""
        s = self._status
        return {} if s is None else dict(s.as_dict(_STATUS_KEYS))
