"""The six-axis disturbance observer of the paper (Appendix A.4, A30-A39), batched.

Model accelerations from the *measured* motor factors u_r (A30: tau_r = mix_matrix @ u_r, the
eq.-3 signals that the motors actually produce):

* A31, world NED: v_dot = -(4 Tmax tau_Tr / m) (u1, u2, cos(phi) cos(theta)) - (K1 / m) v|v|
  + (0, 0, g), with (u1, u2, cos phi cos theta) the third column of R(euler) (A1);
* A32, body FRD:  w_dot = J^-1 (Gamma tau_r[1:] - w x J w - K2 w|w|), Gamma = (2 sqrt2 l Tmax,
  2 sqrt2 l Tmax, 4 Qmax) = :attr:`VehicleParams.channel_effectiveness` [1:].

Observer (A33 for the force, A36 for the torque -- A36 is missing from the paper's text; it is
A33 with v -> w = (p, q, r) and k_f -> k_t):

    d_hat = z + k v_r,    z_dot = -k d_hat - k v_dot_model

so that d_hat_dot = k (v_r_dot - v_dot_model - d_hat): a first-order filter (time constant
1 / k) of the acceleration residual, whose error obeys e_dot = -k e for a constant disturbance
(A35, A38). d_f is an acceleration in world NED (m/s^2), d_t an angular acceleration in body FRD
(rad/s^2). Discrete form at the control tick dt: z_{k+1} = z_k + dt (-k d_hat_k - k a_mid), with
a_mid the mean of the model accelerations at the two ends of the tick (trapezoid: the velocity
increment v_{k+1} - v_k integrates the acceleration over the whole tick, during which the motors
and the attitude move). Stable for k dt < 2 (k = 5, dt = 4 ms: 0.02).

Reported estimates: force m d_f (N, world NED) and torque J d_t (N m, body FRD), the wrench an
external agent would apply to produce them (compare with ``Plant.set_external_wrench``).

Ground contact: on the ground the floor's reaction is a "disturbance" of -m g (the paper's
Figure 21 reads -12.75 N before take-off). The observer keeps estimating there (status shows it,
as the paper's log does); the *controller* decides whether to compensate (gated until airborne,
see :mod:`quadsmc_gym.control.smc`). :meth:`DisturbanceObserver.reset_rows` restarts chosen
vehicles at d_hat = 0.
"""

from __future__ import annotations

import numpy as np

from quadsmc_gym.frames import rotmat_from_euler
from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["DisturbanceObserver", "gyroscopic", "model_accelerations", "observer_constants"]


def gyroscopic(w: np.ndarray, j: np.ndarray) -> np.ndarray:
    """w x (J w) for body rates w (N, 3) and a diagonal inertia j (3,), N m."""
    p, q, r = w[:, 0], w[:, 1], w[:, 2]
    out = np.empty_like(w)
    out[:, 0] = q * r * (j[2] - j[1])
    out[:, 1] = p * r * (j[0] - j[2])
    out[:, 2] = p * q * (j[1] - j[0])
    return out


def model_accelerations(vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                        motors: np.ndarray, vehicle: VehicleParams = S500
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1 / A31-A32 accelerations from measured motor factors.

    Args:
        vel: world NED velocity (N, 3), m/s.
        euler: ZYX Euler angles (N, 3), rad.
        rates: body rates (N, 3), rad/s.
        motors: measured motor factors (N, 4).
    Returns:
        (v_dot (N, 3) m/s^2 world NED, w_dot (N, 3) rad/s^2 body FRD).
    """
    veh = vehicle
    tau_r = motors @ np.asarray(veh.mix_matrix).T                      # A30, (N, 4)
    gam = np.asarray(veh.channel_effectiveness)
    z_body = rotmat_from_euler(euler)[..., :, 2]                        # (u1, u2, c phi c theta)
    v_dot = -(gam[0] * tau_r[:, :1] / veh.m) * z_body - (veh.K1 / veh.m) * vel * np.abs(vel)
    v_dot[:, 2] += veh.g
    j = np.asarray(veh.inertia)
    w_dot = (gam[1:] * tau_r[:, 1:] - gyroscopic(rates, j) - veh.K2 * rates * np.abs(rates)) / j
    return v_dot, w_dot


def observer_constants(vehicle: VehicleParams, dt: float) -> np.ndarray:
    """The constant vector of the observer kernel (kernels/control.py: mixer block with the
    mix_matrix, then S_M ... S_DT)."""
    from quadsmc_gym.kernels import control as kc

    c = np.zeros(kc.S_END)
    c[kc.MX_MIX:kc.MX_MIX + 16] = np.asarray(vehicle.mix_matrix, dtype=float).ravel()
    c[kc.S_M] = vehicle.m
    c[kc.S_G] = vehicle.g
    c[kc.S_K1] = vehicle.K1
    c[kc.S_K2] = vehicle.K2
    c[kc.S_K1M] = vehicle.K1 / vehicle.m
    c[kc.S_GAM:kc.S_GAM + 4] = np.asarray(vehicle.channel_effectiveness)
    c[kc.S_J:kc.S_J + 3] = np.asarray(vehicle.inertia)
    c[kc.S_DT] = float(dt)
    return c


def _state_view(lo: int, hi: int) -> property:
    def get(self: DisturbanceObserver) -> np.ndarray:
        return self._buf[:, lo:hi]

    def put(self: DisturbanceObserver, value: np.ndarray) -> None:
        self._buf[:, lo:hi] = value

    return property(get, put)


class DisturbanceObserver:
    """Batched A33/A36 observer for N vehicles.

    Args:
        k_f: force observer gains (3,) or (N, 3), 1/s.
        k_t: torque observer gains (3,) or (N, 3), 1/s.
        dt: update period, s (the control tick).
        vehicle: the model's parameters (eq. 1, Table 1).

    The state (z_f, z_t, d_f, d_t, the previous model accelerations, the gains, a started flag)
    lives in one (N, 25) array ``_buf`` (layout ``O_*`` of :mod:`quadsmc_gym.kernels.control`);
    the attributes ``z_f``, ``d_f``, ... are views of it. The reference path (``QUADSMC_KERNELS=
    numpy``) builds a fresh buffer every update; the compiled path (and the SMC's kernel, which
    runs this observer inside its own tick) updates it in place.
    """

    z_f = _state_view(0, 3)
    z_t = _state_view(3, 6)
    d_f = _state_view(6, 9)
    d_t = _state_view(9, 12)
    _a_prev = _state_view(12, 15)
    _al_prev = _state_view(15, 18)
    k_f = _state_view(18, 21)
    k_t = _state_view(21, 24)

    def __init__(self, k_f: np.ndarray, k_t: np.ndarray, dt: float,
                 vehicle: VehicleParams = S500) -> None:
        self.vehicle = vehicle
        self.dt = float(dt)
        self._k_f0 = np.atleast_2d(np.asarray(k_f, dtype=float))
        self._k_t0 = np.atleast_2d(np.asarray(k_t, dtype=float))
        for name, k in (("k_f", self._k_f0), ("k_t", self._k_t0)):
            if k.ndim != 2 or k.shape[1] != 3:
                raise ValueError(f"{name} must have shape (3,) or (N, 3), got {k.shape}")
            if not (np.isfinite(k).all() and (k > 0).all() and (k * self.dt < 2).all()):
                raise ValueError(f"{name} must be finite, > 0 and < 2 / dt = {2 / self.dt} "
                                 "(stability of the discrete observer)")
        self._kernel = kernels_enabled()
        self._c = observer_constants(vehicle, self.dt) if self._kernel else None
        self.reset(max(self._k_f0.shape[0], self._k_t0.shape[0]))

    @property
    def _started(self) -> np.ndarray:
        return self._buf[:, 24] != 0.0

    @_started.setter
    def _started(self, value: np.ndarray) -> None:
        self._buf[:, 24] = np.asarray(value, dtype=bool)

    def reset(self, n: int) -> None:
        """Restart n vehicles at d_hat = 0 (the first update initialises z from v)."""
        for name, k in (("k_f", self._k_f0), ("k_t", self._k_t0)):
            if k.shape[0] not in (1, n):
                raise ValueError(f"{name} has {k.shape[0]} rows; {n} vehicles need 1 or {n}")
        self.n = int(n)
        self._buf = np.zeros((n, 25))
        self.k_f = np.broadcast_to(self._k_f0, (n, 3))
        self.k_t = np.broadcast_to(self._k_t0, (n, 3))

    def reset_rows(self, rows: np.ndarray) -> None:
        """Restart the vehicles where ``rows`` (N,) bool is True at d_hat = 0."""
        self._started = self._started & ~rows
        self.d_f[rows] = 0.0
        self.d_t[rows] = 0.0

    def update(self, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray, motors: np.ndarray,
               active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One tick with the measured state and motor factors; returns (d_f, d_t), (N, 3) each
        in m/s^2 and rad/s^2. Rows where ``active`` (N,) is False are left unchanged."""
        act = np.ones(self.n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if self._kernel:
            from quadsmc_gym.kernels.control import observer_tick

            observer_tick(self._c, *(np.ascontiguousarray(a, dtype=float)
                                     for a in (vel, euler, rates, motors)),
                          np.ascontiguousarray(act), self._buf)
            return self.d_f.copy(), self.d_t.copy()
        a, al = model_accelerations(vel, euler, rates, motors, self.vehicle)
        new = act & ~self._started
        run = act & self._started
        kf, kt, dt = self.k_f, self.k_t, self.dt
        # running rows: z_{k+1} = z_k + dt (-k d_hat_k - k a_mid); d_hat = z + k v
        z_f = self.z_f + dt * (-kf * self.d_f - kf * 0.5 * (a + self._a_prev))
        z_t = self.z_t + dt * (-kt * self.d_t - kt * 0.5 * (al + self._al_prev))
        # new rows start at d_hat = 0: z = -k v
        z_f = np.where(new[:, None], -kf * vel, z_f)
        z_t = np.where(new[:, None], -kt * rates, z_t)
        upd = (run | new)[:, None]
        z_f = np.where(upd, z_f, self.z_f)
        z_t = np.where(upd, z_t, self.z_t)
        d_f = np.where(upd, z_f + kf * vel, self.d_f)
        d_t = np.where(upd, z_t + kt * rates, self.d_t)
        a_prev = np.where(upd, a, self._a_prev)
        al_prev = np.where(upd, al, self._al_prev)
        started = self._started | act
        # a fresh buffer: arrays returned by earlier updates are never overwritten
        self._buf = np.concatenate([z_f, z_t, d_f, d_t, a_prev, al_prev, kf, kt,
                                    started[:, None].astype(float)], axis=1)
        return self.d_f, self.d_t

    @property
    def force(self) -> np.ndarray:
        """Estimated external force m d_f, world NED, N, (N, 3)."""
        return self.vehicle.m * self.d_f

    @property
    def torque(self) -> np.ndarray:
        """Estimated external torque J d_t, body FRD, N m, (N, 3)."""
        return np.asarray(self.vehicle.inertia) * self.d_t
