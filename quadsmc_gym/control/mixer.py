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

from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["MIXER_KINDS", "SIMPLE_LIMITS", "MixResult", "Mixer", "mix_improved", "mix_simple",
           "mixer_constants", "to_pwm"]

MIXER_KINDS = ("simple", "improved")
SIMPLE_LIMITS = np.array([[0.0, -0.05, -0.05, -0.2], [1.0, 0.05, 0.05, 0.2]])
"""Figure 5 clamps: row 0 lower, row 1 upper bounds of (tau_T, tau_R, tau_P, tau_Y)."""
_FULL_LIMITS = np.array([[0.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, 1.0]])
_TOL = 1e-12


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


def _result(vehicle: VehicleParams, v: np.ndarray, req: np.ndarray, rp_scaled: np.ndarray,
            thrust_shifted: np.ndarray, yaw_reduced: np.ndarray,
            motor_clipped: np.ndarray) -> MixResult:
    produced = v @ vehicle.mix_matrix.T
    tol = 1e-9
    return MixResult(v, produced, produced < req - tol, produced > req + tol, rp_scaled,
                     thrust_shifted, yaw_reduced, motor_clipped)


def mix_simple(tau: np.ndarray, vehicle: VehicleParams = S500, lower: float = 0.0) -> MixResult:
    """Figure 5 mixer: fixed clamps, unmix, clip motors to [lower, 1]. tau (N, 4)."""
    t = _check_tau(tau)
    u = _patterns(vehicle)
    tc = np.clip(t, SIMPLE_LIMITS[0], SIMPLE_LIMITS[1])
    raw = tc @ u.T
    v = np.clip(raw, lower, 1.0)
    clipped = (np.abs(raw - v) > _TOL).any(axis=1)
    chan = np.abs(tc - t) > _TOL
    return _result(vehicle, v, t, chan[:, 1] | chan[:, 2], chan[:, 0], chan[:, 3], clipped)


def mix_improved(tau: np.ndarray, vehicle: VehicleParams = S500,
                 lower: float = 0.0) -> MixResult:
    """Figure 6 desaturating mixer (module docstring). tau (N, 4) -> motors in [lower, 1]."""
    t = _check_tau(tau)
    if not 0.0 <= lower < 1.0:
        raise ValueError(f"lower = {lower!r} must be in [0, 1)")
    u = _patterns(vehicle)
    ct = u[0, 0]
    c_r, c_p, c_y = u[:, 1], u[:, 2], u[:, 3]
    width = 1.0 - lower
    tc = np.clip(t, _FULL_LIMITS[0], _FULL_LIMITS[1])
    thr, roll, pitch, yaw = tc[:, 0] * ct, tc[:, 1], tc[:, 2], tc[:, 3]

    # 1-2. roll/pitch first; scaled down (direction kept) only if they fit at no thrust
    rp = roll[:, None] * c_r + pitch[:, None] * c_p
    spread = rp.max(axis=1) - rp.min(axis=1)
    rp_scaled = spread > width + _TOL
    scale = np.where(rp_scaled, width / np.maximum(spread, _TOL), 1.0)
    rp = rp * scale[:, None]

    # 3-5. thrust and yaw. Write the yaw as y * s, y = |yaw| scaled down to y' in [0, |yaw|]
    # (never beyond the request, never reversed), s = sign(yaw) * c_y = +1 on the motors the
    # yaw raises. Split the motors by s: a_up / A_up = min / max of rp over the rising ones,
    # a_dn / A_dn over the falling ones. Motor limits lower <= T + rp_i + y s_i <= 1 give
    #   y <= T - lower + a_dn,  y <= 1 - A_up - T,  y >= lower - a_up - T,  y >= T - 1 + A_dn.
    sgn = np.where(yaw >= 0.0, 1.0, -1.0)
    up = (sgn[:, None] * c_y) > 0
    big = 1e9
    a_up = np.where(up, rp, big).min(axis=1)
    big_up = np.where(up, rp, -big).max(axis=1)
    a_dn = np.where(~up, rp, big).min(axis=1)
    big_dn = np.where(~up, rp, -big).max(axis=1)
    y_req = np.abs(yaw)
    # largest yaw for which roll/pitch still fit at *some* thrust (spread <= width)
    y_fit = np.clip(0.5 * (width - big_up + a_dn), 0.0, y_req)
    # the thrusts reachable with some y in [0, y_fit]: [t_min, t_max]
    y1 = np.clip(0.5 * (a_dn - a_up), 0.0, y_fit)
    t_min = np.maximum(lower - a_up - y1, lower - a_dn + y1)
    y2 = np.clip(0.5 * (big_dn - big_up), 0.0, y_fit)
    t_max = np.minimum(1.0 - big_up - y2, 1.0 - big_dn + y2)
    # thrust before yaw: the reachable thrust closest to the request ("thrust unsaturated");
    # then the largest yaw that fits at that thrust ("yaw reduced to the headroom")
    thr2 = np.clip(thr, t_min, np.maximum(t_max, t_min))
    y = np.clip(np.minimum.reduce([y_req, thr2 - lower + a_dn, 1.0 - big_up - thr2]), 0.0, None)
    yaw_reduced = y < y_req - _TOL
    yaw1 = sgn * y
    v = np.clip(thr2[:, None] + rp + yaw1[:, None] * c_y, lower, 1.0)
    thrust_shifted = np.abs(thr2 - thr) > _TOL
    return _result(vehicle, v, t, rp_scaled, thrust_shifted, yaw_reduced,
                   np.zeros(len(v), dtype=bool))


def to_pwm(motors: np.ndarray, vehicle: VehicleParams = S500) -> np.ndarray:
    """Motor factors (N, 4) in [0, 1] -> PWM pulse widths (N, 4), us."""
    m = np.asarray(motors, dtype=float)
    return vehicle.pwm_min_us + (vehicle.pwm_max_us - vehicle.pwm_min_us) * m


def mixer_constants(vehicle: VehicleParams, kind: str, lower: float) -> np.ndarray:
    """The mixer block of a compiled kernel's constant vector (``MX_*`` of
    :mod:`quadsmc_gym.kernels.control`): mix and unmix matrices, the Figure 5 clamps, the floor,
    the kind and the PWM range, shape (MX_END,)."""
    from quadsmc_gym.kernels import control as kc

    if kind not in MIXER_KINDS:
        raise ValueError(f"mixer = {kind!r}; allowed: {MIXER_KINDS}")
    c = np.zeros(kc.MX_END)
    c[kc.MX_MIX:kc.MX_MIX + 16] = np.asarray(vehicle.mix_matrix, dtype=float).ravel()
    c[kc.MX_UNMIX:kc.MX_UNMIX + 16] = _patterns(vehicle).ravel()
    c[kc.MX_SLO:kc.MX_SLO + 4] = SIMPLE_LIMITS[0]
    c[kc.MX_SHI:kc.MX_SHI + 4] = SIMPLE_LIMITS[1]
    c[kc.MX_LOWER] = float(lower)
    c[kc.MX_KIND] = 1.0 if kind == "improved" else 0.0
    c[kc.MX_PWM0] = vehicle.pwm_min_us
    c[kc.MX_PWMR] = vehicle.pwm_max_us - vehicle.pwm_min_us
    return c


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
        # compiled path (chosen once, here): the same steps per vehicle, kernels/control.py
        self._c = mixer_constants(vehicle, kind, self.lower) if kernels_enabled() else None

    def __call__(self, tau: np.ndarray) -> MixResult:
        if self._c is not None:
            from quadsmc_gym.kernels.control import mix_batch

            t = _check_tau(tau)
            n = t.shape[0]
            st = np.empty((n, 25))
            st[:, :4] = t
            motors = np.empty((n, 4))
            mix_batch(self._c, np.ones(n, dtype=bool), motors, st)
            flags = st[:, 12:24] != 0.0
            return MixResult(motors, st[:, 4:8], flags[:, :4], flags[:, 4:8], flags[:, 8],
                             flags[:, 9], flags[:, 10], flags[:, 11])
        if self.kind == "simple":
            return mix_simple(tau, self.vehicle, self.lower)
        return mix_improved(tau, self.vehicle, self.lower)

    def pwm(self, motors: np.ndarray) -> np.ndarray:
        """PWM (N, 4), us, of motor factors (N, 4)."""
        return to_pwm(motors, self.vehicle)
