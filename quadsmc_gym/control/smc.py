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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control.base import (
    ObsArrays,
    gather_observation,
    unpack_observation,
)
from quadsmc_gym.control.filters import SetpointFilter
from quadsmc_gym.control.gains import SMCGains
from quadsmc_gym.control.mixer import Mixer, mixer_constants
from quadsmc_gym.control.observer import DisturbanceObserver, gyroscopic, observer_constants
from quadsmc_gym.frames import euler_rate_matrix, wrap_angle
from quadsmc_gym.kernels import control as kc
from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = [
    "COS_FLOOR",
    "GATE_H0",
    "GATE_RAMP",
    "SETPOINT_FILTER_HZ",
    "TAU_T_FLOOR_FRACTION",
    "SMCController",
    "inverse_euler_rate_matrix",
    "saturation",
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


def saturation(x: np.ndarray, kind: str = "sat") -> np.ndarray:
    """Eq. 9 ``sat(x)`` = clip(x, -1, 1) (x = s / eps), or ``sgn`` (eq. 6)."""
    if kind == "sat":
        return np.clip(x, -1.0, 1.0)
    return np.sign(x)


def inverse_euler_rate_matrix(euler: np.ndarray) -> np.ndarray:
    """W^-1: body rates from Euler rates, w = W^-1 eta_dot, (N, 3, 3) (defined at any pitch)."""
    sr, cr = np.sin(euler[:, 0]), np.cos(euler[:, 0])
    sp, cp = np.sin(euler[:, 1]), np.cos(euler[:, 1])
    m = np.zeros((euler.shape[0], 3, 3))
    m[:, 0, 0] = 1.0
    m[:, 0, 2] = -sp
    m[:, 1, 1] = cr
    m[:, 1, 2] = sr * cp
    m[:, 2, 1] = -sr
    m[:, 2, 2] = cr * cp
    return m


def _euler_rate_matrix_dot(euler: np.ndarray, eta_dot: np.ndarray) -> np.ndarray:
    """d/dt W(euler) for Euler rates eta_dot, (N, 3, 3)."""
    sr, cr = np.sin(euler[:, 0]), np.cos(euler[:, 0])
    cp = np.cos(euler[:, 1])
    tp = np.tan(euler[:, 1])
    sec2 = 1.0 / cp ** 2
    phid, thd = eta_dot[:, 0], eta_dot[:, 1]
    m = np.zeros((euler.shape[0], 3, 3))
    m[:, 0, 1] = phid * cr * tp + thd * sr * sec2
    m[:, 0, 2] = -phid * sr * tp + thd * cr * sec2
    m[:, 1, 1] = -phid * sr
    m[:, 1, 2] = -phid * cr
    m[:, 2, 1] = phid * cr / cp + thd * sr * tp / cp
    m[:, 2, 2] = -phid * sr / cp + thd * cr * tp / cp
    return m


def _as_gains(gains: SMCGains | Sequence[SMCGains] | None) -> SMCGains:
    if gains is None:
        from quadsmc_gym.control import default_smc_gains
        return default_smc_gains()
    if isinstance(gains, SMCGains):
        return gains
    gl = list(gains)
    if not gl or not all(isinstance(g, SMCGains) for g in gl):
        raise ValueError("gains must be an SMCGains, a batched SMCGains or a list of SMCGains")
    return SMCGains.stack(gl)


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

    A tick runs as one compiled kernel (:func:`quadsmc_gym.kernels.control.smc_tick`: observer,
    laws, setpoint filter, mixer, status) unless ``QUADSMC_KERNELS=numpy`` selects the
    vectorised reference (:meth:`_act`); the two agree to rounding
    (``tests/test_kernels_control.py``).
    """

    def __init__(self, gains: SMCGains | Sequence[SMCGains] | None = None, observer: bool = True,
                 mixer: str = "improved", switching: str = "sat", tilt_max_deg: float = 35.0,
                 vehicle: VehicleParams | None = None,
                 setpoint_filter_hz: float = SETPOINT_FILTER_HZ) -> None:
        if switching not in SWITCHING:
            raise ValueError(f"switching = {switching!r}; allowed: {SWITCHING}")
        if not 0.0 < tilt_max_deg < 80.0:
            raise ValueError(f"tilt_max_deg = {tilt_max_deg!r} must be in (0, 80)")
        self.gains = _as_gains(gains)
        self.vehicle = vehicle if vehicle is not None else self.gains.vehicle
        self.use_observer = bool(observer)
        self.mixer = Mixer(mixer, self.vehicle)
        self.switching = switching
        self.sin_tilt_max = math.sin(math.radians(tilt_max_deg))
        self.dt = 1.0 / self.vehicle.control_hz
        self._filter = SetpointFilter(setpoint_filter_hz, SETPOINT_FILTER_ZETA, self.dt, 2)
        self.n: int | None = None
        self._status: dict[str, np.ndarray] | kc.KernelStatus = {}
        # the compiled tick (kernels/control.py) or the numpy reference (_act), chosen here
        self._kernel = kernels_enabled()
        self._ck = self._kernel_constants()
        b = self.gains.batch_size
        self.reset(1 if b is None else b)

    # ------------------------------------------------------------------ protocol
    def reset(self, n: int = 1) -> None:
        """Forget all state (filters, observer, status) and prepare for n vehicles."""
        n = int(n)
        if n < 1:
            raise ValueError(f"n = {n} must be >= 1")
        g = self.gains.broadcast(n)
        self._g = g
        self.n = n
        self._filter.reset(n)
        self.observer = DisturbanceObserver(g["k_f"], g["k_t"], self.dt, self.vehicle)
        self.observer.reset(n)
        # per-vehicle gain matrices, built once per reset
        veh = self.vehicle
        gam = np.asarray(veh.channel_effectiveness)
        j = np.asarray(veh.inertia)
        self._a_p = np.concatenate([g["a1"], g["a2"][:, None]], axis=1)          # (n, 3)
        self._a_a = np.concatenate([g["a3"], g["a4"][:, None]], axis=1)          # (n, 3)
        # E1 of the attitude surfaces in rad/s^2: k5 Gamma / J (roll, pitch), k7 Gamma_Y / Jz
        self._e1_a = np.concatenate([g["k5"], g["k7"][:, None]], axis=1) * (gam[1:] / j)
        self._inv_eps = 1.0 / np.asarray(g["eps"])                               # (n, 6)
        self._k4 = g["a2"] * veh.m / gam[0]                                      # A12
        self._status = {}
        gk = np.empty((n, kc.SG_END))
        gk[:, kc.SG_AP:kc.SG_AP + 3] = self._a_p
        gk[:, kc.SG_AA:kc.SG_AA + 3] = self._a_a
        gk[:, kc.SG_E1:kc.SG_E1 + 3] = self._e1_a
        gk[:, kc.SG_IEPS:kc.SG_IEPS + 6] = self._inv_eps
        gk[:, kc.SG_K4] = self._k4
        gk[:, kc.SG_K3] = g["k3"]
        gk[:, kc.SG_B3] = g["b3"]
        gk[:, kc.SG_B4] = g["b4"]
        gk[:, kc.SG_K1:kc.SG_K1 + 2] = g["k1"]
        gk[:, kc.SG_B1] = g["b1"]
        gk[:, kc.SG_B2] = g["b2"]
        gk[:, kc.SG_C:kc.SG_C + 2] = g["c"]
        self._gk = gk

    def _kernel_constants(self) -> np.ndarray:
        """The constant vector of :func:`quadsmc_gym.kernels.control.smc_tick`."""
        veh, f = self.vehicle, self._filter
        c = observer_constants(veh, self.dt)
        c[:kc.MX_END] = mixer_constants(veh, self.mixer.kind, self.mixer.lower)
        gam = np.asarray(veh.channel_effectiveness)
        c[kc.S_JG:kc.S_JG + 3] = np.asarray(veh.inertia) / gam[1:]
        c[kc.S_CMH] = veh.cm_height_landed
        c[kc.S_H0] = GATE_H0
        c[kc.S_RAMP] = GATE_RAMP
        c[kc.S_COSF] = COS_FLOOR
        c[kc.S_TAUF] = TAU_T_FLOOR_FRACTION * veh.hover_throttle
        c[kc.S_SINT] = self.sin_tilt_max
        c[kc.S_PHI:kc.S_PHI + 4] = f.phi.ravel()
        c[kc.S_WN2] = f.wn ** 2
        c[kc.S_2ZW] = 2.0 * f.zeta * f.wn
        c[kc.S_HOVER] = S500.hover_throttle   # unpack_observation's clean hover
        c[kc.S_OBS] = 1.0 if self.use_observer else 0.0
        c[kc.S_SGN] = 1.0 if self.switching == "sgn" else 0.0
        return c

    def act(self, obs: Observation) -> np.ndarray:
        """One tick: motor factors (N, 4) in [idle, 1] (idle for vehicles with bad input)."""
        if self._kernel:
            a = gather_observation(obs, self.n)
            n = a[1].shape[0]
            motors = np.empty((n, 4))
            st = np.empty((n, kc.SMC_K))
            if kc.smc_tick(*a, self._ck, self._gk, self._filter._buf, self.observer._buf,
                           motors, st):
                raise ValueError("tau contains a non-finite value")
            self._status = kc.KernelStatus(kc.SMC_VIEWS, st, motors)
            return motors
        o = unpack_observation(obs, self.n)
        return self._act(o)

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
        return dict(s if isinstance(s, dict) else s.as_dict())

    # ------------------------------------------------------------------ the law
    def _act(self, o: ObsArrays) -> np.ndarray:
        veh, g, ok, n = self.vehicle, self._g, o.ok, o.n
        gam = veh.channel_effectiveness
        j = veh.inertia
        m = veh.m
        sw = self.switching

        # --- observer (A30-A39) and its ground gate
        if self.use_observer:
            d_f, d_t = self.observer.update(o.vel, o.euler, o.rates, o.motors, active=ok)
            height = -o.pos[:, 2] - veh.cm_height_landed
            gate = np.minimum(np.maximum((height - GATE_H0) / GATE_RAMP, 0.0), 1.0)
            df_c = d_f * gate[:, None]
            dt_c = d_t * gate[:, None]
        else:
            gate = np.zeros(n)
            df_c = dt_c = np.zeros((n, 3))

        # --- translational errors and sliding variables (NED)
        e_p = o.pos - o.ref_pos
        ed_p = o.vel - o.ref_vel
        s_p = self._a_p * e_p + ed_p
        sat_p = saturation(s_p * self._inv_eps[:, :3], sw)
        vel = o.vel
        drag = veh.K1 * vel * np.abs(vel)

        # --- Z (A13 + A39)
        cphi = np.cos(o.euler[:, 0])
        ctheta = np.cos(o.euler[:, 1])
        psi = o.euler[:, 2]
        cc = np.maximum(cphi * ctheta, COS_FLOOR)
        k3p = np.maximum(g["k3"], g["b3"] * np.abs(e_p[:, 2]) + g["b4"] * np.abs(ed_p[:, 2]))
        tau_t = (k3p * sat_p[:, 2] + self._k4 * ed_p[:, 2] / cc
                 + (m * (veh.g - o.ref_acc[:, 2] + df_c[:, 2]) - drag[:, 2]) / (gam[0] * cc))

        # --- X, Y (A6, A7 + A39), divided by the commanded thrust
        tau_div = np.minimum(np.maximum(tau_t, TAU_T_FLOOR_FRACTION * veh.hover_throttle), 1.0)
        k1p = np.maximum(g["k1"], g["b1"][:, None] * np.abs(e_p[:, :2])
                         + g["b2"][:, None] * np.abs(ed_p[:, :2]))
        acc_xy = (k1p * sat_p[:, :2] + g["a1"] * ed_p[:, :2] + g["c"] * s_p[:, :2]
                  - o.ref_acc[:, :2] + df_c[:, :2])
        u12 = (m * acc_xy - drag[:, :2]) / (gam[0] * tau_div[:, None])
        # tilt limit: |(u1, u2)| <= sin(tilt_max), direction kept
        norm = np.sqrt(u12[:, 0] ** 2 + u12[:, 1] ** 2)
        tilt_limited = norm > self.sin_tilt_max
        shrink = np.where(tilt_limited, self.sin_tilt_max / np.maximum(norm, 1e-12), 1.0)
        u12 = u12 * shrink[:, None]
        # A8, arguments clipped to the arcsin domain
        sps, cps = np.sin(psi), np.cos(psi)
        raw = np.empty((n, 2))
        raw[:, 0] = np.arcsin(np.clip(u12[:, 0] * sps - u12[:, 1] * cps, -1.0, 1.0))
        raw[:, 1] = np.arcsin(np.clip((u12[:, 0] * cps + u12[:, 1] * sps) / np.cos(raw[:, 0]),
                                      -1.0, 1.0))
        att_x, att_xd, att_xdd = self._filter.update(raw, active=ok)

        # --- attitude (A14-A29 as one closed-form solve + A39)
        eta_des = np.empty((n, 3))
        eta_des_d = np.empty((n, 3))
        eta_des_dd = np.empty((n, 3))
        eta_des[:, :2], eta_des[:, 2] = att_x, o.ref_yaw
        eta_des_d[:, :2], eta_des_d[:, 2] = att_xd, o.ref_yaw_rate
        eta_des_dd[:, :2], eta_des_dd[:, 2] = att_xdd, o.ref_yaw_acc
        w = o.rates
        wm = euler_rate_matrix(o.euler)
        eta_d = np.einsum("nij,nj->ni", wm, w)
        e_a = o.euler - eta_des
        e_a[:, 2] = wrap_angle(e_a[:, 2])
        ed_a = eta_d - eta_des_d
        s_a = self._a_a * e_a + ed_a
        sat_a = saturation(s_a * self._inv_eps[:, 3:], sw)
        target = eta_des_dd - self._e1_a * sat_a - self._a_a * ed_a
        body = (-gyroscopic(w, j) - veh.K2 * w * np.abs(w)) / j
        b = (target - np.einsum("nij,nj->ni", _euler_rate_matrix_dot(o.euler, eta_d), w)
             - np.einsum("nij,nj->ni", wm, body))
        tau_cmd = np.empty((n, 4))
        tau_cmd[:, 0] = tau_t
        tau_cmd[:, 1:] = (j / gam[1:]) * (
            np.einsum("nij,nj->ni", inverse_euler_rate_matrix(o.euler), b) - dt_c)

        # --- mixer and PWM
        tau_cmd[~ok] = 0.0
        res = self.mixer(tau_cmd)
        motors = res.motors
        if not ok.all():
            motors = np.where(ok[:, None], motors, self.mixer.lower)

        self._status = {
            "s": np.concatenate([s_p, s_a], axis=1),
            "e": np.concatenate([e_p, e_a], axis=1),
            "e_dot": np.concatenate([ed_p, ed_a], axis=1),
            "sat": np.concatenate([sat_p, sat_a], axis=1),
            "k1_eff": k1p, "k3_eff": k3p,
            "att_des": eta_des, "att_des_rate": eta_des_d, "att_des_acc": eta_des_dd,
            "att_des_raw": raw, "tilt_limited": tilt_limited,
            "force_est": self.observer.force if self.use_observer else np.zeros((n, 3)),
            "torque_est": self.observer.torque if self.use_observer else np.zeros((n, 3)),
            "dob_gate": gate,
            "tau_cmd": tau_cmd, "tau": res.tau,
            "motors": motors, "pwm": self.mixer.pwm(motors),
            "sat_pos": res.sat_pos, "sat_neg": res.sat_neg,
            "rp_scaled": res.rp_scaled, "thrust_shifted": res.thrust_shifted,
            "yaw_reduced": res.yaw_reduced, "motor_clipped": res.motor_clipped,
            "bad_obs": ~ok,
        }
        return motors

    # ------------------------------------------------------------------ helpers
    def model(self) -> dict[str, Any]:
        """The control effectiveness the laws assume, per unit signal: p_dot, q_dot, r_dot in
        rad/s^2 (Gamma / J) and the vertical acceleration per unit tau_T in m/s^2 (4 Tmax / m)."""
        veh = self.vehicle
        gam = np.asarray(veh.channel_effectiveness)
        return {"rates_dot_per_tau": gam[1:] / np.asarray(veh.inertia),
                "z_dd_per_tau_T": -gam[0] / veh.m}
