"""Filters used by the controllers, batched over vehicles and reset-safe.

:class:`SetpointFilter` -- the command filter of the SMC's attitude setpoints. The attitude laws
(A14-A29) need the first and second time derivatives of phi_des and theta_des, which come out of
the position laws through A8 and are not known analytically (they depend on the sliding
variables, the saturation and the measured yaw). A second-order low-pass

    x_dd = wn^2 (u - x) - 2 zeta wn x_d

driven by the raw setpoint u yields a smooth setpoint x and its exact derivatives x_d, x_dd (the
filter's own states, no numerical differencing). It is discretised exactly for an input held over
one tick (s_{k+1} = Phi s_k + (I - Phi) (u, 0)), so it is stable for every wn dt, and its steady
state is x = u with zero derivatives. The controller uses x (not u) as the attitude setpoint, so
setpoint, rate and acceleration are mutually consistent. Delay at low frequency: 2 zeta / wn.

:class:`LowPass` -- first-order low-pass (the PID's derivative-on-measurement filter).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LowPass", "SetpointFilter"]


def _expm2(a: np.ndarray) -> np.ndarray:
    """Matrix exponential of a 2x2 matrix (scaling and squaring of a Taylor series)."""
    norm = float(np.abs(a).sum(axis=1).max())
    k = max(0, math.ceil(math.log2(norm)) + 4) if norm > 0 else 0
    b = a / (2.0 ** k)
    out = np.eye(2)
    term = np.eye(2)
    for i in range(1, 16):
        term = term @ b / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


class SetpointFilter:
    """Second-order command filter for (N, k) setpoints, with derivatives.

    Args:
        bandwidth_hz: natural frequency wn / (2 pi), Hz.
        zeta: damping ratio.
        dt: update period, s.
        width: k, the number of filtered channels per vehicle.
    """

    def __init__(self, bandwidth_hz: float, zeta: float, dt: float, width: int) -> None:
        if not (bandwidth_hz > 0 and zeta > 0 and dt > 0 and width > 0):
            raise ValueError("SetpointFilter needs bandwidth_hz, zeta, dt, width > 0, got "
                             f"{bandwidth_hz}, {zeta}, {dt}, {width}")
        self.wn = 2.0 * math.pi * float(bandwidth_hz)
        self.zeta = float(zeta)
        self.dt = float(dt)
        self.width = int(width)
        a = np.array([[0.0, 1.0], [-self.wn ** 2, -2.0 * self.zeta * self.wn]])
        self.phi = _expm2(a * self.dt)
        self.reset(1)

    def reset(self, n: int) -> None:
        """Forget every vehicle's state; the next update starts at rest on its input."""
        # one (N, 2 k + 1) state array: x, x_d and a started flag (the SMC's compiled tick
        # updates it in place; the attributes x, xd are views of it)
        self._buf = np.zeros((n, 2 * self.width + 1))

    @property
    def x(self) -> np.ndarray:
        """Filtered setpoint (N, k)."""
        return self._buf[:, :self.width]

    @property
    def xd(self) -> np.ndarray:
        """Its first derivative (N, k), per s."""
        return self._buf[:, self.width:2 * self.width]

    @property
    def _started(self) -> np.ndarray:
        return self._buf[:, 2 * self.width] != 0.0

    def update(self, u: np.ndarray, active: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one tick with input u (N, k); return (x, x_d, x_dd), each (N, k).

        Rows where ``active`` (N,) is False keep their state (their output is the held state).
        A row's first update after reset starts the filter at rest on its input.
        """
        n = self._buf.shape[0]
        act = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        started = self._started
        new = act & ~started
        p = self.phi
        x0, xd0 = self.x, self.xd
        dx = x0 - u
        x1 = u + p[0, 0] * dx + p[0, 1] * xd0
        xd1 = p[1, 0] * dx + p[1, 1] * xd0
        x1 = np.where(new[:, None], u, x1)
        xd1 = np.where(new[:, None], 0.0, xd1)
        x = np.where(act[:, None], x1, x0)
        xd = np.where(act[:, None], xd1, xd0)
        # a fresh state array: arrays returned by earlier updates are never overwritten
        self._buf = np.concatenate([x, xd, (started | act)[:, None].astype(float)], axis=1)
        uu = np.where(act[:, None], u, x)
        xdd = self.wn ** 2 * (uu - x) - 2.0 * self.zeta * self.wn * xd
        return x, xd, xdd


class LowPass:
    """First-order low-pass y_dot = (u - y) wc, exact for a held input; (N, k) batched.

    Args:
        cutoff_hz: cutoff frequency, Hz (<= 0 disables the filter: y = u).
        dt: update period, s.
    """

    def __init__(self, cutoff_hz: float, dt: float) -> None:
        self.alpha = 1.0 if cutoff_hz <= 0 else -math.expm1(-2.0 * math.pi * cutoff_hz * dt)
        self.y: np.ndarray | None = None

    def reset(self) -> None:
        self.y = None

    def update(self, u: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """Filter u (N, k); the first call starts at y = u. Inactive rows are held."""
        if self.y is None:
            self.y = np.array(u, dtype=float)
            return self.y
        y = self.y + self.alpha * (u - self.y)
        if active is not None:
            y = np.where(np.asarray(active, dtype=bool)[:, None], y, self.y)
        self.y = y
        return self.y
