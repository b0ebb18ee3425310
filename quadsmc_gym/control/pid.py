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
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control.base import (
    ObsArrays,
    gather_observation,
    unpack_observation,
)
from quadsmc_gym.control.filters import LowPass
from quadsmc_gym.control.gains import PIDGains
from quadsmc_gym.control.mixer import Mixer, mixer_constants
from quadsmc_gym.control.smc import GATE_H0
from quadsmc_gym.kernels import control as kc
from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["D_CUTOFF_HZ", "THR_MIN", "PIDController"]

D_CUTOFF_HZ = 30.0
"""Low-pass cutoff of the derivative terms (rates and velocity), Hz (paper: 30 Hz filtering)."""
THR_MIN = 0.12
"""MPC_THR_MIN: the smallest collective thrust the position controller commands."""


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (np.cross is slow for small N)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (N, 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    out = np.empty_like(a)
    out[:, 0] = aw * bw - ax * bx - ay * by - az * bz
    out[:, 1] = aw * bx + ax * bw + ay * bz - az * by
    out[:, 2] = aw * by - ax * bz + ay * bw + az * bx
    out[:, 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def _qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _quat_from_euler(e: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (N, 3) -> unit quaternions (N, 4) of R = Rz Ry Rx (body FRD -> NED)."""
    h = 0.5 * e
    cr, sr = np.cos(h[:, 0]), np.sin(h[:, 0])
    cp, sp = np.cos(h[:, 1]), np.sin(h[:, 1])
    cy, sy = np.cos(h[:, 2]), np.sin(h[:, 2])
    q = np.empty((e.shape[0], 4))
    q[:, 0] = cr * cp * cy + sr * sp * sy
    q[:, 1] = sr * cp * cy - cr * sp * sy
    q[:, 2] = cr * sp * cy + sr * cp * sy
    q[:, 3] = cr * cp * sy - sr * sp * cy
    return q


def _quat_from_rotmat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) -> unit quaternions (N, 4), w >= 0 (Shepperd's branch choice:
    the largest of w, x, y, z is computed from the diagonal, the rest from off-diagonals)."""
    n = r.shape[0]
    d0, d1, d2 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    tr = d0 + d1 + d2
    k = np.argmax(np.stack([tr, d0, d1, d2]), axis=0)
    s21, s12 = r[:, 2, 1], r[:, 1, 2]
    s02, s20 = r[:, 0, 2], r[:, 2, 0]
    s10, s01 = r[:, 1, 0], r[:, 0, 1]
    cand = np.empty((4, n, 4))
    big = np.sqrt(np.maximum(np.stack([1.0 + tr, 1.0 + d0 - d1 - d2, 1.0 - d0 + d1 - d2,
                                       1.0 - d0 - d1 + d2]), 1e-12)) * 2.0   # 4 |q_k|
    inv = 1.0 / big
    cand[0, :, 0] = 0.25 * big[0]
    cand[0, :, 1] = (s21 - s12) * inv[0]
    cand[0, :, 2] = (s02 - s20) * inv[0]
    cand[0, :, 3] = (s10 - s01) * inv[0]
    cand[1, :, 0] = (s21 - s12) * inv[1]
    cand[1, :, 1] = 0.25 * big[1]
    cand[1, :, 2] = (s01 + s10) * inv[1]
    cand[1, :, 3] = (s02 + s20) * inv[1]
    cand[2, :, 0] = (s02 - s20) * inv[2]
    cand[2, :, 1] = (s01 + s10) * inv[2]
    cand[2, :, 2] = 0.25 * big[2]
    cand[2, :, 3] = (s12 + s21) * inv[2]
    cand[3, :, 0] = (s10 - s01) * inv[3]
    cand[3, :, 1] = (s02 + s20) * inv[3]
    cand[3, :, 2] = (s12 + s21) * inv[3]
    cand[3, :, 3] = 0.25 * big[3]
    q = cand[k, np.arange(n)]
    q /= np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    return np.where(q[:, :1] < 0.0, -q, q)


def _quat_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit vectors u to v, (N, 4) (antiparallel: 180 deg turn)."""
    q = np.empty((u.shape[0], 4))
    q[:, 0] = 1.0 + np.einsum("ij,ij->i", u, v)
    q[:, 1:] = _cross(u, v)
    anti = q[:, 0] < 1e-9
    if anti.any():
        # a half turn about any axis orthogonal to u
        alt = np.where(np.abs(u[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]),
                       np.array([[0.0, 1.0, 0.0]]))
        axis = _cross(u, alt)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        q[anti, 0] = 0.0
        q[anti, 1:] = axis[anti]
    return q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]


def attitude_from_bodyz(z_b: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) body FRD -> NED with body z axis z_b (unit, NED) and heading
    yaw (rad) (PX4's bodyzToAttitude construction)."""
    n = z_b.shape[0]
    cy, sy = np.cos(yaw), np.sin(yaw)
    y_c = np.zeros((n, 3))
    y_c[:, 0], y_c[:, 1] = -sy, cy
    x_b = _cross(y_c, z_b)
    nx = np.sqrt(np.einsum("ij,ij->i", x_b, x_b))
    level = np.zeros((n, 3))
    level[:, 0], level[:, 1] = cy, sy
    # z_b horizontal and along y_c: fall back to a level x axis
    x_b = np.where((nx > 1e-6)[:, None], x_b / np.maximum(nx, 1e-12)[:, None], level)
    r = np.empty((n, 3, 3))
    r[:, :, 0] = x_b
    r[:, :, 1] = _cross(z_b, x_b)
    r[:, :, 2] = z_b
    return r


def _as_pid_gains(gains: PIDGains | Sequence[PIDGains] | None) -> PIDGains:
    if gains is None:
        from quadsmc_gym.control import default_pid_gains
        return default_pid_gains()
    if isinstance(gains, PIDGains):
        return gains
    gl = list(gains)
    if not gl or not all(isinstance(g, PIDGains) for g in gl):
        raise ValueError("gains must be a PIDGains, a batched PIDGains or a list of PIDGains")
    return PIDGains.stack(gl)


class PIDController:
    """PX4-style cascade (module docstring), N vehicles, one gain set per vehicle or shared.

    Args:
        gains: a :class:`PIDGains`, a batched set (B = N) or a list of N sets; None: defaults.
        mixer: ``"improved"`` or ``"simple"`` (the same mixers as the SMC).
        tilt_max_deg: tilt limit, deg.
        vehicle: the controller's vehicle model (hover throttle, mixer); default the gains'.

    A tick runs as one compiled kernel (:func:`quadsmc_gym.kernels.control.pid_tick`) unless
    ``QUADSMC_KERNELS=numpy`` selects the vectorised reference (:meth:`_act`); the two agree to
    rounding (``tests/test_kernels_control.py``).
    """

    def __init__(self, gains: PIDGains | Sequence[PIDGains] | None = None,
                 mixer: str = "improved", tilt_max_deg: float = 35.0,
                 vehicle: VehicleParams | None = None) -> None:
        if not 0.0 < tilt_max_deg < 80.0:
            raise ValueError(f"tilt_max_deg = {tilt_max_deg!r} must be in (0, 80)")
        self.gains = _as_pid_gains(gains)
        self.vehicle = vehicle if vehicle is not None else self.gains.vehicle
        self.mixer = Mixer(mixer, self.vehicle)
        self.tilt_max = math.radians(tilt_max_deg)
        self.dt = 1.0 / self.vehicle.control_hz
        self.n: int | None = None
        self._status: dict[str, np.ndarray] | kc.KernelStatus = {}
        # the compiled tick (kernels/control.py) or the numpy reference (_act), chosen here
        self._kernel = kernels_enabled()
        b = self.gains.batch_size
        self.reset(1 if b is None else b)

    def reset(self, n: int = 1) -> None:
        """Forget integrators, filters and saturation history; prepare for n vehicles."""
        n = int(n)
        if n < 1:
            raise ValueError(f"n = {n} must be >= 1")
        self.n = n
        g = self.gains.broadcast(n)
        self._g = g
        self._kp = np.stack([g["xy_p"], g["xy_p"], g["z_p"]], axis=1)
        self._kvp = np.stack([g["xy_vel_p"], g["xy_vel_p"], g["z_vel_p"]], axis=1)
        self._kvi = np.stack([g["xy_vel_i"], g["xy_vel_i"], g["z_vel_i"]], axis=1)
        self._kvd = np.stack([g["xy_vel_d"], g["xy_vel_d"], g["z_vel_d"]], axis=1)
        self._vel_int = np.zeros((n, 3))
        self._rate_int = np.zeros((n, 3))
        self._prev_rates: np.ndarray | None = None
        self._prev_vel: np.ndarray | None = None
        self._rate_d = LowPass(D_CUTOFF_HZ, self.dt)
        self._vel_d = LowPass(D_CUTOFF_HZ, self.dt)
        self._sat_pos = np.zeros((n, 4), dtype=bool)
        self._sat_neg = np.zeros((n, 4), dtype=bool)
        self._status = {}
        # compiled path: gains, constants and state as kernels/control.py lays them out
        gk = np.empty((n, kc.PG_END))
        gk[:, kc.PG_KP:kc.PG_KP + 3] = self._kp
        gk[:, kc.PG_KVP:kc.PG_KVP + 3] = self._kvp
        gk[:, kc.PG_KVI:kc.PG_KVI + 3] = self._kvi
        gk[:, kc.PG_KVD:kc.PG_KVD + 3] = self._kvd
        wy = float(self.gains.yaw_weight)
        gk[:, kc.PG_ATT:kc.PG_ATT + 3] = g["att_p"] * np.array([1.0, 1.0, 1.0 / max(wy, 1e-4)])
        gk[:, kc.PG_RP:kc.PG_RP + 3] = g["rate_p"]
        gk[:, kc.PG_RI:kc.PG_RI + 3] = g["rate_i"]
        gk[:, kc.PG_RD:kc.PG_RD + 3] = g["rate_d"]
        self._gk = gk
        self._ck = self._kernel_constants()
        self._ks = np.zeros((n, kc.PS_END))
        self._kfirst = True

    def _kernel_constants(self) -> np.ndarray:
        """The constant vector of :func:`quadsmc_gym.kernels.control.pid_tick`."""
        veh, gains = self.vehicle, self.gains
        c = np.zeros(kc.P_END)
        c[:kc.MX_END] = mixer_constants(veh, self.mixer.kind, self.mixer.lower)
        c[kc.P_G] = veh.g
        c[kc.P_G01] = 0.1 * veh.g
        c[kc.P_HOVER] = veh.hover_throttle
        c[kc.P_CMH] = veh.cm_height_landed
        c[kc.P_H0] = GATE_H0
        c[kc.P_THRMIN] = THR_MIN
        c[kc.P_DT] = self.dt
        c[kc.P_ALPHA] = self._vel_d.alpha
        c[kc.P_TILT] = self.tilt_max
        c[kc.P_VMAX:kc.P_VMAX + 3] = np.asarray(gains.vel_max, dtype=float)
        c[kc.P_VLIM:kc.P_VLIM + 3] = np.asarray(gains.vel_int_lim, dtype=float)
        c[kc.P_RLIM:kc.P_RLIM + 3] = np.asarray(gains.rate_int_lim, dtype=float)
        c[kc.P_RMAX:kc.P_RMAX + 3] = np.asarray(gains.rate_max, dtype=float)
        c[kc.P_WY] = float(gains.yaw_weight)
        c[kc.P_CLEAN] = S500.hover_throttle   # unpack_observation's clean hover
        return c

    def act(self, obs: Observation) -> np.ndarray:
        """One tick: motor factors (N, 4) in [idle, 1] (idle for vehicles with bad input)."""
        if self._kernel:
            a = gather_observation(obs, self.n)
            n = a[1].shape[0]
            motors = np.empty((n, 4))
            st = np.empty((n, kc.PID_K))
            bad = kc.pid_tick(*a, self._ck, self._gk, self._ks, self._kfirst, motors, st)
            self._kfirst = False
            if bad:
                raise ValueError("tau contains a non-finite value")
            self._status = kc.KernelStatus(kc.PID_VIEWS, st, motors)
            return motors
        return self._act(unpack_observation(obs, self.n))

    def status(self) -> dict[str, np.ndarray]:
        s = self._status
        return dict(s if isinstance(s, dict) else s.as_dict())

    def _act(self, o: ObsArrays) -> np.ndarray:
        g, veh, ok, dt = self._g, self.vehicle, o.ok, self.dt
        gains = self.gains
        vel_max = np.asarray(gains.vel_max, dtype=float)
        n = o.n
        height = -o.pos[:, 2] - veh.cm_height_landed
        landed = height < GATE_H0

        # 1. position P
        e_p = o.ref_pos - o.pos
        v_sp = self._kp * e_p + o.ref_vel
        vxy = np.linalg.norm(v_sp[:, :2], axis=1, keepdims=True)
        v_sp[:, :2] *= np.minimum(1.0, vel_max[0] / np.maximum(vxy, 1e-12))
        v_sp[:, 2] = np.clip(v_sp[:, 2], -vel_max[2], 1.5)  # MPC_Z_VEL_MAX_UP / _DN

        # 2. velocity PID, D on measurement
        e_v = v_sp - o.vel
        if self._prev_vel is None:
            self._prev_vel = o.vel.copy()
        acc_meas = self._vel_d.update((o.vel - self._prev_vel) / dt, active=ok)
        self._prev_vel = np.where(ok[:, None], o.vel, self._prev_vel)
        kvp, kvi, kvd = self._kvp, self._kvi, self._kvd
        acc_sp = kvp * e_v + self._vel_int - kvd * acc_meas + o.ref_acc

        # 3. acceleration -> body z axis (tilt-limited) and collective thrust
        gz = veh.g
        up = np.maximum(gz - acc_sp[:, 2], 0.1 * gz)        # vertical specific force, > 0
        horiz = -acc_sp[:, :2]
        hn = np.sqrt(horiz[:, 0] ** 2 + horiz[:, 1] ** 2)
        tilt_raw = np.arctan2(hn, up)
        tilt_lim = tilt_raw > self.tilt_max
        tilt = np.minimum(tilt_raw, self.tilt_max)
        dir_h = horiz / np.maximum(hn, 1e-12)[:, None]
        z_b = np.empty((n, 3))
        z_b[:, :2] = dir_h * np.sin(tilt)[:, None]
        z_b[:, 2] = np.cos(tilt)
        thr_raw = veh.hover_throttle * up / (gz * np.cos(tilt))
        thr = np.clip(thr_raw, THR_MIN, 1.0)

        # velocity integrator with anti-windup (thrust clip, tilt limit, mixer thrust saturation)
        lim = np.asarray(gains.vel_int_lim, dtype=float)
        dint = kvi * e_v * dt
        # NED z: a positive z error asks for less thrust
        thr_hi = (thr_raw >= 1.0) | self._sat_pos[:, 0]
        thr_lo = (thr_raw <= THR_MIN) | self._sat_neg[:, 0]
        freeze_z = (thr_hi & (dint[:, 2] < 0)) | (thr_lo & (dint[:, 2] > 0))
        push_out = np.sum(dint[:, :2] * acc_sp[:, :2], axis=1) > 0
        freeze_xy = (tilt_lim & push_out) | landed
        dint[:, 2] = np.where(freeze_z, 0.0, dint[:, 2])
        dint[:, :2] = np.where(freeze_xy[:, None], 0.0, dint[:, :2])
        vel_int = np.clip(self._vel_int + dint, -lim, lim)
        self._vel_int = np.where(ok[:, None], vel_int, self._vel_int)

        # 4. attitude P on the quaternion error with yaw weighting
        sr, cr = np.sin(o.euler[:, 0]), np.cos(o.euler[:, 0])
        sp, cp = np.sin(o.euler[:, 1]), np.cos(o.euler[:, 1])
        sy, cy = np.sin(o.euler[:, 2]), np.cos(o.euler[:, 2])
        e_z = np.empty((n, 3))            # body z in NED: third column of R
        e_z[:, 0] = cr * sp * cy + sr * sy
        e_z[:, 1] = cr * sp * sy - sr * cy
        e_z[:, 2] = cr * cp
        r_row2 = np.empty((n, 3))         # world z in body: third row of R
        r_row2[:, 0] = -sp
        r_row2[:, 1] = sr * cp
        r_row2[:, 2] = cr * cp
        q = _quat_from_euler(o.euler)
        qd = _quat_from_rotmat(attitude_from_bodyz(z_b, o.ref_yaw))
        qd_red = _qmul(_quat_between(e_z, z_b), q)
        q_mix = _qmul(_qconj(qd_red), qd)
        q_mix = np.where(q_mix[:, :1] < 0.0, -q_mix, q_mix)
        wy = float(gains.yaw_weight)
        qw = np.clip(q_mix[:, 0], -1.0, 1.0)
        qz = np.clip(q_mix[:, 3], -1.0, 1.0)
        yaw_part = np.zeros((n, 4))
        yaw_part[:, 0] = np.cos(wy * np.arccos(qw))
        yaw_part[:, 3] = np.sin(wy * np.arcsin(qz))
        qd_w = _qmul(qd_red, yaw_part)
        qe = _qmul(_qconj(q), qd_w)
        eq = 2.0 * np.where(qe[:, :1] < 0.0, -qe[:, 1:], qe[:, 1:])
        # PX4 divides the yaw gain by the yaw weight, so that a small yaw error sees MC_YAW_P
        att_p = g["att_p"] * np.array([1.0, 1.0, 1.0 / max(wy, 1e-4)])
        rate_sp = att_p * eq + r_row2 * o.ref_yaw_rate[:, None]  # R^T e_z * yaw rate
        rmax = np.asarray(gains.rate_max, dtype=float)
        rate_sp = np.clip(rate_sp, -rmax, rmax)

        # 5. rate PID, D on measurement
        w = o.rates
        if self._prev_rates is None:
            self._prev_rates = w.copy()
        wdot = self._rate_d.update((w - self._prev_rates) / dt, active=ok)
        self._prev_rates = np.where(ok[:, None], w, self._prev_rates)
        e_w = rate_sp - w
        tau_att = g["rate_p"] * e_w + self._rate_int - g["rate_d"] * wdot
        rdint = g["rate_i"] * e_w * dt
        freeze = ((self._sat_pos[:, 1:] & (rdint > 0)) | (self._sat_neg[:, 1:] & (rdint < 0))
                  | landed[:, None])
        rlim = np.asarray(gains.rate_int_lim, dtype=float)
        rate_int = np.clip(self._rate_int + np.where(freeze, 0.0, rdint), -rlim, rlim)
        self._rate_int = np.where(ok[:, None], rate_int, self._rate_int)

        # mixer
        tau_cmd = np.empty((n, 4))
        tau_cmd[:, 0] = thr
        tau_cmd[:, 1:] = tau_att
        tau_cmd = np.where(ok[:, None], tau_cmd, 0.0)
        res = self.mixer(tau_cmd)
        self._sat_pos = np.where(ok[:, None], res.sat_pos, self._sat_pos)
        self._sat_neg = np.where(ok[:, None], res.sat_neg, self._sat_neg)
        motors = np.where(ok[:, None], res.motors, self.mixer.lower)
        self._status = {
            "vel_sp": v_sp, "acc_sp": acc_sp, "rate_sp": rate_sp, "att_err": eq,
            "vel_int": self._vel_int.copy(), "rate_int": self._rate_int.copy(),
            "tilt_limited": tilt_lim, "body_z_sp": z_b,
            "tau_cmd": tau_cmd, "tau": res.tau, "motors": motors,
            "pwm": self.mixer.pwm(motors), "sat_pos": res.sat_pos, "sat_neg": res.sat_neg,
            "rp_scaled": res.rp_scaled, "thrust_shifted": res.thrust_shifted,
            "yaw_reduced": res.yaw_reduced, "motor_clipped": res.motor_clipped,
            "bad_obs": ~ok,
        }
        return motors
