"""Wind fields: ``velocity(t, pos) -> (N, 3)`` air velocity in world NED, m/s.

Every field is a :class:`WindField`; fields add with ``+`` (the field of a sum is the sum of the
fields). Stochastic fields draw from a ``numpy.random.Generator`` seeded through :meth:`reset`.

This module holds the base class and the simple analytic fields (:class:`NoWind`,
:class:`Constant`, :class:`Gust`, :class:`Sinusoid`, :class:`SumField`). The fan jet lives in
:mod:`quadsmc_gym.world.fan`, the chamber turbulence and recirculation in
:mod:`quadsmc_gym.world.turbulence`.

Calling convention shared by every field: ``t`` is the time in s, a float (every vehicle at the
same time) or an (N,) array of per-vehicle times (finite), and ``pos`` the (N, 3) NED positions in
m (finite; a NaN raises ValueError). The plants pass each vehicle's *episode* time (the time since
that vehicle's last reset, :attr:`AnalyticPlant.episode_t`): a vehicle reset in the middle of a
batch sees a time-dependent field (a gust, a fan's spin-up) from its own start, exactly as a
vehicle alone would. Stateful fields advance their state from one call's ``t`` to the next, per
vehicle, so within one episode (between two resets of that vehicle) its ``t`` must be
non-decreasing; calling twice with the same ``t`` returns the same value.

Resets: ``reset(n, seed, ids=None)`` restarts all n rows (``ids=None``) or only rows ``ids``
(a partial reset: the vector env's autoreset), the other rows untouched. Stochastic fields give
every vehicle its own counter-based stream (:class:`~quadsmc_gym.random_streams.VehicleStreams`),
so a vehicle's air does not depend on the batch it flies in. ``seed``: None, an int, a
``SeedSequence``, a ``Generator``, a ``VehicleStreams`` or a sequence of per-row seeds (one per
reset row; :func:`~quadsmc_gym.random_streams.seed_keys`).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from quadsmc_gym.jit import Kernel, inline, njit
from quadsmc_gym.random_streams import VehicleStreams

__all__ = ["Constant", "Gust", "NoWind", "Sinusoid", "SumField", "WindField", "as_pos",
           "as_times", "check_ids", "check_pos", "check_time", "npmax", "npmin", "reset_field",
           "supports_partial_reset"]

_F64 = np.dtype(np.float64)

Time = float | np.ndarray
"""A time argument: a float (s) or an (N,) array of per-vehicle times (s)."""


class WindField:
    """Base class of wind fields.

    Subclasses implement :meth:`velocity`. :meth:`reset` restarts any internal state (for a
    stochastic field: its random streams) for ``n`` vehicles from ``seed``, or for rows ``ids``
    only. A stochastic field sets ``vehicle_streams = True`` when it accepts a
    :class:`~quadsmc_gym.random_streams.VehicleStreams` as ``seed`` (one stream per reset row);
    :class:`SumField` then hands it per-vehicle child streams, and other fields a
    ``Generator``.
    """

    vehicle_streams: ClassVar[bool] = False

    def reset(self, n: int, seed: Any = None, ids: np.ndarray | None = None) -> None:
        """Restart internal state for ``n`` vehicles, or for rows ``ids`` only (deterministic
        fields ignore it)."""

    def velocity(self, t: Time, pos: np.ndarray) -> np.ndarray:
        """Air velocity (N, 3), world NED, m/s, at time ``t`` (s, float or (N,)) and positions
        ``pos`` (N, 3)."""
        raise NotImplementedError

    def velocity_after(self, other: WindField, t: Time, pos: np.ndarray) -> np.ndarray | None:
        """``other.velocity(t, pos) + self.velocity(t, pos)`` (0 + other + self, in that order)
        in one pass, where this field can make it cheaper than the two calls (e.g. turbulence
        that evaluates its fan jet anyway); None: it cannot. :class:`SumField` of two fields
        asks its second field."""
        return None

    def kernel(self) -> Kernel | None:
        """The compiled per-tick velocity of this field, or None where there is none (then the
        closed-loop driver calls :meth:`velocity`). Its convention:
        ``fn(pos (N, 3), times (N,) or (0,), t, out (N, 3), *args) -> int`` (0: ok; else the
        input was bad and nothing moved): the numbers of ``velocity(times or t, pos)``."""
        return None

    def kernel_after(self, other: WindField) -> Kernel | None:
        """:meth:`kernel` of ``other + self`` in one pass, as :meth:`velocity_after`."""
        return None

    def __add__(self, other: WindField) -> SumField:
        if not isinstance(other, WindField):
            return NotImplemented
        return SumField((self, other))


_NO_TIMES = np.zeros(0)


@inline
def npmax(a, b):  # type: ignore[no-untyped-def]
    """``np.maximum`` of two floats (NaN propagates; equal values give b)."""
    if a != a:
        return a
    return a if a > b else b


@inline
def npmin(a, b):  # type: ignore[no-untyped-def]
    """``np.minimum`` of two floats (NaN propagates; equal values give b)."""
    if a != a:
        return a
    return a if a < b else b


@njit
def _all_finite(a):  # type: ignore[no-untyped-def]
    """``np.isfinite(a).all()`` of a 2-D float64 array."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


def as_pos(pos: Any) -> np.ndarray:
    """Positions for a compiled field: a float64 (N, 3) ndarray passes as it is (its finiteness
    is the compiled function's check); anything else goes through :func:`check_pos`."""
    if type(pos) is np.ndarray and pos.dtype is _F64 and pos.ndim == 2 and pos.shape[1] == 3:
        return pos
    return check_pos(pos)


def as_times(t: Any, n: int) -> tuple[float, np.ndarray]:
    """A time argument as the compiled fields take it: ``(t, empty)`` for one clock (s),
    ``(0.0, t)`` for (n,) per-vehicle clocks (float64; finiteness of an array is the compiled
    function's check). Other forms go through :func:`check_time` (which raises)."""
    if type(t) is float or type(t) is int:
        tf = float(t)
        if math.isfinite(tf):
            return tf, _NO_TIMES
    elif type(t) is np.ndarray and t.dtype is _F64 and t.shape == (n,):
        return 0.0, t
    tt = check_time(t, n)
    if isinstance(tt, np.ndarray):
        return 0.0, np.ascontiguousarray(tt, dtype=np.float64)
    return float(tt), _NO_TIMES


def check_pos(pos: np.ndarray) -> np.ndarray:
    """Validate positions: a finite float (N, 3) array, else ValueError."""
    p = np.asarray(pos, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {p.shape}")
    if not _finite(p):
        raise ValueError(f"positions contain a non-finite value: {p[~np.isfinite(p)][0]!r}")
    return p


def _finite(p: np.ndarray) -> bool:
    if p.dtype is _F64:
        return bool(_all_finite(p))
    return bool(np.isfinite(p).all())


_check_pos = check_pos


def check_time(t: Time, n: int | None = None) -> Time:
    """Validate a time: a finite float, or a finite 1-D float array (one time per vehicle, of
    length ``n`` when given); else ValueError. A scalar comes back as a float."""
    if isinstance(t, np.ndarray) and t.ndim > 0:
        arr = np.asarray(t, dtype=float)
        if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
            raise ValueError(f"time t must be a float or an (N,) array of per-vehicle times"
                             f"{'' if n is None else f' with N = {n}'}, got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"time t contains a non-finite value: {arr[~np.isfinite(arr)][0]!r}")
        return arr
    try:
        tf = float(t)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"time t = {t!r} must be a finite number of seconds") from exc
    if not math.isfinite(tf):
        raise ValueError(f"time t = {t!r} must be a finite number of seconds")
    return tf


def check_ids(ids: Any, n: int) -> np.ndarray:
    """Validate row indices of a partial reset: unique ints in [0, n), as an (M,) intp array."""
    arr = np.asarray(ids)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise ValueError(f"ids mask must have shape ({n},), got {arr.shape}")
        return np.flatnonzero(arr)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"ids = {ids!r} must be integer row indices")
    r = arr.astype(np.intp).reshape(-1)
    if r.size and (r.min() < 0 or r.max() >= n):
        raise ValueError(f"ids = {r.tolist()} must be row indices in [0, {n})")
    if np.unique(r).size != r.size:
        raise ValueError(f"ids = {r.tolist()} must not repeat a row")
    return r


def supports_partial_reset(f: WindField) -> bool:
    """Whether ``f.reset`` takes the ``ids`` keyword (partial resets)."""
    try:
        return "ids" in inspect.signature(f.reset).parameters
    except (TypeError, ValueError):
        return False


def reset_field(f: WindField, n: int, seed: Any, ids: np.ndarray | None = None) -> None:
    """``f.reset(n, seed[, ids=ids])``, with a clear error for a field that cannot reset a
    subset of its rows."""
    if ids is None:
        f.reset(n, seed)
        return
    if not supports_partial_reset(f):
        raise ValueError(f"wind field {type(f).__name__} cannot reset a subset of vehicles: its "
                         "reset(n, seed) has no 'ids' keyword (needed by partial plant resets "
                         "and the vector env's autoreset); add reset(n, seed, ids=None)")
    f.reset(n, seed, ids=ids)


def _times(t: Time, n: int) -> np.ndarray:
    """A validated time as an (n,) float array."""
    tt = check_time(t, n)
    return tt if isinstance(tt, np.ndarray) else np.full(n, tt)


def _vec3(owner: str, value: tuple[float, float, float]) -> None:
    if len(value) != 3 or not np.isfinite(np.asarray(value, dtype=float)).all():
        raise ValueError(f"{owner} must be 3 finite components, got {value!r}")


@dataclass(frozen=True)
class NoWind(WindField):
    """Still air."""

    def velocity(self, t: Time, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        check_time(t, p.shape[0])
        return np.zeros_like(p)

    def kernel(self) -> Kernel:
        return Kernel(still_air_kernel, ())


@njit
def still_air_kernel(pos: np.ndarray, times: np.ndarray, t: float, out: np.ndarray) -> int:
    """:class:`NoWind`'s kernel (:meth:`WindField.kernel`): zeros."""
    out[:] = 0.0
    return 0


@dataclass(frozen=True)
class Constant(WindField):
    """Uniform, steady wind ``v`` (3,), world NED, m/s."""

    v: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _vec3("Constant wind v", self.v)

    def velocity(self, t: Time, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        check_time(t, p.shape[0])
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

    def _edge(self, s: np.ndarray) -> np.ndarray:
        s = np.clip(s, 0.0, 1.0)
        return 0.5 * (1.0 - np.cos(np.pi * s)) if self.shape == "1-cos" else s

    def profile(self, t: Time) -> Time:
        """The gust envelope g(t) in [0, 1]: a float for a float t, (N,) for (N,) times."""
        t = check_time(t)
        g = self._profile(np.atleast_1d(t))
        return g if isinstance(t, np.ndarray) else float(g[0])

    def _profile(self, t: np.ndarray) -> np.ndarray:
        fall = self.rise_time if self.fall_time is None else self.fall_time
        tau = t - self.t_start
        g = np.zeros(t.shape)
        rising = (tau >= 0.0) & (tau < self.rise_time)
        if rising.any():
            g[rising] = self._edge(tau[rising] / self.rise_time)
        tau2 = tau - self.rise_time
        g[(tau >= self.rise_time) & (tau2 <= self.hold_time)] = 1.0
        tau3 = tau2 - self.hold_time
        falling = (tau2 > self.hold_time) & (tau3 < fall)
        if falling.any():
            g[falling] = 1.0 - self._edge(tau3[falling] / fall)
        return g

    def velocity(self, t: Time, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        g = self._profile(_times(t, p.shape[0]))
        return g[:, None] * np.asarray(self.amplitude, dtype=float)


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

    def velocity(self, t: Time, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        s = np.sin(2.0 * math.pi * self.frequency_hz * _times(t, p.shape[0]) + self.phase)
        return np.asarray(self.mean, dtype=float) + s[:, None] * np.asarray(self.amplitude,
                                                                             dtype=float)


@dataclass(frozen=True)
class SumField(WindField):
    """The sum of several fields."""

    fields: tuple[WindField, ...] = field(default_factory=tuple)
    vehicle_streams: ClassVar[bool] = True

    def child_seeds(self, n_rows: int, seed: Any) -> list[Any]:
        """The seed each field gets from ``reset`` for ``n_rows`` reset rows: child ``j`` of the
        per-vehicle streams of ``seed`` (``VehicleStreams.spawn(j)``), so adding a field never
        changes the draws of the others and a vehicle's draws depend on its own seed only;
        fields without ``vehicle_streams`` get a ``Generator`` seeded from those child keys."""
        root = VehicleStreams.from_seed(seed, n_rows)
        out: list[Any] = []
        for j, f in enumerate(self.fields):
            child = root.spawn(j)
            out.append(child if f.vehicle_streams
                       else np.random.default_rng(child.keys.tolist()))
        return out

    def reset(self, n: int, seed: Any = None, ids: np.ndarray | None = None) -> None:
        rows = n if ids is None else check_ids(ids, n).size
        for f, s in zip(self.fields, self.child_seeds(rows, seed), strict=True):
            reset_field(f, n, s, None if ids is None else np.asarray(ids))

    def __post_init__(self) -> None:
        for f in self.fields:
            if not isinstance(f, WindField):
                raise ValueError(f"SumField.fields must be WindField instances, got {f!r}")

    def kernel(self) -> Kernel | None:
        fs = self.fields
        return fs[1].kernel_after(fs[0]) if len(fs) == 2 else None

    def velocity(self, t: Time, pos: np.ndarray) -> np.ndarray:
        fs = self.fields
        if len(fs) == 2:  # e.g. a fan + the turbulence around it: one pass (velocity_after)
            v = fs[1].velocity_after(fs[0], t, pos)
            if v is not None:
                return v
        p = _check_pos(pos)
        out = np.zeros_like(p)
        for f in fs:
            out += f.velocity(t, p)
        return out

    def __add__(self, other: WindField) -> SumField:
        if not isinstance(other, WindField):
            return NotImplemented
        return SumField((*self.fields, other))
