"""Compiled per-tick path of :class:`~quadsmc_gym.plant.mujoco_plant.MujocoPlant` (the Python
around ``mj_step`` / ``Batch.step``).

MuJoCo itself integrates the physics; what the plant does around it every 250 Hz tick is small
arithmetic on a few numbers per vehicle, which numpy spends microseconds per call on. Three
kernels take it over:

* :func:`motor_command_ok`: the fast accept of a motor command (every entry in [0, 1], so
  clipping is the identity); anything else goes to the full check, which raises or clips.
* :func:`mujoco_tick_begin`: the loads held over the tick, written straight into the live
  ``qfrc_applied`` / ``xfrc_applied`` (drag on airspeed, rotational drag, the external wrench,
  the ball's drag), the ground-effect factor, and the motor model of *every substep* (PWM latch,
  first-order lag, ``ctrl = Tmax ge u`` and the yaw-torque correction): substep 0 is written
  into ``ctrl`` / ``qfrc_applied``, the later ones into ``sub`` for the plant to copy in before
  each further ``mj_step``. The motor factors do not depend on the physics, so all of a tick's
  substeps are known before the first step. The latch's command (``prev``) and the episode
  tick counter are updated last.
* :func:`mujoco_state`: the State's arrays from ``qpos`` / ``qvel`` (MuJoCo z-up / FLU ->
  NED / FRD, the quaternion's rotation matrix, ZYX Euler angles, the payload ball of either
  string model).

The kernels do, per vehicle, *the same IEEE operations in the same order* as the vectorised
numpy reference in ``plant/mujoco_plant.py`` (sums left to right as numpy reduces three or four
elements; no fused multiply-add: ``fastmath`` is off), and parameter-only numbers (the motor
lag factor ``-expm1(-physics_dt / tau)``) are computed by numpy when the parameter block is
built. So the loads, the motor factors and the positions, velocities and rates of the State are
the reference's bit for bit; the Euler angles and the ground-effect factor's ``cos`` come from
libm instead of numpy's SIMD functions (a last-bit difference at most).

Two more kernels do the flight envs' bookkeeping of a tick (backend-independent, here beside the
plant's because the env's tick is where the plant is called from; the numpy reference is in
``quadsmc_gym/envs/flight.py``): :func:`flight_outcome` (the termination reason and the reward
terms of ``crash_reasons`` / ``reward_terms``) and :func:`flight_observation` (the observation's
clipped arrays). They, too, repeat the reference's operations: the same numbers, bit for bit.

Vehicles are processed one at a time, so a vehicle's numbers do not depend on N or on its place
in the batch. The live MuJoCo arrays (``qpos``, ``qvel``, ``qfrc_applied``, ``xfrc_applied``,
``ctrl``) are C-contiguous for one ``MjData`` and strided views for a ``mujoco.batch.Batch``;
the kernels index them either way.

Array layouts (float64 unless said):

* ``par`` (N, N_PARAMS) C-contiguous: per-vehicle parameters, columns ``P_*`` below;
* ``cfg`` (N_CFG,): the plant's configuration and model addresses, entries ``C_*`` below
  (integers stored as floats, exact);
* ``blk`` (6, N, 3) C-contiguous: the State's pos, vel, euler, rates, payload pos, payload vel
  (rows ``B_*``; the payload rows are left untouched without a payload);
* ``cmd``, ``u``, ``prev``, ``mot`` (N, 4): the tick's command, the motor factors, the command
  the latch holds (both updated in place) and the State's copy of the motor factors;
* ``wind`` (N, 3): wind at the CM for this tick, NED m/s;
* ``ep_tick`` (N,) int64: the episode tick counters (the tick's start; incremented in place once
  its motor factors are done);
* ``sub`` (n_substeps, N, 5): per later substep, the four ctrl values and the free joint's FLU
  z torque (``qfrc_applied``; only written with ground effect).
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.kernels import njit
from quadsmc_gym.kernels.motors import motor_command_ok  # re-exported

__all__ = ["B_EULER", "B_POS", "B_PPOS", "B_PVEL", "B_RATES", "B_VEL", "C_ACT0", "C_DOF",
           "C_DRAG_COEF", "C_DT", "C_EDGE_EPS", "C_GE", "C_GE_INV_MAX", "C_GE_RADIUS", "C_H",
           "C_NSUB", "C_PAYLOAD", "C_PBODY", "C_PD", "C_PQ", "C_PWM_PERIOD", "C_QP",
           "N_CFG", "N_OUTCOME_CFG", "N_PARAMS", "O_AIRBORNE_REF", "O_FLOOR_Z", "O_HALF_X",
           "O_HALF_Y", "O_HEIGHT", "O_HOVER", "O_TILT", "O_WALL_MARGIN", "O_W_ATTITUDE",
           "O_W_CRASH", "O_W_EFFORT", "O_W_POSITION", "PAYLOAD_NONE", "PAYLOAD_ROD",
           "PAYLOAD_TENDON", "P_ALPHA", "P_ATTACH", "P_CDA", "P_EXT_FORCE", "P_EXT_TORQUE", "P_K2",
           "P_P_CDA", "P_P_LEN", "P_QMAX", "P_ROTOR_Z", "P_SPIN", "P_TMAX", "RC_BAD_HEIGHT",
           "RC_BAD_WIND", "RC_OK", "REASON_FLOOR", "REASON_NAN", "REASON_NONE", "REASON_TILT",
           "REASON_WALL", "flight_observation", "flight_outcome", "motor_command_ok",
           "mujoco_state", "mujoco_tick_begin"]

# ---- per-vehicle parameter columns of par (N, N_PARAMS)
P_CDA = 0  # vehicle drag area Cd*A, m^2
P_K2 = 1  # rotational drag coefficient K2, N m s^2
P_TMAX = 2  # max thrust per rotor, N
P_QMAX = 3  # max reaction torque per rotor, N m
P_ROTOR_Z = 4  # rotor-hub z in body FRD, m
P_ALPHA = 5  # motor lag factor per substep, -expm1(-physics_dt / tau)
P_SPIN = 6  # motor spin signs (4 columns)
P_EXT_FORCE = 10  # external force, world NED, N (3)
P_EXT_TORQUE = 13  # external torque, body FRD, N m (3)
P_P_CDA = 16  # payload ball drag area, m^2
P_ATTACH = 17  # payload attach point, body FRD, m (3)
P_P_LEN = 20  # string / rod length, m
N_PARAMS = 21

# ---- configuration entries of cfg (N_CFG,)
C_DT = 0  # control tick, s
C_H = 1  # physics_dt, s
C_NSUB = 2  # substeps per tick
C_PWM_PERIOD = 3  # PWM latch period, s (0: no latch)
C_EDGE_EPS = 4  # latch edge tolerance, s
C_GE = 5  # 1.0: ground effect on
C_GE_RADIUS = 6  # rotor radius of the ground-effect law, m
C_GE_INV_MAX = 7  # 1 / max ground-effect factor
C_DRAG_COEF = 8  # -1/2 rho, kg/m^3
C_PAYLOAD = 9  # PAYLOAD_* below
C_QP = 10  # vehicle free joint's first qpos address
C_DOF = 11  # vehicle free joint's first dof address
C_PQ = 12  # payload joint's first qpos address
C_PD = 13  # payload joint's first dof address
C_PBODY = 14  # payload body id
C_ACT0 = 15  # first rotor actuator (four consecutive)
N_CFG = 16

PAYLOAD_NONE = 0
PAYLOAD_TENDON = 1
PAYLOAD_ROD = 2

# ---- rows of blk (6, N, 3)
B_POS = 0
B_VEL = 1
B_EULER = 2
B_RATES = 3
B_PPOS = 4
B_PVEL = 5

# ---- return codes of mujoco_tick_begin
RC_OK = 0
RC_BAD_WIND = 1  # a non-finite wind entry: nothing written
RC_BAD_HEIGHT = 2  # a non-finite rotor height (ground effect): loads written, motors untouched


@njit
def mujoco_tick_begin(cmd: np.ndarray, wind: np.ndarray, blk: np.ndarray, par: np.ndarray,
                      cfg: np.ndarray, ep_tick: np.ndarray, u: np.ndarray, prev: np.ndarray,
                      qfrc: np.ndarray, xfrc: np.ndarray, ctrl: np.ndarray,
                      sub: np.ndarray) -> int:
    """Loads and motor factors of one tick (module docstring); returns an ``RC_*`` code."""
    n = cmd.shape[0]
    for i in range(n):
        for j in range(3):
            if not math.isfinite(wind[i, j]):
                return RC_BAD_WIND
    coef = cfg[C_DRAG_COEF]
    payload = int(cfg[C_PAYLOAD])
    dof = int(cfg[C_DOF])
    pbody = int(cfg[C_PBODY])
    ge_on = cfg[C_GE] != 0.0
    bad_height = False
    for i in range(n):
        w0, w1, w2 = wind[i, 0], wind[i, 1], wind[i, 2]
        # drag on airspeed, world NED: -1/2 rho CdA |v_air| v_air (drag_force), + external
        a0 = blk[B_VEL, i, 0] - w0
        a1 = blk[B_VEL, i, 1] - w1
        a2 = blk[B_VEL, i, 2] - w2
        k = (coef * par[i, P_CDA]) * math.sqrt((a0 * a0 + a1 * a1) + a2 * a2)
        f0 = k * a0 + par[i, P_EXT_FORCE]
        f1 = k * a1 + par[i, P_EXT_FORCE + 1]
        f2 = k * a2 + par[i, P_EXT_FORCE + 2]
        # rotational drag, body FRD: -K2 w|w| (rotational_drag), + external
        mk2 = -par[i, P_K2]
        r0, r1, r2 = blk[B_RATES, i, 0], blk[B_RATES, i, 1], blk[B_RATES, i, 2]
        t0 = mk2 * r0 * abs(r0) + par[i, P_EXT_TORQUE]
        t1 = mk2 * r1 * abs(r1) + par[i, P_EXT_TORQUE + 1]
        t2 = mk2 * r2 * abs(r2) + par[i, P_EXT_TORQUE + 2]
        # to MuJoCo (world z-up force, body FLU torque): flip y and z
        qfrc[i, dof] = f0
        qfrc[i, dof + 1] = -f1
        qfrc[i, dof + 2] = -f2
        qfrc[i, dof + 3] = t0
        qfrc[i, dof + 4] = -t1
        qfrc[i, dof + 5] = -t2
        if payload != PAYLOAD_NONE:
            b0 = blk[B_PVEL, i, 0] - w0
            b1 = blk[B_PVEL, i, 1] - w1
            b2 = blk[B_PVEL, i, 2] - w2
            kb = (coef * par[i, P_P_CDA]) * math.sqrt((b0 * b0 + b1 * b1) + b2 * b2)
            xfrc[i, pbody, 0] = kb * b0
            xfrc[i, pbody, 1] = -(kb * b1)
            xfrc[i, pbody, 2] = -(kb * b2)
        if ge_on:
            h = -(blk[B_POS, i, 2] + (math.cos(blk[B_EULER, i, 0])
                                      * math.cos(blk[B_EULER, i, 1])) * par[i, P_ROTOR_Z])
            if not math.isfinite(h):
                bad_height = True
    if bad_height:
        return RC_BAD_HEIGHT

    dt = cfg[C_DT]
    hs = cfg[C_H]
    nsub = int(cfg[C_NSUB])
    period = cfg[C_PWM_PERIOD]
    eps = cfg[C_EDGE_EPS]
    act0 = int(cfg[C_ACT0])
    wz = dof + 5
    for i in range(n):
        scale = par[i, P_TMAX]
        tz_base = 0.0
        yaw_excess = 0.0
        if ge_on:
            h = -(blk[B_POS, i, 2] + (math.cos(blk[B_EULER, i, 0])
                                      * math.cos(blk[B_EULER, i, 1])) * par[i, P_ROTOR_Z])
            hm = h if h >= 1e-6 else 1e-6
            ratio = cfg[C_GE_RADIUS] / (4.0 * hm)
            d = 1.0 - ratio * ratio
            inv_max = cfg[C_GE_INV_MAX]
            ge = 1.0 / (d if d >= inv_max else inv_max)
            scale = scale * ge
            tz_base = -(-par[i, P_K2] * blk[B_RATES, i, 2] * abs(blk[B_RATES, i, 2])
                        + par[i, P_EXT_TORQUE + 2])
            yaw_excess = (ge - 1.0) * par[i, P_QMAX]
        alpha = par[i, P_ALPHA]
        t_tick = float(ep_tick[i]) * dt
        for k in range(nsub):
            if period == 0.0:
                new = True
            else:
                t_sub = t_tick + float(k) * hs
                new = math.floor((t_sub + eps) / period) * period >= t_tick - eps
            ysum = 0.0
            for j in range(4):
                target = cmd[i, j] if new else prev[i, j]
                uj = u[i, j] + (target - u[i, j]) * alpha
                u[i, j] = uj
                if k == 0:
                    ctrl[i, act0 + j] = uj * scale
                else:
                    sub[k, i, j] = uj * scale
                if j == 0:
                    ysum = uj * par[i, P_SPIN]
                else:
                    ysum = ysum + uj * par[i, P_SPIN + j]
            if ge_on:
                yaw = tz_base + yaw_excess * ysum
                if k == 0:
                    qfrc[i, wz] = yaw
                else:
                    sub[k, i, 4] = yaw
        for j in range(4):
            prev[i, j] = cmd[i, j]
        ep_tick[i] += 1
    return RC_OK


@njit
def _rotmat(qw: float, qx: float, qy: float, qz: float, r: np.ndarray) -> None:
    """Rotation body FRD -> world NED (3, 3) into ``r`` from a MuJoCo quaternion (FLU -> z-up):
    frames._rotmat_from_quat (normalised), then F R F with F = diag(1, -1, -1)."""
    nrm = math.sqrt(((qw * qw + qx * qx) + qy * qy) + qz * qz)
    w = qw / nrm
    x = qx / nrm
    y = qy / nrm
    z = qz / nrm
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = -(2 * (x * y - w * z))
    r[0, 2] = -(2 * (x * z + w * y))
    r[1, 0] = -(2 * (x * y + w * z))
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = -(2 * (x * z - w * y))
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)


@njit
def _matvec(r: np.ndarray, v0: float, v1: float, v2: float, out: np.ndarray) -> None:
    """out = r @ v, each row summed left to right (as the reference's (r * v).sum(axis=2))."""
    for a in range(3):
        out[a] = (r[a, 0] * v0 + r[a, 1] * v1) + r[a, 2] * v2


@njit
def mujoco_state(qpos: np.ndarray, qvel: np.ndarray, u: np.ndarray, par: np.ndarray,
                 cfg: np.ndarray, blk: np.ndarray, mot: np.ndarray) -> None:
    """The State's arrays into ``blk`` and ``mot`` (module docstring) from qpos / qvel."""
    n = qpos.shape[0]
    qp = int(cfg[C_QP])
    dof = int(cfg[C_DOF])
    payload = int(cfg[C_PAYLOAD])
    pq = int(cfg[C_PQ])
    pd = int(cfg[C_PD])
    rot = np.empty((3, 3))
    rj = np.empty((3, 3))
    tmp = np.empty(3)
    rel = np.empty(3)
    for i in range(n):
        px, py, pz = qpos[i, qp], -qpos[i, qp + 1], -qpos[i, qp + 2]
        vx, vy, vz = qvel[i, dof], -qvel[i, dof + 1], -qvel[i, dof + 2]
        wx, wy, wz = qvel[i, dof + 3], -qvel[i, dof + 4], -qvel[i, dof + 5]
        blk[B_POS, i, 0] = px
        blk[B_POS, i, 1] = py
        blk[B_POS, i, 2] = pz
        blk[B_VEL, i, 0] = vx
        blk[B_VEL, i, 1] = vy
        blk[B_VEL, i, 2] = vz
        blk[B_RATES, i, 0] = wx
        blk[B_RATES, i, 1] = wy
        blk[B_RATES, i, 2] = wz
        _rotmat(qpos[i, qp + 3], qpos[i, qp + 4], qpos[i, qp + 5], qpos[i, qp + 6], rot)
        # euler_from_rotmat: pitch clipped to [-pi/2, pi/2] through the clip of -R31
        s = -rot[2, 0]
        if s < -1.0:
            s = -1.0
        elif s > 1.0:
            s = 1.0
        blk[B_EULER, i, 0] = math.atan2(rot[2, 1], rot[2, 2])
        blk[B_EULER, i, 1] = math.asin(s)
        blk[B_EULER, i, 2] = math.atan2(rot[1, 0], rot[0, 0])
        for j in range(4):
            mot[i, j] = u[i, j]
        if payload == PAYLOAD_TENDON:
            blk[B_PPOS, i, 0] = qpos[i, pq]
            blk[B_PPOS, i, 1] = -qpos[i, pq + 1]
            blk[B_PPOS, i, 2] = -qpos[i, pq + 2]
            blk[B_PVEL, i, 0] = qvel[i, pd]
            blk[B_PVEL, i, 1] = -qvel[i, pd + 1]
            blk[B_PVEL, i, 2] = -qvel[i, pd + 2]
        elif payload == PAYLOAD_ROD:
            # ball = p + R (a + R_j (0, 0, L)); v = v_cm + R (w x rel + R_j (w_j x (0, 0, L)))
            length = par[i, P_P_LEN]
            _rotmat(qpos[i, pq], qpos[i, pq + 1], qpos[i, pq + 2], qpos[i, pq + 3], rj)
            _matvec(rj, 0.0, 0.0, length, tmp)
            rel[0] = par[i, P_ATTACH] + tmp[0]
            rel[1] = par[i, P_ATTACH + 1] + tmp[1]
            rel[2] = par[i, P_ATTACH + 2] + tmp[2]
            _matvec(rot, rel[0], rel[1], rel[2], tmp)
            blk[B_PPOS, i, 0] = px + tmp[0]
            blk[B_PPOS, i, 1] = py + tmp[1]
            blk[B_PPOS, i, 2] = pz + tmp[2]
            jx, jy, jz = qvel[i, pd], -qvel[i, pd + 1], -qvel[i, pd + 2]
            # w_j x (0, 0, L) (the reference's _cross with the zero components kept)
            c0 = jy * length - jz * 0.0
            c1 = jz * 0.0 - jx * length
            c2 = jx * 0.0 - jy * 0.0
            _matvec(rj, c0, c1, c2, tmp)
            e0 = (wy * rel[2] - wz * rel[1]) + tmp[0]
            e1 = (wz * rel[0] - wx * rel[2]) + tmp[1]
            e2 = (wx * rel[1] - wy * rel[0]) + tmp[2]
            _matvec(rot, e0, e1, e2, tmp)
            blk[B_PVEL, i, 0] = vx + tmp[0]
            blk[B_PVEL, i, 1] = vy + tmp[1]
            blk[B_PVEL, i, 2] = vz + tmp[2]


# ====================================================================== env bookkeeping
# The per-tick crash test, reward terms and observation of the flight envs
# (quadsmc_gym/envs/flight.py: crash_reasons, reward_terms and the observation clip are the numpy
# reference). Backend-independent; they live here beside the plant's kernels because the envs'
# tick is the MuJoCo plant's caller.

# ---- entries of the outcome configuration (N_OUTCOME_CFG,)
O_W_POSITION = 0  # reward weight per m of position error
O_W_ATTITUDE = 1  # per rad of attitude error
O_W_EFFORT = 2  # per unit of sum (v - hover)^2
O_W_CRASH = 3  # one-off crash penalty
O_HOVER = 4  # hover throttle
O_FLOOR_Z = 5  # NED z above which a flying vehicle is back on the floor, m
O_TILT = 6  # tilt limit, rad
O_WALL_MARGIN = 7  # wall / ceiling margin, m
O_HALF_X = 8  # chamber half length (north), m
O_HALF_Y = 9  # chamber half width (east), m
O_HEIGHT = 10  # chamber height, m
O_AIRBORNE_REF = 11  # reference altitude above which the vehicle should fly, m
N_OUTCOME_CFG = 12

# ---- termination reason codes (row 0 of the outcome); the names are envs.flight.REASONS
REASON_NONE = 0
REASON_FLOOR = 1
REASON_WALL = 2
REASON_TILT = 3
REASON_NAN = 4

_TWO_PI = 2.0 * math.pi
_DBL_MAX = 1.7976931348623157e308  # np.nan_to_num's replacement of +inf


@njit
def flight_outcome(pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                   motors: np.ndarray, ref: np.ndarray, cmd: np.ndarray, cfg: np.ndarray,
                   out: np.ndarray) -> None:
    """Crash test and reward terms of N vehicles into ``out`` (5, N): reason code (``REASON_*``,
    as float), then the position, attitude, effort and crash terms.

    Args: the truth (pos, vel, euler, rates (N, 3), motors (N, 4)), the reference rows ``ref``
    (N, 12: pos, vel, acc, yaw, yaw_rate, yaw_acc), the commanded motors ``cmd`` (N, 4) and the
    configuration ``cfg`` (``O_*``).
    """
    n = pos.shape[0]
    for i in range(n):
        finite = True
        for j in range(3):
            if not (math.isfinite(pos[i, j]) and math.isfinite(vel[i, j])
                    and math.isfinite(euler[i, j]) and math.isfinite(rates[i, j])):
                finite = False
        for j in range(4):
            if not math.isfinite(motors[i, j]):
                finite = False
        if finite:
            x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
            e0, e1, e2 = euler[i, 0], euler[i, 1], euler[i, 2]
        else:
            x = y = z = e0 = e1 = e2 = 0.0
        # crash_reasons: floor, then wall, then tilt, then nan override
        code = REASON_NONE
        if z > cfg[O_FLOOR_Z] and -ref[i, 2] > cfg[O_AIRBORNE_REF]:
            code = REASON_FLOOR
        hx, hy = cfg[O_HALF_X], cfg[O_HALF_Y]
        d = hx - x
        d = min(d, hx + x)
        d = min(d, hy - y)
        d = min(d, hy + y)
        d = min(d, cfg[O_HEIGHT] + z)
        if d < cfg[O_WALL_MARGIN]:
            code = REASON_WALL
        if abs(e0) > cfg[O_TILT] or abs(e1) > cfg[O_TILT]:
            code = REASON_TILT
        if not finite:
            code = REASON_NAN
        # reward_terms: a non-finite truth counts as on the reference, level
        if finite:
            dx, dy, dz = x - ref[i, 0], y - ref[i, 1], z - ref[i, 2]
        else:
            dx = ref[i, 0] - ref[i, 0]
            dy = ref[i, 1] - ref[i, 1]
            dz = ref[i, 2] - ref[i, 2]
        e_pos = math.sqrt((dx * dx + dy * dy) + dz * dz)
        wy = ((e2 - ref[i, 9]) + math.pi) % _TWO_PI - math.pi
        e_att = math.sqrt((e0 * e0 + e1 * e1) + wy * wy)
        effort = 0.0
        for j in range(4):
            u = cmd[i, j]
            if u != u:
                u = 0.0
            elif u > _DBL_MAX:
                u = _DBL_MAX
            elif u < -_DBL_MAX:
                u = -_DBL_MAX
            du = u - cfg[O_HOVER]
            effort = du * du if j == 0 else effort + du * du
        out[0, i] = float(code)
        out[1, i] = -cfg[O_W_POSITION] * e_pos
        out[2, i] = -cfg[O_W_ATTITUDE] * e_att
        out[3, i] = -cfg[O_W_EFFORT] * effort
        out[4, i] = -cfg[O_W_CRASH] * (1.0 if code != REASON_NONE else 0.0)


@njit
def flight_observation(pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                       motors: np.ndarray, ref: np.ndarray, high: np.ndarray,
                       state_out: np.ndarray, ref_out: np.ndarray,
                       motors_out: np.ndarray) -> None:
    """The observation arrays of N vehicles: the estimate (pos, vel, euler, rates (N, 3) ->
    ``state_out`` (N, 12)) and its motors (N, 4) clipped to the bounds with NaN -> 0, the
    reference rows (N, 12) clipped. ``high`` (2, 12): the state and reference bounds."""
    n = pos.shape[0]
    for i in range(n):
        for j in range(12):
            g = j // 3
            c = j - 3 * g
            if g == 0:
                v = pos[i, c]
            elif g == 1:
                v = vel[i, c]
            elif g == 2:
                v = euler[i, c]
            else:
                v = rates[i, c]
            hi = high[0, j]
            if v != v:
                v = 0.0
            elif v < -hi:
                v = -hi
            elif v > hi:
                v = hi
            state_out[i, j] = v
            r = ref[i, j]
            hr = high[1, j]
            if r < -hr:
                r = -hr
            elif r > hr:
                r = hr
            ref_out[i, j] = r
        for j in range(4):
            m = motors[i, j]
            if m != m:
                m = 0.0
            elif m < 0.0:
                m = 0.0
            elif m > 1.0:
                m = 1.0
            motors_out[i, j] = m


# ---- the single env's tick record: outcome, observation and info arrays in one fresh row
# (N, TICK_COLS) per vehicle, so that one kernel call and one allocation serve them all
TK_OUTCOME = 0  # 0..4: reason code and the four reward terms (flight_outcome's rows)
TK_STATE = 5  # 5..16: the observation's state (flight_observation)
TK_REF = 17  # 17..28: the observation's reference
TK_MOTORS = 29  # 29..32: the observation's motors
TK_TRUTH = 33  # 33..44: the truth's pos, vel, euler, rates (copies)
TK_ROWS = 45  # 45..56: the reference rows (copies)
TK_CMD = 57  # 57..60: the commanded motors (copies)
TK_APPLIED = 61  # 61..64: the truth's (applied) motor factors (copies)
TK_WIND = 65  # 65..67: the wind at the CM over the tick (copies)
TK_PAYLOAD = 68  # 68..73: the truth's payload position and velocity (copies of blocks 4, 5)
TICK_COLS = 74


@njit
def flight_tick_record(truth: np.ndarray, truth_motors: np.ndarray, est: np.ndarray,
                       est_motors: np.ndarray, ref: np.ndarray, cmd: np.ndarray,
                       wind: np.ndarray, cfg: np.ndarray, high: np.ndarray,
                       out: np.ndarray) -> None:
    """One tick's bookkeeping of N flights into ``out`` (N, ``TICK_COLS``), columns ``TK_*``:
    :func:`flight_outcome` of the truth, :func:`flight_observation` of the estimate (the same
    functions: the same numbers) and copies of the info's arrays.

    Args: ``truth`` (6, N, 3) the truth's pos, vel, euler, rates, payload pos, payload vel
    blocks and ``truth_motors`` (N, 4); ``est`` (4, N, 3) the estimate's pos, vel, euler, rates
    and ``est_motors`` (N, 4); the reference rows ``ref`` (N, 12), the commanded motors ``cmd``
    (N, 4), the ``wind`` (N, 3), ``cfg`` (``O_*``) and ``high`` (2, 12) the observation bounds.
    """
    n = ref.shape[0]
    o5 = np.empty((5, n))
    flight_outcome(truth[0], truth[1], truth[2], truth[3], truth_motors, ref, cmd, cfg, o5)
    st = np.empty((n, 12))
    rf = np.empty((n, 12))
    mo = np.empty((n, 4))
    flight_observation(est[0], est[1], est[2], est[3], est_motors, ref, high, st, rf, mo)
    for i in range(n):
        for j in range(5):
            out[i, TK_OUTCOME + j] = o5[j, i]
        for j in range(12):
            out[i, TK_STATE + j] = st[i, j]
            out[i, TK_REF + j] = rf[i, j]
            out[i, TK_ROWS + j] = ref[i, j]
        for j in range(4):
            out[i, TK_MOTORS + j] = mo[i, j]
            out[i, TK_CMD + j] = cmd[i, j]
            out[i, TK_APPLIED + j] = truth_motors[i, j]
        for g in range(4):
            for j in range(3):
                out[i, TK_TRUTH + 3 * g + j] = truth[g, i, j]
        for j in range(3):
            out[i, TK_WIND + j] = wind[i, j]
            out[i, TK_PAYLOAD + j] = truth[4, i, j]
            out[i, TK_PAYLOAD + 3 + j] = truth[5, i, j]
