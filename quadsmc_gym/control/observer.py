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

Compiled: :func:`observer_update_vehicle` is the one implementation (the SMC's tick calls it;
:meth:`DisturbanceObserver.update` runs it over a batch). Constants: :data:`OBSERVER_FIELDS`;
state: one :data:`OBSERVER_STATE` record per vehicle.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.control.base import OBS_RECORD, as_records, record_dtype
from quadsmc_gym.control.mixer import MIXER_FIELDS
from quadsmc_gym.jit import inline, njit
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["OBSERVER_FIELDS", "OBSERVER_STATE", "DisturbanceObserver", "model_accelerations",
           "model_accelerations_vehicle", "observer_constants", "observer_update_vehicle"]

_F8 = np.float64
OBSERVER_FIELDS = [
    MIXER_FIELDS[0],             # mix (4, 4): A30, tau_r = mix @ u_r
    ("m", _F8),                  # mass, kg
    ("g", _F8),                  # gravity, m/s^2
    ("K1", _F8),                 # translational drag coefficient, kg/m
    ("K2", _F8),                 # rotational drag coefficient, N m s^2
    ("K1_m", _F8),               # K1 / m, 1/m
    ("gam", _F8, (4,)),          # channel effectiveness (4 Tmax, 2 sqrt2 l Tmax (2), 4 Qmax)
    ("J", _F8, (3,)),            # inertia diagonal, kg m^2
    ("dt", _F8),                 # control period, s
]
"""The observer's constants: fields of its (and the SMC's) constant record."""
OBSERVER_STATE = record_dtype([
    ("z_f", _F8, (3,)), ("z_t", _F8, (3,)),      # A33 / A36 internal states
    ("d_f", _F8, (3,)),                          # force estimate, m/s^2, world NED
    ("d_t", _F8, (3,)),                          # torque estimate, rad/s^2, body FRD
    ("a_prev", _F8, (3,)), ("alpha_prev", _F8, (3,)),   # last tick's model accelerations
    ("k_f", _F8, (3,)), ("k_t", _F8, (3,)),      # gains, 1/s
    ("started", np.bool_),
])
"""One vehicle's observer state."""
_OBSERVER_CONST = record_dtype(OBSERVER_FIELDS)


def observer_constants(vehicle: VehicleParams, dt: float,
                       dtype: np.dtype = _OBSERVER_CONST) -> np.ndarray:
    """A (1,) constant record of ``dtype`` (any record holding :data:`OBSERVER_FIELDS`) with the
    observer's fields filled; other fields zero."""
    c = as_records(np.zeros(1, dtype=dtype))
    c["mix"] = np.asarray(vehicle.mix_matrix, dtype=float)
    c["m"] = vehicle.m
    c["g"] = vehicle.g
    c["K1"] = vehicle.K1
    c["K2"] = vehicle.K2
    c["K1_m"] = vehicle.K1 / vehicle.m
    c["gam"] = np.asarray(vehicle.channel_effectiveness)
    c["J"] = np.asarray(vehicle.inertia)
    c["dt"] = float(dt)
    return c


@inline
def model_accelerations_vehicle(c: np.void, o: np.void) -> tuple[float, float, float, float,
                                                                  float, float]:
    """A30-A32 for one vehicle: (v_dot world NED m/s^2, w_dot body FRD rad/s^2) as six floats.

    c: a record with :data:`OBSERVER_FIELDS`; o: an :data:`~quadsmc_gym.control.base.OBS_RECORD`
    (vel, rates, motors and the sines / cosines of the Euler angles are read)."""
    m = c.mix
    u0, u1, u2, u3 = o.motors[0], o.motors[1], o.motors[2], o.motors[3]
    # A30: tau_r = mix_matrix @ u_r
    tr0 = m[0, 0] * u0 + m[0, 1] * u1 + m[0, 2] * u2 + m[0, 3] * u3
    tr1 = m[1, 0] * u0 + m[1, 1] * u1 + m[1, 2] * u2 + m[1, 3] * u3
    tr2 = m[2, 0] * u0 + m[2, 1] * u1 + m[2, 2] * u2 + m[2, 3] * u3
    tr3 = m[3, 0] * u0 + m[3, 1] * u1 + m[3, 2] * u2 + m[3, 3] * u3
    sr, cr = o.sin[0], o.cos[0]
    sp, cp = o.sin[1], o.cos[1]
    sy, cy = o.sin[2], o.cos[2]
    # A31, world NED: thrust along the body z axis (third column of R), drag, gravity
    coef = -(c.gam[0] * tr0 / c.m)
    k1m = c.K1_m
    v0, v1, v2 = o.vel[0], o.vel[1], o.vel[2]
    a0 = coef * (cr * sp * cy + sr * sy) - k1m * v0 * abs(v0)
    a1 = coef * (cr * sp * sy - sr * cy) - k1m * v1 * abs(v1)
    a2 = coef * (cr * cp) - k1m * v2 * abs(v2) + c.g
    # A32, body FRD: J^-1 (Gamma tau_r - w x J w - K2 w|w|)
    j0, j1, j2 = c.J[0], c.J[1], c.J[2]
    k2 = c.K2
    p, q, r = o.rates[0], o.rates[1], o.rates[2]
    al0 = (c.gam[1] * tr1 - q * r * (j2 - j1) - k2 * p * abs(p)) / j0
    al1 = (c.gam[2] * tr2 - p * r * (j0 - j2) - k2 * q * abs(q)) / j1
    al2 = (c.gam[3] * tr3 - p * q * (j1 - j0) - k2 * r * abs(r)) / j2
    return a0, a1, a2, al0, al1, al2


@inline
def observer_update_vehicle(c: np.void, ob: np.void, o: np.void) -> None:
    """A33 / A36, one tick of one vehicle, in place on its :data:`OBSERVER_STATE` record ob.

    z_{k+1} = z_k + dt (-k d_hat_k - k a_mid), a_mid the mean of this and the last tick's model
    acceleration; d_hat = z + k v. The first update after a (re)start sets d_hat = 0."""
    a0, a1, a2, al0, al1, al2 = model_accelerations_vehicle(c, o)
    dt = c.dt
    started = ob.started
    for k in range(3):
        kf = ob.k_f[k]
        kt = ob.k_t[k]
        a = a0 if k == 0 else (a1 if k == 1 else a2)
        al = al0 if k == 0 else (al1 if k == 1 else al2)
        vk = o.vel[k]
        wk = o.rates[k]
        if started:
            zf = ob.z_f[k] + dt * (-kf * ob.d_f[k] - kf * 0.5 * (a + ob.a_prev[k]))
            zt = ob.z_t[k] + dt * (-kt * ob.d_t[k] - kt * 0.5 * (al + ob.alpha_prev[k]))
        else:
            zf = -kf * vk
            zt = -kt * wk
        ob.z_f[k] = zf
        ob.z_t[k] = zt
        ob.d_f[k] = zf + kf * vk
        ob.d_t[k] = zt + kt * wk
        ob.a_prev[k] = a
        ob.alpha_prev[k] = al
    ob.started = True


@njit
def _fill(vel: np.ndarray, eul: np.ndarray, rates: np.ndarray, mot: np.ndarray,
          x: np.ndarray) -> None:
    for i in range(vel.shape[0]):
        o = x[i]
        for k in range(3):
            o.vel[k] = vel[i, k]
            o.rates[k] = rates[i, k]
            o.sin[k] = math.sin(eul[i, k])
            o.cos[k] = math.cos(eul[i, k])
        for k in range(4):
            o.motors[k] = mot[i, k]


@njit
def _model_batch(c: np.ndarray, x: np.ndarray, a: np.ndarray, al: np.ndarray) -> None:
    cc = c[0]
    for i in range(x.shape[0]):
        a[i, 0], a[i, 1], a[i, 2], al[i, 0], al[i, 1], al[i, 2] = \
            model_accelerations_vehicle(cc, x[i])


@njit
def _update_batch(c: np.ndarray, x: np.ndarray, active: np.ndarray, ob: np.ndarray) -> None:
    cc = c[0]
    for i in range(x.shape[0]):
        if active[i]:
            observer_update_vehicle(cc, ob[i], x[i])


def _inputs(vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
            motors: np.ndarray) -> np.ndarray:
    a = [np.ascontiguousarray(v, dtype=float) for v in (vel, euler, rates, motors)]
    x = as_records(np.zeros(a[0].shape[0], dtype=OBS_RECORD))
    _fill(*a, x)
    return x


def model_accelerations(vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                        motors: np.ndarray, vehicle: VehicleParams = S500
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1 / A31-A32 accelerations from measured motor factors (the observer's model).

    Args:
        vel: world NED velocity (N, 3), m/s.
        euler: ZYX Euler angles (N, 3), rad.
        rates: body rates (N, 3), rad/s.
        motors: measured motor factors (N, 4).
    Returns:
        (v_dot (N, 3) m/s^2 world NED, w_dot (N, 3) rad/s^2 body FRD).
    """
    x = _inputs(vel, euler, rates, motors)
    a = np.empty((x.shape[0], 3))
    al = np.empty((x.shape[0], 3))
    _model_batch(observer_constants(vehicle, 1.0), x, a, al)
    return a, al


def _state_view(name: str) -> property:
    def get(self: DisturbanceObserver) -> np.ndarray:
        return self._state[name]

    def put(self: DisturbanceObserver, value: np.ndarray) -> None:
        self._state[name] = value

    return property(get, put)


class DisturbanceObserver:
    """Batched A33/A36 observer for N vehicles.

    Args:
        k_f: force observer gains (3,) or (N, 3), 1/s.
        k_t: torque observer gains (3,) or (N, 3), 1/s.
        dt: update period, s (the control tick).
        vehicle: the model's parameters (eq. 1, Table 1).

    The state lives in one (N,) :data:`OBSERVER_STATE` record array ``_state``, updated in place
    (by :meth:`update` or by the SMC's tick); the attributes ``z_f``, ``d_f``, ... are views.
    """

    z_f = _state_view("z_f")
    z_t = _state_view("z_t")
    d_f = _state_view("d_f")
    d_t = _state_view("d_t")
    k_f = _state_view("k_f")
    k_t = _state_view("k_t")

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
        self._c = observer_constants(vehicle, self.dt)
        self.reset(max(self._k_f0.shape[0], self._k_t0.shape[0]))

    def reset(self, n: int) -> None:
        """Restart n vehicles at d_hat = 0 (the first update initialises z from v)."""
        for name, k in (("k_f", self._k_f0), ("k_t", self._k_t0)):
            if k.shape[0] not in (1, n):
                raise ValueError(f"{name} has {k.shape[0]} rows; {n} vehicles need 1 or {n}")
        self.n = int(n)
        self._state = as_records(np.zeros(n, dtype=OBSERVER_STATE))
        self._state["k_f"] = self._k_f0
        self._state["k_t"] = self._k_t0

    def reset_rows(self, rows: np.ndarray) -> None:
        """Restart the vehicles where ``rows`` (N,) bool is True at d_hat = 0."""
        rows = np.asarray(rows, dtype=bool)
        self._state["started"] &= ~rows
        self.d_f[rows] = 0.0
        self.d_t[rows] = 0.0

    def update(self, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray, motors: np.ndarray,
               active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One tick with the measured state and motor factors; returns copies of (d_f, d_t),
        (N, 3) each in m/s^2 and rad/s^2. Rows where ``active`` (N,) is False are unchanged."""
        act = np.ones(self.n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        _update_batch(self._c, _inputs(vel, euler, rates, motors), np.ascontiguousarray(act),
                      self._state)
        return self.d_f.copy(), self.d_t.copy()

    @property
    def force(self) -> np.ndarray:
        """Estimated external force m d_f, world NED, N, (N, 3)."""
        return self.vehicle.m * self.d_f

    @property
    def torque(self) -> np.ndarray:
        """Estimated external torque J d_t, body FRD, N m, (N, 3)."""
        return np.asarray(self.vehicle.inertia) * self.d_t
