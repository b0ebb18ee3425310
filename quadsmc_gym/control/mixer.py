"""Control-signal mixers (paper section 3.2): normalised signals -> motor factors -> PWM.

Input ``tau`` (N, 4) = (tau_T, tau_R, tau_P, tau_Y) in the units of eq. 3 (tau_T in [0, 1], the
others in [-1, 1]); output motor factors (N, 4) in [lower, 1], PX4 quad-x order. The only
allocation is :attr:`VehicleParams.unmix_matrix` (the inverse of eq. 3, derived in vehicle.py):
its columns are the motor patterns of thrust (1, 1, 1, 1), roll (-1, 1, 1, -1), pitch
(1, -1, 1, -1) and yaw (1, 1, -1, -1). The paper's eq. 14 (+-0.707 entries, roll/pitch signs
flipped) is PX4's legacy mixer in PX4's own units; it is *not* used here.

* ``"simple"`` (Figure 5): clamp |tau_R|, |tau_P| <= 0.05, |tau_Y| <= 0.2, tau_T in [0, 1],
  unmix, clip every motor to [lower, 1]. No desaturation.
* ``"improved"`` (Figure 6), our reading of the figure and text:

  1. clamp tau_T to [0, 1] and tau_R, tau_P, tau_Y to [-1, 1];
  2. mix roll and pitch, rp = tau_R c_R + tau_P c_P; if its spread max(rp) - min(rp) exceeds the
     motor range (1 - lower), scale roll and pitch down together (direction kept);
  3. unsaturate the thrust: move it to the value closest to tau_T at which the roll/pitch pattern
     fits in the motor range together with *some* yaw between zero and the request (boost when a
     motor would go below the floor, cut when one would exceed 1);
  4. mix yaw separately and reduce |tau_Y| (sign kept) to the largest value that fits the
     headroom left at that thrust -- yaw has the lowest priority: position before heading
     (section 3.2);
  5. (thrust re-adjusted) step 3 already chose the thrust knowing how much yaw can follow, so
     the thrust is never moved *for* yaw: a saturated yaw costs heading, never altitude.

  Priorities: roll/pitch > thrust > yaw. A wrench that is feasible as given is reproduced
  exactly; roll and pitch are reduced only when they cannot fit even with zero yaw; the result
  is continuous in the request (no jump at the edge of the feasible set).

``lower`` is the idle floor: the controllers pass :attr:`VehicleParams.idle_factor` so that an
armed motor never drops below the idle PWM (``pwm_idle_us``, section 3.2's "idle-speed terms").
PWM = pwm_min + (pwm_max - pwm_min) v, in us.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from quadsmc_gym.control.base import as_records, record_dtype
from quadsmc_gym.jit import inline, njit
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["FLAG_ARRAYS", "MIXER_FIELDS", "MIXER_KINDS", "MIX_STATUS_FIELDS", "SIMPLE_LIMITS",
           "MixResult", "Mixer", "mix_batch", "mix_improved", "mix_simple", "mix_vehicle",
           "mixer_constants", "to_pwm"]

MIXER_KINDS = ("simple", "improved")
SIMPLE_LIMITS = np.array([[0.0, -0.05, -0.05, -0.2], [1.0, 0.05, 0.05, 0.2]])
"""Figure 5 clamps: row 0 lower, row 1 upper bounds of (tau_T, tau_R, tau_P, tau_Y)."""
_TOL = 1e-12        # a signal or motor "moved" when it changed by more than this
_SAT_TOL = 1e-9     # saturation flags: produced signal beyond the request by more than this
_BIG = 1e9

_F8 = np.float64
MIXER_FIELDS = [
    ("mix", _F8, (4, 4)),          # eq. 3: tau = mix @ motors (VehicleParams.mix_matrix)
    ("unmix", _F8, (4, 4)),        # motors = unmix @ tau (VehicleParams.unmix_matrix)
    ("simple_lo", _F8, (4,)),      # Figure 5 clamps (SIMPLE_LIMITS)
    ("simple_hi", _F8, (4,)),
    ("lower", _F8),                # idle floor of the motor factors
    ("improved", np.bool_),        # Figure 6 (True) or Figure 5 (False)
    ("pwm_min_us", _F8),
    ("pwm_range_us", _F8),         # pwm_max_us - pwm_min_us
]
"""The mixer's constants: fields of every controller's constant record (one (1,) array)."""
MIX_STATUS_FIELDS = [
    ("tau_cmd", _F8, (4,)),        # the request (tau_T, tau_R, tau_P, tau_Y)
    ("tau", _F8, (4,)),            # the signals produced, mix @ motors
    ("pwm", _F8, (4,)),            # us
    ("sat_pos", np.uint8, (4,)), ("sat_neg", np.uint8, (4,)),   # flags 0 / 1 (numba has no
    ("rp_scaled", np.bool_), ("thrust_shifted", np.bool_),      # nested bool arrays)
    ("yaw_reduced", np.bool_),
    ("motor_clipped", np.bool_), ("bad_obs", np.bool_),
]
"""The mixer's part of a controller's per-vehicle status record."""
FLAG_ARRAYS = ("sat_pos", "sat_neg")
"""uint8 0 / 1 fields read as bool arrays (``rec[name].view(bool)``)."""
_MIXER_CONST = record_dtype(MIXER_FIELDS)
_MIX_STATUS = record_dtype(MIX_STATUS_FIELDS)


@dataclass(frozen=True)
class MixResult:
    """Output of a mixer for N vehicles.

    Attributes:
        motors: motor factors (N, 4) in [lower, 1].
        tau: the normalised signals actually produced, mix_matrix @ motors, (N, 4).
        sat_pos: (N, 4) bool per channel (T, R, P, Y): the produced signal is below the request
            (the request was positive-saturated); for integrator anti-windup.
        sat_neg: (N, 4) bool: the produced signal is above the request (negative saturation).
        rp_scaled: (N,) bool, roll/pitch scaled down (improved) or clamped (simple).
        thrust_shifted: (N,) bool, thrust moved away from the request.
        yaw_reduced: (N,) bool, yaw reduced (improved) or clamped (simple).
        motor_clipped: (N,) bool, a motor was clipped after unmixing (simple mixer only).
    """

    motors: np.ndarray
    tau: np.ndarray
    sat_pos: np.ndarray
    sat_neg: np.ndarray
    rp_scaled: np.ndarray
    thrust_shifted: np.ndarray
    yaw_reduced: np.ndarray
    motor_clipped: np.ndarray


def _check_tau(tau: np.ndarray) -> np.ndarray:
    t = np.asarray(tau, dtype=float)
    if t.ndim != 2 or t.shape[1] != 4:
        raise ValueError(
            f"tau must have shape (N, 4) = (tau_T, tau_R, tau_P, tau_Y), got {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("tau contains a non-finite value")
    return t


@functools.lru_cache(maxsize=64)
def _patterns(vehicle: VehicleParams) -> np.ndarray:
    u = np.asarray(vehicle.unmix_matrix)
    ct = u[:, 0]
    if not np.allclose(ct, ct[0]) or ct[0] <= 0:
        raise ValueError("the mixers assume a uniform thrust column in unmix_matrix (quad-x)")
    return u


def mixer_constants(vehicle: VehicleParams, kind: str, lower: float,
                    dtype: np.dtype = _MIXER_CONST) -> np.ndarray:
    """A (1,) constant record of ``dtype`` (any record holding :data:`MIXER_FIELDS`) with the
    mixer's fields filled: the vehicle's allocation, the Figure 5 clamps, the floor, the kind
    and the PWM range; other fields zero."""
    if kind not in MIXER_KINDS:
        raise ValueError(f"mixer = {kind!r}; allowed: {MIXER_KINDS}")
    c = as_records(np.zeros(1, dtype=dtype))
    c["mix"] = np.asarray(vehicle.mix_matrix, dtype=float)
    c["unmix"] = _patterns(vehicle)
    c["simple_lo"] = SIMPLE_LIMITS[0]
    c["simple_hi"] = SIMPLE_LIMITS[1]
    c["lower"] = float(lower)
    c["improved"] = kind == "improved"
    c["pwm_min_us"] = vehicle.pwm_min_us
    c["pwm_range_us"] = vehicle.pwm_max_us - vehicle.pwm_min_us
    return c


@inline
def mix_vehicle(c: np.void, st: np.ndarray, motors: np.ndarray, i: int, good: bool) -> int:
    """Mix vehicle i's request ``st[i].tau_cmd`` into ``motors[i]`` (module docstring).

    c: a constant record with :data:`MIXER_FIELDS`; st: the controller's (N,) status records
    (with :data:`MIX_STATUS_FIELDS`), whose mixer part is written here. A bad vehicle
    (``good`` False) gets a zero request, idle motors and ``bad_obs``. Returns 1 where a good
    vehicle's request is not finite (the caller raises), else 0.
    """
    r = st[i]
    if not good:
        for j in range(4):
            r.tau_cmd[j] = 0.0
    t0, t1, t2, t3 = r.tau_cmd[0], r.tau_cmd[1], r.tau_cmd[2], r.tau_cmd[3]
    nonfinite = 0 if (np.isfinite(t0) and np.isfinite(t1) and np.isfinite(t2)
                      and np.isfinite(t3)) else 1
    lower = c.lower
    u = c.unmix
    if not c.improved:
        # Figure 5: clamp, unmix, clip
        tc0 = min(max(t0, c.simple_lo[0]), c.simple_hi[0])
        tc1 = min(max(t1, c.simple_lo[1]), c.simple_hi[1])
        tc2 = min(max(t2, c.simple_lo[2]), c.simple_hi[2])
        tc3 = min(max(t3, c.simple_lo[3]), c.simple_hi[3])
        clipped = False
        for j in range(4):
            raw = u[j, 0] * tc0 + u[j, 1] * tc1 + u[j, 2] * tc2 + u[j, 3] * tc3
            vj = min(max(raw, lower), 1.0)
            motors[i, j] = vj
            if abs(raw - vj) > _TOL:
                clipped = True
        f_rp = abs(tc1 - t1) > _TOL or abs(tc2 - t2) > _TOL
        f_thr = abs(tc0 - t0) > _TOL
        f_yaw = abs(tc3 - t3) > _TOL
        f_clip = clipped
    else:
        # Figure 6, step 1: clamp
        width = 1.0 - lower
        thr = min(max(t0, 0.0), 1.0) * u[0, 0]
        roll = min(max(t1, -1.0), 1.0)
        pitch = min(max(t2, -1.0), 1.0)
        yaw = min(max(t3, -1.0), 1.0)
        # step 2: roll/pitch first; scaled down (direction kept) only if they fit at no thrust
        rp0 = roll * u[0, 1] + pitch * u[0, 2]
        rp1 = roll * u[1, 1] + pitch * u[1, 2]
        rp2 = roll * u[2, 1] + pitch * u[2, 2]
        rp3 = roll * u[3, 1] + pitch * u[3, 2]
        spread = max(max(rp0, rp1), max(rp2, rp3)) - min(min(rp0, rp1), min(rp2, rp3))
        f_rp = spread > width + _TOL
        if f_rp:
            scale = width / max(spread, _TOL)
            rp0 *= scale
            rp1 *= scale
            rp2 *= scale
            rp3 *= scale
        # steps 3-5: thrust, then yaw. Write the yaw as y s, y = |yaw| reduced to [0, |yaw|],
        # s = sign(yaw) unmix[:, 3] = +1 on the motors the yaw raises. a_up / big_up: min / max
        # of rp over the rising motors, a_dn / big_dn over the falling ones. The motor limits
        # lower <= T + rp_j + y s_j <= 1 give y <= T - lower + a_dn, y <= 1 - big_up - T,
        # y >= lower - a_up - T, y >= T - 1 + big_dn.
        sgn = 1.0 if yaw >= 0.0 else -1.0
        a_up = _BIG
        big_up = -_BIG
        a_dn = _BIG
        big_dn = -_BIG
        for j in range(4):
            rp = rp0 if j == 0 else (rp1 if j == 1 else (rp2 if j == 2 else rp3))
            if sgn * u[j, 3] > 0:
                a_up = min(a_up, rp)
                big_up = max(big_up, rp)
            else:
                a_dn = min(a_dn, rp)
                big_dn = max(big_dn, rp)
        y_req = abs(yaw)
        # the largest yaw for which roll/pitch still fit at *some* thrust
        y_fit = min(max(0.5 * (width - big_up + a_dn), 0.0), y_req)
        # the thrusts reachable with some y in [0, y_fit]: [t_min, t_max]
        y1 = min(max(0.5 * (a_dn - a_up), 0.0), y_fit)
        t_min = max(lower - a_up - y1, lower - a_dn + y1)
        y2 = min(max(0.5 * (big_dn - big_up), 0.0), y_fit)
        t_max = min(1.0 - big_up - y2, 1.0 - big_dn + y2)
        # thrust before yaw: the reachable thrust closest to the request; then the largest
        # yaw that fits at that thrust
        thr2 = min(max(thr, t_min), max(t_max, t_min))
        y = max(min(min(y_req, thr2 - lower + a_dn), 1.0 - big_up - thr2), 0.0)
        yaw1 = sgn * y
        motors[i, 0] = min(max(thr2 + rp0 + yaw1 * u[0, 3], lower), 1.0)
        motors[i, 1] = min(max(thr2 + rp1 + yaw1 * u[1, 3], lower), 1.0)
        motors[i, 2] = min(max(thr2 + rp2 + yaw1 * u[2, 3], lower), 1.0)
        motors[i, 3] = min(max(thr2 + rp3 + yaw1 * u[3, 3], lower), 1.0)
        f_thr = abs(thr2 - thr) > _TOL
        f_yaw = y < y_req - _TOL
        f_clip = False
    # the signals produced (eq. 3) and the saturation flags against the request
    m = c.mix
    v0, v1, v2, v3 = motors[i, 0], motors[i, 1], motors[i, 2], motors[i, 3]
    for j in range(4):
        p = m[j, 0] * v0 + m[j, 1] * v1 + m[j, 2] * v2 + m[j, 3] * v3
        req = r.tau_cmd[j]
        r.tau[j] = p
        r.sat_pos[j] = p < req - _SAT_TOL
        r.sat_neg[j] = p > req + _SAT_TOL
    for j in range(4):
        if not good:
            motors[i, j] = lower
        r.pwm[j] = c.pwm_min_us + c.pwm_range_us * motors[i, j]
    r.rp_scaled = f_rp
    r.thrust_shifted = f_thr
    r.yaw_reduced = f_yaw
    r.motor_clipped = f_clip
    r.bad_obs = not good
    return nonfinite


@njit
def mix_batch(c: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Mix N requests tau (N, 4) with the (1,) constant record c: motors (N, 4), the (N,)
    mixer status records and the number of non-finite requests."""
    cc = c[0]
    n = tau.shape[0]
    motors = np.empty((n, 4))
    st = as_records(np.empty(n, dtype=_MIX_STATUS))
    bad = 0
    for i in range(n):
        for j in range(4):
            st[i].tau_cmd[j] = tau[i, j]
        bad += mix_vehicle(cc, st, motors, i, True)
    return motors, st, bad


@njit
def _pwm_batch(c: np.ndarray, motors: np.ndarray, out: np.ndarray) -> None:
    cc = c[0]
    for i in range(motors.shape[0]):
        for j in range(motors.shape[1]):
            out[i, j] = cc.pwm_min_us + cc.pwm_range_us * motors[i, j]


@functools.lru_cache(maxsize=64)
def _constants(vehicle: VehicleParams, kind: str, lower: float) -> np.ndarray:
    c = mixer_constants(vehicle, kind, lower)
    c.flags.writeable = False
    return c


def _mix(tau: np.ndarray, c: np.ndarray) -> MixResult:
    motors, st, _ = mix_batch(c, np.ascontiguousarray(_check_tau(tau)))
    return MixResult(motors, st["tau"], st["sat_pos"].view(np.bool_),
                     st["sat_neg"].view(np.bool_), st["rp_scaled"],
                     st["thrust_shifted"], st["yaw_reduced"], st["motor_clipped"])


def mix_simple(tau: np.ndarray, vehicle: VehicleParams = S500, lower: float = 0.0) -> MixResult:
    """Figure 5 mixer: fixed clamps, unmix, clip motors to [lower, 1]. tau (N, 4)."""
    return _mix(tau, _constants(vehicle, "simple", float(lower)))


def mix_improved(tau: np.ndarray, vehicle: VehicleParams = S500,
                 lower: float = 0.0) -> MixResult:
    """Figure 6 desaturating mixer (module docstring). tau (N, 4) -> motors in [lower, 1]."""
    _check_tau(tau)
    if not 0.0 <= lower < 1.0:
        raise ValueError(f"lower = {lower!r} must be in [0, 1)")
    return _mix(tau, _constants(vehicle, "improved", float(lower)))


def to_pwm(motors: np.ndarray, vehicle: VehicleParams = S500) -> np.ndarray:
    """Motor factors (N, 4) in [0, 1] -> PWM pulse widths (N, 4), us."""
    m = np.ascontiguousarray(np.atleast_2d(np.asarray(motors, dtype=float)))
    out = np.empty_like(m)
    _pwm_batch(_constants(vehicle, "simple", 0.0), m.reshape(m.shape[0], -1),
               out.reshape(m.shape[0], -1))
    return out.reshape(np.shape(motors))


class Mixer:
    """A configured mixer: ``Mixer("improved")(tau) -> MixResult`` with the idle floor.

    Args:
        kind: ``"simple"`` (Figure 5) or ``"improved"`` (Figure 6).
        vehicle: the vehicle whose allocation (unmix_matrix) and PWM range are used.
        idle: floor armed motors at :attr:`VehicleParams.idle_factor` (default True).
    """

    def __init__(self, kind: str = "improved", vehicle: VehicleParams = S500,
                 idle: bool = True) -> None:
        if kind not in MIXER_KINDS:
            raise ValueError(f"mixer = {kind!r}; allowed: {MIXER_KINDS}")
        self.kind = kind
        self.vehicle = vehicle
        self.lower = float(vehicle.idle_factor) if idle else 0.0
        self._c = _constants(vehicle, kind, self.lower)

    def __call__(self, tau: np.ndarray) -> MixResult:
        return _mix(tau, self._c)

    def pwm(self, motors: np.ndarray) -> np.ndarray:
        """PWM (N, 4), us, of motor factors (N, 4)."""
        return to_pwm(motors, self.vehicle)
