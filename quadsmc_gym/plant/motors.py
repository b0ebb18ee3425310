"""ESC and motor model shared by both plants: a 400 Hz PWM latch, then a first-order lag.

The flight controller issues a command every control tick (250 Hz). The ESC latches the newest
command at each PWM edge (every 1 / pwm_rate_hz s), so a command reaches the motor 0-2.5 ms after
it is issued. The motor factor then follows the latched value with time constant ``tau``:
``u(t + dt) = u(t) + (latched - u(t)) (1 - exp(-dt / tau))`` (exact for a held input). Both plants
call :meth:`MotorModel.advance` once per physics substep and apply thrust ``Tmax u`` over that
substep, so their motor dynamics are the same by construction.

Times may be per vehicle: ``t_tick`` and ``t_sub`` are floats or (N,) arrays. The plants pass
each vehicle's episode time, so the latch's phase (PWM edges every 2.5 ms against 4 ms ticks)
restarts with the vehicle: a vehicle reset in the middle of a batch meets the same edges as a
vehicle alone. :meth:`MotorModel.reset` can restart a subset of rows (``ids``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MotorModel"]

_EDGE_EPS = 1e-9  # s: a substep that starts on a PWM edge sees that edge


class MotorModel:
    """Batched PWM latch + first-order motor lag for N vehicles x 4 motors.

    Args:
        n: number of vehicles.
        tau: motor time constant, s, scalar or (N,).
        pwm_rate_hz: ESC latch rate, Hz; None or 0 latches every substep (no latch delay).
    """

    def __init__(self, n: int, tau: float | np.ndarray, pwm_rate_hz: float | None) -> None:
        self.n = int(n)
        self.tau = np.broadcast_to(np.asarray(tau, dtype=float), (self.n,)).copy()
        if (self.tau <= 0).any() or not np.isfinite(self.tau).all():
            raise ValueError(f"motor time constant must be finite and > 0, got {self.tau}")
        if pwm_rate_hz is not None and pwm_rate_hz < 0:
            raise ValueError(f"pwm_rate_hz must be >= 0 or None, got {pwm_rate_hz}")
        self.pwm_period = 1.0 / pwm_rate_hz if pwm_rate_hz else 0.0
        self.u = np.zeros((self.n, 4))
        self._prev_cmd = np.zeros((self.n, 4))

    def reset(self, u0: np.ndarray, ids: np.ndarray | None = None) -> None:
        """Set the motor factors and the previously latched command to ``u0``: (N, 4) for all
        rows, or (len(ids), 4) for rows ``ids`` only."""
        if ids is None:
            self.u = np.array(u0, dtype=float).reshape(self.n, 4)
            self._prev_cmd = self.u.copy()
            return
        rows = np.asarray(ids, dtype=np.intp).reshape(-1)
        v = np.array(u0, dtype=float).reshape(rows.size, 4)
        self.u[rows] = v
        self._prev_cmd[rows] = v

    def latched(self, cmd: np.ndarray, t_tick: float | np.ndarray,
                t_sub: float | np.ndarray) -> np.ndarray:
        """The command the ESC holds at time ``t_sub`` when ``cmd`` was issued at ``t_tick``
        (s; floats, or (N,) per-vehicle times)."""
        if self.pwm_period == 0.0:
            return cmd
        p = self.pwm_period
        if not isinstance(t_tick, np.ndarray) and not isinstance(t_sub, np.ndarray):
            # one clock for all vehicles (the same IEEE operations as the array path)
            last = math.floor((float(t_sub) + _EDGE_EPS) / p) * p
            return cmd if last >= float(t_tick) - _EDGE_EPS else self._prev_cmd
        new = np.floor((np.add(t_sub, _EDGE_EPS)) / p) * p >= np.subtract(t_tick, _EDGE_EPS)
        new = np.broadcast_to(new, (self.n,))
        if new.all():
            return cmd
        if not new.any():
            return self._prev_cmd
        return np.where(new[:, None], cmd, self._prev_cmd)

    def lag_factor(self, dt: float) -> np.ndarray:
        """The lag's step factor ``1 - exp(-dt / tau)`` (N,) for a step of ``dt`` s (the number
        :meth:`advance` uses; compiled per-tick paths precompute it with this method)."""
        return -np.expm1(-dt / self.tau)

    def advance(self, target: np.ndarray, dt: float) -> np.ndarray:
        """Move the motor factors toward ``target`` (N, 4) over ``dt`` s; return them (N, 4)."""
        alpha = self.lag_factor(dt)[:, None]
        self.u = self.u + (target - self.u) * alpha
        return self.u

    def end_tick(self, cmd: np.ndarray) -> None:
        """Record the command of the finished tick (the one the latch holds until its next edge)."""
        self._prev_cmd = np.array(cmd, dtype=float, copy=True)
