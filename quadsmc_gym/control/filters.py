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

from quadsmc_gym.control.base import as_records
from quadsmc_gym.jit import inline, njit

__all__ = ["FILTER_FIELDS", "LowPass", "SetpointFilter", "filter_channel", "filter_constants",
           "filter_state_dtype", "lowpass_step"]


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
    """Second-order setpoint filter with exact discretisation, N vehicles x k channels.

    Args:
        bandwidth_hz: natural frequency wn / (2 pi), Hz.
        zeta: damping ratio.
        dt: update period, s.
        width: k, the number of filtered channels per vehicle.

    Constants: the (1,) record ``_c`` (:data:`FILTER_FIELDS`); state: the (N,) record array
    ``_state`` (x, xd of width k and a started flag), updated in place by :meth:`update` and by
    the SMC's tick (:func:`filter_channel`).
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
        self._c = filter_constants(self)
        self._dtype = filter_state_dtype(self.width)
        self.reset(1)

    def reset(self, n: int) -> None:
        """Forget every vehicle's state; the next update starts at rest on its input."""
        self._state = as_records(np.zeros(n, dtype=self._dtype))

    @property
    def x(self) -> np.ndarray:
        """Filtered setpoint (N, k)."""
        return self._state["x"]

    @property
    def xd(self) -> np.ndarray:
        """Its first derivative (N, k), per s."""
        return self._state["xd"]

    def update(self, u: np.ndarray, active: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one tick with input u (N, k); return fresh (x, x_d, x_dd), each (N, k).

        Rows where ``active`` (N,) is False keep their state (their output is the held state).
        A row's first update after reset starts the filter at rest on its input.
        """
        n = self._state.shape[0]
        uu = np.ascontiguousarray(u, dtype=float)
        if uu.shape != (n, self.width):
            raise ValueError(f"u must have shape {(n, self.width)}, got {uu.shape}")
        act = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        out = np.empty((3, n, self.width))
        _update_batch(self._c, self._state, uu, np.ascontiguousarray(act), out)
        return out[0], out[1], out[2]


_F8 = np.float64
FILTER_FIELDS = [
    ("phi", _F8, (2, 2)),   # transition matrix of (x - u, x_d) over one tick
    ("wn2", _F8),           # wn^2, 1/s^2
    ("zw2", _F8),           # 2 zeta wn, 1/s
]
"""The setpoint filter's constants: fields of its (and the SMC's) constant record."""


def filter_state_dtype(width: int) -> np.dtype:
    """One vehicle's filter state: x, x_d (width,) and a started flag."""
    return np.dtype([("x", _F8, (width,)), ("xd", _F8, (width,)), ("started", np.bool_)],
                    align=True)


def filter_constants(f: SetpointFilter, c: np.ndarray | None = None) -> np.ndarray:
    """Fill the :data:`FILTER_FIELDS` of the (1,) record c (default a new one) from f."""
    if c is None:
        c = as_records(np.zeros(1, dtype=np.dtype(FILTER_FIELDS, align=True)))
    c["phi"] = f.phi
    c["wn2"] = f.wn ** 2
    c["zw2"] = 2.0 * f.zeta * f.wn
    return c


@inline
def filter_channel(c: np.void, f: np.void, k: int, u: float,
                   active: bool) -> tuple[float, float, float]:
    """Channel k of one vehicle's filter state f for one tick with input u: (x, x_d, x_dd).

    ``active`` False holds the state (output: the held state, driven by u = x). The caller
    sets ``f.started = True`` after the vehicle's channels ran (the first update starts at rest
    on u)."""
    x, xd = f.x[k], f.xd[k]
    if active:
        if f.started:
            dx = x - u
            x, xd = u + c.phi[0, 0] * dx + c.phi[0, 1] * xd, c.phi[1, 0] * dx + c.phi[1, 1] * xd
        else:
            x, xd = u, 0.0
        f.x[k] = x
        f.xd[k] = xd
    else:
        u = x
    return x, xd, c.wn2 * (u - x) - c.zw2 * xd


@njit
def _update_batch(c: np.ndarray, fs: np.ndarray, u: np.ndarray, active: np.ndarray,
                  out: np.ndarray) -> None:
    cc = c[0]
    for i in range(u.shape[0]):
        f = fs[i]
        for k in range(u.shape[1]):
            out[0, i, k], out[1, i, k], out[2, i, k] = filter_channel(cc, f, k, u[i, k],
                                                                      active[i])
        if active[i]:
            f.started = True


@inline
def lowpass_step(y: float, u: float, alpha: float) -> float:
    """One tick of the first-order low-pass: y + alpha (u - y)."""
    return y + alpha * (u - y)


@njit
def _lowpass_batch(y: np.ndarray, u: np.ndarray, alpha: float, active: np.ndarray,
                   out: np.ndarray) -> None:
    for i in range(u.shape[0]):
        for k in range(u.shape[1]):
            out[i, k] = lowpass_step(y[i, k], u[i, k], alpha) if active[i] else y[i, k]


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
        uu = np.ascontiguousarray(u, dtype=float)
        if self.y is None:
            self.y = uu.copy()
            return self.y
        act = np.ones(uu.shape[0], dtype=bool) if active is None else np.asarray(active, bool)
        out = np.empty_like(uu)
        _lowpass_batch(self.y, uu, self.alpha, np.ascontiguousarray(act), out)
        self.y = out
        return self.y
