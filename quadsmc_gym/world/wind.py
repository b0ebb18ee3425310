"""Wind fields: ``velocity(t, pos) -> (N, 3)`` air velocity in world NED, m/s.

Every field is a :class:`WindField`; fields add with ``+`` (the field of a sum is the sum of the
fields). Stochastic fields draw from a ``numpy.random.Generator`` seeded through :meth:`reset`.

This module holds the base class and the simple analytic fields (:class:`NoWind`,
:class:`Constant`, :class:`Gust`, :class:`Sinusoid`, :class:`SumField`). The fan jet lives in
:mod:`quadsmc_gym.world.fan`, the chamber turbulence and recirculation in
:mod:`quadsmc_gym.world.turbulence`.

Calling convention shared by every field: ``t`` is the simulation time in s (finite), ``pos``
the (N, 3) NED positions in m (finite; a NaN raises ValueError). Stateful fields advance their
state from one call's ``t`` to the next, so within one episode (between two resets) ``t`` must be
non-decreasing; calling twice with the same ``t`` returns the same value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Constant", "Gust", "NoWind", "Sinusoid", "SumField", "WindField", "check_pos",
           "check_time"]


class WindField:
    """Base class of wind fields.

    Subclasses implement :meth:`velocity`. :meth:`reset` restarts any internal state (for a
    stochastic field: its random stream) for ``n`` vehicles from ``seed``.
    """

    def reset(self, n: int, seed: int | np.random.Generator | None = None) -> None:
        """Restart internal state for ``n`` vehicles (deterministic fields ignore it)."""

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        """Air velocity (N, 3), world NED, m/s, at time ``t`` [s] and positions ``pos`` (N, 3)."""
        raise NotImplementedError

    def __add__(self, other: WindField) -> SumField:
        if not isinstance(other, WindField):
            return NotImplemented
        return SumField((self, other))


def check_pos(pos: np.ndarray) -> np.ndarray:
    """Validate positions: a finite float (N, 3) array, else ValueError."""
    p = np.asarray(pos, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"positions contain a non-finite value: {p[~np.isfinite(p)][0]!r}")
    return p


_check_pos = check_pos


def check_time(t: float) -> float:
    """Validate a time: a finite float, else ValueError."""
    try:
        tf = float(t)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"time t = {t!r} must be a finite number of seconds") from exc
    if not math.isfinite(tf):
        raise ValueError(f"time t = {t!r} must be a finite number of seconds")
    return tf


def _vec3(owner: str, value: tuple[float, float, float]) -> None:
    if len(value) != 3 or not np.isfinite(np.asarray(value, dtype=float)).all():
        raise ValueError(f"{owner} must be 3 finite components, got {value!r}")


@dataclass(frozen=True)
class NoWind(WindField):
    """Still air."""

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        check_time(t)
        return np.zeros_like(_check_pos(pos))


@dataclass(frozen=True)
class Constant(WindField):
    """Uniform, steady wind ``v`` (3,), world NED, m/s."""

    v: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _vec3("Constant wind v", self.v)

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        check_time(t)
        p = _check_pos(pos)
        return np.broadcast_to(np.asarray(self.v, dtype=float), p.shape).copy()


GUST_SHAPES = ("1-cos", "ramp")


@dataclass(frozen=True)
class Gust(WindField):
    """A uniform discrete gust: rise, hold, fall, NED m/s.

    ``v(t) = amplitude * g(t)`` with ``g`` rising from 0 to 1 over ``rise_time`` starting at
    ``t_start``, holding 1 for ``hold_time`` (``math.inf``: stays, the MIL-F-8785C discrete-gust
    "step" shape), then falling back to 0 over ``fall_time`` (None: equal to ``rise_time``).
    The edges are ``(1 - cos(pi s)) / 2`` (``shape="1-cos"``, the standard discrete gust of
    MIL-F-8785C / FAR 25.341 with zero slope at both ends) or linear (``shape="ramp"``), with
    ``s`` in [0, 1] the fraction of the edge. A zero rise or fall time is a step.

    Attributes:
        amplitude: peak gust velocity (3,), world NED, m/s.
        t_start: start of the rise, s.
        rise_time: duration of the rising edge, s (>= 0).
        hold_time: duration at the peak, s (>= 0, may be inf).
        fall_time: duration of the falling edge, s (>= 0), or None for ``rise_time``.
        shape: ``"1-cos"`` or ``"ramp"``.
    """

    amplitude: tuple[float, float, float] = (-3.0, 0.0, 0.0)
    t_start: float = 1.0
    rise_time: float = 0.5
    hold_time: float = 0.0
    fall_time: float | None = None
    shape: str = "1-cos"

    def __post_init__(self) -> None:
        _vec3("Gust amplitude", self.amplitude)
        if not math.isfinite(self.t_start):
            raise ValueError(f"Gust.t_start = {self.t_start!r} must be finite")
        fall = self.rise_time if self.fall_time is None else self.fall_time
        for name, v in (("rise_time", self.rise_time), ("fall_time", fall)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"Gust.{name} = {v!r} must be finite and >= 0")
        if not (self.hold_time >= 0):  # inf allowed, NaN refused
            raise ValueError(f"Gust.hold_time = {self.hold_time!r} must be >= 0 (inf allowed)")
        if self.shape not in GUST_SHAPES:
            raise ValueError(f"Gust.shape = {self.shape!r}; allowed: {', '.join(GUST_SHAPES)}")

    def _edge(self, s: float) -> float:
        s = min(max(s, 0.0), 1.0)
        return 0.5 * (1.0 - math.cos(math.pi * s)) if self.shape == "1-cos" else s

    def profile(self, t: float) -> float:
        """The gust envelope g(t) in [0, 1]."""
        t = check_time(t)
        fall = self.rise_time if self.fall_time is None else self.fall_time
        tau = t - self.t_start
        if tau < 0.0:
            return 0.0
        if tau < self.rise_time:
            return self._edge(tau / self.rise_time)
        tau -= self.rise_time
        if tau <= self.hold_time:
            return 1.0
        tau -= self.hold_time
        if tau < fall:
            return 1.0 - self._edge(tau / fall)
        return 0.0

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        g = self.profile(t)
        return np.broadcast_to(g * np.asarray(self.amplitude, dtype=float), p.shape).copy()


@dataclass(frozen=True)
class Sinusoid(WindField):
    """A uniform oscillating wind ``mean + amplitude * sin(2 pi f t + phase)``, NED m/s.

    Attributes:
        amplitude: (3,) per-axis amplitude, m/s.
        frequency_hz: oscillation frequency, Hz (> 0).
        phase: phase at t = 0, rad (the same on every axis).
        mean: (3,) steady part, m/s.
    """

    amplitude: tuple[float, float, float] = (1.0, 0.0, 0.0)
    frequency_hz: float = 0.5
    phase: float = 0.0
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _vec3("Sinusoid amplitude", self.amplitude)
        _vec3("Sinusoid mean", self.mean)
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise ValueError(f"Sinusoid.frequency_hz = {self.frequency_hz!r} must be finite, > 0")
        if not math.isfinite(self.phase):
            raise ValueError(f"Sinusoid.phase = {self.phase!r} must be finite")

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        s = math.sin(2.0 * math.pi * self.frequency_hz * check_time(t) + self.phase)
        v = np.asarray(self.mean, dtype=float) + s * np.asarray(self.amplitude, dtype=float)
        return np.broadcast_to(v, p.shape).copy()


@dataclass(frozen=True)
class SumField(WindField):
    """The sum of several fields."""

    fields: tuple[WindField, ...] = field(default_factory=tuple)

    def reset(self, n: int, seed: int | np.random.Generator | None = None) -> None:
        # One child stream per field, spawned from the seed, so adding a field never changes the
        # draws of the others.
        children = np.random.default_rng(seed).spawn(len(self.fields))
        for f, rng in zip(self.fields, children, strict=True):
            f.reset(n, rng)

    def __post_init__(self) -> None:
        for f in self.fields:
            if not isinstance(f, WindField):
                raise ValueError(f"SumField.fields must be WindField instances, got {f!r}")

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        out = np.zeros_like(p)
        for f in self.fields:
            out += f.velocity(t, p)
        return out

    def __add__(self, other: WindField) -> SumField:
        if not isinstance(other, WindField):
            return NotImplemented
        return SumField((*self.fields, other))
