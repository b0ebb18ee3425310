"""Compiled per-tick kernels of the controllers: SMC + observer + setpoint filter, PID, mixers.

Each kernel is the numba twin of the vectorised reference code in :mod:`quadsmc_gym.control`
(``smc.py``, ``observer.py``, ``filters.py``, ``pid.py``, ``mixer.py``): the same equations in
the same order of operations, written for one vehicle at a time inside a loop over the batch, so a
vehicle's numbers do not depend on N or on its row (no BLAS product, no pairwise sum across
vehicles). They differ from the reference only by rounding (libm vs numpy's transcendental
functions, the order of 3- and 4-term sums inside numpy's matmul/einsum); ``tests/
test_kernels_control.py`` checks the agreement.

Data layout (all float64, C-contiguous; built by the controller classes at reset):

* a *constant vector* ``c`` per controller: the mixer block (``MX_*``, shared by SMC and PID)
  followed by the controller's own constants (``S_*`` or ``P_*``); flags (mixer kind,
  observer on/off, switching function) are stored as 0.0 / 1.0;
* a *gain matrix* (N, G) per controller (``SG_*`` / ``PG_*`` columns), one row per vehicle;
* *state matrices* (N, S) updated in place: the setpoint filter (``F_*``), the observer (``O_*``)
  and the PID's integrators and filters (``PS_*``); a per-row ``started`` flag is 0.0 / 1.0;
* a fresh *status matrix* (N, K) per tick that the kernel fills with every status quantity
  (``SMC_STATUS`` / ``PID_STATUS`` give the column layout; boolean flags as 0.0 / 1.0), from
  which ``status()`` builds its named views lazily.

The observation arrays are passed as they come (state (N, 3)/(N, 4), reference (N, ...) or (1,
...) broadcast); each kernel checks a vehicle's inputs for finiteness and, as
:func:`quadsmc_gym.control.base.unpack_observation` does, replaces a bad vehicle's inputs by a
hover at the origin, flags it, holds its state and gives it idle motors.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadsmc_gym.kernels import njit

__all__ = ["MX_END", "PID_STATUS", "PID_VIEWS", "SMC_STATUS", "SMC_VIEWS", "KernelStatus",
           "mix_batch", "observer_tick", "pid_tick", "smc_tick", "status_offsets", "status_views"]

# ----------------------------------------------------------------------------- layouts
# mixer block of the constant vector (both controllers, and Mixer's own kernel)
MX_MIX = 0          # mix_matrix (4, 4) row-major: tau = M @ v
MX_UNMIX = 16       # unmix_matrix (4, 4) row-major: v = U @ tau
MX_SLO = 32         # SIMPLE_LIMITS lower (tau_T, tau_R, tau_P, tau_Y)
MX_SHI = 36         # SIMPLE_LIMITS upper
MX_LOWER = 40       # idle floor of the motor factors
MX_KIND = 41        # 1.0: improved mixer, 0.0: simple
MX_PWM0 = 42        # pwm_min_us
MX_PWMR = 43        # pwm_max_us - pwm_min_us
MX_END = 44

# SMC constants (after the mixer block)
S_M = MX_END + 0          # mass, kg
S_G = MX_END + 1          # gravity, m/s^2
S_K1 = MX_END + 2         # translational drag coefficient
S_K2 = MX_END + 3         # rotational drag coefficient
S_K1M = MX_END + 4        # K1 / m (observer)
S_GAM = MX_END + 5        # channel effectiveness (4)
S_J = MX_END + 9          # inertia diagonal (3)
S_JG = MX_END + 12        # J / Gamma[1:] (3)
S_DT = MX_END + 15        # control period, s
S_CMH = MX_END + 16       # CM height when landed, m
S_H0 = MX_END + 17        # GATE_H0
S_RAMP = MX_END + 18      # GATE_RAMP
S_COSF = MX_END + 19      # COS_FLOOR
S_TAUF = MX_END + 20      # TAU_T_FLOOR_FRACTION * hover throttle
S_SINT = MX_END + 21      # sin(tilt_max)
S_PHI = MX_END + 22       # setpoint filter transition matrix (2, 2) row-major
S_WN2 = MX_END + 26       # wn ** 2
S_2ZW = MX_END + 27       # 2 zeta wn
S_HOVER = MX_END + 28     # hover throttle (motor factor of a sanitised row)
S_OBS = MX_END + 29       # 1.0: observer on
S_SGN = MX_END + 30       # 1.0: sgn switching, 0.0: sat
S_END = MX_END + 31

# SMC gain columns
SG_AP = 0       # a1 (x, y), a2 (z)
SG_AA = 3       # a3 (roll, pitch), a4 (yaw)
SG_E1 = 6       # k5 Gamma / J (roll, pitch), k7 Gamma_Y / Jz
SG_IEPS = 9     # 1 / eps (6)
SG_K4 = 15
SG_K3 = 16
SG_B3 = 17
SG_B4 = 18
SG_K1 = 19      # (2)
SG_B1 = 21
SG_B2 = 22
SG_C = 23       # (2)
SG_END = 25

# setpoint filter state (width 2)
F_X = 0
F_XD = 2
F_STARTED = 4
F_END = 5

# observer state
O_ZF = 0
O_ZT = 3
O_DF = 6
O_DT = 9
O_AP = 12       # previous model acceleration (force)
O_ALP = 15      # previous model angular acceleration (torque)
O_KF = 18
O_KT = 21
O_STARTED = 24
O_END = 25

# PID constants (after the mixer block)
P_G = MX_END + 0
P_G01 = MX_END + 1        # 0.1 g
P_HOVER = MX_END + 2
P_CMH = MX_END + 3
P_H0 = MX_END + 4
P_THRMIN = MX_END + 5
P_DT = MX_END + 6
P_ALPHA = MX_END + 7      # LowPass alpha of the D terms
P_TILT = MX_END + 8       # tilt_max, rad
P_VMAX = MX_END + 9       # vel_max (3)
P_VLIM = MX_END + 12      # vel_int_lim (3)
P_RLIM = MX_END + 15      # rate_int_lim (3)
P_RMAX = MX_END + 18      # rate_max (3)
P_WY = MX_END + 21        # yaw weight
P_CLEAN = MX_END + 22     # motor factor of a sanitised row (S500 hover, unpack_observation)
P_END = MX_END + 23

# PID gain columns
PG_KP = 0
PG_KVP = 3
PG_KVI = 6
PG_KVD = 9
PG_ATT = 12     # att_p with the yaw gain divided by the yaw weight
PG_RP = 15
PG_RI = 18
PG_RD = 21
PG_END = 24

# PID state
PS_VINT = 0
PS_RINT = 3
PS_PVEL = 6
PS_PRATE = 9
PS_YV = 12      # low-passed velocity derivative
PS_YW = 15      # low-passed rate derivative
PS_SATP = 18    # last mixer saturation flags (4)
PS_SATN = 22
PS_END = 26

# status layouts: (key, width, kind); width 0 is an (N,) column; kind "f" float, "b" bool,
# "m" the motors array returned by act() (not a status column)
SMC_STATUS = (
    ("s", 6, "f"), ("e", 6, "f"), ("e_dot", 6, "f"), ("sat", 6, "f"),
    ("k1_eff", 2, "f"), ("k3_eff", 0, "f"),
    ("att_des", 3, "f"), ("att_des_rate", 3, "f"), ("att_des_acc", 3, "f"),
    ("att_des_raw", 2, "f"), ("tilt_limited", 0, "b"),
    ("force_est", 3, "f"), ("torque_est", 3, "f"), ("dob_gate", 0, "f"),
    ("tau_cmd", 4, "f"), ("tau", 4, "f"), ("motors", 4, "m"), ("pwm", 4, "f"),
    ("sat_pos", 4, "b"), ("sat_neg", 4, "b"), ("rp_scaled", 0, "b"),
    ("thrust_shifted", 0, "b"), ("yaw_reduced", 0, "b"), ("motor_clipped", 0, "b"),
    ("bad_obs", 0, "b"),
)
PID_STATUS = (
    ("vel_sp", 3, "f"), ("acc_sp", 3, "f"), ("rate_sp", 3, "f"), ("att_err", 3, "f"),
    ("vel_int", 3, "f"), ("rate_int", 3, "f"), ("tilt_limited", 0, "b"), ("body_z_sp", 3, "f"),
    ("tau_cmd", 4, "f"), ("tau", 4, "f"), ("motors", 4, "m"), ("pwm", 4, "f"),
    ("sat_pos", 4, "b"), ("sat_neg", 4, "b"), ("rp_scaled", 0, "b"),
    ("thrust_shifted", 0, "b"), ("yaw_reduced", 0, "b"), ("motor_clipped", 0, "b"),
    ("bad_obs", 0, "b"),
)


def status_offsets(spec: tuple[tuple[str, int, str], ...]) -> tuple[dict[str, int], int]:
    """Column offset of each status key (motors excluded) and the total width K."""
    off: dict[str, int] = {}
    k = 0
    for name, width, kind in spec:
        if kind == "m":
            continue
        off[name] = k
        k += max(width, 1)
    return off, k


_SO, SMC_K = status_offsets(SMC_STATUS)
ST_S, ST_E, ST_ED, ST_SAT = _SO["s"], _SO["e"], _SO["e_dot"], _SO["sat"]
ST_K1, ST_K3 = _SO["k1_eff"], _SO["k3_eff"]
ST_AD, ST_ADR, ST_ADA, ST_RAW = (_SO["att_des"], _SO["att_des_rate"], _SO["att_des_acc"],
                                 _SO["att_des_raw"])
ST_TILT, ST_F, ST_T, ST_GATE = (_SO["tilt_limited"], _SO["force_est"], _SO["torque_est"],
                                _SO["dob_gate"])
ST_TAUC = _SO["tau_cmd"]      # then tau, pwm, sat_pos, sat_neg, 4 flags, bad_obs: contiguous
_PO, PID_K = status_offsets(PID_STATUS)
PT_VSP, PT_ASP, PT_RSP, PT_ERR = _PO["vel_sp"], _PO["acc_sp"], _PO["rate_sp"], _PO["att_err"]
PT_VINT, PT_RINT, PT_TILT, PT_ZB = (_PO["vel_int"], _PO["rate_int"], _PO["tilt_limited"],
                                    _PO["body_z_sp"])
PT_TAUC = _PO["tau_cmd"]
for _o in (_SO, _PO):   # the mixer part of both layouts: tau_cmd, tau, pwm, sat_pos, ... bad_obs
    _t = _o["tau_cmd"]
    assert (_o["tau"], _o["pwm"], _o["sat_pos"], _o["sat_neg"], _o["rp_scaled"],
            _o["thrust_shifted"], _o["yaw_reduced"], _o["motor_clipped"], _o["bad_obs"]) == (
        _t + 4, _t + 8, _t + 12, _t + 16, _t + 20, _t + 21, _t + 22, _t + 23, _t + 24)

_TOL = 1e-12          # mixer.py's _TOL
_SAT_TOL = 1e-9       # mixer.py's saturation-flag tolerance
_BIG = 1e9


# ----------------------------------------------------------------------------- helpers
# Performance note: a numba helper that takes arrays costs reference-count updates (atomic
# operations) at every call that LLVM cannot prune in branchy code; they dominated a first
# version of these kernels. So the per-vehicle loops below call only scalar helpers, and the
# work is split into passes over the batch (gather, observer, law, mixer), each one call.

# work matrix X (N, X_END) written by _gather: one vehicle's sanitised inputs per row
X_POS = 0       # pos, vel, euler, rates (3 each)
X_VEL = 3
X_EUL = 6
X_RATES = 9
X_MOT = 12      # motors clipped to [0, 1] (4)
X_RPOS = 16     # reference pos, vel, acc (3 each), yaw, yaw rate, yaw acc
X_RVEL = 19
X_RACC = 22
X_RYAW = 25
X_RYR = 26
X_RYA = 27
X_TRIG = 28     # sin, cos of roll, pitch, yaw (6)
X_END = 34


@njit
def _fin(a: float, b: float, c: float) -> bool:
    return math.isfinite(a) and math.isfinite(b) and math.isfinite(c)


@njit
def _gather(t: float, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray, rates: np.ndarray,
            mot: np.ndarray, rpos: np.ndarray, rvel: np.ndarray, racc: np.ndarray,
            ryaw: np.ndarray, ryr: np.ndarray, rya: np.ndarray, clean_motor: float,
            x: np.ndarray, ok: np.ndarray) -> None:
    """unpack_observation per vehicle: ok[i] False where an input (or t) is not finite, and
    then row i of x is a clean hover at the origin (zeros, motors ``clean_motor``); otherwise
    the inputs, motors clipped to [0, 1]. (1, ...) reference arrays are broadcast. Also the
    sines and cosines of the Euler angles."""
    n = pos.shape[0]
    sp_ = 0 if rpos.shape[0] == 1 else 1
    sv_ = 0 if rvel.shape[0] == 1 else 1
    sa_ = 0 if racc.shape[0] == 1 else 1
    sy_ = 0 if ryaw.shape[0] == 1 else 1
    sr_ = 0 if ryr.shape[0] == 1 else 1
    sc_ = 0 if rya.shape[0] == 1 else 1
    tfin = math.isfinite(t)
    for i in range(n):
        a, b, e = i * sp_, i * sv_, i * sa_
        good = (tfin and _fin(pos[i, 0], pos[i, 1], pos[i, 2])
                and _fin(vel[i, 0], vel[i, 1], vel[i, 2])
                and _fin(eul[i, 0], eul[i, 1], eul[i, 2])
                and _fin(rates[i, 0], rates[i, 1], rates[i, 2])
                and _fin(mot[i, 0], mot[i, 1], mot[i, 2]) and math.isfinite(mot[i, 3])
                and _fin(rpos[a, 0], rpos[a, 1], rpos[a, 2])
                and _fin(rvel[b, 0], rvel[b, 1], rvel[b, 2])
                and _fin(racc[e, 0], racc[e, 1], racc[e, 2])
                and _fin(ryaw[i * sy_], ryr[i * sr_], rya[i * sc_]))
        ok[i] = good
        if good:
            for k in range(3):
                x[i, X_POS + k] = pos[i, k]
                x[i, X_VEL + k] = vel[i, k]
                x[i, X_EUL + k] = eul[i, k]
                x[i, X_RATES + k] = rates[i, k]
                x[i, X_RPOS + k] = rpos[a, k]
                x[i, X_RVEL + k] = rvel[b, k]
                x[i, X_RACC + k] = racc[e, k]
            for k in range(4):
                x[i, X_MOT + k] = min(max(mot[i, k], 0.0), 1.0)
            x[i, X_RYAW] = ryaw[i * sy_]
            x[i, X_RYR] = ryr[i * sr_]
            x[i, X_RYA] = rya[i * sc_]
        else:
            for k in range(X_TRIG):
                x[i, k] = 0.0
            h = min(max(clean_motor, 0.0), 1.0)
            for k in range(4):
                x[i, X_MOT + k] = h
        for k in range(3):
            ang = x[i, X_EUL + k]
            x[i, X_TRIG + 2 * k] = math.sin(ang)
            x[i, X_TRIG + 2 * k + 1] = math.cos(ang)


@njit
def _mix_pass(c: np.ndarray, ok: np.ndarray, motors: np.ndarray, st: np.ndarray,
              o: int) -> int:
    """mix_simple / mix_improved (mixer.py, same steps) for every vehicle.

    Reads the requests from st[:, o:o+4] (zeroed there for a bad vehicle), writes the motors
    (idle for a bad vehicle) and the mixer part of the status from column o: tau_cmd, tau, pwm,
    sat_pos, sat_neg, rp_scaled, thrust_shifted, yaw_reduced, motor_clipped, bad_obs. Returns
    the number of good vehicles whose request is not finite (the caller raises, as
    mixer._check_tau does)."""
    lower = c[MX_LOWER]
    improved = c[MX_KIND] != 0.0
    u = MX_UNMIX
    mm = MX_MIX
    width = 1.0 - lower
    ct = c[u]
    nonfinite = 0
    for i in range(motors.shape[0]):
        good = ok[i]
        if not good:
            for j in range(4):
                st[i, o + j] = 0.0
        t0, t1, t2, t3 = st[i, o], st[i, o + 1], st[i, o + 2], st[i, o + 3]
        if not (_fin(t0, t1, t2) and math.isfinite(t3)):
            nonfinite += 1
        if not improved:
            # Figure 5: clamp, unmix, clip
            tc0 = min(max(t0, c[MX_SLO]), c[MX_SHI])
            tc1 = min(max(t1, c[MX_SLO + 1]), c[MX_SHI + 1])
            tc2 = min(max(t2, c[MX_SLO + 2]), c[MX_SHI + 2])
            tc3 = min(max(t3, c[MX_SLO + 3]), c[MX_SHI + 3])
            clipped = False
            for j in range(4):
                raw = (c[u + 4 * j] * tc0 + c[u + 4 * j + 1] * tc1 + c[u + 4 * j + 2] * tc2
                       + c[u + 4 * j + 3] * tc3)
                vj = min(max(raw, lower), 1.0)
                motors[i, j] = vj
                if abs(raw - vj) > _TOL:
                    clipped = True
            f_rp = abs(tc1 - t1) > _TOL or abs(tc2 - t2) > _TOL
            f_thr = abs(tc0 - t0) > _TOL
            f_yaw = abs(tc3 - t3) > _TOL
            f_clip = clipped
        else:
            # Figure 6: desaturating mixer
            thr = min(max(t0, 0.0), 1.0) * ct
            roll = min(max(t1, -1.0), 1.0)
            pitch = min(max(t2, -1.0), 1.0)
            yaw = min(max(t3, -1.0), 1.0)
            rp0 = roll * c[u + 1] + pitch * c[u + 2]
            rp1 = roll * c[u + 5] + pitch * c[u + 6]
            rp2 = roll * c[u + 9] + pitch * c[u + 10]
            rp3 = roll * c[u + 13] + pitch * c[u + 14]
            spread = max(max(rp0, rp1), max(rp2, rp3)) - min(min(rp0, rp1), min(rp2, rp3))
            f_rp = spread > width + _TOL
            if f_rp:
                scale = width / max(spread, _TOL)
                rp0 *= scale
                rp1 *= scale
                rp2 *= scale
                rp3 *= scale
            sgn = 1.0 if yaw >= 0.0 else -1.0
            a_up = _BIG
            big_up = -_BIG
            a_dn = _BIG
            big_dn = -_BIG
            for j in range(4):
                rp = rp0 if j == 0 else (rp1 if j == 1 else (rp2 if j == 2 else rp3))
                if sgn * c[u + 4 * j + 3] > 0:
                    a_up = min(a_up, rp)
                    big_up = max(big_up, rp)
                else:
                    a_dn = min(a_dn, rp)
                    big_dn = max(big_dn, rp)
            y_req = abs(yaw)
            y_fit = min(max(0.5 * (width - big_up + a_dn), 0.0), y_req)
            y1 = min(max(0.5 * (a_dn - a_up), 0.0), y_fit)
            t_min = max(lower - a_up - y1, lower - a_dn + y1)
            y2 = min(max(0.5 * (big_dn - big_up), 0.0), y_fit)
            t_max = min(1.0 - big_up - y2, 1.0 - big_dn + y2)
            thr2 = min(max(thr, t_min), max(t_max, t_min))
            y = max(min(min(y_req, thr2 - lower + a_dn), 1.0 - big_up - thr2), 0.0)
            yaw1 = sgn * y
            motors[i, 0] = min(max(thr2 + rp0 + yaw1 * c[u + 3], lower), 1.0)
            motors[i, 1] = min(max(thr2 + rp1 + yaw1 * c[u + 7], lower), 1.0)
            motors[i, 2] = min(max(thr2 + rp2 + yaw1 * c[u + 11], lower), 1.0)
            motors[i, 3] = min(max(thr2 + rp3 + yaw1 * c[u + 15], lower), 1.0)
            f_thr = abs(thr2 - thr) > _TOL
            f_yaw = y < y_req - _TOL
            f_clip = False
        v0, v1, v2, v3 = motors[i, 0], motors[i, 1], motors[i, 2], motors[i, 3]
        for j in range(4):
            # tau = mix_matrix @ motors (eq. 3), the produced signals
            p = (c[mm + 4 * j] * v0 + c[mm + 4 * j + 1] * v1 + c[mm + 4 * j + 2] * v2
                 + c[mm + 4 * j + 3] * v3)
            req = st[i, o + j]
            st[i, o + 4 + j] = p
            st[i, o + 12 + j] = 1.0 if p < req - _SAT_TOL else 0.0
            st[i, o + 16 + j] = 1.0 if p > req + _SAT_TOL else 0.0
        for j in range(4):
            if not good:
                motors[i, j] = lower
            st[i, o + 8 + j] = c[MX_PWM0] + c[MX_PWMR] * motors[i, j]
        st[i, o + 20] = 1.0 if f_rp else 0.0
        st[i, o + 21] = 1.0 if f_thr else 0.0
        st[i, o + 22] = 1.0 if f_yaw else 0.0
        st[i, o + 23] = 1.0 if f_clip else 0.0
        st[i, o + 24] = 0.0 if good else 1.0
    return nonfinite


@njit
def mix_batch(c: np.ndarray, ok: np.ndarray, motors: np.ndarray, st: np.ndarray) -> int:
    """The configured mixer for a batch (Mixer's compiled path): requests in st[:, 0:4] (N, 25),
    motors (N, 4) and the rest of st as in _mix_pass."""
    return _mix_pass(c, ok, motors, st, 0)


@njit
def _switch(x: float, sgn: bool) -> float:
    """saturation(): sat = clip(x, -1, 1) or np.sign."""
    if sgn:
        if x > 0.0:
            return 1.0
        if x < 0.0:
            return -1.0
        return x  # 0.0 (np.sign keeps the zero)
    return min(max(x, -1.0), 1.0)


@njit
def _wrap(a: float) -> float:
    """frames.wrap_angle: (a + pi) mod 2 pi - pi, Python/numpy floor-mod semantics."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit
def _observer_pass(c: np.ndarray, x: np.ndarray, ok: np.ndarray, ob: np.ndarray) -> None:
    """observer.model_accelerations + DisturbanceObserver.update for every vehicle (inputs in
    x as _gather writes them: vel, rates, motors, trig); a bad vehicle's observer holds."""
    m = MX_MIX
    gam0, gam1, gam2, gam3 = c[S_GAM], c[S_GAM + 1], c[S_GAM + 2], c[S_GAM + 3]
    mass = c[S_M]
    k1m = c[S_K1M]
    gz = c[S_G]
    j0, j1, j2 = c[S_J], c[S_J + 1], c[S_J + 2]
    k2 = c[S_K2]
    dt = c[S_DT]
    for i in range(x.shape[0]):
        if not ok[i]:
            continue
        mot0, mot1, mot2, mot3 = x[i, X_MOT], x[i, X_MOT + 1], x[i, X_MOT + 2], x[i, X_MOT + 3]
        # A30: tau_r = mix_matrix @ motors
        tr0 = c[m] * mot0 + c[m + 1] * mot1 + c[m + 2] * mot2 + c[m + 3] * mot3
        tr1 = c[m + 4] * mot0 + c[m + 5] * mot1 + c[m + 6] * mot2 + c[m + 7] * mot3
        tr2 = c[m + 8] * mot0 + c[m + 9] * mot1 + c[m + 10] * mot2 + c[m + 11] * mot3
        tr3 = c[m + 12] * mot0 + c[m + 13] * mot1 + c[m + 14] * mot2 + c[m + 15] * mot3
        sr, cr = x[i, X_TRIG], x[i, X_TRIG + 1]
        sp, cp = x[i, X_TRIG + 2], x[i, X_TRIG + 3]
        sy, cy = x[i, X_TRIG + 4], x[i, X_TRIG + 5]
        # A31: world NED, body z axis = third column of R(euler)
        coef = -(gam0 * tr0 / mass)
        v0, v1, v2 = x[i, X_VEL], x[i, X_VEL + 1], x[i, X_VEL + 2]
        a0 = coef * (cr * sp * cy + sr * sy) - k1m * v0 * abs(v0)
        a1 = coef * (cr * sp * sy - sr * cy) - k1m * v1 * abs(v1)
        a2 = coef * (cr * cp) - k1m * v2 * abs(v2) + gz
        # A32: body FRD
        p, q, r = x[i, X_RATES], x[i, X_RATES + 1], x[i, X_RATES + 2]
        al0 = (gam1 * tr1 - q * r * (j2 - j1) - k2 * p * abs(p)) / j0
        al1 = (gam2 * tr2 - p * r * (j0 - j2) - k2 * q * abs(q)) / j1
        al2 = (gam3 * tr3 - p * q * (j1 - j0) - k2 * r * abs(r)) / j2
        started = ob[i, O_STARTED] != 0.0
        for k in range(3):
            kf = ob[i, O_KF + k]
            kt = ob[i, O_KT + k]
            a = a0 if k == 0 else (a1 if k == 1 else a2)
            al = al0 if k == 0 else (al1 if k == 1 else al2)
            vk = x[i, X_VEL + k]
            wk = x[i, X_RATES + k]
            if started:
                # z_{k+1} = z_k + dt (-k d_hat_k - k a_mid)
                zf = ob[i, O_ZF + k] + dt * (-kf * ob[i, O_DF + k]
                                             - kf * 0.5 * (a + ob[i, O_AP + k]))
                zt = ob[i, O_ZT + k] + dt * (-kt * ob[i, O_DT + k]
                                             - kt * 0.5 * (al + ob[i, O_ALP + k]))
            else:
                # a new row starts at d_hat = 0: z = -k v
                zf = -kf * vk
                zt = -kt * wk
            ob[i, O_ZF + k] = zf
            ob[i, O_ZT + k] = zt
            ob[i, O_DF + k] = zf + kf * vk
            ob[i, O_DT + k] = zt + kt * wk
            ob[i, O_AP + k] = a
            ob[i, O_ALP + k] = al
        ob[i, O_STARTED] = 1.0


@njit
def observer_tick(c: np.ndarray, vel: np.ndarray, eul: np.ndarray, rates: np.ndarray,
                  mot: np.ndarray, active: np.ndarray, ob: np.ndarray) -> None:
    """DisturbanceObserver.update for a batch (its compiled path): state ob (N, O_END) in
    place. c needs the mixer block's mix matrix and S_M ... S_DT."""
    n = vel.shape[0]
    x = np.zeros((n, X_END))
    for i in range(n):
        for k in range(3):
            x[i, X_VEL + k] = vel[i, k]
            x[i, X_RATES + k] = rates[i, k]
            x[i, X_TRIG + 2 * k] = math.sin(eul[i, k])
            x[i, X_TRIG + 2 * k + 1] = math.cos(eul[i, k])
        for k in range(4):
            x[i, X_MOT + k] = mot[i, k]
    _observer_pass(c, x, active, ob)


# ----------------------------------------------------------------------------- SMC
@njit
def smc_tick(t: float, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray, rates: np.ndarray,
             mot: np.ndarray, rpos: np.ndarray, rvel: np.ndarray, racc: np.ndarray,
             ryaw: np.ndarray, ryr: np.ndarray, rya: np.ndarray, c: np.ndarray, g: np.ndarray,
             fs: np.ndarray, ob: np.ndarray, motors: np.ndarray, st: np.ndarray) -> int:
    """One SMCController tick for N vehicles (smc.py's _act, same equations and order).

    Inputs: the observation arrays; constants c (S_END); gains g (N, SG_END); filter state fs
    (N, F_END) and observer state ob (N, O_END), updated in place. Outputs: motors (N, 4) and
    the status matrix st (N, SMC_K). Returns the number of good vehicles whose mixer request was
    not finite (the caller raises)."""
    n = pos.shape[0]
    x = np.empty((n, X_END))
    okv = np.empty(n, dtype=np.bool_)
    _gather(t, pos, vel, eul, rates, mot, rpos, rvel, racc, ryaw, ryr, rya, c[S_HOVER], x, okv)
    use_obs = c[S_OBS] != 0.0
    if use_obs:
        _observer_pass(c, x, okv, ob)
    sgn = c[S_SGN] != 0.0
    m = c[S_M]
    gz = c[S_G]
    k1 = c[S_K1]
    k2 = c[S_K2]
    gam0 = c[S_GAM]
    j0, j1, j2 = c[S_J], c[S_J + 1], c[S_J + 2]
    sint = c[S_SINT]
    phi00, phi01, phi10, phi11 = c[S_PHI], c[S_PHI + 1], c[S_PHI + 2], c[S_PHI + 3]
    wn2 = c[S_WN2]
    zw2 = c[S_2ZW]
    for i in range(n):
        ok = okv[i]
        sr, cr = x[i, X_TRIG], x[i, X_TRIG + 1]
        sp, cp = x[i, X_TRIG + 2], x[i, X_TRIG + 3]
        sps, cps = x[i, X_TRIG + 4], x[i, X_TRIG + 5]
        tp = math.tan(x[i, X_EUL + 1])

        # --- observer estimates and their ground gate
        if use_obs:
            height = -x[i, X_POS + 2] - c[S_CMH]
            gate = min(max((height - c[S_H0]) / c[S_RAMP], 0.0), 1.0)
            dfc0 = ob[i, O_DF] * gate
            dfc1 = ob[i, O_DF + 1] * gate
            dfc2 = ob[i, O_DF + 2] * gate
            dtc0 = ob[i, O_DT] * gate
            dtc1 = ob[i, O_DT + 1] * gate
            dtc2 = ob[i, O_DT + 2] * gate
            for k in range(3):
                st[i, ST_F + k] = m * ob[i, O_DF + k]
                st[i, ST_T + k] = c[S_J + k] * ob[i, O_DT + k]
        else:
            gate = 0.0
            dfc0 = dfc1 = dfc2 = dtc0 = dtc1 = dtc2 = 0.0
            for k in range(3):
                st[i, ST_F + k] = 0.0
                st[i, ST_T + k] = 0.0
        st[i, ST_GATE] = gate

        # --- translational errors and sliding variables (NED)
        e0 = x[i, X_POS] - x[i, X_RPOS]
        e1 = x[i, X_POS + 1] - x[i, X_RPOS + 1]
        e2 = x[i, X_POS + 2] - x[i, X_RPOS + 2]
        ed0 = x[i, X_VEL] - x[i, X_RVEL]
        ed1 = x[i, X_VEL + 1] - x[i, X_RVEL + 1]
        ed2 = x[i, X_VEL + 2] - x[i, X_RVEL + 2]
        s0 = g[i, SG_AP] * e0 + ed0
        s1 = g[i, SG_AP + 1] * e1 + ed1
        s2 = g[i, SG_AP + 2] * e2 + ed2
        sat0 = _switch(s0 * g[i, SG_IEPS], sgn)
        sat1 = _switch(s1 * g[i, SG_IEPS + 1], sgn)
        sat2 = _switch(s2 * g[i, SG_IEPS + 2], sgn)
        v0, v1, v2 = x[i, X_VEL], x[i, X_VEL + 1], x[i, X_VEL + 2]
        drag0 = k1 * v0 * abs(v0)
        drag1 = k1 * v1 * abs(v1)
        drag2 = k1 * v2 * abs(v2)

        # --- Z (A13 + A39)
        cc = max(cr * cp, c[S_COSF])
        k3p = max(g[i, SG_K3], g[i, SG_B3] * abs(e2) + g[i, SG_B4] * abs(ed2))
        tau_t = (k3p * sat2 + g[i, SG_K4] * ed2 / cc
                 + (m * (gz - x[i, X_RACC + 2] + dfc2) - drag2) / (gam0 * cc))

        # --- X, Y (A6, A7 + A39), divided by the commanded thrust
        tau_div = min(max(tau_t, c[S_TAUF]), 1.0)
        k1p0 = max(g[i, SG_K1], g[i, SG_B1] * abs(e0) + g[i, SG_B2] * abs(ed0))
        k1p1 = max(g[i, SG_K1 + 1], g[i, SG_B1] * abs(e1) + g[i, SG_B2] * abs(ed1))
        acc0 = (k1p0 * sat0 + g[i, SG_AP] * ed0 + g[i, SG_C] * s0 - x[i, X_RACC] + dfc0)
        acc1 = (k1p1 * sat1 + g[i, SG_AP + 1] * ed1 + g[i, SG_C + 1] * s1 - x[i, X_RACC + 1]
                + dfc1)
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

        # --- setpoint filter (filters.SetpointFilter.update), state held for a bad vehicle
        xf0, xf1 = fs[i, F_X], fs[i, F_X + 1]
        xd0, xd1 = fs[i, F_XD], fs[i, F_XD + 1]
        if ok:
            if fs[i, F_STARTED] != 0.0:
                dx0 = xf0 - raw0
                dx1 = xf1 - raw1
                xf0, xd0 = raw0 + phi00 * dx0 + phi01 * xd0, phi10 * dx0 + phi11 * xd0
                xf1, xd1 = raw1 + phi00 * dx1 + phi01 * xd1, phi10 * dx1 + phi11 * xd1
            else:
                xf0, xd0, xf1, xd1 = raw0, 0.0, raw1, 0.0
            fs[i, F_X], fs[i, F_X + 1] = xf0, xf1
            fs[i, F_XD], fs[i, F_XD + 1] = xd0, xd1
            fs[i, F_STARTED] = 1.0
            uu0, uu1 = raw0, raw1
        else:
            uu0, uu1 = xf0, xf1
        xdd0 = wn2 * (uu0 - xf0) - zw2 * xd0
        xdd1 = wn2 * (uu1 - xf1) - zw2 * xd1

        # --- attitude (A14-A29 as one closed-form solve + A39)
        p, q, r = x[i, X_RATES], x[i, X_RATES + 1], x[i, X_RATES + 2]
        w01 = sr * tp
        w02 = cr * tp
        w21 = sr / cp
        w22 = cr / cp
        eta_d0 = p + w01 * q + w02 * r
        eta_d1 = cr * q + -sr * r
        eta_d2 = w21 * q + w22 * r
        ea0 = x[i, X_EUL] - xf0
        ea1 = x[i, X_EUL + 1] - xf1
        ea2 = _wrap(x[i, X_EUL + 2] - x[i, X_RYAW])
        eda0 = eta_d0 - xd0
        eda1 = eta_d1 - xd1
        eda2 = eta_d2 - x[i, X_RYR]
        sa0 = g[i, SG_AA] * ea0 + eda0
        sa1 = g[i, SG_AA + 1] * ea1 + eda1
        sa2 = g[i, SG_AA + 2] * ea2 + eda2
        sta0 = _switch(sa0 * g[i, SG_IEPS + 3], sgn)
        sta1 = _switch(sa1 * g[i, SG_IEPS + 4], sgn)
        sta2 = _switch(sa2 * g[i, SG_IEPS + 5], sgn)
        tg0 = xdd0 - g[i, SG_E1] * sta0 - g[i, SG_AA] * eda0
        tg1 = xdd1 - g[i, SG_E1 + 1] * sta1 - g[i, SG_AA + 1] * eda1
        tg2 = x[i, X_RYA] - g[i, SG_E1 + 2] * sta2 - g[i, SG_AA + 2] * eda2
        bd0 = (-(q * r * (j2 - j1)) - k2 * p * abs(p)) / j0
        bd1 = (-(p * r * (j0 - j2)) - k2 * q * abs(q)) / j1
        bd2 = (-(p * q * (j1 - j0)) - k2 * r * abs(r)) / j2
        # d/dt W (smc._euler_rate_matrix_dot) at eta_dot
        sec2 = 1.0 / (cp * cp)
        phid, thd = eta_d0, eta_d1
        m01 = phid * cr * tp + thd * sr * sec2
        m02 = -phid * sr * tp + thd * cr * sec2
        m11 = -phid * sr
        m12 = -phid * cr
        m21 = phid * cr / cp + thd * sr * tp / cp
        m22 = -phid * sr / cp + thd * cr * tp / cp
        b0 = tg0 - (m01 * q + m02 * r) - (bd0 + w01 * bd1 + w02 * bd2)
        b1 = tg1 - (m11 * q + m12 * r) - (cr * bd1 + -sr * bd2)
        b2 = tg2 - (m21 * q + m22 * r) - (w21 * bd1 + w22 * bd2)

        # --- status and the request to the mixer: tau = Gamma^-1 J (W^-1 b - d_t)
        st[i, ST_S], st[i, ST_S + 1], st[i, ST_S + 2] = s0, s1, s2
        st[i, ST_S + 3], st[i, ST_S + 4], st[i, ST_S + 5] = sa0, sa1, sa2
        st[i, ST_E], st[i, ST_E + 1], st[i, ST_E + 2] = e0, e1, e2
        st[i, ST_E + 3], st[i, ST_E + 4], st[i, ST_E + 5] = ea0, ea1, ea2
        st[i, ST_ED], st[i, ST_ED + 1], st[i, ST_ED + 2] = ed0, ed1, ed2
        st[i, ST_ED + 3], st[i, ST_ED + 4], st[i, ST_ED + 5] = eda0, eda1, eda2
        st[i, ST_SAT], st[i, ST_SAT + 1], st[i, ST_SAT + 2] = sat0, sat1, sat2
        st[i, ST_SAT + 3], st[i, ST_SAT + 4], st[i, ST_SAT + 5] = sta0, sta1, sta2
        st[i, ST_K1], st[i, ST_K1 + 1], st[i, ST_K3] = k1p0, k1p1, k3p
        st[i, ST_AD], st[i, ST_AD + 1], st[i, ST_AD + 2] = xf0, xf1, x[i, X_RYAW]
        st[i, ST_ADR], st[i, ST_ADR + 1], st[i, ST_ADR + 2] = xd0, xd1, x[i, X_RYR]
        st[i, ST_ADA], st[i, ST_ADA + 1], st[i, ST_ADA + 2] = xdd0, xdd1, x[i, X_RYA]
        st[i, ST_RAW], st[i, ST_RAW + 1] = raw0, raw1
        st[i, ST_TILT] = 1.0 if tilt else 0.0
        st[i, ST_TAUC] = tau_t
        st[i, ST_TAUC + 1] = c[S_JG] * (b0 + -sp * b2 - dtc0)
        st[i, ST_TAUC + 2] = c[S_JG + 1] * (cr * b1 + sr * cp * b2 - dtc1)
        st[i, ST_TAUC + 3] = c[S_JG + 2] * (-sr * b1 + cr * cp * b2 - dtc2)

    # --- mixer and PWM
    return _mix_pass(c, okv, motors, st, ST_TAUC)


# ----------------------------------------------------------------------------- PID
@njit
def _qmul(aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float,
          bz: float) -> tuple[float, float, float, float]:
    """Hamilton product (w, x, y, z), pid._qmul."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit
def _qnorm(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    s = math.sqrt(w * w + x * x + y * y + z * z)
    return w / s, x / s, y / s, z / s


@njit
def _cross(a0: float, a1: float, a2: float, b0: float, b1: float,
           b2: float) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit
def _quat_from_rotmat(xb0: float, xb1: float, xb2: float, yb0: float, yb1: float, yb2: float,
                      zb0: float, zb1: float, zb2: float) -> tuple[float, float, float, float]:
    """pid._quat_from_rotmat of R = [x_b y_b z_b] (columns): unit quaternion, w >= 0."""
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
def _quat_between(u0: float, u1: float, u2: float, v0: float, v1: float,
                  v2: float) -> tuple[float, float, float, float]:
    """pid._quat_between: the shortest rotation taking unit u to unit v (antiparallel: a half
    turn about an axis orthogonal to u)."""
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
def pid_tick(t: float, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray, rates: np.ndarray,
             mot: np.ndarray, rpos: np.ndarray, rvel: np.ndarray, racc: np.ndarray,
             ryaw: np.ndarray, ryr: np.ndarray, rya: np.ndarray, c: np.ndarray, g: np.ndarray,
             ps: np.ndarray, first: bool, motors: np.ndarray, st: np.ndarray) -> int:
    """One PIDController tick for N vehicles (pid.py's _act, same equations and order).

    ps (N, PS_END) is the controller state, updated in place; ``first`` is True on the first
    tick after reset (the derivative filters and previous values start there). Outputs motors
    (N, 4) and the status matrix st (N, PID_K). Returns the number of good vehicles whose mixer
    request was not finite."""
    n = pos.shape[0]
    x = np.empty((n, X_END))
    okv = np.empty(n, dtype=np.bool_)
    _gather(t, pos, vel, eul, rates, mot, rpos, rvel, racc, ryaw, ryr, rya, c[P_CLEAN], x, okv)
    gz = c[P_G]
    dt = c[P_DT]
    alpha = c[P_ALPHA]
    tmax = c[P_TILT]
    thr_min = c[P_THRMIN]
    wy = c[P_WY]
    for i in range(n):
        ok = okv[i]
        height = -x[i, X_POS + 2] - c[P_CMH]
        landed = height < c[P_H0]

        # 1. position P
        vs0 = g[i, PG_KP] * (x[i, X_RPOS] - x[i, X_POS]) + x[i, X_RVEL]
        vs1 = g[i, PG_KP + 1] * (x[i, X_RPOS + 1] - x[i, X_POS + 1]) + x[i, X_RVEL + 1]
        vs2 = g[i, PG_KP + 2] * (x[i, X_RPOS + 2] - x[i, X_POS + 2]) + x[i, X_RVEL + 2]
        vxy = math.sqrt(vs0 * vs0 + vs1 * vs1)
        f = min(1.0, c[P_VMAX] / max(vxy, 1e-12))
        vs0 = vs0 * f
        vs1 = vs1 * f
        vs2 = min(max(vs2, -c[P_VMAX + 2]), 1.5)

        # 2. velocity PID, D on measurement (low-passed derivative of the velocity)
        for k in range(3):
            vk = x[i, X_VEL + k]
            if first:
                ps[i, PS_PVEL + k] = vk
            du = (vk - ps[i, PS_PVEL + k]) / dt
            if first:
                ps[i, PS_YV + k] = du
            elif ok:
                y = ps[i, PS_YV + k]
                ps[i, PS_YV + k] = y + alpha * (du - y)
            if ok:
                ps[i, PS_PVEL + k] = vk
        ev0 = vs0 - x[i, X_VEL]
        ev1 = vs1 - x[i, X_VEL + 1]
        ev2 = vs2 - x[i, X_VEL + 2]
        as0 = (g[i, PG_KVP] * ev0 + ps[i, PS_VINT] - g[i, PG_KVD] * ps[i, PS_YV]
               + x[i, X_RACC])
        as1 = (g[i, PG_KVP + 1] * ev1 + ps[i, PS_VINT + 1] - g[i, PG_KVD + 1] * ps[i, PS_YV + 1]
               + x[i, X_RACC + 1])
        as2 = (g[i, PG_KVP + 2] * ev2 + ps[i, PS_VINT + 2] - g[i, PG_KVD + 2] * ps[i, PS_YV + 2]
               + x[i, X_RACC + 2])

        # 3. acceleration -> body z axis (tilt-limited) and collective thrust
        up = max(gz - as2, c[P_G01])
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
        thr_raw = c[P_HOVER] * up / (gz * ctl)
        thr = min(max(thr_raw, thr_min), 1.0)

        # velocity integrator with anti-windup (thrust clip, tilt limit, mixer saturation)
        di0 = g[i, PG_KVI] * ev0 * dt
        di1 = g[i, PG_KVI + 1] * ev1 * dt
        di2 = g[i, PG_KVI + 2] * ev2 * dt
        thr_hi = (thr_raw >= 1.0) or ps[i, PS_SATP] != 0.0
        thr_lo = (thr_raw <= thr_min) or ps[i, PS_SATN] != 0.0
        if (thr_hi and di2 < 0) or (thr_lo and di2 > 0):
            di2 = 0.0
        push_out = di0 * as0 + di1 * as1 > 0
        if (tilt_lim and push_out) or landed:
            di0 = 0.0
            di1 = 0.0
        if ok:
            lim0, lim1, lim2 = c[P_VLIM], c[P_VLIM + 1], c[P_VLIM + 2]
            ps[i, PS_VINT] = min(max(ps[i, PS_VINT] + di0, -lim0), lim0)
            ps[i, PS_VINT + 1] = min(max(ps[i, PS_VINT + 1] + di1, -lim1), lim1)
            ps[i, PS_VINT + 2] = min(max(ps[i, PS_VINT + 2] + di2, -lim2), lim2)

        # 4. attitude P on the quaternion error with yaw weighting
        sr, cr = x[i, X_TRIG], x[i, X_TRIG + 1]
        sp, cp = x[i, X_TRIG + 2], x[i, X_TRIG + 3]
        sy, cy = x[i, X_TRIG + 4], x[i, X_TRIG + 5]
        ez0 = cr * sp * cy + sr * sy          # body z in NED: third column of R
        ez1 = cr * sp * sy - sr * cy
        ez2 = cr * cp
        # q from the Euler angles (pid._quat_from_euler)
        hr, hp, hy = 0.5 * x[i, X_EUL], 0.5 * x[i, X_EUL + 1], 0.5 * x[i, X_EUL + 2]
        chr_, shr = math.cos(hr), math.sin(hr)
        chp, shp = math.cos(hp), math.sin(hp)
        chy, shy = math.cos(hy), math.sin(hy)
        qw = chr_ * chp * chy + shr * shp * shy
        qx = shr * chp * chy - chr_ * shp * shy
        qy = chr_ * shp * chy + shr * chp * shy
        qz = chr_ * chp * shy - shr * shp * chy
        # qd from body z and the reference yaw (attitude_from_bodyz, _quat_from_rotmat)
        cyr, syr = math.cos(x[i, X_RYAW]), math.sin(x[i, X_RYAW])
        xb0, xb1, xb2 = _cross(-syr, cyr, 0.0, zb0, zb1, zb2)
        nx = math.sqrt(xb0 * xb0 + xb1 * xb1 + xb2 * xb2)
        if nx > 1e-6:
            dn = max(nx, 1e-12)
            xb0, xb1, xb2 = xb0 / dn, xb1 / dn, xb2 / dn
        else:
            xb0, xb1, xb2 = cyr, syr, 0.0
        yb0, yb1, yb2 = _cross(zb0, zb1, zb2, xb0, xb1, xb2)
        q0, q1, q2, q3 = _quat_from_rotmat(xb0, xb1, xb2, yb0, yb1, yb2, zb0, zb1, zb2)
        # reduced attitude (tilt first), then the yaw share of the remaining error
        bw, bx, by, bz = _quat_between(ez0, ez1, ez2, zb0, zb1, zb2)
        rw, rx, ry, rz = _qmul(bw, bx, by, bz, qw, qx, qy, qz)
        mw, mx, my, mz = _qmul(rw, -rx, -ry, -rz, q0, q1, q2, q3)
        if mw < 0.0:
            mw, mx, my, mz = -mw, -mx, -my, -mz
        cw = min(max(mw, -1.0), 1.0)
        cz = min(max(mz, -1.0), 1.0)
        yw = math.cos(wy * math.acos(cw))
        yz = math.sin(wy * math.asin(cz))
        dw, dx, dy, dz = _qmul(rw, rx, ry, rz, yw, 0.0, 0.0, yz)
        ew, ex, ey, ez = _qmul(qw, -qx, -qy, -qz, dw, dx, dy, dz)
        if ew < 0.0:
            ex, ey, ez = -ex, -ey, -ez
        eq0, eq1, eq2 = 2.0 * ex, 2.0 * ey, 2.0 * ez
        # rate setpoint: P on the error + the reference yaw rate about world z (R^T e_z)
        yr = x[i, X_RYR]
        rm0, rm1, rm2 = c[P_RMAX], c[P_RMAX + 1], c[P_RMAX + 2]
        rs0 = min(max(g[i, PG_ATT] * eq0 + -sp * yr, -rm0), rm0)
        rs1 = min(max(g[i, PG_ATT + 1] * eq1 + sr * cp * yr, -rm1), rm1)
        rs2 = min(max(g[i, PG_ATT + 2] * eq2 + cr * cp * yr, -rm2), rm2)

        # 5. rate PID, D on measurement; rate integrator with anti-windup
        for k in range(3):
            wk = x[i, X_RATES + k]
            if first:
                ps[i, PS_PRATE + k] = wk
            du = (wk - ps[i, PS_PRATE + k]) / dt
            if first:
                ps[i, PS_YW + k] = du
            elif ok:
                y = ps[i, PS_YW + k]
                ps[i, PS_YW + k] = y + alpha * (du - y)
            if ok:
                ps[i, PS_PRATE + k] = wk
            rsk = rs0 if k == 0 else (rs1 if k == 1 else rs2)
            e_w = rsk - wk
            st[i, PT_TAUC + 1 + k] = (g[i, PG_RP + k] * e_w + ps[i, PS_RINT + k]
                                      - g[i, PG_RD + k] * ps[i, PS_YW + k])
            rdint = g[i, PG_RI + k] * e_w * dt
            frz = ((ps[i, PS_SATP + 1 + k] != 0.0 and rdint > 0)
                   or (ps[i, PS_SATN + 1 + k] != 0.0 and rdint < 0) or landed)
            if ok:
                rlim = c[P_RLIM + k]
                ri = ps[i, PS_RINT + k] + (0.0 if frz else rdint)
                ps[i, PS_RINT + k] = min(max(ri, -rlim), rlim)

        # status (the mixer part follows)
        st[i, PT_VSP], st[i, PT_VSP + 1], st[i, PT_VSP + 2] = vs0, vs1, vs2
        st[i, PT_ASP], st[i, PT_ASP + 1], st[i, PT_ASP + 2] = as0, as1, as2
        st[i, PT_RSP], st[i, PT_RSP + 1], st[i, PT_RSP + 2] = rs0, rs1, rs2
        st[i, PT_ERR], st[i, PT_ERR + 1], st[i, PT_ERR + 2] = eq0, eq1, eq2
        for k in range(3):
            st[i, PT_VINT + k] = ps[i, PS_VINT + k]
            st[i, PT_RINT + k] = ps[i, PS_RINT + k]
        st[i, PT_TILT] = 1.0 if tilt_lim else 0.0
        st[i, PT_ZB], st[i, PT_ZB + 1], st[i, PT_ZB + 2] = zb0, zb1, zb2
        st[i, PT_TAUC] = thr

    # mixer; its saturation flags feed the next tick's anti-windup
    nonfinite = _mix_pass(c, okv, motors, st, PT_TAUC)
    for i in range(n):
        if okv[i]:
            for j in range(4):
                ps[i, PS_SATP + j] = st[i, PT_TAUC + 12 + j]
                ps[i, PS_SATN + j] = st[i, PT_TAUC + 16 + j]
    return nonfinite


# ----------------------------------------------------------------------------- status views
def status_views(spec: tuple[tuple[str, int, str], ...]) -> tuple[tuple[str, str, Any], ...]:
    """(key, kind, index into the status matrix) for each key of a status layout."""
    out = []
    k = 0
    for name, width, kind in spec:
        if kind == "m":
            out.append((name, kind, None))
            continue
        out.append((name, kind, (slice(None), k) if width == 0 else
                    (slice(None), slice(k, k + width))))
        k += max(width, 1)
    return tuple(out)


SMC_VIEWS = status_views(SMC_STATUS)
PID_VIEWS = status_views(PID_STATUS)


class KernelStatus:
    """A tick's status matrix with its named views, built on first use (status() of the
    compiled controllers). Each tick has its own matrix, so views handed out are never
    overwritten by later ticks.

    Args:
        views: SMC_VIEWS or PID_VIEWS.
        buf: the (N, K) status matrix the kernel filled.
        motors: the (N, 4) motor factors act() returned.
    """

    __slots__ = ("_d", "buf", "motors", "views")

    def __init__(self, views: tuple[tuple[str, str, Any], ...], buf: np.ndarray,
                 motors: np.ndarray) -> None:
        self.views = views
        self.buf = buf
        self.motors = motors
        self._d: dict[str, np.ndarray] | None = None

    def as_dict(self) -> dict[str, np.ndarray]:
        """key -> array (leading axis N), in the layout's order; float keys are views of the
        matrix, boolean keys views of one boolean copy of it."""
        if self._d is None:
            buf = self.buf
            nz = buf != 0.0
            self._d = {name: (self.motors if kind == "m" else
                              (buf if kind == "f" else nz)[index])
                       for name, kind, index in self.views}
        return self._d
