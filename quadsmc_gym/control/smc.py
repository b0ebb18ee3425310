r"""The paper's sliding-mode controller (Appendix A) with the 6-D disturbance observer, batched.

One convention throughout: eq. 1 with eq. 3, NED/FRD, PX4 quad-x. A positive normalised signal
produces a positive acceleration about its axis:

    p_dot = (2 sqrt2 l Tmax tau_R - (w x Jw)_x - K2 p|p|) / Jx
    (q: Jy, tau_P; r: 4 Qmax tau_Y, Jz)
    (x, y, z)_dd = -(4 Tmax tau_T / m) (u1, u2, cos phi cos theta) - (K1/m) v|v| + (0, 0, g)

Each law is derived in the general form of eq. 10 for w_dd = F + beta u:
u = (1/beta)(-E1 sat(s/eps) - E2 s - E3 e_dot - F + w_dd_des), s = a e + e_dot, with E3 = a (eq. 8)
-- not copied from the paper, whose A14/A17 assume the opposite roll/pitch sign and whose eq. 14
carries a 1/sqrt2 (paper-notes.md). The results:

* **X, Y** (A6, A7; beta = -4 Tmax tau_T / m): with e = x - x_des,
  u1 = [m (k1' sat(s/eps) + k2 e_dot + c s - x_dd_des + d_fx) - K1 x_dot|x_dot|] / (4 Tmax tau_T),
  k1' = max(k1, b1|e| + b2|e_dot|), k2 = a1 (A5). The sign agrees with A6 (A6 is right in NED);
  ``+ m d_fx`` is A39's force compensation. tau_T is the *commanded*, DOB-compensated thrust of
  the Z law of this tick, floored at ``TAU_T_FLOOR_FRACTION`` x hover throttle (not A39's
  measured tau_Tr): the measured factor lags the command by the motor time constant, is near
  zero on the ground (a division by ~0 at take-off) and would feed the motor lag back into the
  attitude setpoint; the command is the thrust the new attitude will be flown with.
* **Tilt limit**: the demanded horizontal acceleration (u1, u2) is scaled down, direction kept,
  so that |(u1, u2)| <= sin(tilt_max) (the body z axis then leans at most tilt_max, default
  35 deg). **A8**: phi_des = arcsin(u1 sin psi - u2 cos psi), theta_des = arcsin((u1 cos psi +
  u2 sin psi) / cos phi_des), arguments clipped to [-1, 1], psi the measured yaw.
* **Z** (A13; beta = -4 Tmax cos phi cos theta / m), NED (z down, e = z - z_des > 0 means too low):
  tau_T = k3' sat(s_z/eps) + k4 e_dot / (c phi c theta) + (m g - m z_dd_des - K1 z_dot|z_dot|
  + m d_fz) / (4 Tmax c phi c theta), k3' = max(k3, b3|e| + b4|e_dot|), k4 = a2 m / (4 Tmax)
  (A12); c phi c theta floored at ``COS_FLOOR``.
* **Attitude** (A14-A29 in one step): with eta = (phi, theta, psi), eta_dot = W w
  (:func:`quadsmc_gym.frames.euler_rate_matrix`), w_dot = J^-1 (Gamma tau - w x Jw - K2 w|w|) + d_t,
  Gamma = diag(2 sqrt2 l Tmax, 2 sqrt2 l Tmax, 4 Qmax):

      eta_dd = W J^-1 Gamma tau + W_dot w + W J^-1 (-w x Jw - K2 w|w|) + W d_t.

  Setting eta_dd to the sliding-mode target eta_dd_des - (Gamma_i / J_i)(k5_i sat(s_i/eps_i)) - a_i
  e_dot_i per axis (E1 = k5 Gamma / J, k7 for yaw; E3 = a, i.e. k6 = a3 J / (2 sqrt2 l Tmax),
  k8 = a4 Jz / (4 Qmax): A19, A26) gives the paper's coupled system A tau = B (A27-A29) with
  A = W J^-1 Gamma. It is solved in closed form, tau = Gamma^-1 J W^-1 B, W^-1 being the
  rates-from-Euler-rates matrix (no numerical inverse; batched). The observer's term W d_t drops
  out as tau' = tau - Gamma^-1 J d_t: A39's torque compensation, with a *minus* sign in this
  convention. The yaw error is wrapped to [-pi, pi).
* **Setpoint derivatives**: phi_des, theta_des pass through :class:`~.filters.SetpointFilter`
  (second order, ``SETPOINT_FILTER_HZ`` = 4 Hz, zeta 0.8, exact discretisation): its output and
  its states are the setpoint and its first and second derivatives used above (delay about
  2 zeta / wn = 64 ms, small beside the position loop's 1-2 s). The bandwidth is a noise
  trade-off: A8 turns the noise of the position/velocity estimate into setpoint noise, and its
  second derivative grows as wn^2. With the VIO/IMU sensor model (world/sensors.py) the PWM
  chatter at hover was 67 us at 12 Hz, 20 us at 6 Hz and 10 us at 4 Hz (the paper's fine-tuned
  vehicle: 50 us), while noiseless tracking of the figure eight was as good or better at 4 Hz.
  Yaw uses the reference's analytic yaw, yaw_rate, yaw_acc.
* **Observer gating**: before take-off the floor carries the weight and the observer reads about
  -m g (paper Figure 21). Compensating that would cancel the take-off thrust. The observer runs
  all the time (status shows its estimate); its compensation is multiplied by a gate that ramps
  from 0 to 1 as the height of the CM above its landed height goes from ``GATE_H0`` (2 cm) to
  ``GATE_H0 + GATE_RAMP`` (7 cm): off on the ground, fully on after a few centimetres, continuous
  (no thrust step at lift-off or touch-down). At lift-off the estimate is already near zero
  (thrust = weight), so take-off is clean.

Compiled: :func:`smc_tick` is the whole tick (observation rule, observer, the laws above in
order, setpoint filter, mixer, status), one call per :meth:`SMCController.act`. Its data travel
as named records: the constants (:data:`SMC_CONST`: the mixer's, the observer's, the filter's
and the SMC's own fields), the per-vehicle gains (:data:`SMC_GAINS`), the observer and filter
states, and the per-vehicle status (:data:`SMC_STATUS`, from which ``status()`` is read).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control.base import (
    OBS_RECORD,
    CompiledAct,
    as_records,
    gather_rows,
    record_dtype,
)
from quadsmc_gym.control.filters import (
    FILTER_FIELDS,
    SetpointFilter,
    filter_channel,
    filter_constants,
)
from quadsmc_gym.control.gains import SMCGains
from quadsmc_gym.control.mixer import (
    FLAG_ARRAYS,
    MIX_STATUS_FIELDS,
    MIXER_FIELDS,
    Mixer,
    mix_vehicle,
    mixer_constants,
)
from quadsmc_gym.control.observer import (
    OBSERVER_FIELDS,
    DisturbanceObserver,
    observer_constants,
    observer_update_vehicle,
)
from quadsmc_gym.jit import Kernel, inline, njit
from quadsmc_gym.validation import ArgumentTypeError, bool_flag, choice, finite_float, positive_int
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = [
    "COS_FLOOR",
    "GATE_H0",
    "GATE_RAMP",
    "SETPOINT_FILTER_HZ",
    "SMC_CONST",
    "SMC_GAINS",
    "SMC_STATUS",
    "TAU_T_FLOOR_FRACTION",
    "SMCController",
    "inverse_euler_rate_matrix",
    "saturation",
    "smc_tick",
]

TAU_T_FLOOR_FRACTION = 0.25
"""tau_T used to divide u1, u2 is floored at this fraction of the hover throttle."""
COS_FLOOR = 0.5
"""cos(phi) cos(theta) in A13 is floored here (60 deg of tilt)."""
SETPOINT_FILTER_HZ = 4.0
SETPOINT_FILTER_ZETA = 0.8
GATE_H0 = 0.02
GATE_RAMP = 0.05
SWITCHING = ("sat", "sgn")

_F8 = np.float64
_B = np.bool_
SMC_CONST = record_dtype(MIXER_FIELDS, OBSERVER_FIELDS, FILTER_FIELDS, [
    ("J_gam", _F8, (3,)),        # J / Gamma[1:]: angular acceleration -> signal, kg m^2 / (N m)
    ("cm_height", _F8),          # CM height when landed, m
    ("gate_h0", _F8),            # GATE_H0, m
    ("gate_ramp", _F8),          # GATE_RAMP, m
    ("cos_floor", _F8),          # COS_FLOOR
    ("tau_t_floor", _F8),        # TAU_T_FLOOR_FRACTION x hover throttle
    ("sin_tilt_max", _F8),
    ("clean_motor", _F8),        # motor factor of a sanitised (bad) row
    ("observer", _B),            # run and compensate with the observer
    ("sgn", _B),                 # sgn switching (eq. 6) instead of sat (eq. 9)
])
"""The SMC's constants: one (1,) record built at construction."""
SMC_GAINS = record_dtype([
    ("a_p", _F8, (3,)),          # a1 (x, y), a2 (z), 1/s
    ("a_a", _F8, (3,)),          # a3 (roll, pitch), a4 (yaw), 1/s
    ("e1_a", _F8, (3,)),         # k5 Gamma / J (roll, pitch), k7 Gamma_Y / Jz, rad/s^2
    ("inv_eps", _F8, (6,)),      # 1 / eps per surface (x, y, z, roll, pitch, yaw)
    ("k4", _F8),                 # a2 m / (4 Tmax) (A12)
    ("k3", _F8), ("b3", _F8), ("b4", _F8),
    ("k1", _F8, (2,)), ("b1", _F8), ("b2", _F8),
    ("c", _F8, (2,)),
])
"""One vehicle's SMC gains, built at reset from the :class:`SMCGains`."""
SMC_STATUS = record_dtype([
    ("s", _F8, (6,)), ("e", _F8, (6,)), ("e_dot", _F8, (6,)), ("sat", _F8, (6,)),
    ("k1_eff", _F8, (2,)), ("k3_eff", _F8),
    ("att_des", _F8, (3,)), ("att_des_rate", _F8, (3,)), ("att_des_acc", _F8, (3,)),
    ("att_des_raw", _F8, (2,)), ("tilt_limited", _B),
    ("force_est", _F8, (3,)), ("torque_est", _F8, (3,)), ("dob_gate", _F8),
], MIX_STATUS_FIELDS)
"""One vehicle's status after a tick (``status()``, with the motors act() returned)."""
_STATUS_KEYS = tuple(k for k in SMC_STATUS.names if k != "bad_obs")
_STATUS_KEYS = (*_STATUS_KEYS[:_STATUS_KEYS.index("pwm")], "motors",
                *_STATUS_KEYS[_STATUS_KEYS.index("pwm"):], "bad_obs")


# ----------------------------------------------------------------------------- the law
@inline
def switch(x: float, sgn: bool) -> float:
    """Eq. 9 sat(x) = clip(x, -1, 1) (x = s / eps), or eq. 6 sgn(x) (sign, 0 at 0)."""
    if sgn:
        if x > 0.0:
            return 1.0
        if x < 0.0:
            return -1.0
        return x
    return min(max(x, -1.0), 1.0)


@inline
def wrap(a: float) -> float:
    """a wrapped to [-pi, pi): (a + pi) mod 2 pi - pi (floor-mod, as numpy)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@inline
def euler_rate_matrix_dot(sr: float, cr: float, cp: float, tp: float, phid: float,
                          thd: float) -> tuple[float, float, float, float, float, float]:
    """The non-zero entries (01, 02, 11, 12, 21, 22) of d/dt W(eta) at Euler rates
    (phid, thd), W the Euler-rates-from-body-rates matrix (frames.euler_rate_matrix)."""
    sec2 = 1.0 / (cp * cp)
    return (phid * cr * tp + thd * sr * sec2, -phid * sr * tp + thd * cr * sec2,
            -phid * sr, -phid * cr,
            phid * cr / cp + thd * sr * tp / cp, -phid * sr / cp + thd * cr * tp / cp)


@inline
def inverse_euler_rates(sr: float, cr: float, sp: float, cp: float, b0: float, b1: float,
                        b2: float) -> tuple[float, float, float]:
    """W^-1 b: body rates (FRD) from Euler rates b (defined at any pitch)."""
    return b0 + -sp * b2, cr * b1 + sr * cp * b2, -sr * b1 + cr * cp * b2


@njit
def smc_tick(t: float, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray, rates: np.ndarray,
             mot: np.ndarray, rpos: np.ndarray, rvel: np.ndarray, racc: np.ndarray,
             ryaw: np.ndarray, ryr: np.ndarray, rya: np.ndarray, const: np.ndarray,
             gains: np.ndarray, fs: np.ndarray, obs: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, int]:
    """One SMC tick of N vehicles (module docstring), one vehicle at a time.

    Inputs: the observation arrays of :func:`~quadsmc_gym.control.base.gather_observation`;
    const (1,) :data:`SMC_CONST`; gains (N,) :data:`SMC_GAINS`; fs (N,) setpoint-filter states
    and obs (N,) observer states, updated in place (held for a bad vehicle). Returns fresh
    motors (N, 4), status (N,) :data:`SMC_STATUS` and the number of good vehicles whose mixer
    request was not finite (the caller raises). (The outputs are allocated here: numpy builds
    a structured array about 5 us slower than numba does.)"""
    n = pos.shape[0]
    x = as_records(np.empty(n, dtype=OBS_RECORD))
    motors = np.empty((n, 4))
    status = as_records(np.empty(n, dtype=SMC_STATUS))
    c = const[0]
    gather_rows(t, pos, vel, eul, rates, mot, rpos, rvel, racc, ryaw, ryr, rya, c.clean_motor, x)
    sgn = c.sgn
    m, gz, k1, k2, gam0 = c.m, c.g, c.K1, c.K2, c.gam[0]
    j0, j1, j2 = c.J[0], c.J[1], c.J[2]
    sint = c.sin_tilt_max
    nonfinite = 0
    for i in range(n):
        o, g, st, ob = x[i], gains[i], status[i], obs[i]
        ok = o.ok
        sr, cr = o.sin[0], o.cos[0]
        sp, cp = o.sin[1], o.cos[1]
        sps, cps = o.sin[2], o.cos[2]
        tp = math.tan(o.euler[1])

        # --- observer (A30-A39) and its ground gate
        if c.observer:
            if ok:
                observer_update_vehicle(c, ob, o)
            height = -o.pos[2] - c.cm_height
            gate = min(max((height - c.gate_h0) / c.gate_ramp, 0.0), 1.0)
            dfc0, dfc1, dfc2 = ob.d_f[0] * gate, ob.d_f[1] * gate, ob.d_f[2] * gate
            dtc0, dtc1, dtc2 = ob.d_t[0] * gate, ob.d_t[1] * gate, ob.d_t[2] * gate
            for k in range(3):
                st.force_est[k] = m * ob.d_f[k]
                st.torque_est[k] = c.J[k] * ob.d_t[k]
        else:
            gate = 0.0
            dfc0 = dfc1 = dfc2 = dtc0 = dtc1 = dtc2 = 0.0
            for k in range(3):
                st.force_est[k] = 0.0
                st.torque_est[k] = 0.0
        st.dob_gate = gate

        # --- translational errors and sliding variables (NED)
        e0 = o.pos[0] - o.ref_pos[0]
        e1 = o.pos[1] - o.ref_pos[1]
        e2 = o.pos[2] - o.ref_pos[2]
        ed0 = o.vel[0] - o.ref_vel[0]
        ed1 = o.vel[1] - o.ref_vel[1]
        ed2 = o.vel[2] - o.ref_vel[2]
        s0 = g.a_p[0] * e0 + ed0
        s1 = g.a_p[1] * e1 + ed1
        s2 = g.a_p[2] * e2 + ed2
        sat0 = switch(s0 * g.inv_eps[0], sgn)
        sat1 = switch(s1 * g.inv_eps[1], sgn)
        sat2 = switch(s2 * g.inv_eps[2], sgn)
        v0, v1, v2 = o.vel[0], o.vel[1], o.vel[2]
        drag0 = k1 * v0 * abs(v0)
        drag1 = k1 * v1 * abs(v1)
        drag2 = k1 * v2 * abs(v2)

        # --- Z (A13 + A39)
        cc = max(cr * cp, c.cos_floor)
        k3p = max(g.k3, g.b3 * abs(e2) + g.b4 * abs(ed2))
        tau_t = (k3p * sat2 + g.k4 * ed2 / cc
                 + (m * (gz - o.ref_acc[2] + dfc2) - drag2) / (gam0 * cc))

        # --- X, Y (A6, A7 + A39), divided by the commanded thrust
        tau_div = min(max(tau_t, c.tau_t_floor), 1.0)
        k1p0 = max(g.k1[0], g.b1 * abs(e0) + g.b2 * abs(ed0))
        k1p1 = max(g.k1[1], g.b1 * abs(e1) + g.b2 * abs(ed1))
        acc0 = k1p0 * sat0 + g.a_p[0] * ed0 + g.c[0] * s0 - o.ref_acc[0] + dfc0
        acc1 = k1p1 * sat1 + g.a_p[1] * ed1 + g.c[1] * s1 - o.ref_acc[1] + dfc1
        u1 = (m * acc0 - drag0) / (gam0 * tau_div)
        u2 = (m * acc1 - drag1) / (gam0 * tau_div)
        # tilt limit: |(u1, u2)| <= sin(tilt_max), direction kept
        norm = math.sqrt(u1 * u1 + u2 * u2)
        tilt = norm > sint
        if tilt:
            shrink = sint / max(norm, 1e-12)
            u1 = u1 * shrink
            u2 = u2 * shrink
        # A8, arguments clipped to the arcsin domain
        raw0 = math.asin(min(max(u1 * sps - u2 * cps, -1.0), 1.0))
        raw1 = math.asin(min(max((u1 * cps + u2 * sps) / math.cos(raw0), -1.0), 1.0))

        # --- setpoint filter: phi_des, theta_des and their derivatives (held if bad)
        xf0, xd0, xdd0 = filter_channel(c, fs[i], 0, raw0, ok)
        xf1, xd1, xdd1 = filter_channel(c, fs[i], 1, raw1, ok)
        if ok:
            fs[i].started = True

        # --- attitude (A14-A29 as one closed-form solve + A39)
        p, q, r = o.rates[0], o.rates[1], o.rates[2]
        w01 = sr * tp                   # W (frames.euler_rate_matrix): eta_dot = W w
        w02 = cr * tp
        w21 = sr / cp
        w22 = cr / cp
        eta_d0 = p + w01 * q + w02 * r
        eta_d1 = cr * q + -sr * r
        eta_d2 = w21 * q + w22 * r
        ea0 = o.euler[0] - xf0
        ea1 = o.euler[1] - xf1
        ea2 = wrap(o.euler[2] - o.ref_yaw)
        eda0 = eta_d0 - xd0
        eda1 = eta_d1 - xd1
        eda2 = eta_d2 - o.ref_yaw_rate
        sa0 = g.a_a[0] * ea0 + eda0
        sa1 = g.a_a[1] * ea1 + eda1
        sa2 = g.a_a[2] * ea2 + eda2
        sta0 = switch(sa0 * g.inv_eps[3], sgn)
        sta1 = switch(sa1 * g.inv_eps[4], sgn)
        sta2 = switch(sa2 * g.inv_eps[5], sgn)
        # the sliding-mode target eta_dd
        tg0 = xdd0 - g.e1_a[0] * sta0 - g.a_a[0] * eda0
        tg1 = xdd1 - g.e1_a[1] * sta1 - g.a_a[1] * eda1
        tg2 = o.ref_yaw_acc - g.e1_a[2] * sta2 - g.a_a[2] * eda2
        # the body's own angular acceleration J^-1 (-w x Jw - K2 w|w|)
        bd0 = (-(q * r * (j2 - j1)) - k2 * p * abs(p)) / j0
        bd1 = (-(p * r * (j0 - j2)) - k2 * q * abs(q)) / j1
        bd2 = (-(p * q * (j1 - j0)) - k2 * r * abs(r)) / j2
        # B = target - W_dot w - W body
        m01, m02, m11, m12, m21, m22 = euler_rate_matrix_dot(sr, cr, cp, tp, eta_d0, eta_d1)
        b0 = tg0 - (m01 * q + m02 * r) - (bd0 + w01 * bd1 + w02 * bd2)
        b1 = tg1 - (m11 * q + m12 * r) - (cr * bd1 + -sr * bd2)
        b2 = tg2 - (m21 * q + m22 * r) - (w21 * bd1 + w22 * bd2)
        # tau = Gamma^-1 J (W^-1 B - d_t)
        wb0, wb1, wb2 = inverse_euler_rates(sr, cr, sp, cp, b0, b1, b2)

        # --- status and the request to the mixer
        st.s[0], st.s[1], st.s[2], st.s[3], st.s[4], st.s[5] = s0, s1, s2, sa0, sa1, sa2
        st.e[0], st.e[1], st.e[2], st.e[3], st.e[4], st.e[5] = e0, e1, e2, ea0, ea1, ea2
        st.e_dot[0], st.e_dot[1], st.e_dot[2] = ed0, ed1, ed2
        st.e_dot[3], st.e_dot[4], st.e_dot[5] = eda0, eda1, eda2
        st.sat[0], st.sat[1], st.sat[2], st.sat[3], st.sat[4], st.sat[5] = (
            sat0, sat1, sat2, sta0, sta1, sta2)
        st.k1_eff[0], st.k1_eff[1], st.k3_eff = k1p0, k1p1, k3p
        st.att_des[0], st.att_des[1], st.att_des[2] = xf0, xf1, o.ref_yaw
        st.att_des_rate[0], st.att_des_rate[1], st.att_des_rate[2] = xd0, xd1, o.ref_yaw_rate
        st.att_des_acc[0], st.att_des_acc[1], st.att_des_acc[2] = xdd0, xdd1, o.ref_yaw_acc
        st.att_des_raw[0], st.att_des_raw[1] = raw0, raw1
        st.tilt_limited = tilt
        st.tau_cmd[0] = tau_t
        st.tau_cmd[1] = c.J_gam[0] * (wb0 - dtc0)
        st.tau_cmd[2] = c.J_gam[1] * (wb1 - dtc1)
        st.tau_cmd[3] = c.J_gam[2] * (wb2 - dtc2)

        # --- mixer and PWM
        nonfinite += mix_vehicle(c, status, motors, i, ok)
    return motors, status, nonfinite


@njit
def _switch_batch(x: np.ndarray, sgn: bool, out: np.ndarray) -> None:
    for i in range(x.size):
        out[i] = switch(x[i], sgn)


@njit
def _attitude_matrices(euler: np.ndarray, eta_dot: np.ndarray, winv: np.ndarray,
                       wdot: np.ndarray) -> None:
    for i in range(euler.shape[0]):
        sr, cr = math.sin(euler[i, 0]), math.cos(euler[i, 0])
        sp, cp = math.sin(euler[i, 1]), math.cos(euler[i, 1])
        for k in range(3):
            col = inverse_euler_rates(sr, cr, sp, cp, 1.0 if k == 0 else 0.0,
                                      1.0 if k == 1 else 0.0, 1.0 if k == 2 else 0.0)
            winv[i, 0, k], winv[i, 1, k], winv[i, 2, k] = col
        (wdot[i, 0, 1], wdot[i, 0, 2], wdot[i, 1, 1], wdot[i, 1, 2], wdot[i, 2, 1],
         wdot[i, 2, 2]) = euler_rate_matrix_dot(sr, cr, cp, math.tan(euler[i, 1]),
                                                eta_dot[i, 0], eta_dot[i, 1])


def saturation(x: np.ndarray, kind: str = "sat") -> np.ndarray:
    """Eq. 9 ``sat(x)`` = clip(x, -1, 1) (x = s / eps), or ``sgn`` (eq. 6), elementwise."""
    a = np.asarray(x, dtype=float)
    flat = np.ascontiguousarray(a).ravel()
    out = np.empty_like(flat)
    _switch_batch(flat, kind == "sgn", out)
    return out.reshape(a.shape)


def _matrices(euler: np.ndarray, eta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.ascontiguousarray(euler, dtype=float)
    winv = np.zeros((e.shape[0], 3, 3))
    wdot = np.zeros((e.shape[0], 3, 3))
    _attitude_matrices(e, np.ascontiguousarray(eta_dot, dtype=float), winv, wdot)
    return winv, wdot


def inverse_euler_rate_matrix(euler: np.ndarray) -> np.ndarray:
    """W^-1: body rates from Euler rates, w = W^-1 eta_dot, (N, 3, 3) (defined at any pitch)."""
    e = np.asarray(euler, dtype=float)
    return _matrices(e, np.zeros_like(e))[0]


def _euler_rate_matrix_dot(euler: np.ndarray, eta_dot: np.ndarray) -> np.ndarray:
    """d/dt W(euler) for Euler rates eta_dot, (N, 3, 3)."""
    return _matrices(euler, eta_dot)[1]


def _as_gains(gains: SMCGains | Sequence[SMCGains] | None) -> SMCGains:
    if gains is None:
        from quadsmc_gym.control.gain_sets import default_smc_gains

        return default_smc_gains()
    if isinstance(gains, SMCGains):
        return gains
    allowed = "None, an SMCGains, a batched SMCGains or a non-empty list of SMCGains"
    if isinstance(gains, (str, bytes, Mapping)) or not isinstance(gains, Iterable):
        raise ArgumentTypeError(f"gains = {gains!r} is not an SMCGains; allowed: {allowed}")
    gl = list(gains)
    if not gl or not all(isinstance(g, SMCGains) for g in gl):
        bad = next((g for g in gl if not isinstance(g, SMCGains)), None)
        raise ArgumentTypeError(f"gains = {gains!r}: "
                                + ("empty" if not gl else f"{bad!r} is not an SMCGains")
                                + f"; allowed: {allowed}")
    return SMCGains.stack(gl)


class _Status:
    """A tick's status records and motors; the dict of named views is built on first use.
    Each tick has its own records, so views handed out are never overwritten later."""

    __slots__ = ("_d", "motors", "rec")

    def __init__(self, rec: np.ndarray, motors: np.ndarray) -> None:
        self.rec = rec
        self.motors = motors
        self._d: dict[str, np.ndarray] | None = None

    def as_dict(self, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        if self._d is None:
            rec = self.rec
            self._d = {k: (self.motors if k == "motors" else
                           rec[k].view(np.bool_) if k in FLAG_ARRAYS else rec[k]) for k in keys}
        return self._d


class SMCController:
    """Sliding-mode controller of Appendix A + disturbance observer + mixer (module docstring).

    Args:
        gains: an :class:`SMCGains` (one set for every vehicle), a batched set (B = N: one set
            per vehicle, e.g. a PSO swarm) or a list of N sets. None: the shipped defaults.
        observer: run and compensate with the 6-D observer (A30-A39).
        mixer: ``"improved"`` (Figure 6) or ``"simple"`` (Figure 5).
        switching: ``"sat"`` (eq. 9 boundary layer) or ``"sgn"`` (eq. 6).
        tilt_max_deg: tilt limit of the attitude setpoint, deg.
        vehicle: the controller's model of the vehicle; default the gains' vehicle.

    A tick is one compiled call, :func:`smc_tick`.
    """

    status_dtype = SMC_STATUS
    """The dtype of one vehicle's status record (:meth:`kernel`'s status output)."""

    def __init__(self, gains: SMCGains | Sequence[SMCGains] | None = None, observer: bool = True,
                 mixer: str = "improved", switching: str = "sat", tilt_max_deg: float = 35.0,
                 vehicle: VehicleParams | None = None,
                 setpoint_filter_hz: float = SETPOINT_FILTER_HZ) -> None:
        choice("switching", switching, SWITCHING)
        tilt_max_deg = finite_float("tilt_max_deg", tilt_max_deg, 0.0, 80.0, low_open=True,
                                    high_open=True)
        if vehicle is not None and not isinstance(vehicle, VehicleParams):
            raise ArgumentTypeError(f"vehicle = {vehicle!r}; allowed: None or a VehicleParams")
        setpoint_filter_hz = finite_float("setpoint_filter_hz", setpoint_filter_hz, 0.0,
                                          low_open=True)
        self.gains = _as_gains(gains)
        self.vehicle = vehicle if vehicle is not None else self.gains.vehicle
        self.use_observer = bool_flag("observer", observer)
        self.mixer = Mixer(mixer, self.vehicle)
        self.switching = switching
        self.sin_tilt_max = math.sin(math.radians(tilt_max_deg))
        self.dt = 1.0 / self.vehicle.control_hz
        self._filter = SetpointFilter(setpoint_filter_hz, SETPOINT_FILTER_ZETA, self.dt, 2)
        self.n: int | None = None
        self._status: _Status | None = None
        self._c = self._constants()
        b = self.gains.batch_size
        self.reset(1 if b is None else b)

    def _constants(self) -> np.ndarray:
        """The (1,) :data:`SMC_CONST` record."""
        veh = self.vehicle
        c = mixer_constants(veh, self.mixer.kind, self.mixer.lower, SMC_CONST)
        o = observer_constants(veh, self.dt)
        for name in o.dtype.names:
            c[name] = o[name]
        filter_constants(self._filter, c)
        gam = np.asarray(veh.channel_effectiveness)
        c["J_gam"] = np.asarray(veh.inertia) / gam[1:]
        c["cm_height"] = veh.cm_height_landed
        c["gate_h0"] = GATE_H0
        c["gate_ramp"] = GATE_RAMP
        c["cos_floor"] = COS_FLOOR
        c["tau_t_floor"] = TAU_T_FLOOR_FRACTION * veh.hover_throttle
        c["sin_tilt_max"] = self.sin_tilt_max
        c["clean_motor"] = S500.hover_throttle   # a sanitised row: a clean hover
        c["observer"] = self.use_observer
        c["sgn"] = self.switching == "sgn"
        return c

    # ------------------------------------------------------------------ protocol
    def reset(self, n: int = 1) -> None:
        """Forget all state (filters, observer, status) and prepare for n vehicles."""
        n = positive_int("n", n)
        g = self.gains.broadcast(n)
        self.n = n
        self._filter.reset(n)
        self.observer = DisturbanceObserver(g["k_f"], g["k_t"], self.dt, self.vehicle)
        self.observer.reset(n)
        veh = self.vehicle
        gam = np.asarray(veh.channel_effectiveness)
        j = np.asarray(veh.inertia)
        r = as_records(np.zeros(n, dtype=SMC_GAINS))
        r["a_p"] = np.concatenate([g["a1"], g["a2"][:, None]], axis=1)
        r["a_a"] = np.concatenate([g["a3"], g["a4"][:, None]], axis=1)
        # E1 of the attitude surfaces in rad/s^2: k5 Gamma / J (roll, pitch), k7 Gamma_Y / Jz
        r["e1_a"] = np.concatenate([g["k5"], g["k7"][:, None]], axis=1) * (gam[1:] / j)
        r["inv_eps"] = 1.0 / np.asarray(g["eps"])
        r["k4"] = g["a2"] * veh.m / gam[0]                                      # A12
        for k in ("k3", "b3", "b4", "k1", "b1", "b2", "c"):
            r[k] = g[k]
        self._gains = r
        self._status = None
        self._bind_act()

    def _bind_act(self) -> None:
        """Bind ``act``'s compiled tick to the current records (after :meth:`reset`, or after a
        subclass replaced the filter or the observer)."""
        self._act = CompiledAct(smc_tick, (self._c, self._gains, self._filter._state,
                                           self.observer._state), self.n, self.status_dtype)

    def act(self, obs: Observation) -> np.ndarray:
        """One tick: motor factors (N, 4) in [idle, 1] (idle for vehicles with bad input)."""
        motors, st, bad = self._act(obs)
        if bad:
            raise ValueError("tau contains a non-finite value")
        self._status = _Status(st, motors)
        return motors

    def kernel(self) -> Kernel:
        """The compiled tick for the closed-loop driver: :func:`smc_tick` on this controller's
        records (bound after :meth:`reset`); ``finish(status, motors)`` keeps the last tick's
        status for :meth:`status`."""
        return Kernel(smc_tick, (self._c, self._gains, self._filter._state,
                                 self.observer._state), self._finish)

    def _finish(self, status: np.ndarray, motors: np.ndarray) -> None:
        self._status = _Status(status, motors)

    def status(self) -> dict[str, np.ndarray]:
        """The last tick's internals, arrays with a leading N axis.

        Keys: ``s``, ``e``, ``e_dot``, ``sat`` (N, 6) per surface (x, y, z, roll, pitch, yaw;
        m/s, m, m/s, 1 / rad/s, rad, rad/s); ``k1_eff`` (N, 2), ``k3_eff`` (N,) the variable
        reaching gains; ``att_des``, ``att_des_rate``, ``att_des_acc`` (N, 3) the filtered
        attitude setpoint and its derivatives (rad, rad/s, rad/s^2; yaw from the reference);
        ``att_des_raw`` (N, 2) A8's unfiltered roll/pitch setpoint; ``tilt_limited`` (N,);
        ``force_est`` (N, 3) N world NED, ``torque_est`` (N, 3) N m body FRD (observer);
        ``dob_gate`` (N,) the compensation gate in [0, 1]; ``tau_cmd`` (N, 4) the signals sent to
        the mixer, ``tau`` (N, 4) those produced; ``motors`` (N, 4), ``pwm`` (N, 4) us; mixer
        flags ``sat_pos``, ``sat_neg`` (N, 4), ``rp_scaled``, ``thrust_shifted``,
        ``yaw_reduced``, ``motor_clipped`` (N,); ``bad_obs`` (N,).
        """
        s = self._status
        return {} if s is None else dict(s.as_dict(_STATUS_KEYS))

    # ------------------------------------------------------------------ helpers
    def model(self) -> dict[str, Any]:
        """The control effectiveness the laws assume, per unit signal: p_dot, q_dot, r_dot in
        rad/s^2 (Gamma / J) and the vertical acceleration per unit tau_T in m/s^2 (4 Tmax / m)."""
        veh = self.vehicle
        gam = np.asarray(veh.channel_effectiveness)
        return {"rates_dot_per_tau": gam[1:] / np.asarray(veh.inertia),
                "z_dd_per_tau_T": -gam[0] / veh.m}
