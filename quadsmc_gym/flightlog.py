"""Fly a controller in an environment to the end and keep everything: :class:`FlightLog`.

(``quadsmc_gym.rollout`` is the function :func:`rollout` of this module.)

``rollout(env, controller, seed=0) -> FlightLog`` works with any controller of the
:class:`~quadsmc_gym.control.base.Controller` protocol (SMC, PID, a wrapped SB3 policy) and any
:class:`~quadsmc_gym.envs.flight.S500FlightEnv` (made by ``gym.make``; wrappers are looked
through). The log holds time series as arrays with a leading time axis T and saves to an open
format: ``.npz`` (NumPy; every array under its name plus a JSON ``meta`` string) with a CSV export
of the scalar columns.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym._io import atomic_write
from quadsmc_gym.metrics import time_mask, tracking_rms

__all__ = ["FlightLog", "rollout"]

FORMAT_VERSION = 1


@dataclass
class FlightLog:
    """Time series of one flight (leading axis T = number of control ticks + 1).

    Attributes:
        t: time, s, (T,).
        pos, vel, euler, rates: truth, NED m, m/s, rad, FRD rad/s, (T, 3).
        est_pos, est_vel, est_euler, est_rates: the estimate the controller saw, (T, 3).
        ref_pos, ref_vel: reference position and velocity, NED, (T, 3).
        ref_yaw: reference yaw, rad, (T,).
        motors: commanded motor factors, (T, 4) (row 0: zeros, before the first command).
        motors_applied: motor factors the ESCs applied, (T, 4).
        pwm: commanded PWM, us, (T, 4) (NaN where the controller reports none).
        dob_force: observer force estimate, N, world NED, (T, 3) (NaN without an observer).
        dob_torque: observer torque estimate, N m, body FRD, (T, 3) (NaN without an observer).
        sliding: sliding variables s of x, y, z, roll, pitch, yaw, (T, 6) (NaN if none).
        err, err_rate: the SMC's tracking errors e and de/dt of the same six axes (m, rad;
            m/s, rad/s), (T, 6) (NaN if none): the phase portraits of Figures 12-17.
        wind: air velocity at the vehicle, NED m/s, (T, 3).
        payload_pos, payload_vel: payload ball, NED, (T, 3) (NaN without a payload).
        reward: reward of the tick that ended at this row, (T,) (row 0: 0).
        meta: controller, env id and kwargs, seed, termination, package version.
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    est_pos: np.ndarray
    est_vel: np.ndarray
    est_euler: np.ndarray
    est_rates: np.ndarray
    ref_pos: np.ndarray
    ref_vel: np.ndarray
    ref_yaw: np.ndarray
    motors: np.ndarray
    motors_applied: np.ndarray
    pwm: np.ndarray
    dob_force: np.ndarray
    dob_torque: np.ndarray
    sliding: np.ndarray
    err: np.ndarray
    err_rate: np.ndarray
    wind: np.ndarray
    payload_pos: np.ndarray
    payload_vel: np.ndarray
    reward: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def crashed(self) -> bool:
        """True if the episode terminated (crash or invalid action) before its end."""
        return bool(self.meta.get("terminated", False))

    def metrics(self, window: tuple[float, float] | None = None) -> dict[str, float]:
        """The paper's table entries over ``window`` (s; default the whole flight).

        Keys ``rms_x_cm, rms_y_cm, rms_z_cm, rms_roll_deg, rms_pitch_deg, rms_yaw_deg``
        (roll and pitch errors are against level, as the paper's logs report the attitude
        error of a vehicle that should fly level), ``pos_total_cm, att_total_deg`` (eq. 16) and
        ``crashed`` (1.0 or 0.0).
        """
        mask = None if window is None else time_mask(self.t, *window)
        ref_att = np.zeros_like(self.euler)
        ref_att[:, 2] = self.ref_yaw
        rms = tracking_rms(self.pos, self.ref_pos, self.euler, ref_att, mask=mask).as_dict()
        out = {("rms_" + k if not k.endswith("total_cm") and not k.endswith("total_deg") else k):
               float(v) for k, v in rms.items()}
        out["crashed"] = float(self.crashed)
        return out

    # ------------------------------------------------------------------ persistence
    def _arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta"}

    def save(self, path: str | os.PathLike) -> Path:
        """Write the log to ``path`` (``.npz``), atomically (a temp file renamed into place)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"FlightLog.save writes .npz files, got {path.name!r}")
        meta = dict(self.meta, format_version=FORMAT_VERSION)
        with atomic_write(path, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta, default=str)),
                                **self._arrays())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> FlightLog:
        """Read a log written by :meth:`save`; a truncated or foreign file is a clear error."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise ValueError(f"{path} is not a readable FlightLog (.npz): {exc}") from exc
        names = [f.name for f in fields(cls) if f.name != "meta"]
        missing = [n for n in names if n not in data]
        if "meta" not in data or missing:
            raise ValueError(f"{path} is not a FlightLog: missing {missing or ['meta']}")
        meta = json.loads(str(data["meta"]))
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: FlightLog format {meta.get('format_version')!r}, this "
                             f"version reads {FORMAT_VERSION}")
        return cls(**{n: data[n] for n in names}, meta=meta)

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Export every series as columns (``pos_x``, ``motors_1``, ...) to a CSV file."""
        path = Path(path)
        cols: dict[str, np.ndarray] = {}
        for name, a in self._arrays().items():
            if a.ndim == 1:
                cols[name] = a
            else:
                labels = ("x", "y", "z") if a.shape[1] == 3 else [str(i + 1) for i in
                                                                   range(a.shape[1])]
                for j, lab in enumerate(labels):
                    cols[f"{name}_{lab}"] = a[:, j]
        header = ",".join(cols)
        table = np.column_stack(list(cols.values()))
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.9g")
        return path


def _status_array(status: dict[str, np.ndarray], key: str, width: int) -> np.ndarray:
    v = status.get(key)
    if v is None:
        return np.full(width, np.nan)
    a = np.asarray(v, dtype=float).reshape(-1)
    return a[:width] if a.size >= width else np.full(width, np.nan)


def rollout(env: Any, controller: Any, seed: int | None = 0, max_steps: int | None = None,
            options: dict[str, Any] | None = None) -> FlightLog:
    """Fly ``controller`` in ``env`` from ``reset(seed)`` to termination or truncation.

    Args:
        env: an ``S500FlightEnv`` or a Gymnasium wrapper around one.
        controller: anything with ``reset(n)``, ``act(Observation) -> (1, 4)``, ``status()``.
        seed: the episode seed (wind, sensor noise, domain randomisation).
        max_steps: stop after this many ticks (None: the episode's natural end).
    """
    base = env.unwrapped
    from quadsmc_gym.envs.flight import S500FlightEnv

    if not isinstance(base, S500FlightEnv):
        raise ValueError(f"rollout needs an S500FlightEnv (or a wrapper of one), got "
                         f"{type(base).__name__}")
    _, info = env.reset(seed=seed, options=options)
    controller.reset(1)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in (
        "t", "pos", "vel", "euler", "rates", "est_pos", "est_vel", "est_euler", "est_rates",
        "ref_pos", "ref_vel", "ref_yaw", "motors", "motors_applied", "pwm", "dob_force",
        "dob_torque", "sliding", "err", "err_rate", "wind", "payload_pos", "payload_vel",
        "reward")}

    def record(info: dict[str, Any], cmd: np.ndarray, status: dict[str, np.ndarray],
               reward: float) -> None:
        est = base.controller_observation.state
        tr = info["truth"]
        rows["t"].append(np.asarray(info["t"]))
        for k in ("pos", "vel", "euler", "rates"):
            rows[k].append(tr[k])
            rows[f"est_{k}"].append(getattr(est, k)[0])
        rows["ref_pos"].append(info["reference"]["pos"])
        rows["ref_vel"].append(info["reference"]["vel"])
        rows["ref_yaw"].append(np.asarray(info["reference"]["yaw"]))
        rows["motors"].append(np.asarray(cmd, dtype=float).reshape(4))
        rows["motors_applied"].append(info["motors_applied"])
        rows["pwm"].append(_status_array(status, "pwm", 4))
        rows["dob_force"].append(_status_array(status, "force_est", 3))
        rows["dob_torque"].append(_status_array(status, "torque_est", 3))
        rows["sliding"].append(_status_array(status, "s", 6))
        rows["err"].append(_status_array(status, "e", 6))
        rows["err_rate"].append(_status_array(status, "e_dot", 6))
        rows["wind"].append(info["wind"])
        nan3 = np.full(3, np.nan)
        rows["payload_pos"].append(nan3 if info["payload_pos"] is None else info["payload_pos"])
        rows["payload_vel"].append(nan3 if info["payload_vel"] is None else info["payload_vel"])
        rows["reward"].append(np.asarray(reward))

    record(info, np.zeros(4), {}, 0.0)
    terminated = truncated = False
    steps = 0
    limit = base.max_steps if max_steps is None else int(max_steps)
    while not (terminated or truncated) and steps < limit:
        cmd = np.asarray(controller.act(base.controller_observation), dtype=float)
        status = controller.status()
        _, reward, terminated, truncated, info = env.step(cmd.reshape(4))
        steps += 1
        record(info, cmd, status, float(reward))
    arrays = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    from quadsmc_gym import __version__

    meta = {
        "controller": type(controller).__name__,
        "env": getattr(getattr(env, "spec", None), "id", None),
        "env_kwargs": {k: (v if isinstance(v, (int, float, str, bool, type(None))) else repr(v))
                       for k, v in base._init_kwargs.items()},
        "seed": seed,
        "steps": steps,
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "termination": info.get("termination", ""),
        "quadsmc_gym_version": __version__,
    }
    return FlightLog(**arrays, meta=meta)
