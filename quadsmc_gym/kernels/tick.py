"""One whole single-vehicle MuJoCo env tick in one compiled call: wind, loads and motors, every
``mj_step``, the State, the sensors and the env's bookkeeping.

:class:`~quadsmc_gym.envs.flight.S500FlightEnv` on MuJoCo with N = 1 spends most of a tick in
the Python between its kernels (a dozen kernel dispatches, four numpy ufunc calls, the loop
around ``mj_step``). :func:`mujoco_env_tick` runs the same kernels, in the same order, on the
same arrays, from inside one compiled function:

1. the wind field's phases (:func:`~quadsmc_gym.kernels.world.turb_prep`, numpy's ``exp`` /
   ``tanh`` / ``log`` loops through :mod:`~quadsmc_gym.kernels.native`, ``turb_mid``,
   ``turb_finish``), exactly as ``ChamberTurbulence._velocity_kernel`` sequences them;
2. :func:`~quadsmc_gym.kernels.mujoco.mujoco_tick_begin`, then ``mj_step`` per substep with
   the later substeps' ``ctrl`` (and yaw torque) copied in between, then
   :func:`~quadsmc_gym.kernels.mujoco.mujoco_state`: ``MujocoPlant._step_compiled``;
3. ``SensorModel._measure_kernel``: the radius uniforms, numpy's ``log``, ``sensor_measure``;
4. :func:`~quadsmc_gym.kernels.mujoco.flight_tick_record`: the env's ``_tick_record``.

So its numbers are the general path's bit for bit (``tests/test_fused_tick.py``). The arrays
arrive by address (slots of an :class:`~quadsmc_gym.kernels.native.AddressTable`, named in
:data:`SLOTS`); the fresh output arrays of the tick arrive as arguments. The Python side
(``quadsmc_gym/envs/fused.py``) builds the table at reset, checks per tick that no component was
replaced, and writes the few Python scalars back.

Return codes: ``T_OK``; ``T_BAD_COMMAND`` / ``T_WIND_INPUT`` before anything moved (the caller
takes the general path, which clips or raises); ``T_BEGIN_FAILED`` after the wind field
advanced (the caller raises the general path's error for ``rc_begin``).
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.kernels import mujoco as km
from quadsmc_gym.kernels import njit
from quadsmc_gym.kernels import streams as ks
from quadsmc_gym.kernels import world as kw
from quadsmc_gym.kernels.motors import motor_command_ok
from quadsmc_gym.kernels.native import (
    call_mj_step,
    call_unary,
    f64_1d,
    f64_2d,
    f64_3d,
    i64_1d,
    u64_1d,
)

__all__ = ["OPTS", "SLOTS", "T_BAD_COMMAND", "T_BEGIN_FAILED", "T_OK", "T_WIND_INPUT",
           "WIND_NONE", "WIND_TURBULENCE", "mujoco_env_tick"]

SLOTS = (
    # native entry points and scratch
    "fn_mj_step", "fn_exp", "fn_log", "fn_tanh", "mj_model", "mj_data", "scratch", "opts",
    # plant (MujocoPlant's kernel buffers and live MjData views, N = 1)
    "cfg", "par", "ep_tick", "u", "prev_cmd", "qpos", "qvel", "qfrc", "xfrc", "ctrl", "sub",
    # wind (ChamberTurbulence's kernel plan and state; the fan's parameters)
    "no_times", "turb_tp", "turb_fp", "turb_w", "turb_flags", "turb_t_last", "turb_e",
    "turb_th", "turb_a", "turb_lu", "turb_common", "room_keys", "room_ctr", "room_xi",
    "jet_keys", "jet_ctr", "jet_xi",
    # sensors (SensorModel's kernel state)
    "s_keys", "s_ctr", "s_rows", "s_log_u", "s_fs", "s_ring", "s_head", "s_cfg",
    "s_icfg",
    # env bookkeeping (FlightBook's arrays)
    "book_cfg", "book_high",
)
(FN_MJ_STEP, FN_EXP, FN_LOG, FN_TANH, MJ_MODEL, MJ_DATA, SCRATCH, OPTS_SLOT,
 CFG, PAR, EP_TICK, U, PREV_CMD, QPOS, QVEL, QFRC, XFRC, CTRL, SUB,
 NO_TIMES, TURB_TP, TURB_FP, TURB_W, TURB_FLAGS, TURB_T_LAST, TURB_E, TURB_TH, TURB_A, TURB_LU,
 TURB_COMMON, ROOM_KEYS, ROOM_CTR, ROOM_XI, JET_KEYS, JET_CTR, JET_XI,
 S_KEYS, S_CTR, S_ROWS, S_LOG_U, S_FS, S_RING, S_HEAD, S_CFG, S_ICFG,
 BOOK_CFG, BOOK_HIGH) = range(len(SLOTS))

# entries of the int64 "opts" slot
OPTS = ("wind", "add_fan", "has_tanh", "sensor_draws")
O_WIND, O_ADD_FAN, O_HAS_TANH, O_SENSOR_DRAWS = range(len(OPTS))
WIND_NONE = 0  # still air: ``wind`` is the plant's own (zero) wind array, left as it is
WIND_TURBULENCE = 1  # ChamberTurbulence (with its fan jet added where add_fan)

T_OK = 0
T_BAD_COMMAND = 1  # a command outside [0, 1] or non-finite: nothing moved
T_WIND_INPUT = 2  # the wind kernel refused its input: nothing moved
T_BEGIN_FAILED = 3  # mujoco_tick_begin returned rc_begin != RC_OK, the wind already advanced


@njit
def _wind(tab: np.ndarray, opts: np.ndarray, pos: np.ndarray, t: float, wind: np.ndarray,
          common: np.ndarray) -> int:
    """The turbulence field's ``_velocity_kernel(t, pos, add_fan)`` into ``wind`` (N, 3).
    ``common`` (2,): the field's shared last time and 1.0 where it is None; updated as the
    method updates ``_t_common`` (one float clock). Returns the prep code (0: done)."""
    scratch = i64_1d(tab, SCRATCH)
    flags = i64_1d(tab, TURB_FLAGS)
    tp = f64_1d(tab, TURB_TP)
    fp = f64_1d(tab, TURB_FP)
    w = f64_2d(tab, TURB_W)
    rk, rc = u64_1d(tab, ROOM_KEYS), u64_1d(tab, ROOM_CTR)
    jk, jc = u64_1d(tab, JET_KEYS), u64_1d(tab, JET_CTR)
    is_none = common[1] != 0.0
    kw.turb_prep(pos, f64_1d(tab, NO_TIMES), t, is_none, math.nan if is_none else common[0],
                 f64_1d(tab, TURB_T_LAST), tp, fp, rk, rc, jk, jc, w, flags)
    if flags[0] != 0:
        return flags[0]
    if flags[3] != 0:  # every row on the one clock t
        common[0] = t
        common[1] = 0.0
    else:
        common[1] = 1.0
    call_unary(tab[FN_EXP, 0], f64_2d(tab, TURB_E), scratch)
    if opts[O_HAS_TANH] != 0:
        call_unary(tab[FN_TANH, 0], f64_2d(tab, TURB_TH), scratch)
    kw.turb_mid(pos, tp, fp, w)
    advance = flags[2] > 0
    if advance:
        call_unary(tab[FN_EXP, 0], f64_2d(tab, TURB_A), scratch)
        call_unary(tab[FN_LOG, 0], f64_2d(tab, TURB_LU), scratch)
    kw.turb_finish(tp, w, f64_2d(tab, ROOM_XI), rk, rc, f64_2d(tab, JET_XI), jk, jc, advance,
                   opts[O_ADD_FAN] != 0, wind)
    return 0


@njit
def mujoco_env_tick(tab: np.ndarray, cmd: np.ndarray, blk: np.ndarray, rows: np.ndarray,
                    wind: np.ndarray, truth: np.ndarray, truth_mot: np.ndarray,
                    est: np.ndarray, est_mot: np.ndarray, record: np.ndarray,
                    fresh: np.ndarray) -> int:
    """One env tick of one vehicle (module docstring).

    Args:
        tab: the address table (len(SLOTS), 4) int64.
        cmd: (1, 4) motor command in [0, 1]; blk: (6, 1, 3) the tick start's State block.
        rows: (1, 12) the reference rows of the tick's end (the observation's).
        wind: (1, 3) NED m/s, a fresh output (the plant's own array in still air).
        truth, truth_mot, est, est_mot, record: fresh outputs, (6, 1, 3), (1, 4), (4, 1, 3),
            (1, 4), (1, TICK_COLS).
        fresh: the sensors' fresh flags (1,) bool (a bool array travels best as itself).
    Returns a ``T_*`` code (and the plant's ``rc_begin`` in ``record[0, 0]`` for
    ``T_BEGIN_FAILED``).
    """
    if cmd.shape[0] != 1 or not motor_command_ok(cmd):
        return T_BAD_COMMAND
    opts = i64_1d(tab, OPTS_SLOT)
    cfg = f64_1d(tab, CFG)
    par = f64_2d(tab, PAR)
    ep_tick = i64_1d(tab, EP_TICK)
    u = f64_2d(tab, U)
    # 1. wind at the tick start's CM, on the vehicle's episode clock
    if opts[O_WIND] == WIND_TURBULENCE:
        t = float(ep_tick[0]) * cfg[km.C_DT]
        code = _wind(tab, opts, blk[0], t, wind, f64_1d(tab, TURB_COMMON))
        if code != 0:
            return T_WIND_INPUT
    # 2. the plant's tick
    qfrc = f64_2d(tab, QFRC)
    ctrl = f64_2d(tab, CTRL)
    sub = f64_3d(tab, SUB)
    rc = km.mujoco_tick_begin(cmd, wind, blk, par, cfg, ep_tick, u, f64_2d(tab, PREV_CMD), qfrc,
                              f64_3d(tab, XFRC), ctrl, sub)
    if rc != km.RC_OK:
        record[0, 0] = rc
        return T_BEGIN_FAILED
    step, m, d = tab[FN_MJ_STEP, 0], tab[MJ_MODEL, 0], tab[MJ_DATA, 0]
    call_mj_step(step, m, d)
    act0 = int(cfg[km.C_ACT0])
    wz = int(cfg[km.C_DOF]) + 5
    ge = cfg[km.C_GE] != 0.0
    for k in range(1, int(cfg[km.C_NSUB])):
        for j in range(4):
            ctrl[0, act0 + j] = sub[k, 0, j]
        if ge:
            qfrc[0, wz] = sub[k, 0, 4]
        call_mj_step(step, m, d)
    km.mujoco_state(f64_2d(tab, QPOS), f64_2d(tab, QVEL), u, par, cfg, truth, truth_mot)
    # 3. the sensors on the new truth
    s_keys, s_ctr, s_rows = u64_1d(tab, S_KEYS), u64_1d(tab, S_CTR), i64_1d(tab, S_ROWS)
    lu = f64_2d(tab, S_LOG_U)
    if opts[O_SENSOR_DRAWS] != 0:
        ks.radius_uniforms(s_keys, s_ctr, s_rows, lu)
        call_unary(tab[FN_LOG, 0], lu, i64_1d(tab, SCRATCH))
    for j in range(4):
        est_mot[0, j] = truth_mot[0, j]
    kw.sensor_measure(truth[0], truth[1], truth[2], truth[3], s_rows, False, s_keys, s_ctr, lu,
                      f64_2d(tab, S_FS), f64_3d(tab, S_RING), i64_1d(tab, S_HEAD), fresh,
                      f64_1d(tab, S_CFG), i64_1d(tab, S_ICFG), est)
    # 4. the env's bookkeeping
    km.flight_tick_record(truth, truth_mot, est, est_mot, rows, cmd, wind, f64_1d(tab, BOOK_CFG),
                          f64_2d(tab, BOOK_HIGH), record)
    return T_OK
