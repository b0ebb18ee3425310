"""The fused tick of the single MuJoCo env: one compiled call per ``env.step``
(:func:`quadsmc_gym.kernels.tick.mujoco_env_tick`) instead of the plant's, wind field's, sensors'
and bookkeeping's own kernel calls and the Python between them.

:class:`FusedTick` is built by :meth:`S500FlightEnv.reset` where every component is the one the
kernel repeats: a one-vehicle :class:`~quadsmc_gym.plant.mujoco_plant.MujocoPlant` on its
compiled path, still air or :class:`~quadsmc_gym.world.turbulence.ChamberTurbulence` (with the
fan jet it surrounds, the wind scenarios' ``fan + turbulence``), the compiled
:class:`~quadsmc_gym.world.sensors.SensorModel`, and numpy's ``exp`` / ``log`` / ``tanh`` loops
and ``mj_step`` reachable (:mod:`quadsmc_gym.kernels.native`). Anything else (another wind
field, ``QUADSMC_KERNELS=numpy``, ``env.fuse_ticks = False``) keeps the general path, whose
numbers the fused tick reproduces bit for bit (``tests/test_fused_tick.py``).

Each tick first checks that no component or state array was replaced since reset (a user may
swap the wind field, call the plant directly, or a numpy fallback may have replaced an array);
if one was, the plan is dropped and the general path runs from then on until the next reset.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from quadsmc_gym.kernels import mujoco as km
from quadsmc_gym.kernels import tick as kt
from quadsmc_gym.kernels.native import AddressTable, mj_step_address, native_loops
from quadsmc_gym.plant.base import state_from_arrays
from quadsmc_gym.world.sensors import _new_state
from quadsmc_gym.world.wind import _NO_TIMES

if TYPE_CHECKING:
    from quadsmc_gym.envs.flight import S500FlightEnv

__all__ = ["FusedTick"]

_F64 = np.dtype(np.float64)


def _turbulence_of(wind: Any) -> tuple[Any, bool] | None:
    """(the ChamberTurbulence, add its fan) for the wind fields the kernel repeats, else None."""
    from quadsmc_gym.world.turbulence import ChamberTurbulence
    from quadsmc_gym.world.wind import SumField, _fusable

    if type(wind) is ChamberTurbulence:
        return wind, False
    if type(wind) is SumField:
        fs = wind.fields
        if len(fs) == 2 and getattr(fs[1], "jet", None) is fs[0] and _fusable(fs[0], fs[1]):
            return fs[1], True
    return None


class FusedTick:
    """The address table and the identity guards of one env's fused tick (module docstring)."""

    def __init__(self, env: S500FlightEnv, table: AddressTable, turb: Any) -> None:
        p = env.plant
        s = env.sensors
        self.env_plant, self.env_sensors, self.wind = p, s, p.wind
        self.data, self.par, self.u = p._data, p._par, p.motors.u
        self.fs, self.streams = s._fs, s._streams
        self.table = table
        self.tab = table.rows
        self.fresh = s._fresh
        self.turb = turb
        self.payload = p.payload is not None
        self.ticks = 0  # ticks this plan ran
        self.state: Any = None  # the plant's State the last fused tick made, and its block
        self.block: Any = None
        if turb is not None:
            self.kp, self.t_last = turb._kp, turb._t_last
            self.xi_r, self.xi_j = turb._room.xi, turb._jet.xi
            self.common = table.arrays[kt.TURB_COMMON]
            self.common_seen: Any = object()  # forces the first sync

    # ------------------------------------------------------------------ building
    @classmethod
    def build(cls, env: S500FlightEnv) -> FusedTick | None:
        """The fused tick of ``env`` just after its reset, or None where it does not apply."""
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant
        from quadsmc_gym.world.sensors import SensorModel

        p, s = env.plant, env.sensors
        if not (env._trust_obs and type(p) is MujocoPlant
                and p.n == 1 and p._kernels and p._batch is None and p._same_clock
                and type(s) is SensorModel and s._kern and s.n == 1
                and s._streams is not None):
            return None
        turb, add_fan = None, False
        if p.wind is not None:
            found = _turbulence_of(p.wind)
            if found is None:
                return None
            turb, add_fan = found
            if not (turb._kern and turb._room is not None and turb._jet is not None
                    and turb._t_last is not None and turb._n == 1):
                return None
        loops, step = native_loops(), mj_step_address()
        if loops is None or step is None:
            return None
        t = AddressTable(kt.SLOTS)
        for slot, fn in zip(("fn_exp", "fn_log", "fn_tanh"), loops, strict=True):
            t.put_int(slot, fn)
        t.put_int("fn_mj_step", step)
        t.put_int("mj_model", p.model._address)
        t.put_int("mj_data", p._data._address)
        t.put("scratch", np.zeros(5, dtype=np.int64))
        opts = np.zeros(len(kt.OPTS), dtype=np.int64)
        opts[kt.O_SENSOR_DRAWS] = int(bool(s._n_draw))
        mm = p.motors
        for slot, a in (("cfg", p._cfg), ("par", p._par), ("ep_tick", p._ep_tick),
                        ("u", mm.u), ("prev_cmd", mm._prev_cmd), ("qpos", p._qpos),
                        ("qvel", p._qvel), ("qfrc", p._qfrc), ("xfrc", p._xfrc),
                        ("ctrl", p._ctrl), ("sub", p._sub), ("no_times", _NO_TIMES)):
            t.put(slot, a)
        placeholder = np.zeros((1, 1))
        if turb is None:
            opts[kt.O_WIND] = kt.WIND_NONE
            for slot in ("turb_tp", "turb_fp", "turb_w", "turb_flags", "turb_t_last", "turb_e",
                         "turb_th", "turb_a", "turb_lu", "turb_common", "room_keys",
                         "room_ctr", "room_xi", "jet_keys", "jet_ctr", "jet_xi"):
                t.put(slot, placeholder)  # never read in still air
        else:
            plan = turb._kp if turb._kp is not None else turb._kernel_plan()
            tp, fp, e, th, a, lu = plan
            opts[kt.O_WIND] = kt.WIND_TURBULENCE
            opts[kt.O_ADD_FAN] = int(add_fan)
            opts[kt.O_HAS_TANH] = int(th is not None)
            rs, js = turb._room.streams, turb._jet.streams
            for slot, arr in (("turb_tp", tp), ("turb_fp", fp), ("turb_w", turb._work),
                              ("turb_flags", turb._flags), ("turb_t_last", turb._t_last),
                              ("turb_e", e), ("turb_th", placeholder if th is None else th),
                              ("turb_a", a), ("turb_lu", lu), ("turb_common", np.zeros(2)),
                              ("room_keys", rs.keys), ("room_ctr", rs.counters),
                              ("room_xi", turb._room.xi), ("jet_keys", js.keys),
                              ("jet_ctr", js.counters), ("jet_xi", turb._jet.xi)):
                t.put(slot, arr)
        t.put("opts", opts)
        st = s._streams
        for slot, arr in (("s_keys", st.keys), ("s_ctr", st.counters), ("s_rows", s._all_rows),
                          ("s_log_u", s._log_u[:1]), ("s_fs", s._fs), ("s_ring", s._ring),
                          ("s_head", s._head), ("s_cfg", s._kcfg),
                          ("s_icfg", s._kicfg), ("book_cfg", env._book._cfg),
                          ("book_high", env._book._high)):
            if not (isinstance(arr, np.ndarray) and arr.flags.c_contiguous):
                return None
            t.put(slot, arr)
        if t.missing():
            raise RuntimeError(f"fused tick: slots {t.missing()} were not filled")
        return cls(env, t, turb)

    # ------------------------------------------------------------------ stepping
    def intact(self, env: S500FlightEnv) -> bool:
        """Whether every component and state array the table names is still the env's, and the
        plant's State the one the last fused tick (or the reset) left."""
        p = env.plant
        s = env.sensors
        if (p is not self.env_plant or s is not self.env_sensors or p.wind is not self.wind
                or p._data is not self.data or p._par is not self.par
                or p.motors.u is not self.u or s._fs is not self.fs
                or s._streams is not self.streams):
            return False
        tb = self.turb
        return tb is None or (tb._kp is self.kp and tb._t_last is self.t_last
                              and tb._room.xi is self.xi_r and tb._jet.xi is self.xi_j)

    def step(self, env: S500FlightEnv, motors: np.ndarray) -> tuple | None:
        """``env.step``'s return for the motor command ``motors`` (4,) float64, or None where
        the general path must take this tick (a command outside [0, 1], a replaced component:
        nothing was changed then)."""
        if not self.intact(env):
            env._fused = None
            return None
        p = env.plant
        st = p._state
        if st is not self.state:  # a State the plant made itself (a general-path tick)
            blk = st.pos.base
            if blk is None or blk.shape != (6, 1, 3) or st.vel.base is not blk:
                return None
            self.state, self.block = st, blk
        tb = self.turb
        if tb is not None:
            c = tb._t_common
            if c is not self.common_seen:  # the general path moved it: sync the kernel's copy
                com = self.common
                com[0], com[1] = (math.nan, 1.0) if c is None else (c, 0.0)
            wind = np.empty((1, 3))
        else:
            wind = p._wind
        rows = env._reference_rows(env._steps + 1)
        truth, truth_mot = np.empty((6, 1, 3)), np.empty((1, 4))
        est, est_mot = np.empty((4, 1, 3)), np.empty((1, 4))
        rec = np.empty((1, km.TICK_COLS))
        code = _tick(self.tab, motors.reshape(1, 4), self.block, rows, wind, truth, truth_mot,
                     est, est_mot, rec, self.fresh)
        if code:
            if code == kt.T_BEGIN_FAILED:
                p._raise_tick_begin(int(rec[0, 0]), wind, st)
            return None
        if tb is not None:
            com = self.common
            c = None if com[1] else float(com[0])
            tb.__dict__["_t_common"] = c  # (past __setattr__: the parameters' cache guard)
            self.common_seen = c
            p._wind = wind
        p._tick += 1
        t = p._tick * p.dt
        if self.payload:
            state = state_from_arrays(t, truth[0], truth[1], truth[2], truth[3], truth_mot,
                                      truth[4], truth[5])
        else:
            state = state_from_arrays(t, truth[0], truth[1], truth[2], truth[3], truth_mot)
        p._state = env._truth = self.state = state
        self.block = truth
        env._steps += 1
        env._ref_rows = rows
        env._ref = None
        env._estimate = _new_state(t, est[0], est[1], est[2], est[3], est_mot)
        self.ticks += 1
        return env._step_record(rec[0], state)


_tick = kt.mujoco_env_tick
