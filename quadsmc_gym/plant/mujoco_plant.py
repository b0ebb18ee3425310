"""The MuJoCo plant: N S500s in the closed chamber (assets/chamber.xml), one 250 Hz tick per step.

Physics per control tick (``dt = 1 / control_hz`` = 4 ms), ``n_substeps`` MuJoCo steps of
``physics_dt`` (default 2 ms, explicit Euler):

* **Rotors**: one ``motor`` actuator per rotor site, gear ``(0, 0, 1, 0, 0, -spin Qmax/Tmax)`` in
  the site (body FLU) frame, so ``ctrl = Tmax u`` gives thrust ``Tmax u`` along body up and the
  reaction torque ``Qmax u`` (FRD sign ``+spin``). ``u`` comes from the shared compiled motor
  model of :mod:`quadsmc_gym.plant.motors` *every substep* (PWM latch -> lag -> ctrl ->
  ``mj_step``), the same code as the analytic plant's.
* **Drag** on airspeed ``v - wind`` (:func:`~quadsmc_gym.world.aero.drag_force`, the vehicle's
  ``drag_area``), rotational drag ``-K2 w|w|`` (:func:`~quadsmc_gym.world.aero.rotational_drag`)
  and the external force/torque hooks, evaluated once per tick at the tick's start and held over
  its substeps. They are written to ``qfrc_applied`` of the vehicle's free joint: its first three
  components are a world-frame force at the body origin (= the CM) and its last three a torque in
  the body's own FLU frame (the free joint's angular velocity is body-frame), which is exactly
  ``xfrc_applied`` with the torque rotated to the world, without the rotation. The wind comes
  from the :class:`~quadsmc_gym.world.wind.WindField` at the CM once per tick
  (:attr:`MujocoPlant.last_wind`). The payload ball feels its own drag (``Payload.drag_area``) on
  its airspeed, with the wind taken at the vehicle's CM, through its body's ``xfrc_applied``.
* **Ground effect** (``ground_effect=True``): thrust times
  :func:`~quadsmc_gym.world.aero.ground_effect_factor` of the rotor-hub height
  ``-(z + R_33 rotor_z)``, one factor per vehicle per tick (as the analytic plant); the yaw
  reaction torque is not scaled (the actuator scales it with ctrl; ``qfrc_applied`` takes the
  excess back each substep).
* **Payload** (:mod:`quadsmc_gym.plant.mujoco_scene`): ``string="tendon"`` (default) a free ball
  on a spatial tendon limited to ``[0, length]`` -- pulls only when taut, can rest on the floor
  and go slack; ``string="rod"`` a ball joint with a massless rigid link.
* **Contacts**: floor, walls and ceiling collide with the landing gear, frame and ball.

Per-tick path, written once and compiled: :func:`mujoco_tick_begin` (the loads, the motor model
of every substep) and :func:`mujoco_state` (the State's arrays, with the frame conversion of
:mod:`quadsmc_gym.frames`); per substep only the ``ctrl`` copy and ``mj_step`` remain in Python.
Per-vehicle parameters travel as :data:`MUJOCO_PARAMS` records. ``NUMBA_DISABLE_JIT=1`` runs the
same functions as plain Python for debugging.

An unstable simulation (MuJoCo's warning and automatic reset, e.g. after a huge velocity) is
detected from MuJoCo's warning counters: that vehicle's State is NaN (never a landed pose at the
origin) until its next :meth:`MujocoPlant.reset`. A plant is stepped by one thread at a time
(a second one gets a RuntimeError), and its ``model`` cannot be replaced (build a new plant, or
use :meth:`MujocoPlant.set_vehicles`).

N = 1 steps one ``MjData`` with ``mj_step``; N > 1 steps a ``mujoco.batch.Batch`` whose qpos,
qvel, ctrl, qfrc_applied and xfrc_applied are bound as live ``(N, ...)`` views. Only qpos and
qvel are read back (derived fields of a Batch lag one substep). Vehicle i of a Batch flies
bit-identically to the same vehicle alone.

Clocks and partial resets: :attr:`t` is the plant time since the last full reset,
:attr:`episode_t` (N,) each vehicle's time since its own reset. ``reset(..., ids=rows)``
restarts only those rows (``Batch.reset(ids)``, their motor model and PWM latch, ball, wind rows
and random streams, and their per-vehicle model fields when :meth:`set_vehicles` changed them);
the others are untouched. The wind field's time argument and the PWM latch phase run on each
vehicle's episode clock, so a vehicle reset mid-batch flies as a vehicle alone from that reset.

All frame conversions go through :mod:`quadsmc_gym.frames`: MuJoCo's world is z-up (x north,
y west) with FLU bodies.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from functools import partial
from typing import Any

import mujoco
import numpy as np

from quadsmc_gym import mjcf_names as names
from quadsmc_gym._threads import SingleThreaded
from quadsmc_gym.contracts import State, state_from_arrays
from quadsmc_gym.frames import mj_quat_from_euler, ned_to_mj, rotmat_from_euler
from quadsmc_gym.jit import Kernel, inline, njit
from quadsmc_gym.plant.base import (
    KernelTicks,
    PlantKernels,
    check_motor_command,
    check_reset_arrays,
    check_state_array,
)
from quadsmc_gym.plant.motors import (
    MotorModel,
    motor_command_ok,
    motor_end_tick,
    motor_substep,
    pwm_latch_new,
)
from quadsmc_gym.plant.mujoco_scene import STRING_MODELS, build_model, scene_info
from quadsmc_gym.validation import bool_flag
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.aero import (
    AIR_DENSITY,
    GROUND_EFFECT_MAX,
    ROTOR_RADIUS,
    drag_scale,
    ground_effect_factor,
    ground_effect_gain,
)
from quadsmc_gym.world.chamber import CHAMBER
from quadsmc_gym.world.lab import RealVehicle, World, get_world
from quadsmc_gym.world.payload import Payload, payload_from_name
from quadsmc_gym.world.rotors import (
    LOAD_WIDTH,
    check_reals,
    fan_records,
    rotor_thrust,
    rotor_tick,
)
from quadsmc_gym.world.wind import NoWind, WindField, check_ids, reset_field

__all__ = ["CHAMBER_HALF_X", "CHAMBER_HALF_Y", "CHAMBER_HEIGHT", "MUJOCO_CONFIG", "MUJOCO_PARAMS",
           "MujocoPlant", "mujoco_state", "mujoco_tick_begin"]

CHAMBER_HALF_X = CHAMBER.length_x / 2.0
"""Half the chamber's inside length along north, m (from ``world.chamber.CHAMBER``)."""
CHAMBER_HALF_Y = CHAMBER.width_y / 2.0
"""Half the chamber's inside width along east, m."""
CHAMBER_HEIGHT = CHAMBER.height
"""Chamber floor to ceiling, m."""

_BALL_SHIFT_MARGIN = 0.002  # m: gap between a resting ball and the foot it lies beside
# Vehicle parameters the model's geometry (not per-vehicle arrays) fixes: equal for all vehicles.
_SHARED_FIELDS = ("cm_height_landed", "control_hz", "pwm_rate_hz")


_F64 = np.dtype(np.float64)
_NO_ROWS = np.empty((0, 3))  # the payload outputs without a payload (never read)

_F8 = np.float64
MUJOCO_PARAMS = np.dtype([
    ("cda", _F8),                # vehicle drag area Cd*A, m^2
    ("k2", _F8),                 # rotational drag coefficient K2, N m s^2
    ("tmax", _F8),               # max thrust per rotor, N
    ("qmax", _F8),               # max reaction torque per rotor, N m
    ("rotor_z", _F8),            # rotor-hub z in body FRD, m
    ("spin", _F8, (4,)),         # motor spin signs (+1: FRD +z reaction torque)
    ("ext_force", _F8, (3,)),    # external force, world NED, N
    ("ext_torque", _F8, (3,)),   # external torque, body FRD, N m
    ("p_cda", _F8),              # payload ball drag area, m^2
    ("attach", _F8, (3,)),       # payload attach point, body FRD, m
    ("p_len", _F8),              # string / rod length, m
], align=True)
"""One vehicle's parameters (and external-wrench hook) as the compiled tick reads them."""

MUJOCO_CONFIG = np.dtype([
    ("dt", _F8),                 # control tick, s
    ("h", _F8),                  # physics_dt, s
    ("nsub", np.int64),          # substeps per tick
    ("pwm_period", _F8),         # PWM latch period, s (0: no latch)
    ("ground_effect", np.bool_),
    ("payload", np.int64),       # PAYLOAD_NONE / _TENDON / _ROD
    ("qp", np.int64),            # vehicle free joint's first qpos address
    ("dof", np.int64),           # vehicle free joint's first dof address
    ("pq", np.int64),            # payload joint's first qpos address
    ("pd", np.int64),            # payload joint's first dof address
    ("pbody", np.int64),         # payload body id
    ("act0", np.int64),          # first of the four consecutive rotor actuators
    ("lab", np.bool_),           # per-rotor loads of world.rotors (else Tmax u and drag on cda)
], align=True)
"""The plant's configuration and model addresses, one record (a (1,) array)."""

PAYLOAD_NONE = 0
PAYLOAD_TENDON = 1
PAYLOAD_ROD = 2
RC_OK = 0
RC_BAD_WIND = 1  # a non-finite wind entry: nothing written
RC_BAD_HEIGHT = 2  # a non-finite rotor height (ground effect): loads written, motors untouched
_HALF_RHO = 0.5 * AIR_DENSITY  # kg/m^3
_GE_INV_MAX = 1.0 / GROUND_EFFECT_MAX
# MuJoCo's warnings that come with its automatic reset of an unstable simulation
_UNSTABLE = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
             int(mujoco.mjtWarning.mjWARN_BADQACC))
_W0, _W1, _W2 = _UNSTABLE


@inline
def _free_joint_loads(qfrc: np.ndarray, i: int, dof: int, r: np.ndarray, rates: np.ndarray,
                      f0: float, f1: float, f2: float, t0: float, t1: float, t2: float) -> None:
    """Vehicle i's free-joint loads: the force (f0, f1, f2) (world NED, N) and torque (t0, t1,
    t2) (body FRD, N m) plus ``-K2 w|w|`` and the external wrench, written to MuJoCo's world
    z-up force and body FLU torque (y and z flipped)."""
    mk2 = -r.k2
    r0, r1, r2 = rates[i, 0], rates[i, 1], rates[i, 2]
    qfrc[i, dof] = f0 + r.ext_force[0]
    qfrc[i, dof + 1] = -(f1 + r.ext_force[1])
    qfrc[i, dof + 2] = -(f2 + r.ext_force[2])
    qfrc[i, dof + 3] = (t0 + mk2 * r0 * abs(r0)) + r.ext_torque[0]
    qfrc[i, dof + 4] = -((t1 + mk2 * r1 * abs(r1)) + r.ext_torque[1])
    qfrc[i, dof + 5] = -((t2 + mk2 * r2 * abs(r2)) + r.ext_torque[2])


@inline
def _ideal_loads(i: int, w0: float, w1: float, w2: float, vel: np.ndarray, rates: np.ndarray,
                 r: np.ndarray, dof: int, qfrc: np.ndarray) -> None:
    """Vehicle i's free-joint loads in the ideal world: drag on the airspeed ``v - wind``
    (``-1/2 rho CdA |v_air| v_air``, world) and :func:`_free_joint_loads`' terms."""
    a0 = vel[i, 0] - w0  # airspeed, NED
    a1 = vel[i, 1] - w1
    a2 = vel[i, 2] - w2
    k = drag_scale(a0, a1, a2, _HALF_RHO * r.cda)
    _free_joint_loads(qfrc, i, dof, r, rates, k * a0, k * a1, k * a2, 0.0, 0.0, 0.0)


@inline
def _lab_loads(i: int, wind: np.ndarray, vel: np.ndarray, rates: np.ndarray, pos: np.ndarray,
               qpos: np.ndarray, par: np.ndarray, c: Any, ep_tick: np.ndarray, mot: np.ndarray,
               qfrc: np.ndarray, rp: np.ndarray, fans: np.ndarray, ratio: np.ndarray,
               rot: np.ndarray, hub: np.ndarray, lo: np.ndarray) -> bool:
    """Vehicle i's loads in the lab world at the tick's start (:func:`~quadsmc_gym.world.
    rotors.rotor_loads`): the free joint's force (airframe drag, H-forces, external) and torque
    (the rotor loads' moments, ``-K2 w|w|``, external), and each rotor's thrust ratio
    ``T_j / T_static(u_j)`` into ``ratio[i]``. Returns True when the rotor-hub height is not
    finite (ground effect on); nothing is written then."""
    r = par[i]
    w0, w1, w2 = wind[i, 0], wind[i, 1], wind[i, 2]
    _rotmat(qpos[i], c.qp + 3, rot)  # the tick start's attitude (the State read qpos)
    ge = 1.0
    if c.ground_effect:
        h = -(pos[i, 2] + rot[2, 2] * r.rotor_z)
        if not math.isfinite(h):
            return True
        ge = ground_effect_gain(h, ROTOR_RADIUS, _GE_INV_MAX)
    rotor_tick(rp, fans, i, float(ep_tick[i]) * c.dt, pos[i], rot, vel[i, 0], vel[i, 1],
               vel[i, 2], rates[i, 0], rates[i, 1], rates[i, 2], w0, w1, w2, mot[i].u, ge, hub,
               lo, ratio)
    hx, hy = lo[4], lo[5]  # the H-forces, body x and y: to the world by R's columns 0, 1
    _free_joint_loads(qfrc, i, c.dof, r, rates, (lo[10] + rot[0, 0] * hx) + rot[0, 1] * hy,
                      (lo[11] + rot[1, 0] * hx) + rot[1, 1] * hy,
                      (lo[12] + rot[2, 0] * hx) + rot[2, 1] * hy, lo[7], lo[8], lo[9])
    return False


@njit
def mujoco_tick_begin(cmd: np.ndarray, wind: np.ndarray, vel: np.ndarray, euler: np.ndarray,
                      rates: np.ndarray, pos: np.ndarray, pvel: np.ndarray, par: np.ndarray,
                      cfg: np.ndarray, ep_tick: np.ndarray, mot: np.ndarray, lost: np.ndarray,
                      qfrc: np.ndarray, xfrc: np.ndarray, ctrl: np.ndarray,
                      sub_ctrl: np.ndarray, sub_yaw: np.ndarray, rp: np.ndarray,
                      fans: np.ndarray, ratio: np.ndarray, qpos: np.ndarray) -> int:
    """The loads held over one tick and the motor factors of every substep; returns ``RC_*``.

    Args:
        cmd: (N, 4) motor commands; wind: (N, 3) wind at the CMs, NED m/s.
        vel, euler, rates, pos, pvel: (N, 3) the tick start's State (NED m/s, rad, FRD rad/s,
            NED m, payload ball NED m/s; ``pvel`` unread without payload).
        par, cfg: (N,) :data:`MUJOCO_PARAMS` and (1,) :data:`MUJOCO_CONFIG`.
        ep_tick: (N,) int64 episode ticks (incremented); mot: (N,) motor records (updated);
        lost: (N,) bool, vehicles whose simulation MuJoCo reset (no loads, no ground effect).
        qfrc, xfrc, ctrl: the live MuJoCo arrays (N, nv), (N, nbody, 6), (N, nu), written:
            drag on the airspeed ``v - wind`` (``-1/2 rho CdA |v_air| v_air``, world) and
            ``-K2 w|w|`` (body) plus the external wrench on the free joint (z-up / FLU), the
            ball's drag on its body, and substep 0's ``ctrl = Tmax ge u``.
        sub_ctrl, sub_yaw: (nsub, N, 4) and (nsub, N): the later substeps' ctrl and (with
            ground effect) the free joint's FLU z torque, copied in by the plant before each
            further ``mj_step`` (the motor factors do not depend on the physics).
        rp, fans, ratio, qpos: the lab world (``cfg.lab``): (N,) rotor records, (K,) fan
            records, an (N, 4) scratch and the live qpos (the attitude's rotation matrix comes
            from its quaternion, without trigonometry). Its rotor loads
            (:func:`~quadsmc_gym.world.rotors.rotor_tick`) are evaluated at the tick's start
            with the motor factors then applied: each rotor's thrust over its static thrust
            (inflow and ground effect) is held over the tick, so substep k's ``ctrl_j =
            T_static(u_jk) ratio_j``; the H-forces, moments and airframe drag go to the free
            joint (in place of the ideal drag on ``cda``); the reaction torque follows ctrl
            through the actuator's gear.
    """
    n = cmd.shape[0]
    for i in range(n):
        for j in range(3):
            if not math.isfinite(wind[i, j]):
                return RC_BAD_WIND
    c = cfg[0]
    dof = c.dof
    ge_on = c.ground_effect
    lab = c.lab
    bad_height = False
    rot = np.empty((3, 3))
    hub = np.empty((4, 3))
    lo = np.empty(LOAD_WIDTH)
    for i in range(n):
        if lost[i]:
            continue
        r = par[i]
        w0, w1, w2 = wind[i, 0], wind[i, 1], wind[i, 2]
        if lab:
            if _lab_loads(i, wind, vel, rates, pos, qpos, par, c, ep_tick, mot, qfrc, rp,
                          fans, ratio, rot, hub, lo):
                bad_height = True
        else:
            _ideal_loads(i, w0, w1, w2, vel, rates, r, dof, qfrc)
        if c.payload != PAYLOAD_NONE:
            b0 = pvel[i, 0] - w0
            b1 = pvel[i, 1] - w1
            b2 = pvel[i, 2] - w2
            kb = drag_scale(b0, b1, b2, _HALF_RHO * r.p_cda)
            xfrc[i, c.pbody, 0] = kb * b0
            xfrc[i, c.pbody, 1] = -(kb * b1)
            xfrc[i, c.pbody, 2] = -(kb * b2)
        if ge_on and not lab:
            h = -(pos[i, 2] + (math.cos(euler[i, 0]) * math.cos(euler[i, 1])) * r.rotor_z)
            if not math.isfinite(h):
                bad_height = True
    if bad_height:
        return RC_BAD_HEIGHT
    dt = c.dt
    hs = c.h
    period = c.pwm_period
    act0 = c.act0
    wz = dof + 5
    for i in range(n):
        if lab and not lost[i]:
            t_tick = float(ep_tick[i]) * dt
            for k in range(c.nsub):
                t_sub = t_tick + float(k) * hs
                motor_substep(mot, i, cmd, pwm_latch_new(t_tick, t_sub, period))
                u = mot[i].u
                for j in range(4):
                    tj = rotor_thrust(rp, i, j, u[j], t_sub) * ratio[i, j]
                    if k == 0:
                        ctrl[i, act0 + j] = tj
                    else:
                        sub_ctrl[k, i, j] = tj
                if ge_on and k > 0:  # the plant copies sub_yaw in: keep the tick's torque
                    sub_yaw[k, i] = qfrc[i, wz]
            motor_end_tick(mot, i, cmd)
            ep_tick[i] += 1
            continue
        r = par[i]
        scale = r.tmax
        tz_base = 0.0
        yaw_excess = 0.0
        use_ge = ge_on and not lost[i]
        if use_ge:
            # rotor-hub height -(z + R33 rotor_z); the actuator turns -spin Qmax ge u about FLU
            # z, the free joint's torque takes the excess (ge - 1) back: yaw is not scaled
            h = -(pos[i, 2] + (math.cos(euler[i, 0]) * math.cos(euler[i, 1])) * r.rotor_z)
            ge = ground_effect_gain(h, ROTOR_RADIUS, _GE_INV_MAX)
            scale = scale * ge
            tz_base = -(-r.k2 * rates[i, 2] * abs(rates[i, 2]) + r.ext_torque[2])
            yaw_excess = (ge - 1.0) * r.qmax
        t_tick = float(ep_tick[i]) * dt
        for k in range(c.nsub):
            motor_substep(mot, i, cmd, pwm_latch_new(t_tick, t_tick + float(k) * hs, period))
            u = mot[i].u
            ysum = 0.0
            for j in range(4):
                uj = u[j]
                if k == 0:
                    ctrl[i, act0 + j] = uj * scale
                else:
                    sub_ctrl[k, i, j] = uj * scale
                if j == 0:
                    ysum = uj * r.spin[0]
                else:
                    ysum = ysum + uj * r.spin[j]
            if use_ge:
                yaw = tz_base + yaw_excess * ysum
                if k == 0:
                    qfrc[i, wz] = yaw
                else:
                    sub_yaw[k, i] = yaw
            elif ge_on:  # a lost vehicle: no ground-effect correction
                if k == 0:
                    qfrc[i, wz] = 0.0
                else:
                    sub_yaw[k, i] = 0.0
        motor_end_tick(mot, i, cmd)
        ep_tick[i] += 1
    return RC_OK


@inline
def _rotmat(q: np.ndarray, a: int, r: np.ndarray) -> None:
    """Rotation body FRD -> world NED (3, 3) into ``r`` from the MuJoCo quaternion q[a:a+4]
    (FLU -> z-up; normalised here): frames.rotmat_from_mj_quat, i.e. F R_q F, F = diag(1,-1,-1).
    """
    qw, qx, qy, qz = q[a], q[a + 1], q[a + 2], q[a + 3]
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


@inline
def _matvec(r: np.ndarray, v0: float, v1: float, v2: float, out: np.ndarray) -> None:
    """out = r @ v (3,), each row summed left to right."""
    for a in range(3):
        out[a] = (r[a, 0] * v0 + r[a, 1] * v1) + r[a, 2] * v2


@njit
def mujoco_state(qpos: np.ndarray, qvel: np.ndarray, par: np.ndarray, cfg: np.ndarray,
                 mot: np.ndarray, warn: np.ndarray, nbad: np.ndarray, lost: np.ndarray,
                 pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                 ppos: np.ndarray, pvel: np.ndarray, motors: np.ndarray) -> None:
    """The State's arrays from qpos / qvel (N, nq) / (N, nv) (MuJoCo z-up / FLU -> NED / FRD).

    ``warn`` (N, mjNWARNING) are MuJoCo's live warning counters: a change of the unstable-
    simulation counters since ``nbad`` (N,) means MuJoCo reset that vehicle's simulation; the
    vehicle is then ``lost`` (N,) and its State is NaN until its next plant reset. Outputs:
    pos, vel, euler (ZYX, rad), rates (FRD), ppos, pvel (the payload ball; untouched without
    one), each (N, 3), and motors (N, 4), the applied motor factors.
    """
    c = cfg[0]
    qp, dof, pq, pd = c.qp, c.dof, c.pq, c.pd
    payload = c.payload
    rot = np.empty((3, 3))
    rj = np.empty((3, 3))
    tmp = np.empty(3)
    rel = np.empty(3)
    for i in range(qpos.shape[0]):
        cnt = (warn[i, _W0] + warn[i, _W1]) + warn[i, _W2]
        if cnt != nbad[i]:
            nbad[i] = cnt
            lost[i] = True
        for j in range(4):
            motors[i, j] = mot[i].u[j]
        if lost[i]:
            for a in range(3):
                pos[i, a] = vel[i, a] = euler[i, a] = rates[i, a] = math.nan
                if payload != PAYLOAD_NONE:
                    ppos[i, a] = pvel[i, a] = math.nan
            continue
        px, py, pz = qpos[i, qp], -qpos[i, qp + 1], -qpos[i, qp + 2]
        vx, vy, vz = qvel[i, dof], -qvel[i, dof + 1], -qvel[i, dof + 2]
        wx, wy, wz = qvel[i, dof + 3], -qvel[i, dof + 4], -qvel[i, dof + 5]
        pos[i, 0], pos[i, 1], pos[i, 2] = px, py, pz
        vel[i, 0], vel[i, 1], vel[i, 2] = vx, vy, vz
        rates[i, 0], rates[i, 1], rates[i, 2] = wx, wy, wz
        _rotmat(qpos[i], qp + 3, rot)
        s = -rot[2, 0]  # frames.euler_from_rotmat: pitch through the clip of -R31
        if s < -1.0:
            s = -1.0
        elif s > 1.0:
            s = 1.0
        euler[i, 0] = math.atan2(rot[2, 1], rot[2, 2])
        euler[i, 1] = math.asin(s)
        euler[i, 2] = math.atan2(rot[1, 0], rot[0, 0])
        if payload == PAYLOAD_TENDON:  # a free ball
            ppos[i, 0], ppos[i, 1], ppos[i, 2] = qpos[i, pq], -qpos[i, pq + 1], -qpos[i, pq + 2]
            pvel[i, 0], pvel[i, 1], pvel[i, 2] = qvel[i, pd], -qvel[i, pd + 1], -qvel[i, pd + 2]
        elif payload == PAYLOAD_ROD:
            # ball = p + R (a + R_j (0, 0, L)); v = v_cm + R (w x rel + R_j (w_j x (0, 0, L)))
            length = par[i].p_len
            at = par[i].attach
            _rotmat(qpos[i], pq, rj)
            _matvec(rj, 0.0, 0.0, length, tmp)
            rel[0] = at[0] + tmp[0]
            rel[1] = at[1] + tmp[1]
            rel[2] = at[2] + tmp[2]
            _matvec(rot, rel[0], rel[1], rel[2], tmp)
            ppos[i, 0] = px + tmp[0]
            ppos[i, 1] = py + tmp[1]
            ppos[i, 2] = pz + tmp[2]
            jx, jy, jz = qvel[i, pd], -qvel[i, pd + 1], -qvel[i, pd + 2]
            c0 = jy * length - jz * 0.0  # w_j x (0, 0, L), the zero terms kept
            c1 = jz * 0.0 - jx * length
            c2 = jx * 0.0 - jy * 0.0
            _matvec(rj, c0, c1, c2, tmp)
            e0 = (wy * rel[2] - wz * rel[1]) + tmp[0]
            e1 = (wz * rel[0] - wx * rel[2]) + tmp[1]
            e2 = (wx * rel[1] - wy * rel[0]) + tmp[2]
            _matvec(rot, e0, e1, e2, tmp)
            pvel[i, 0] = vx + tmp[0]
            pvel[i, 1] = vy + tmp[1]
            pvel[i, 2] = vz + tmp[2]


def _check_n(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r} must be an integer >= 1")
    return int(n)


class MujocoPlant(KernelTicks):
    """N S500 quadcopters in MuJoCo, advanced one 250 Hz control tick per :meth:`step`.

    Args:
        n: number of vehicles (each its own simulation: they do not collide with each other).
        payload: None, ``"cm"``, ``"offset"`` or a :class:`~quadsmc_gym.world.payload.Payload`.
        vehicle: parameters of every vehicle (see :meth:`set_vehicles` for per-vehicle ones).
        wind: a :class:`~quadsmc_gym.world.wind.WindField` or None (still air).
        ground_effect: scale thrust by the ground-effect factor of the rotor-hub height.
        physics_dt: MuJoCo timestep, s; must divide the control tick ``1 / vehicle.control_hz``.
        pwm_rate_hz: ESC latch rate, Hz (default ``vehicle.pwm_rate_hz``; 0: no latch).
        string: ``"tendon"`` (slack-capable string, default) or ``"rod"`` (rigid link).
        nthread: worker threads of the Batch for n > 1 (0: all CPUs).
        world: ``"ideal"`` (thrust Tmax u at each rotor), ``"lab"`` or a
            :class:`~quadsmc_gym.world.lab.World` (per-rotor aerodynamics and the real
            vehicle's mismatches, :mod:`quadsmc_gym.world.rotors`).

    Attributes:
        n: vehicles; dt: control tick, s; physics_dt: MuJoCo timestep, s.
        n_substeps: physics steps per control tick; wind: the wind field or None.
        payload: the Payload or None; string: ``"tendon"`` or ``"rod"``.
        motors: the MotorModel; model: the MjModel (per-vehicle values of a Batch are in
            :meth:`get_model`).
    """

    def __init__(self, n: int = 1, payload: str | Payload | None = None,
                 vehicle: VehicleParams = S500, wind: WindField | None = None,
                 ground_effect: bool = False, physics_dt: float = 0.002,
                 pwm_rate_hz: float | None = None, *, string: str = "tendon",
                 nthread: int = 0, world: str | World = "ideal") -> None:
        self.n = _check_n(n)
        self.world = get_world(world)
        if not isinstance(vehicle, VehicleParams):
            raise ValueError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
        if wind is not None and not isinstance(wind, WindField):
            raise ValueError(f"wind must be a WindField or None, got {type(wind).__name__}")
        if string not in STRING_MODELS:
            raise ValueError(f"unknown string model {string!r}; allowed: "
                             f"{', '.join(STRING_MODELS)}")
        self.dt = 1.0 / vehicle.control_hz
        if not (isinstance(physics_dt, (int, float)) and math.isfinite(physics_dt)
                and 0.0 < physics_dt <= self.dt):
            raise ValueError(f"physics_dt = {physics_dt!r} must be in (0, {self.dt}] s")
        n_sub = round(self.dt / physics_dt)
        if abs(n_sub * physics_dt - self.dt) > 1e-9 * self.dt:
            raise ValueError(f"physics_dt = {physics_dt!r} s must divide the control tick "
                             f"{self.dt} s (e.g. 0.004, 0.002, 0.001)")
        if pwm_rate_hz is not None and not (math.isfinite(pwm_rate_hz) and pwm_rate_hz >= 0):
            raise ValueError(f"pwm_rate_hz = {pwm_rate_hz!r} must be finite and >= 0 (0: no "
                             "latch) or None (the vehicle's)")
        if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 0:
            raise ValueError(f"nthread = {nthread!r} must be an integer >= 0 (0: all CPUs)")
        self.physics_dt = float(physics_dt)
        self.n_substeps = int(n_sub)
        self.vehicle = vehicle
        self.wind = wind
        self.ground_effect = bool_flag("ground_effect", ground_effect)
        self.pwm_rate_hz = vehicle.pwm_rate_hz if pwm_rate_hz is None else float(pwm_rate_hz)
        self.string = string
        self.nthread = int(nthread)
        self._payload_arg = payload
        self.payload: Payload | None = payload_from_name(payload, vehicle)  # validates now
        self._vehicles: list[VehicleParams] = [vehicle] * self.n
        self._reals: list[RealVehicle | None] = [None] * self.n  # None: the world's
        self._pending: list[VehicleParams] | None = None
        self._pending_reals: list[RealVehicle | None] = self._reals
        self._ext_force = np.zeros((self.n, 3))
        self._ext_torque = np.zeros((self.n, 3))
        self._busy = SingleThreaded("MujocoPlant")
        self._build(vehicle)
        self._apply_vehicles(rebuild=False)
        self.reset()

    # ------------------------------------------------------------------ model and bindings
    def _build(self, base: VehicleParams) -> None:
        """Compile the scene for ``base`` and bind the (N, ...) views of the state."""
        self._base = base
        model = build_model(base, self._payload_arg, self.string)
        model.opt.timestep = self.physics_dt
        self._model = model
        self._info = scene_info(model, None if self.payload is None else self.string)
        n = self.n
        if n == 1:
            self._batch = None
            self._data = mujoco.MjData(model)
            d = self._data
            self._qpos = d.qpos.reshape(1, -1)
            self._qvel = d.qvel.reshape(1, -1)
            self._ctrl = d.ctrl.reshape(1, -1)
            self._qfrc = d.qfrc_applied.reshape(1, -1)
            self._xfrc = d.xfrc_applied.reshape(1, model.nbody, 6)
            self._warn = d.warning.number.reshape(1, -1)  # MuJoCo's live warning counters
            for view, field in ((self._qpos, d.qpos), (self._qvel, d.qvel),
                                (self._ctrl, d.ctrl), (self._qfrc, d.qfrc_applied),
                                (self._xfrc, d.xfrc_applied),
                                (self._warn, d.warning.number)):
                if not np.shares_memory(view, field):  # must write through to MjData
                    raise RuntimeError("MjData field reshape made a copy")
        else:
            try:
                from mujoco.batch import Batch
            except ImportError as err:  # older mujoco: no batched stepping
                raise RuntimeError(
                    f"MujocoPlant(n={n}) needs mujoco.batch (mujoco {mujoco.__version__} has "
                    "none; install mujoco >= 4.0, or use n=1 / AnalyticPlant)") from err
            self._data = None
            self._batch = Batch(model, n, self.nthread)
            b = self._batch
            self._qpos = b.bind("qpos")
            self._qvel = b.bind("qvel")
            self._ctrl = b.bind("ctrl")
            self._qfrc = b.bind("qfrc_applied")
            self._xfrc = b.bind("xfrc_applied")
            self._warn = b.warning[:, :, 1]  # (N, mjNWARNING) live counters
        i = self._info
        self._sl_p = slice(i.vehicle_qpos, i.vehicle_qpos + 3)
        self._sl_q = slice(i.vehicle_qpos + 3, i.vehicle_qpos + 7)
        self._sl_v = slice(i.vehicle_dof, i.vehicle_dof + 3)
        self._sl_w = slice(i.vehicle_dof + 3, i.vehicle_dof + 6)
        self._wz = i.vehicle_dof + 5  # body FLU z torque dof
        self._act = list(i.actuators)
        if self._act != list(range(i.actuators[0], i.actuators[0] + 4)):
            raise ValueError("rotor actuators must be consecutive in the model")
        self._sl_u = slice(i.actuators[0], i.actuators[0] + 4)
        cfg = np.zeros(1, dtype=MUJOCO_CONFIG)
        cfg["dt"] = self.dt
        cfg["h"] = self.physics_dt
        cfg["nsub"] = self.n_substeps
        cfg["pwm_period"] = 1.0 / self.pwm_rate_hz if self.pwm_rate_hz else 0.0
        cfg["ground_effect"] = self.ground_effect
        if self.payload is None:
            cfg["payload"] = PAYLOAD_NONE
        else:
            cfg["payload"] = PAYLOAD_TENDON if self.string == "tendon" else PAYLOAD_ROD
            cfg["pq"] = i.payload_qpos
            cfg["pd"] = i.payload_dof
            cfg["pbody"] = i.payload_body
        cfg["qp"] = i.vehicle_qpos
        cfg["dof"] = i.vehicle_dof
        cfg["act0"] = i.actuators[0]
        cfg["lab"] = self.world.rotors is not None
        self._cfg = cfg
        self._fans = fan_records(self.wind)
        self._lab_ratio = np.ones((self.n, 4))
        self._par = np.zeros(self.n, dtype=MUJOCO_PARAMS)
        self._lost = np.zeros(self.n, dtype=np.bool_)  # MuJoCo reset the vehicle's simulation
        self._nbad = np.zeros(self.n, dtype=np.int64)  # its unstable-warning count seen last
        # substeps after the first: ctrl (and the FLU z torque) computed by mujoco_tick_begin,
        # copied in before their mj_step
        self._sub_ctrl = np.zeros((self.n_substeps, self.n, 4))
        self._sub_yaw = np.zeros((self.n_substeps, self.n))
        ctrl_u = self._ctrl[:, self._sl_u]
        qz = self._qfrc[:, self._wz]
        self._sub_copies = [(ctrl_u, self._sub_ctrl[k], qz if self.ground_effect else None,
                             self._sub_yaw[k]) for k in range(1, self.n_substeps)]
        self._step_fn = (partial(mujoco.mj_step, model, self._data)
                         if self._batch is None else self._batch.step)

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MjModel (vehicle 0's; per-vehicle values of a Batch: :meth:`get_model`).
        Read-only: the plant's data, bindings and parameters are built from it."""
        return self._model

    @model.setter
    def model(self, value: Any) -> None:
        raise AttributeError("MujocoPlant.model cannot be replaced (the plant's MjData or Batch, "
                             "bindings and parameters are built from it); allowed: build a new "
                             "MujocoPlant, or call set_vehicles(...) and reset() for per-vehicle "
                             "parameters")

    def _refresh_params(self) -> None:
        """The per-vehicle parameter records from the parameter arrays (at every reset and
        wrench change)."""
        par = self._par
        par["cda"] = self._cda
        par["k2"] = self._k2
        par["tmax"] = self._tmax
        par["qmax"] = self._qmax
        par["rotor_z"] = self._rotor_z
        par["spin"] = self._spin
        par["ext_force"] = self._ext_force
        par["ext_torque"] = self._ext_torque
        if self.payload is not None:
            par["p_cda"] = self._p_cda
            par["attach"] = self._attach
            par["p_len"] = self._p_len

    def set_vehicles(self, vehicles: Sequence[VehicleParams],
                     real: Sequence[RealVehicle | None] | None = None) -> None:
        """Per-vehicle parameters (domain randomisation): a list of N VehicleParams, and
        optionally N :class:`~quadsmc_gym.world.lab.RealVehicle` flown in place of the world's
        (``real``; None, or a None entry: ``world.vehicle``; read only in a world with rotors,
        :func:`~quadsmc_gym.world.rotors.rotor_params`: its CM offset moves the thrusts' points
        of action, not the MuJoCo body).

        Takes effect at the next :meth:`reset`. Mass, inertia, g, Tmax, Qmax, K2, motor_tau,
        drag_area, l and rotor_z may differ between vehicles (the rotor sites and the payload
        anchor move; the drawn arms and the landing gear keep the first vehicle's geometry);
        ``cm_height_landed``, ``control_hz`` and ``pwm_rate_hz`` must be equal for all.
        """
        rs = check_reals(real, self.n)
        vs = list(vehicles)
        if len(vs) != self.n:
            raise ValueError(f"set_vehicles needs {self.n} VehicleParams, got {len(vs)}")
        for i, v in enumerate(vs):
            if not isinstance(v, VehicleParams):
                raise ValueError(f"vehicles[{i}] must be a VehicleParams, got {type(v).__name__}")
            for f in _SHARED_FIELDS:
                if getattr(v, f) != getattr(vs[0], f):
                    raise ValueError(f"vehicles[{i}].{f} = {getattr(v, f)!r} differs from "
                                     f"vehicles[0].{f} = {getattr(vs[0], f)!r}; it must be "
                                     "equal for every vehicle of one plant")
        if vs[0].control_hz != self._base.control_hz:
            raise ValueError(f"control_hz = {vs[0].control_hz} differs from the plant's "
                             f"{self._base.control_hz} Hz")
        self._pending = vs
        self._pending_reals = rs

    @property
    def vehicles(self) -> list[VehicleParams]:
        """The per-vehicle parameters in force (list of N)."""
        return list(self._vehicles)

    def _apply_vehicles(self, rebuild: bool) -> None:
        """Write the per-vehicle parameters into the model (or the Batch) and numpy arrays.

        ``rebuild`` recompiles the scene for vehicle 0 first (a fresh model: no stale
        per-vehicle values); the other vehicles' differences are then expanded in the Batch.
        """
        vs = self._vehicles
        if rebuild:
            self._build(vs[0])
        self._vehicle_arrays()
        self.motors = MotorModel(self.n, self._tau, self.pwm_rate_hz, self.physics_dt)
        if self.n == 1 or all(v == vs[0] for v in vs):
            return  # the model compiled for vehicle 0 is every vehicle's
        self._write_model_rows(None)

    def _vehicle_arrays(self) -> None:
        """The (N,) / (N, k) numpy parameter arrays from the per-vehicle parameters."""
        vs = self._vehicles

        def col(name: str) -> np.ndarray:
            return np.array([getattr(v, name) for v in vs], dtype=float)

        self._m = col("m")
        self._tmax = col("Tmax")
        self._qmax = col("Qmax")
        self._k2 = col("K2")
        self._cda = col("drag_area")
        self._g = col("g")
        self._rotor_z = col("rotor_z")
        self._h_landed = col("cm_height_landed")
        self._tau = col("motor_tau")
        self._spin = np.array([v.motor_spin for v in vs])  # (N, 4)
        self._store_rotor_records(vs)
        pls = [payload_from_name(self._payload_arg, v) for v in vs]
        if self.payload is not None:
            self._attach = np.array([p.attach for p in pls])  # (N, 3) body FRD, m
            self._p_cda = np.array([p.drag_area for p in pls])
            self._p_len = np.array([p.length for p in pls])
            self._p_radius = np.array([p.radius for p in pls])
            self._p_mass = np.array([p.mass for p in pls])

    def _write_model_rows(self, rows: np.ndarray | None) -> None:
        """Per-simulation model fields of the Batch for ``rows`` (None: all) from the numpy
        arrays; fields equal to the compiled model's stay shared on a full write."""
        vs = self._vehicles
        n = self.n
        m = self.model
        i = self._info
        rotor_sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s)
                       for s in names.ROTOR_SITES]
        # (MjModel field, index into its per-simulation row, (N, ...) values)
        fields: list[tuple[str, tuple, np.ndarray]] = [
            ("body_mass", (i.vehicle_body,), self._m),
            ("body_inertia", (i.vehicle_body,), np.array([v.inertia for v in vs])),
            ("opt.gravity", (), np.column_stack([np.zeros(n), np.zeros(n), -self._g])),
            ("actuator_gear", (self._sl_u, 5), -(self._spin * (self._qmax / self._tmax)[:, None])),
            ("site_pos", (rotor_sites,),
             ned_to_mj(np.array([v.motor_positions_frd for v in vs]))),
        ]
        if self.payload is not None:
            if self.string == "tendon":
                fields.append(("site_pos", (i.anchor_site,), ned_to_mj(self._attach)))
            else:
                fields.append(("body_pos", (i.payload_body,), ned_to_mj(self._attach)))
        b = self._batch
        assert b is not None
        for field, idx, arr in fields:
            if rows is None:
                if (arr == arr[0]).all():
                    continue  # equal to vehicle 0, i.e. to the model
                b.expand(field)[(slice(None), *idx)] = arr
            else:  # row by row: an index list in idx (the rotor sites) would pair with rows
                dst = b.expand(field)
                for k in rows.tolist():
                    dst[(k, *idx)] = arr[k]
        if rows is None:
            b.set_const()  # body_invweight0, tendon_invweight0, ... follow the new masses
        else:
            b.set_const(ids=rows)

    def _take_pending(self, rows: np.ndarray, full: bool) -> None:
        """Put the pending per-vehicle parameters of ``rows`` in force (all on a full reset);
        on a partial reset of a Batch only those rows' model fields are written."""
        pending, pending_r = self._pending, self._pending_reals
        assert pending is not None
        if full or self.n == 1:
            self._vehicles, self._reals = pending, pending_r
            self._pending = None
            self._apply_vehicles(rebuild=True)
            return
        new, new_r = list(self._vehicles), list(self._reals)
        for k in rows.tolist():
            new[k] = pending[k]
            new_r[k] = pending_r[k]
        if all(p == v for p, v in zip(pending, new, strict=True)) and pending_r == new_r:
            self._pending = None
        same = new == self._vehicles
        if same and new_r == self._reals:
            return
        self._vehicles, self._reals = new, new_r
        self._vehicle_arrays()  # the rotor records, in place
        if same:
            return
        self.motors.set_tau(self._tau)
        self._write_model_rows(rows)

    def set_external_wrench(self, force_ned: np.ndarray | None = None,
                            torque_frd: np.ndarray | None = None) -> None:
        """Extra force (N, 3) [N, world NED, at the CM] and torque (N, 3) [N m, body FRD], held
        until changed; None clears that part. A (3,) array applies to every vehicle."""
        self._ext_force = check_state_array("force_ned", force_ned, self.n, 3, np.zeros(3))
        self._ext_torque = check_state_array("torque_frd", torque_frd, self.n, 3, np.zeros(3))
        self._refresh_params()

    # ------------------------------------------------------------------ reset / state
    def reset(self, seed: int | Sequence[int] | None = None, pos: np.ndarray | None = None,
              euler: np.ndarray | None = None, motors: np.ndarray | None = None,
              ids: np.ndarray | Sequence[int] | None = None, *, vel: np.ndarray | None = None,
              rates: np.ndarray | None = None) -> State:
        """Restart every vehicle (``ids=None``) or only rows ``ids``; returns the State (all N).

        Args:
            seed: seeds the wind field (the plant itself draws nothing): an int, a Generator, or
                one seed per reset row (a sequence; row i's wind then depends on its seed only).
            pos: CM positions (M, 3) or (3,) of the M reset rows, world NED, m; default landed at
                the floor centre ``(0, 0, -cm_height_landed)``, where the landing gear stands
                still. Below the landed height or outside the chamber is an error.
            euler: ZYX Euler angles (M, 3) or (3,), rad; default level, yaw 0.
            motors: initial motor factors (M, 4) or (4,) in [0, 1] (the motor lag and the PWM
                latch start there); default 0.
            ids: rows to restart (indices or an (N,) bool mask); None: all. The other rows keep
                their state, motor model, latch, wind state and clock; vehicle parameters given
                by :meth:`set_vehicles` take effect for the reset rows only.
            vel: initial CM velocities (M, 3), world NED, m/s (default 0).
            rates: initial body rates (M, 3), FRD, rad/s (default 0).

        The payload ball starts at rest: hanging (string taut at its static stretch) below its
        anchor when there is room above the floor, else lying on the floor under the anchor
        (beside the foot for the offset payload; the rod variant lays its ball on the floor at
        the rod's length, pointing away from the vehicle).
        """
        with self._busy:
            return self._reset(seed, pos, euler, motors, ids, vel, rates)

    def _reset(self, seed: int | Sequence[int] | None, pos: np.ndarray | None,
               euler: np.ndarray | None, motors: np.ndarray | None,
               ids: np.ndarray | Sequence[int] | None, vel: np.ndarray | None,
               rates: np.ndarray | None) -> State:
        n = self.n
        full = ids is None
        rows = np.arange(n) if full else check_ids(ids, n)
        m = rows.size
        if self._pending is not None:
            self._take_pending(rows, full)
        p0, e0, v0, w0, u0 = check_reset_arrays(self._h_landed[rows], pos, euler, motors, vel,
                                                rates, check_pos=CHAMBER.require_inside)
        if m == 0:
            return self.state

        if self._batch is None:
            mujoco.mj_resetData(self.model, self._data)
        elif full:
            self._batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        else:
            self._batch.reset(ids=rows, stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos, qvel = self._qpos, self._qvel
        qpos[rows, self._sl_p] = ned_to_mj(p0)
        qpos[rows, self._sl_q] = mj_quat_from_euler(e0)
        qvel[rows, self._sl_v] = ned_to_mj(v0)
        qvel[rows, self._sl_w] = ned_to_mj(w0)
        if self.payload is not None:
            self._init_ball(p0, e0, rows)
        self._ctrl[rows] = 0.0
        self._qfrc[rows] = 0.0
        self._xfrc[rows] = 0.0
        self.motors.reset(u0, None if full else rows)
        if full:
            self._tick = 0
            self._ep_tick = np.zeros(n, dtype=np.int64)
            self._wind = np.zeros((n, 3))
        else:
            self._ep_tick[rows] = 0
        self._same_clock = bool((self._ep_tick == self._ep_tick[0]).all())
        if self.wind is not None:
            reset_field(self.wind, n, seed, None if full else rows)
        if self._batch is None:
            mujoco.mj_forward(self.model, self._data)
        self._refresh_params()
        w = self._warn
        self._nbad[rows] = (w[rows, _W0].astype(np.int64) + w[rows, _W1]) + w[rows, _W2]
        self._lost[rows] = False
        self._state = self._make_state()
        # last_wind is the wind at the start pose for the reset rows; the others keep the wind
        # of their last tick (stateful built-in fields give them the same value again at the
        # next step: same time, no new draw)
        keep = self._wind.copy()
        self._update_wind(self._state.pos)
        if not full:
            keep[rows] = self._wind[rows]
            self._wind = keep
        return self._state

    def _anchor_world(self, p0: np.ndarray, e0: np.ndarray,
                      rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Payload anchors (M, 3) world NED of ``rows`` and their rotations body FRD -> NED
        (M, 3, 3)."""
        r = rotmat_from_euler(e0)
        return p0 + (r * self._attach[rows][:, None, :]).sum(axis=2), r

    def _init_ball(self, p0: np.ndarray, e0: np.ndarray, rows: np.ndarray) -> None:
        """Place the payload balls of ``rows`` (p0, e0: (M, 3) of those rows) at rest, hanging
        if there is room, else on the floor."""
        anchor, r = self._anchor_world(p0, e0, rows)
        rest_z = -(self._p_radius[rows] - self._info.ball_penetration)  # NED z of a resting ball
        i = self._info
        if self.string == "tendon":
            stretch = self._string_stretch()[rows]
            hang = anchor.copy()
            hang[:, 2] += self._p_len[rows] + stretch
            floor = anchor.copy()
            floor[:, 2] = rest_z
            # lying under an anchor that sits on a foot: roll it beside the foot (cosmetic: the
            # ball does not collide with the vehicle)
            out = anchor[:, :2] - p0[:, :2]
            norm = np.linalg.norm(out, axis=1, keepdims=True)
            foot_r = float(self.model.geom_size[mujoco.mj_name2id(
                self.model, mujoco.mjtObj.mjOBJ_GEOM, names.FOOT_GEOMS[0]), 0])
            shift = self._p_radius[rows] + foot_r + _BALL_SHIFT_MARGIN
            floor[:, :2] += np.where(norm > 1e-6, out / np.maximum(norm, 1e-12), 0.0) * \
                shift[:, None]
            ball = np.where((hang[:, 2] <= rest_z)[:, None], hang, floor)
            self._qpos[rows, i.payload_qpos:i.payload_qpos + 3] = ned_to_mj(ball)
            self._qpos[rows, i.payload_qpos + 3:i.payload_qpos + 7] = [1.0, 0.0, 0.0, 0.0]
            self._qvel[rows, i.payload_dof:i.payload_dof + 6] = 0.0
        else:
            length = self._p_len[rows]
            drop = rest_z - anchor[:, 2]  # >= length: room to hang
            hangs = drop >= length
            horiz = np.sqrt(np.maximum(length**2 - np.minimum(drop, length) ** 2, 0.0))
            out = anchor[:, :2] - p0[:, :2]
            norm = np.linalg.norm(out, axis=1, keepdims=True)
            aft = -r[:, :2, 0]  # body -x in the world when the anchor is on the centre line
            aft = aft / np.maximum(np.linalg.norm(aft, axis=1, keepdims=True), 1e-12)
            direction = np.where(norm > 1e-6, out / np.maximum(norm, 1e-12), aft)
            d_world = np.zeros_like(anchor)
            d_world[:, :2] = direction * horiz[:, None]
            d_world[:, 2] = np.where(hangs, length, drop)
            d_world /= length[:, None]
            # joint rotation taking the rod's rest direction (FLU (0,0,-1)) onto d (body FLU)
            d_body = ned_to_mj((r * d_world[:, :, None]).sum(axis=1))  # R^T d, fixed order
            q = np.column_stack([1.0 - d_body[:, 2], d_body[:, 1], -d_body[:, 0],
                                 np.zeros(rows.size)])
            q /= np.linalg.norm(q, axis=1, keepdims=True)
            self._qpos[rows, i.payload_qpos:i.payload_qpos + 4] = q
            self._qvel[rows, i.payload_dof:i.payload_dof + 3] = 0.0

    def _string_stretch(self) -> np.ndarray:
        """Static stretch of the taut string under the hanging ball, m, (N,).

        For the constant-impedance limit: (1 - d) invweight0 m_ball g tc^2 zeta^2 (the soft
        constraint's steady state; mujoco_scene.contact_penetration has the same form).
        """
        m = self.model
        t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, names.PAYLOAD_TENDON)
        tc, zeta = m.tendon_solref_lim[t]
        d = m.tendon_solimp_lim[t, 0]
        inv_w = np.full(self.n, m.tendon_invweight0[t])
        if self._batch is not None:
            per_sim = self._batch.expanded("tendon_invweight0")
            if per_sim is not None:
                inv_w = np.asarray(per_sim)[:, t]
        return (1.0 - d) * inv_w * self._p_mass * self._g * tc * tc * zeta * zeta

    @property
    def t(self) -> float:
        """Simulation time since the last full reset, s."""
        return self._tick * self.dt

    @property
    def episode_t(self) -> np.ndarray:
        """Each vehicle's time since its own last reset, s, (N,)."""
        return self._ep_tick * self.dt

    def _clock(self) -> float | np.ndarray:
        """The vehicles' episode time for the wind and the PWM latch: a float while every
        vehicle's clock agrees (bit-identical to the (N,) array the built-in fields would get),
        else (N,)."""
        return float(self._ep_tick[0]) * self.dt if self._same_clock else self._ep_tick * self.dt

    @property
    def last_wind(self) -> np.ndarray:
        """Wind velocity at each CM used over the last tick, (N, 3), world NED, m/s."""
        return self._wind.copy()

    def _make_state(self) -> State:
        """The State from qpos/qvel (derived MuJoCo fields are not used: a Batch's lag)."""
        n = self.n
        pos, vel, euler, rates = (np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)),
                                  np.empty((n, 3)))
        mot = np.empty((n, 4))
        if self.payload is None:
            mujoco_state(self._qpos, self._qvel, self._par, self._cfg, self.motors.rec,
                         self._warn, self._nbad, self._lost, pos, vel, euler, rates, _NO_ROWS,
                         _NO_ROWS, mot)
            return state_from_arrays(self._tick * self.dt, pos, vel, euler, rates, mot)
        ppos, pvel = np.empty((n, 3)), np.empty((n, 3))
        mujoco_state(self._qpos, self._qvel, self._par, self._cfg, self.motors.rec, self._warn,
                     self._nbad, self._lost, pos, vel, euler, rates, ppos, pvel, mot)
        return state_from_arrays(self._tick * self.dt, pos, vel, euler, rates, mot, ppos, pvel)

    # ------------------------------------------------------------------ stepping
    def _update_wind(self, pos_ned: np.ndarray) -> None:
        if self.wind is None:
            return
        w = np.asarray(self.wind.velocity(self._clock(), pos_ned), dtype=float)
        if w.shape != (self.n, 3) or not np.isfinite(w).all():
            raise ValueError(f"wind field returned shape {w.shape} or non-finite values; need "
                             f"finite ({self.n}, 3) m/s")
        self._wind = w

    def step(self, motors: np.ndarray) -> State:
        """Advance one control tick with motor commands (N, 4) in [0, 1]; returns the State."""
        with self._busy:
            n = self.n
            cmd = motors
            if not (type(cmd) is np.ndarray and cmd.dtype is _F64 and cmd.shape == (n, 4)
                    and motor_command_ok(cmd)):
                cmd = check_motor_command(motors, n)  # raises, or clips into a new array
            st = self.state
            if self.wind is None:
                wind = self._wind
            else:
                wind = self.wind.velocity(float(self._ep_tick[0]) * self.dt if self._same_clock
                                          else self._ep_tick * self.dt, st.pos)  # _clock()
                if not (type(wind) is np.ndarray and wind.dtype is _F64):
                    wind = np.asarray(wind, dtype=float)
                if wind.shape != (n, 3):
                    raise ValueError(f"wind field returned shape {wind.shape} or non-finite "
                                     f"values; need finite ({n}, 3) m/s")
            pvel = st.vel if st.payload_vel is None else st.payload_vel
            rc = mujoco_tick_begin(cmd, wind, st.vel, st.euler, st.rates, st.pos, pvel,
                                   self._par, self._cfg, self._ep_tick, self.motors.rec,
                                   self._lost, self._qfrc, self._xfrc, self._ctrl,
                                   self._sub_ctrl, self._sub_yaw, self._rp, self._fans,
                                   self._lab_ratio, self._qpos)
            if rc != RC_OK:
                self._raise_tick_begin(rc, wind, st)
            self._wind = wind
            self._physics()
            self._tick += 1  # (mujoco_tick_begin counted the episode ticks)
            self._state = self._make_state()
            return self._state

    def kernels(self) -> PlantKernels | None:
        """The compiled tick in parts for the closed-loop driver (:class:`~quadsmc_gym.plant.
        base.PlantKernels`), bound to this plant's current arrays (call after :meth:`reset`);
        None where it does not apply (vehicles on different clocks, a wind field without a
        kernel)."""
        if not self._same_clock:
            return None
        wind = (NoWind() if self.wind is None else self.wind).kernel()
        if wind is None:
            return None
        rec = self.motors.rec
        begin = Kernel(mujoco_tick_begin, (self._par, self._cfg, self._ep_tick, rec, self._lost,
                                           self._qfrc, self._xfrc, self._ctrl, self._sub_ctrl,
                                           self._sub_yaw, self._rp, self._fans,
                                           self._lab_ratio, self._qpos))
        state = Kernel(mujoco_state, (self._qpos, self._qvel, self._par, self._cfg, rec,
                                      self._warn, self._nbad, self._lost))
        return PlantKernels("mujoco", begin, self._physics, state, wind, self._ep_tick, self.dt,
                            self.payload is not None, self._finish_kernel_ticks)

    def _physics(self) -> None:
        """The tick's ``mj_step`` substeps, the later substeps' inputs copied in between."""
        step = self._step_fn
        step()
        for ctrl_u, src_u, qz, src_z in self._sub_copies:
            ctrl_u[...] = src_u
            if qz is not None:
                qz[...] = src_z
            step()

    def _raise_tick_begin(self, rc: int, wind: np.ndarray, st: State) -> None:
        """Raise the error of ``mujoco_tick_begin``'s code ``rc`` (not RC_OK) for the tick that
        started at ``st`` with ``wind`` (the compiled paths share it)."""
        if rc == RC_BAD_WIND:
            raise ValueError(f"wind field returned shape {wind.shape} or non-finite values; "
                             f"need finite ({self.n}, 3) m/s")
        self._wind = wind
        e = st.euler
        ground_effect_factor(-(st.pos[:, 2] + np.cos(e[:, 0]) * np.cos(e[:, 1])
                               * self._rotor_z))  # raises for the non-finite height
        raise RuntimeError("ground-effect height check disagrees with the kernel")

    # ------------------------------------------------------------------ renderer / analysis
    def get_model(self, i: int = 0) -> mujoco.MjModel:
        """Vehicle ``i``'s MjModel (with its per-vehicle values); for n = 1 the live model."""
        self._check_index(i)
        if self._batch is None:
            return self.model
        return self._batch.get_model(i)

    def get_data(self, i: int = 0) -> mujoco.MjData:
        """An MjData of vehicle ``i`` with derived fields (xpos, contacts, ...) computed.

        For n = 1 this is the plant's own live MjData (mj_forward is run on it first; do not
        write its state unless you mean to); for n > 1 a fresh copy from the Batch.
        """
        self._check_index(i)
        if self._batch is None:
            mujoco.mj_forward(self.model, self._data)
            return self._data
        data = self._batch.get_data(i)
        mujoco.mj_forward(self._batch.get_model(i), data)
        return data

    def _check_index(self, i: int) -> None:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.n:
            raise ValueError(f"vehicle index {i!r} must be an integer in [0, {self.n})")

    def describe(self) -> dict[str, object]:
        """Configuration summary (for logs and benchmark JSON)."""
        return {
            "plant": "mujoco",
            "mujoco_version": mujoco.__version__,
            "n": self.n,
            "dt_s": self.dt,
            "physics_dt_s": self.physics_dt,
            "substeps": self.n_substeps,
            "integrator": mujoco.mjtIntegrator(self.model.opt.integrator).name,
            "stepper": "mj_step" if self._batch is None else "mujoco.batch.Batch",
            "payload": None if self.payload is None else dataclasses.asdict(self.payload),
            "string": self.string if self.payload is not None else None,
            "ground_effect": self.ground_effect,
            "wind": None if self.wind is None else type(self.wind).__name__,
            "pwm_rate_hz": self.pwm_rate_hz,
        }
