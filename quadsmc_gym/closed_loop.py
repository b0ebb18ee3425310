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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadsmc_gym.contracts import Observation, State
from quadsmc_gym.task import REASONS, FlightTask
from quadsmc_gym.trajectories import reference_from_rows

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
    if stop not in ("all", "any"):
        raise ValueError(f"stop = {stop!r}; allowed: 'all', 'any'")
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
        cmd = controller.act(Observation(state=est, ref=ref, motors=est.motors))
        if record_status:
            st = controller.status()
            for name, (key, w) in STATUS_SERIES.items():
                v = _status_row(st, key, n, w)
                if v is not None:
                    status_series[name][k + 1] = v
        if ended.any():
            cmd = np.where(ended[:, None], 0.0, cmd)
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
