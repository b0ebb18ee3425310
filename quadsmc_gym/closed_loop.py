"""The one closed-loop driver: plant + sensors + controller + reference -> time series.

:func:`fly` runs N vehicles (a batched plant, its sensor model and one batched controller)
along tabulated reference rows, tick by tick, and records what was asked for. It is the loop
behind :func:`quadsmc_gym.rollout` (N = 1, the env's components), the tuning flights
(:func:`quadsmc_gym.tune.batchflight.fly_batch`, N = gain sets x slots) and so the paper runner.

One tick k (k = 0 ... ticks - 1), in the order a flight controller meets it::

    est_k   = sensors.measure(truth_k)                 (done for k = 0 before the loop)
    cmd_k   = controller.act(Observation(est_k, ref_k, est_k.motors))
    truth_{k+1} = plant.step(cmd_k)
    est_{k+1}   = sensors.measure(truth_{k+1})
    code, terms = task.outcome(truth_{k+1}, ref_{k+1}, cmd_k)   (the crash rule and reward)

Row k + 1 of every series holds the quantities of that tick; row 0 the start (commands 0,
reward 0). A vehicle that terminates (the task's crash rule) gets motor commands 0 from then
on; the flight stops once every vehicle has terminated (``stop="all"``, the tuning flights:
later rows repeat the last one) or once any has (``stop="any"``, a single flight: the series
end there).

Where every component offers a compiled kernel (the plant's ``kernels()``, its wind field's,
the sensors' and the controller's ``kernel()``: the functions their public methods call), the
tick above runs as one compiled call per tick around MuJoCo's ``mj_step`` (section "compiled
ticks" below); otherwise (e.g. an RL policy as the controller) as the Python loop of
:func:`fly`. Both give the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadsmc_gym.contracts import Observation, State, state_from_arrays
from quadsmc_gym.task import REASONS, FlightTask
from quadsmc_gym.trajectories import REF_COLUMNS, reference_from_rows
from quadsmc_gym.validation import ArgumentTypeError, choice, finite_float, positive_int

__all__ = ["STATUS_SERIES", "TRUTH_SERIES", "ClosedLoopRecord", "fly"]

TRUTH_SERIES = ("pos", "vel", "euler", "rates", "motors")
"""The State fields recorded as truth (NED m, m/s, ZYX rad, FRD rad/s, applied motor factors)."""
STATUS_SERIES = {"pwm": ("pwm", 4), "dob_force": ("force_est", 3),
                 "dob_torque": ("torque_est", 3), "sliding": ("s", 6), "err": ("e", 6),
                 "err_rate": ("e_dot", 6)}
"""Series taken from ``controller.status()``: series name -> (status key, width); NaN where the
controller reports no such key."""


@dataclass
class ClosedLoopRecord:
    """The time series of a closed-loop flight of N vehicles (T = ticks flown + 1 rows).

    Attributes:
        t: time, s, (T,).
        truth: truth series (T, N, w) by :data:`TRUTH_SERIES` name, plus ``payload_pos`` /
            ``payload_vel`` (NED m, m/s) when the plant has a payload (else absent).
        est: the estimate the controller saw, ``pos``, ``vel``, ``euler``, ``rates`` (T, N, 3)
            (only with ``record_estimate``).
        ref: the reference rows (T, N, 12) (:data:`~quadsmc_gym.trajectories.REF_COLUMNS`).
        cmd: commanded motor factors (T, N, 4) (row 0: zeros).
        status: :data:`STATUS_SERIES` (T, N, w) (only with ``record_status``).
        wind: air velocity at the CM, NED m/s, (T, N, 3) (only with ``record_wind``).
        reward: (T, N) (row 0: 0); terms: the reward terms (T, N, 4) of
            :data:`~quadsmc_gym.task.TERMS`.
        code: termination reason per vehicle, index into :data:`~quadsmc_gym.task.REASONS`, (N,).
        end_tick: the tick at which each vehicle terminated (its row), -1 if it did not, (N,).
        ticks: the control ticks flown.
    """

    t: np.ndarray
    truth: dict[str, np.ndarray]
    ref: np.ndarray
    cmd: np.ndarray
    reward: np.ndarray
    terms: np.ndarray
    code: np.ndarray
    end_tick: np.ndarray
    ticks: int
    est: dict[str, np.ndarray] = field(default_factory=dict)
    status: dict[str, np.ndarray] = field(default_factory=dict)
    wind: np.ndarray | None = None

    @property
    def reasons(self) -> list[str]:
        """The termination reason of each vehicle ('' if none)."""
        return [REASONS[int(c)] for c in self.code]

    @property
    def terminated(self) -> np.ndarray:
        """(N,) bool: the vehicle met the crash rule."""
        return self.end_tick >= 0


def _status_row(status: dict[str, Any], key: str, n: int, width: int) -> np.ndarray | None:
    v = status.get(key)
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    return a.reshape(n, -1)[:, :width] if a.size >= n * width else None


def _checked_commands(cmd: Any, controller: Any, n: int, k: int,
                      ended: np.ndarray) -> np.ndarray:
    """A controller's ``act`` result at the Python boundary (the loop without kernels): motor
    commands of real numbers, shape (n, 4), as float64, with 0 for the vehicles that have
    ``ended`` (n,) and finite for the others; anything else is a ValueError (or
    :class:`~quadsmc_gym.validation.ArgumentTypeError`) naming the controller and the tick
    (before it reaches a plant's compiled tick as a numba typing error)."""
    who = f"{type(controller).__name__}.act at tick {k}"
    if not (type(cmd) is np.ndarray and cmd.dtype == np.float64):
        try:
            arr = np.asarray(cmd)
        except (TypeError, ValueError):
            arr = np.empty(0, dtype=object)
        if arr.dtype.kind not in "iuf":
            raise ArgumentTypeError(f"{who} returned {cmd!r}, not real numbers; allowed: motor "
                                    f"commands, float numbers of shape ({n}, 4)")
        cmd = arr.astype(np.float64)
    if cmd.shape != (n, 4):
        raise ValueError(f"{who} returned motor commands of shape {cmd.shape}; allowed: "
                         f"({n}, 4), one row per vehicle")
    if ended.any():
        cmd = np.where(ended[:, None], 0.0, cmd)
    if not np.isfinite(cmd).all():
        raise ValueError(f"{who} returned non-finite motor commands {cmd.tolist()}; allowed: "
                         "finite numbers (the compiled controllers refuse them alike)")
    return cmd


def fly(plant: Any, sensors: Any, controller: Any, ref_rows: np.ndarray, task: FlightTask,
        state: State, *, ticks: int, dt: float, estimate: State | None = None,
        stop: str = "all",
        record_estimate: bool = False, record_status: bool = False,
        record_wind: bool = False) -> ClosedLoopRecord:
    """Fly N vehicles in closed loop for ``ticks`` control ticks (module docstring).

    Args:
        plant: a reset batched plant of N vehicles (``step(cmd (N, 4)) -> State``).
        sensors: its reset sensor model (``measure(State) -> State``, the estimate).
        controller: a reset controller of N vehicles (``act(Observation) -> (N, 4)``,
            ``status()``).
        ref_rows: the reference rows of ticks 0 ... ticks, (ticks + 1, N, 12) or
            (ticks + 1, 1, 12) (one reference for every vehicle).
        task: the crash rule and reward (:class:`~quadsmc_gym.task.FlightTask`).
        state: the plant's state after its reset (the truth at tick 0).
        ticks: control ticks to fly; dt: the control period, s.
        estimate: the sensors' estimate of ``state`` if it was measured already (an env
            measures at reset); None measures it here.
        stop: ``"all"`` (stop when every vehicle has terminated) or ``"any"``.
        record_estimate, record_status, record_wind: also record those series.
    """
    choice("stop", stop, ("all", "any"))
    ticks = positive_int("ticks", ticks, 0)
    dt = finite_float("dt (s)", dt, 0.0, low_open=True)
    for name, obj, method in (("controller", controller, "act"), ("plant", plant, "step"),
                              ("sensors", sensors, "measure")):
        if not callable(getattr(obj, method, None)):
            raise ArgumentTypeError(f"{name} = {obj!r} has no {method}() method")
    n = state.pos.shape[0]
    if ref_rows.ndim != 3 or ref_rows.shape[0] < ticks + 1 or ref_rows.shape[2] != 12 \
            or ref_rows.shape[1] not in (1, n):
        raise ValueError(f"ref_rows must have shape ({ticks + 1}, {n} or 1, 12), got "
                         f"{ref_rows.shape}")
    rows = np.ascontiguousarray(np.broadcast_to(ref_rows[:ticks + 1], (ticks + 1, n, 12)))
    size = ticks + 1
    truth = {k: np.empty((size, n, getattr(state, k).shape[1])) for k in TRUTH_SERIES}
    if state.payload_pos is not None:
        truth["payload_pos"] = np.empty((size, n, 3))
        truth["payload_vel"] = np.empty((size, n, 3))
    truth_keys = tuple(truth)
    est_keys = ("pos", "vel", "euler", "rates") if record_estimate else ()
    est_series = {k: np.empty((size, n, 3)) for k in est_keys}
    status_series = ({k: np.full((size, n, w), np.nan) for k, (_, w) in STATUS_SERIES.items()}
                     if record_status else {})
    wind = np.empty((size, n, 3)) if record_wind else None
    cmd_series = np.zeros((size, n, 4))
    reward = np.zeros((size, n))
    terms = np.zeros((size, n, 4))
    code = np.zeros(n, np.int64)
    end_tick = np.full(n, -1, np.int64)
    ended = np.zeros(n, dtype=bool)

    est = sensors.measure(state) if estimate is None else estimate
    kernels = _kernels(plant, sensors, controller)
    if kernels is not None:
        return _fly_compiled(kernels, rows, task, state, est, np.asarray(plant.last_wind), ticks,
                             dt, stop, record_estimate, record_status, record_wind)

    def keep(k: int, st: State, es: State) -> None:
        for key in truth_keys:
            truth[key][k] = getattr(st, key)
        for key in est_keys:
            est_series[key][k] = getattr(es, key)
        if wind is not None:
            wind[k] = plant.last_wind

    keep(0, state, est)
    flown = ticks
    for k in range(ticks):
        ref = reference_from_rows(k * dt, rows[k])
        cmd = _checked_commands(controller.act(Observation(state=est, ref=ref,
                                                           motors=est.motors)), controller, n, k,
                                ended)
        if record_status:
            st = controller.status()
            for name, (key, w) in STATUS_SERIES.items():
                v = _status_row(st, key, n, w)
                if v is not None:
                    status_series[name][k + 1] = v
        state = plant.step(cmd)
        est = sensors.measure(state)
        c, tr = task.outcome(state, rows[k + 1], cmd)
        cmd_series[k + 1] = cmd
        terms[k + 1] = tr
        reward[k + 1] = tr.sum(axis=1)
        keep(k + 1, state, est)
        new = (c != 0) & ~ended
        if new.any():
            code[new] = c[new]
            end_tick[new] = k + 1
            ended |= new
        if (stop == "any" and ended.any()) or ended.all():
            flown = k + 1
            break
    if flown < ticks:
        if stop == "any":
            size = flown + 1
            truth = {key: a[:size] for key, a in truth.items()}
            est_series = {key: a[:size] for key, a in est_series.items()}
            status_series = {key: a[:size] for key, a in status_series.items()}
            rows, cmd_series, reward, terms = (rows[:size], cmd_series[:size], reward[:size],
                                               terms[:size])
            wind = None if wind is None else wind[:size]
        else:  # the rows after the last termination hold the last values
            for a in (*truth.values(), *est_series.values(), *status_series.values()):
                a[flown + 1:] = a[flown]
            if wind is not None:
                wind[flown + 1:] = wind[flown]
    t = np.arange(rows.shape[0]) * dt
    return ClosedLoopRecord(t=t, truth=truth, ref=rows, cmd=cmd_series, reward=reward,
                            terms=terms, code=code, end_tick=end_tick, ticks=flown,
                            est=est_series, status=status_series, wind=wind)


# ----------------------------------------------------------------------------- compiled ticks
# Where the plant, its wind field, the sensors and the controller all offer compiled kernels
# (``kernels()`` / ``kernel()``), the driver composes them into one compiled function per phase
# of a tick: the same functions their public methods call, in the same order, so the numbers
# are those of the loop above (tested), at two calls per tick instead of a dozen. The env's
# ``step`` composes the same phases without the controller (:func:`plant_phases`).

_PROGRAMS: dict[tuple[Any, ...], Any] = {}


def _cached(key: tuple[Any, ...], build: Any) -> Any:
    if key not in _PROGRAMS:
        _PROGRAMS[key] = build()
    return _PROGRAMS[key]


def plant_phases(kind: str, wind_fn: Any, begin_fn: Any, state_fn: Any,
                 sensor_fn: Any) -> tuple[Any, Any]:
    """The compiled ``(advance, settle)`` of a plant (kind ``"mujoco"`` or ``"analytic"``, its
    :class:`~quadsmc_gym.plant.base.PlantKernels`), its wind field and its sensors.

    ``advance(cur, nxt, cmd, pos, vel, euler, rates, ppos, pvel, mot, wind, times, ep_tick, dt,
    wind_args, begin_args) -> int`` (0: ok; 2: the wind refused, 3: the plant refused): the wind
    at the State of row ``cur`` into ``wind`` (N, 3), then the plant's tick begin with ``cmd``
    (N, 4) (MuJoCo: loads and motor inputs, run ``physics()`` next; analytic: the whole tick,
    the State into row ``nxt``). ``settle(cur, nxt, pos, vel, euler, rates, ppos, pvel, mot,
    est, state_args, sensor_args)``: (MuJoCo) the State into row ``nxt``, then its estimate into
    ``est`` (4, N, 3). The State arrays are (R, N, w) with rows ``cur`` and ``nxt``."""
    from quadsmc_gym.jit import njit

    def build() -> tuple[Any, Any]:
        if kind == "mujoco":
            @njit
            def advance(cur, nxt, cmd, pos, vel, euler, rates, ppos, pvel, mot, wind, times,
                        ep_tick, dt, wind_args, begin_args):  # type: ignore[no-untyped-def]
                if wind_fn(pos[cur], times, float(ep_tick[0]) * dt, wind, *wind_args):
                    return 2
                pv = pvel[cur] if pvel.shape[2] else vel[cur]
                if begin_fn(cmd, wind, vel[cur], euler[cur], rates[cur], pos[cur], pv,
                            *begin_args):
                    return 3
                return 0

            @njit
            def settle(cur, nxt, pos, vel, euler, rates, ppos, pvel, mot, est, state_args,
                       sensor_args):  # type: ignore[no-untyped-def]
                state_fn(*state_args, pos[nxt], vel[nxt], euler[nxt], rates[nxt], ppos[nxt],
                         pvel[nxt], mot[nxt])
                sensor_fn(pos[nxt], vel[nxt], euler[nxt], rates[nxt], est, *sensor_args)
        else:
            @njit
            def advance(cur, nxt, cmd, pos, vel, euler, rates, ppos, pvel, mot, wind, times,
                        ep_tick, dt, wind_args, begin_args):  # type: ignore[no-untyped-def]
                if wind_fn(pos[cur], times, float(ep_tick[0]) * dt, wind, *wind_args):
                    return 2
                if begin_fn(*begin_args, cmd, wind, ep_tick, pos[nxt], vel[nxt], euler[nxt],
                            rates[nxt], ppos[nxt], pvel[nxt], mot[nxt]) >= 0:
                    return 3
                return 0

            @njit
            def settle(cur, nxt, pos, vel, euler, rates, ppos, pvel, mot, est, state_args,
                       sensor_args):  # type: ignore[no-untyped-def]
                sensor_fn(pos[nxt], vel[nxt], euler[nxt], rates[nxt], est, *sensor_args)
        return advance, settle

    return _cached(("phases", kind, wind_fn, begin_fn, state_fn, sensor_fn), build)


def _bookkeeping_py(k, code, terms, reward, ended, end_code,
                    end_tick):  # type: ignore[no-untyped-def]
    """The reward of tick k + 1 (the sum of its terms) and the vehicles it ended: their reason
    and tick kept; returns how many ended at this tick."""
    new = 0
    for i in range(code.shape[0]):
        tr = terms[k + 1, i]
        reward[k + 1, i] = ((tr[0] + tr[1]) + tr[2]) + tr[3]
        if code[i] != 0 and not ended[i]:
            ended[i] = True
            end_code[i] = code[i]
            end_tick[i] = k + 1
            new += 1
    return new


def _flight_program(kind: str, ctrl_fn: Any, wind_fn: Any, sensor_fn: Any, begin_fn: Any,
                    state_fn: Any) -> tuple[Any, Any]:
    """The driver's compiled ``(tick, last)``: ``tick(k, t, flight)`` the end of tick k - 1 and
    the begin of tick k (the controller on the estimate of k and :func:`plant_phases`' advance;
    settle, the crash rule, the reward and the bookkeeping), ``last(k, flight)`` the end of the
    last tick, both on the arrays of one bundle (:func:`quadsmc_gym.jit.bundle`)."""
    from quadsmc_gym.jit import njit
    from quadsmc_gym.task import task_outcome

    advance, settle = plant_phases(kind, wind_fn, begin_fn, state_fn, sensor_fn)

    def build() -> tuple[Any, Any]:
        bookkeeping = njit(_bookkeeping_py)

        @njit
        def begin(k, t, e_row, s_row, w_row, ended, est, mot, rpos, rvel, racc, ryaw, ryr, rya,
                  cmd_log, status_log, ctrl_args, pos, vel, euler, rates, ppos, pvel, wind_log,
                  times, ep_tick, dt, wind_args, begin_args):  # type: ignore[no-untyped-def]
            e = est[e_row]
            motors, status, bad = ctrl_fn(t, e[0], e[1], e[2], e[3], mot[k], rpos[k], rvel[k],
                                          racc[k], ryaw[k], ryr[k], rya[k], *ctrl_args)
            if bad:
                return 1
            cmd = cmd_log[k + 1]
            for i in range(motors.shape[0]):
                status_log[s_row, i] = status[i]
                for j in range(4):
                    cmd[i, j] = 0.0 if ended[i] else motors[i, j]
            return advance(k, k + 1, cmd, pos, vel, euler, rates, ppos, pvel, mot,
                           wind_log[w_row], times, ep_tick, dt, wind_args, begin_args)

        @njit
        def end(k, e_next, pos, vel, euler, rates, ppos, pvel, mot, est, rows, cmd_log,
                task_cfg, code, terms, reward, ended, end_code, end_tick, state_args,
                sensor_args):  # type: ignore[no-untyped-def]
            settle(k, k + 1, pos, vel, euler, rates, ppos, pvel, mot, est[e_next], state_args,
                   sensor_args)
            task_outcome(pos[k + 1], vel[k + 1], euler[k + 1], rates[k + 1], mot[k + 1],
                         rows[k + 1], cmd_log[k + 1], task_cfg, code, terms[k + 1])
            return bookkeeping(k, code, terms, reward, ended, end_code, end_tick)

        @njit
        def tick(k, t, flight):  # type: ignore[no-untyped-def]
            """``end`` of tick k - 1 (the State of tick k) and ``begin`` of tick k (time ``t``,
            s) in one call, on the arrays of ``flight`` (:func:`_fly_compiled`'s bundle: the
            flags, then ``end``'s and ``begin``'s arrays); returns -1 where the flight stops
            after tick k - 1 (``stop_any`` and a vehicle ended, or every vehicle ended), else
            ``begin``'s code."""
            stop_any, rec_est, rec_wind, rec_status, ended, ends, begins = flight.items
            if k > 0:
                j = k - 1
                if end(j, j + 1 if rec_est else (j + 1) & 1, *ends):
                    if stop_any:
                        return -1
                    done = True
                    for i in range(ended.shape[0]):
                        if not ended[i]:
                            done = False
                    if done:
                        return -1
            return begin(k, t, k if rec_est else k & 1, k + 1 if rec_status else 0,
                         k + 1 if rec_wind else (k + 1) & 1, *begins)

        @njit
        def last(k, flight):  # type: ignore[no-untyped-def]
            """``end`` of the flight's last tick k (the State of tick k + 1)."""
            _, rec_est, _, _, _, ends, _ = flight.items
            end(k, k + 1 if rec_est else (k + 1) & 1, *ends)

        return tick, last

    return _cached(("flight", kind, ctrl_fn, wind_fn, sensor_fn, begin_fn, state_fn), build)


_ERRORS = {1: "the controller's mixer request is not finite (tau contains a non-finite value)",
           2: "the wind field refused its input (a non-finite position or time)",
           3: "the plant refused the tick (a non-finite rotor-hub height or wind)"}


def _kernels(plant: Any, sensors: Any, controller: Any) -> tuple[Any, ...] | None:
    """The plant's, the sensors' and the controller's kernels and the controller's status
    dtype, or None where one of them has no kernel (then :func:`fly` runs its Python loop)."""
    pk = getattr(plant, "kernels", None)
    sk = getattr(sensors, "kernel", None)
    ck = getattr(controller, "kernel", None)
    dtype = getattr(controller, "status_dtype", None)
    if pk is None or sk is None or ck is None or dtype is None:
        return None
    plant_k = pk()
    if plant_k is None:
        return None
    return plant_k, sk(), ck(), dtype


def _fly_compiled(kernels: tuple[Any, ...], rows: np.ndarray, task: FlightTask,
                  state: State, est: State, wind0: np.ndarray, ticks: int, dt: float, stop: str,
                  record_estimate: bool, record_status: bool,
                  record_wind: bool) -> ClosedLoopRecord:
    """:func:`fly` through the composed kernels (module section above)."""
    from quadsmc_gym.jit import bundle

    pk, sk, ck, status_dtype = kernels
    wind_k = pk.wind
    tick, last_end = _flight_program(pk.kind, ck.fn, wind_k.fn, sk.fn, pk.begin.fn,
                                 pk.state.fn if pk.state is not None else None)
    n = state.pos.shape[0]
    size = ticks + 1
    pw = 3 if pk.payload else 0
    pos, vel, euler, rates = (np.empty((size, n, 3)) for _ in range(4))
    ppos, pvel = np.empty((size, n, pw)), np.empty((size, n, pw))
    mot = np.empty((size, n, 4))
    pos[0], vel[0], euler[0], rates[0], mot[0] = (state.pos, state.vel, state.euler,
                                                   state.rates, state.motors)
    if pk.payload:
        ppos[0], pvel[0] = state.payload_pos, state.payload_vel
    est_log = np.empty((size if record_estimate else 2, 4, n, 3))
    est_log[0] = (est.pos, est.vel, est.euler, est.rates)
    wind_log = np.zeros((size if record_wind else 2, n, 3))
    wind_log[0] = wind0
    cmd = np.zeros((size, n, 4))
    reward = np.zeros((size, n))
    terms = np.zeros((size, n, 4))
    code = np.zeros(n, np.int64)
    end_code = np.zeros(n, np.int64)
    end_tick = np.full(n, -1, np.int64)
    ended = np.zeros(n, dtype=np.bool_)
    r = {name: np.ascontiguousarray(rows[:, :, col]) for name, col in REF_COLUMNS.items()}
    status_log = np.zeros((size if record_status else 1, n), dtype=status_dtype)
    times = np.empty(0)
    tick0 = round(state.t / dt)
    state_args = pk.state.args if pk.state is not None else ()
    ends = (pos, vel, euler, rates, ppos, pvel, mot, est_log, rows, cmd, task.cfg, code, terms,
            reward, ended, end_code, end_tick, state_args, sk.args)
    begins = (ended, est_log, mot, r["pos"], r["vel"], r["acc"], r["yaw"], r["yaw_rate"],
              r["yaw_acc"], cmd, status_log, ck.args, pos, vel, euler, rates, ppos, pvel,
              wind_log, times, pk.ep_tick, pk.dt, wind_k.args, pk.begin.args)
    flight = bundle(stop == "any", record_estimate, record_wind, record_status, ended, ends,
                    begins)
    flown = ticks
    physics = pk.physics
    for k in range(ticks):
        rc = tick(k, (tick0 + k) * dt, flight)
        if rc < 0:
            flown = k
            break
        if rc:
            raise ValueError(f"tick {k}: {_ERRORS[rc]}")
        if physics is not None:
            physics()
    else:  # the end of the last tick
        if ticks:
            last_end(ticks - 1, flight)
    last = flown
    last_motors = cmd[last]
    final = (pos[last].copy(), vel[last].copy(), euler[last].copy(), rates[last].copy(),
             mot[last].copy(), ppos[last].copy() if pw else None,
             pvel[last].copy() if pw else None)
    pk.finish(last, wind_log[last if record_wind else last & 1].copy(),
              lambda t: state_from_arrays(t, *final))
    if ck.finish is not None and last > 0:
        ck.finish(status_log[last if record_status else 0].copy(), last_motors.copy())
    sl = slice(None, last + 1) if stop == "any" else slice(None)
    truth = {"pos": pos[sl], "vel": vel[sl], "euler": euler[sl], "rates": rates[sl],
             "motors": mot[sl]}
    if pk.payload:
        truth["payload_pos"], truth["payload_vel"] = ppos[sl], pvel[sl]
    if stop == "all" and last < ticks:  # the rows after the last termination hold the last one
        for a in (*truth.values(), est_log if record_estimate else None,
                  wind_log if record_wind else None):
            if a is not None:
                a[last + 1:] = a[last]
    est_series = ({k: est_log[sl, j] for j, k in enumerate(("pos", "vel", "euler", "rates"))}
                  if record_estimate else {})
    status_series: dict[str, np.ndarray] = {}
    if record_status:
        for name, (key, w) in STATUS_SERIES.items():
            a = np.full((size, n, w), np.nan)
            if key in status_log.dtype.names:
                v = np.asarray(status_log[key][1:], dtype=float)
                a[1:] = v.reshape(size - 1, n, -1)[..., :w]
            if stop == "all" and last < ticks:
                a[last + 1:] = a[last]
            status_series[name] = a[sl]
    t = np.arange(truth["pos"].shape[0]) * dt
    return ClosedLoopRecord(t=t, truth=truth, ref=rows[sl], cmd=cmd[sl], reward=reward[sl],
                            terms=terms[sl], code=end_code, end_tick=end_tick, ticks=last,
                            est=est_series, status=status_series,
                            wind=wind_log[sl] if record_wind else None)


ENV_RECORD = np.dtype([
    ("state", np.float64, (12,)), ("reference", np.float64, (12,)),   # the observation,
    ("motors", np.float64, (4,)),                                     # clipped to its bounds
    ("pos", np.float64, (3,)), ("vel", np.float64, (3,)),             # the truth
    ("euler", np.float64, (3,)), ("rates", np.float64, (3,)),
    ("rows", np.float64, (12,)),                                      # the reference row
    ("cmd", np.float64, (4,)), ("applied", np.float64, (4,)),         # motor factors
    ("wind", np.float64, (3,)),                                       # at the CM, NED m/s
    ("payload_pos", np.float64, (3,)), ("payload_vel", np.float64, (3,)),  # NaN: no payload
    ("est", np.float64, (4, 3)),                                      # the estimate's pos, vel,
                                                                      # euler, rates
    ("code", np.float64), ("terms", np.float64, (4,)),                # crash rule (the REASONS
])                                                                    # index), reward terms
"""One env step of one vehicle as :func:`env_step_program` writes it: a record never written
again once the step returns, every field float64, so that the env hands out its observation,
info and State arrays as slices of one float view (:data:`ENV_SLICES`)."""

ENV_SLICES = {name: slice(off // 8, off // 8 + ENV_RECORD[name].itemsize // 8)
              for name, (_, off) in ENV_RECORD.fields.items()}
"""Each :data:`ENV_RECORD` field's slice of the record's float64 view ``out.view(np.float64)``."""


def env_step_program(advance: Any, settle: Any) -> tuple[Any, Any]:
    """The env's compiled step around MuJoCo's ``mj_step`` (:func:`plant_phases`' ``advance``
    and ``settle``), ``(begin, finish)``, both on the arrays of one episode's bundle
    (:func:`quadsmc_gym.jit.bundle`: ``pos, vel, euler, rates, ppos, pvel, mot`` the (2, 1, w)
    State rows ``cur`` / ``nxt``, ``wind`` (2, 1, 3), ``est`` (4, 1, 3), ``times``,
    ``ep_tick``, ``dt``, ``task_cfg``, the components' argument tuples, and the controller's
    inputs ``ctrl_motors`` (1, 4) and ``ctrl_ref`` (1, 12) beside ``est``).

    ``begin(cur, nxt, cmd, episode) -> int``: the wind at the State of row ``cur`` into
    ``wind[nxt]`` and the plant's tick begin with ``cmd`` (1, 4) (``advance``'s code).
    ``finish(cur, nxt, cmd, table, j, out, i, episode)``: the State of row ``nxt`` and its
    estimate (``settle``), the crash rule and reward terms (:func:`~quadsmc_gym.task.
    task_outcome`) against the reference row ``table[j]`` (12,), the observation
    (:func:`~quadsmc_gym.task.task_observation`) and the info's arrays, into the
    :data:`ENV_RECORD` ``out[i]``; the applied motors and the reference row into the
    controller's inputs."""
    from quadsmc_gym.jit import njit
    from quadsmc_gym.task import task_observation, task_outcome

    def build() -> tuple[Any, Any]:
        @njit
        def begin(cur, nxt, cmd, episode):  # type: ignore[no-untyped-def]
            (pos, vel, euler, rates, ppos, pvel, mot, wind, _, times, ep_tick, dt, _,
             wind_args, begin_args, _, _, _, _) = episode.items
            return advance(cur, nxt, cmd, pos, vel, euler, rates, ppos, pvel, mot, wind[nxt],
                           times, ep_tick, dt, wind_args, begin_args)

        @njit
        def finish(cur, nxt, cmd, table, j, out, i, episode):  # type: ignore[no-untyped-def]
            (pos, vel, euler, rates, ppos, pvel, mot, wind, est, _, _, _, task_cfg, _, _,
             state_args, sensor_args, ctrl_motors, ctrl_ref) = episode.items
            rows = table[j:j + 1]
            settle(cur, nxt, pos, vel, euler, rates, ppos, pvel, mot, est, state_args,
                   sensor_args)
            code = np.empty(1, np.int64)
            terms = np.empty((1, 4))
            task_outcome(pos[nxt], vel[nxt], euler[nxt], rates[nxt], mot[nxt], rows, cmd,
                         task_cfg, code, terms)
            st = np.empty((1, 12))
            rf = np.empty((1, 12))
            mo = np.empty((1, 4))
            task_observation(est[0], est[1], est[2], est[3], mot[nxt], rows, task_cfg, st, rf,
                             mo)
            o = out[i]
            for c in range(12):
                o.state[c] = st[0, c]
                o.reference[c] = rf[0, c]
                o.rows[c] = rows[0, c]
                ctrl_ref[0, c] = rows[0, c]
            for c in range(4):
                ctrl_motors[0, c] = mot[nxt, 0, c]
                o.motors[c] = mo[0, c]
                o.cmd[c] = cmd[0, c]
                o.applied[c] = mot[nxt, 0, c]
                o.terms[c] = terms[0, c]
            for c in range(3):
                o.pos[c] = pos[nxt, 0, c]
                o.vel[c] = vel[nxt, 0, c]
                o.euler[c] = euler[nxt, 0, c]
                o.rates[c] = rates[nxt, 0, c]
                o.wind[c] = wind[nxt, 0, c]
                o.payload_pos[c] = ppos[nxt, 0, c] if ppos.shape[2] else np.nan
                o.payload_vel[c] = pvel[nxt, 0, c] if ppos.shape[2] else np.nan
                for r in range(4):
                    o.est[r, c] = est[r, 0, c]
            o.code = code[0]

        return begin, finish

    return _cached(("env", advance, settle), build)
