"""Reference trajectories of the paper's experiments (section 4), with take-off and landing.

Every trajectory is a chain of segments with **analytic** position, velocity, acceleration, yaw,
yaw rate and yaw acceleration (world NED, m, m/s, m/s^2, rad, rad/s, rad/s^2). Corners are
blended with the minimum-jerk (quintic) smooth step ``s(x) = 10 x^3 - 15 x^4 + 6 x^5``, whose
first and second derivatives vanish at both ends, so position, velocity and acceleration are
continuous at every segment boundary (a controller with acceleration feed-forward sees no jump).
The only intended discontinuity is the step tests' step itself (see :class:`StepTest`).

Flight structure (paper-notes.md, "The experiments"): every flight starts landed at
``(x0, y0, -cm_height_landed)``, climbs to 1 m altitude (``z = -1``) at 0.1 m/s, holds a settle
period (``settle_s``, default 2 s), flies the manoeuvre, holds ``settle_s`` again and lands at
0.1 m/s straight down to ``z = -cm_height_landed``. Climb and descent are constant-rate with a
minimum-jerk velocity blend of ``blend_s`` (default 1 s) at each end; the 0.88 m climb of the S500
takes 0.88 / 0.1 + 1 = 9.8 s. After the end every trajectory holds its final (landed) point.

The manoeuvres:

* ``hover``: hold ``(0, 0, -1)``, yaw 0, for ``hold_s`` (default 30 s).
* ``rectangle``: a 30 cm x 30 cm square in the horizontal plane with one corner at the hover
  point, flown north (+x) first, then east (+y), south, west (clockwise seen from above), each
  side a 3 s minimum-jerk move, a 1 s hover at each corner, yaw 0, twice (32 s).
* ``figure8``: the lemniscate of Gerono ``x = 2R sin(th)``, ``y = R sin(2 th)`` about the hover
  point: two lobes, each 2R x 2R (the size of a circle of radius R = 0.3 m), one loop (both lobes)
  every 8 s, four loops. The phase ``th(t)`` ramps its rate from 0 to 2 pi / 8 s with a
  minimum-jerk blend over ``entry_s`` (default 4 s) at the start and back to 0 at the end (a
  smooth entry and exit from hover; 4 loops + 4 s = 36 s). Yaw faces the direction of travel (the
  path tangent, so it is defined at zero speed too): before the entry the vehicle turns in place
  from yaw 0 to the entry heading (45 deg) over ``align_s`` (default 3 s) and back afterwards.
  Peaks at R = 0.3 m, 8 s: speed 0.67 m/s, yaw rate 2.5 rad/s, yaw acceleration 4.2 rad/s^2.
* ``step`` (``axis`` = ``x``, ``y``, ``z`` or ``yaw``): from hover at ``(0, 0, -1)``, yaw 0, the
  reference jumps by +0.5 m north (x), +0.5 m east (y), 0.3 m *up* (z: altitude 1.0 -> 1.3 m, so
  NED z goes from -1.0 to -1.3) or 90 deg clockwise seen from above (yaw: +pi/2 in NED), then
  holds for ``hold_s`` (default 10 s). By default the step is a true step (position jumps, zero
  velocity/acceleration feed-forward), as in the paper's step-response tests and the PSO cost;
  ``transition_s > 0`` replaces it by a minimum-jerk move of that duration.

API: :class:`Trajectory` (``duration``, ``__call__(t, n=1) -> Reference``, ``sample(t) ->
TrajectorySample``, ``phases``), :class:`TrajectoryBatch` (N vehicles, each its own trajectory,
one :class:`Reference` per tick) and the registry :func:`make_trajectory`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from quadsmc_gym.contracts import Reference, reference_from_arrays
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = [
    "PAPER_TABLES",
    "REF_COLUMNS",
    "TRAJECTORY_NAMES",
    "Phase",
    "Reference",
    "ReferenceTable",
    "StepTest",
    "Trajectory",
    "TrajectoryBatch",
    "TrajectorySample",
    "figure8",
    "hover",
    "make_trajectory",
    "rectangle",
    "reference_from_rows",
    "step_test",
]


REF_COLUMNS = {"pos": slice(0, 3), "vel": slice(3, 6), "acc": slice(6, 9), "yaw": 9,
               "yaw_rate": 10, "yaw_acc": 11}
"""The columns of a reference row (12,): :class:`~quadsmc_gym.contracts.Reference`'s fields
flattened (NED m, m/s, m/s^2; yaw rad, rad/s, rad/s^2). The envs' observation, the reference
tables and the tuning flights all use this layout."""

PAPER_TABLES: dict[str, tuple[str, tuple[str, ...]]] = {
    "table2": ("hover", ("nominal", "weight_cm", "weight_offset", "wind", "wind_weight")),
    "table3": ("rectangle", ("nominal", "weight_cm", "weight_offset")),
    "table4": ("figure8", ("nominal", "weight_cm", "weight_offset")),
}
"""The paper's Tables 2-4: table id -> (trajectory, scenario names in the paper's column
order). The cells the report flies and stage 2's trajectory gate validates on."""


@dataclass(frozen=True)
class TrajectorySample:
    """A trajectory sampled at T times (leading axis is time, not vehicles).

    Attributes: t (T,) s; pos, vel, acc (T, 3) world NED m, m/s, m/s^2; yaw, yaw_rate, yaw_acc
    (T,) rad, rad/s, rad/s^2.
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acc: np.ndarray


@dataclass(frozen=True)
class Phase:
    """A named time window of a trajectory, s."""

    name: str
    t_start: float
    t_end: float


_Eval = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


# ---------------------------------------------------------------------- smooth-step helpers
def _smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk step s(x) = 10x^3 - 15x^4 + 6x^5 on [0, 1] and its first two derivatives."""
    x2 = x * x
    s = x2 * x * (10.0 + x * (-15.0 + 6.0 * x))
    ds = 30.0 * x2 * (1.0 + x * (-2.0 + x))
    dds = 60.0 * x * (1.0 + x * (-3.0 + 2.0 * x))
    return s, ds, dds


def _smoothstep_integral(x: np.ndarray) -> np.ndarray:
    """Integral of the smooth step from 0 to x: 2.5x^4 - 3x^5 + x^6 (0.5 at x = 1)."""
    x4 = x**4
    return x4 * (2.5 + x * (-3.0 + x))


def _rate_profile(t: np.ndarray, dist: float, rate: float,
                  blend: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Progress s(t) from 0 to ``dist`` at constant ``rate`` with minimum-jerk rate blends of
    ``blend`` s at both ends (duration dist / rate + blend); returns s, ds/dt, d2s/dt2."""
    total = dist / rate + blend
    t = np.clip(t, 0.0, total)
    s = rate * (t - 0.5 * blend)
    ds = np.full_like(t, rate)
    dds = np.zeros_like(t)
    up = t < blend
    if up.any():
        x = t[up] / blend
        sig, dsig, _ = _smoothstep(x)
        s[up] = rate * blend * _smoothstep_integral(x)
        ds[up] = rate * sig
        dds[up] = rate * dsig / blend
    down = t > total - blend
    if down.any():
        x = (total - t[down]) / blend
        sig, dsig, _ = _smoothstep(x)
        s[down] = dist - rate * blend * _smoothstep_integral(x)
        ds[down] = rate * sig
        dds[down] = -rate * dsig / blend
    return s, ds, dds


# ---------------------------------------------------------------------- segments
class _Segment:
    """A piece of trajectory on local time [0, duration]."""

    duration: float
    name: str = ""

    def eval(self, tau: np.ndarray) -> _Eval:  # pragma: no cover - interface
        raise NotImplementedError

    def end(self) -> tuple[np.ndarray, float]:
        """Final position (3,) and yaw."""
        p, _, _, y, _, _ = self.eval(np.array([self.duration]))
        return p[0], float(y[0])


class _Hold(_Segment):
    def __init__(self, pos: np.ndarray, yaw: float, duration: float, name: str = "hold"):
        self.pos = np.asarray(pos, dtype=float)
        self.yaw = float(yaw)
        self.duration = float(duration)
        self.name = name

    def eval(self, tau: np.ndarray) -> _Eval:
        m = tau.shape[0]
        z3 = np.zeros((m, 3))
        z = np.zeros(m)
        return np.tile(self.pos, (m, 1)), z3, z3.copy(), np.full(m, self.yaw), z, z.copy()


class _MinJerk(_Segment):
    """Rest-to-rest minimum-jerk move of position and yaw."""

    def __init__(self, p0: np.ndarray, p1: np.ndarray, yaw0: float, yaw1: float,
                 duration: float, name: str = "move"):
        self.p0 = np.asarray(p0, dtype=float)
        self.dp = np.asarray(p1, dtype=float) - self.p0
        self.yaw0 = float(yaw0)
        self.dyaw = float(yaw1) - self.yaw0
        self.duration = float(duration)
        self.name = name

    def eval(self, tau: np.ndarray) -> _Eval:
        T = self.duration
        s, ds, dds = _smoothstep(np.clip(tau / T, 0.0, 1.0))
        pos = self.p0 + s[:, None] * self.dp
        vel = (ds / T)[:, None] * self.dp
        acc = (dds / T**2)[:, None] * self.dp
        return (pos, vel, acc, self.yaw0 + self.dyaw * s, self.dyaw * ds / T,
                self.dyaw * dds / T**2)


class _Cruise(_Segment):
    """Straight line p0 -> p1 at constant speed with minimum-jerk speed blends, fixed yaw."""

    def __init__(self, p0: np.ndarray, p1: np.ndarray, speed: float, blend: float, yaw: float,
                 name: str = "cruise"):
        self.p0 = np.asarray(p0, dtype=float)
        d = np.asarray(p1, dtype=float) - self.p0
        self.dist = float(np.linalg.norm(d))
        if self.dist < speed * blend:
            raise ValueError(f"{name}: distance {self.dist:.3f} m is shorter than speed * blend = "
                             f"{speed * blend:.3f} m; lower blend_s or the rate")
        self.unit = d / self.dist
        self.speed = float(speed)
        self.blend = float(blend)
        self.yaw = float(yaw)
        self.duration = self.dist / self.speed + self.blend
        self.name = name

    def eval(self, tau: np.ndarray) -> _Eval:
        s, ds, dds = _rate_profile(tau, self.dist, self.speed, self.blend)
        m = tau.shape[0]
        z = np.zeros(m)
        return (self.p0 + s[:, None] * self.unit, ds[:, None] * self.unit,
                dds[:, None] * self.unit, np.full(m, self.yaw), z, z.copy())


class _FigureEight(_Segment):
    """Lemniscate of Gerono with a smooth phase ramp; yaw along the path tangent."""

    def __init__(self, center: np.ndarray, radius: float, period: float, loops: int,
                 entry: float, name: str = "figure8"):
        self.center = np.asarray(center, dtype=float)
        self.a = 2.0 * radius
        self.omega = 2.0 * math.pi / period
        self.theta_total = 2.0 * math.pi * loops
        self.entry = float(entry)
        if self.theta_total < self.omega * entry:
            raise ValueError("figure8: entry_s too long for the number of loops")
        self.duration = self.theta_total / self.omega + self.entry
        self.name = name

    @staticmethod
    def heading(theta: np.ndarray) -> np.ndarray:
        """Path-tangent heading, rad, continuous in (-3 pi / 2, pi / 2) (never reaches pi / 2)."""
        return np.mod(np.arctan2(np.cos(2.0 * theta), np.cos(theta)) + 1.5 * math.pi,
                      2.0 * math.pi) - 1.5 * math.pi

    def eval(self, tau: np.ndarray) -> _Eval:
        a = self.a
        th, dth, ddth = _rate_profile(tau, self.theta_total, self.omega, self.entry)
        s1, c1 = np.sin(th), np.cos(th)
        s2, c2 = np.sin(2.0 * th), np.cos(2.0 * th)
        m = tau.shape[0]
        # path derivatives w.r.t. theta
        x, y = a * s1, 0.5 * a * s2
        x1, y1 = a * c1, a * c2
        x2, y2 = -a * s1, -2.0 * a * s2
        x3, y3 = -a * c1, -4.0 * a * c2
        pos = np.tile(self.center, (m, 1))
        pos[:, 0] += x
        pos[:, 1] += y
        vel = np.zeros((m, 3))
        vel[:, 0] = x1 * dth
        vel[:, 1] = y1 * dth
        acc = np.zeros((m, 3))
        acc[:, 0] = x2 * dth**2 + x1 * ddth
        acc[:, 1] = y2 * dth**2 + y1 * ddth
        # heading psi(theta): psi' = (x' y'' - y' x'') / (x'^2 + y'^2), psi'' by the quotient rule
        num = x1 * y2 - y1 * x2
        den = x1 * x1 + y1 * y1
        dnum = x1 * y3 - y1 * x3
        dden = 2.0 * (x1 * x2 + y1 * y2)
        psi1 = num / den
        psi2 = (dnum * den - num * dden) / (den * den)
        yaw = self.heading(th)
        return pos, vel, acc, yaw, psi1 * dth, psi2 * dth**2 + psi1 * ddth


# ---------------------------------------------------------------------- trajectories
class Trajectory:
    """A reference trajectory: a chain of segments with analytic derivatives.

    Attributes:
        name: label.
        duration: total duration, s (after it the final point is held).
        phases: named time windows (take-off, settle, the manoeuvre, landing), s.
    """

    def __init__(self, name: str, segments: Sequence[_Segment],
                 phases: Sequence[Phase] = ()) -> None:
        if not segments:
            raise ValueError("a trajectory needs at least one segment")
        for seg in segments:
            if not (math.isfinite(seg.duration) and seg.duration > 0):
                raise ValueError(f"segment {seg.name!r} has duration {seg.duration!r}; need > 0")
        self.name = name
        self._segments = list(segments)
        starts = [0.0]
        for seg in self._segments:
            starts.append(starts[-1] + seg.duration)
        self._starts = starts[:-1]
        self.duration = starts[-1]
        self.phases = tuple(phases)

    @property
    def boundaries(self) -> np.ndarray:
        """Segment start times after the first, s (where continuity is tested)."""
        return np.array(self._starts[1:])

    def phase(self, name: str) -> Phase:
        """The first phase called ``name``."""
        for p in self.phases:
            if p.name == name:
                return p
        raise ValueError(f"no phase {name!r}; phases: {[p.name for p in self.phases]}")

    def sample(self, t: np.ndarray | float) -> TrajectorySample:
        """Evaluate at times ``t`` (T,) s; before 0 the start and after ``duration`` the final
        point are held."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1:
            raise ValueError(f"t must be a scalar or a 1-D array, got shape {tt.shape}")
        if not np.isfinite(tt).all():
            raise ValueError("t contains a non-finite value")
        m = tt.shape[0]
        pos, vel, acc = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
        yaw, yr, ya = np.empty(m), np.empty(m), np.empty(m)
        idx = np.searchsorted(np.asarray(self._starts), tt, side="right") - 1
        idx = np.clip(idx, 0, len(self._segments) - 1)
        for k in np.unique(idx):
            sel = idx == k
            seg = self._segments[k]
            tau = np.clip(tt[sel] - self._starts[k], 0.0, seg.duration)
            p, v, a, y, dy, ddy = seg.eval(tau)
            pos[sel], vel[sel], acc[sel] = p, v, a
            yaw[sel], yr[sel], ya[sel] = y, dy, ddy
        return TrajectorySample(tt, pos, vel, acc, yaw, yr, ya)

    def _eval_scalar(self, t: float) -> _Eval:
        k = max(bisect.bisect_right(self._starts, t) - 1, 0)
        seg = self._segments[k]
        tau = min(max(t - self._starts[k], 0.0), seg.duration)
        return seg.eval(np.array([tau]))

    def __call__(self, t: float, n: int = 1) -> Reference:
        """The Reference at time ``t`` (s) for ``n`` vehicles flying this trajectory."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t = {t!r} must be finite")
        p, v, a, y, dy, ddy = self._eval_scalar(t)
        if n == 1:
            return Reference(t, p, v, a, y, dy, ddy)
        return Reference(t, np.repeat(p, n, 0), np.repeat(v, n, 0), np.repeat(a, n, 0),
                         np.repeat(y, n), np.repeat(dy, n), np.repeat(ddy, n))

    def __repr__(self) -> str:
        return f"Trajectory({self.name!r}, duration={self.duration:.2f} s)"


class StepTest(Trajectory):
    """A step-response trajectory; ``step_time`` (s) is when the reference jumps, ``axis`` and
    ``size`` (m or rad) say which channel and by how much."""

    def __init__(self, name: str, segments: Sequence[_Segment], phases: Sequence[Phase],
                 axis: str, size: float, step_time: float) -> None:
        super().__init__(name, segments, phases)
        self.axis = axis
        self.size = size
        self.step_time = step_time


class TrajectoryBatch:
    """N vehicles, each flying its own trajectory; one Reference (leading axis N) per call.

    Trajectories shared by several vehicles are evaluated once per call (the loop runs over
    distinct trajectories, never over vehicles).
    """

    def __init__(self, trajectories: Sequence[Trajectory]) -> None:
        trajs = list(trajectories)
        if not trajs:
            raise ValueError("TrajectoryBatch needs at least one trajectory")
        for i, tr in enumerate(trajs):
            if not isinstance(tr, Trajectory):
                raise ValueError(f"trajectories[{i}] is a {type(tr).__name__}, not a Trajectory")
        self.trajectories = trajs
        uniq: dict[int, int] = {}
        self._unique: list[Trajectory] = []
        owner = np.empty(len(trajs), dtype=int)
        for i, tr in enumerate(trajs):
            if id(tr) not in uniq:
                uniq[id(tr)] = len(self._unique)
                self._unique.append(tr)
            owner[i] = uniq[id(tr)]
        self._owner = owner
        self.n = len(trajs)
        self.durations = np.array([tr.duration for tr in trajs])

    @property
    def duration(self) -> float:
        """The longest duration, s."""
        return float(self.durations.max())

    def __call__(self, t: float) -> Reference:
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t = {t!r} must be finite")
        parts = [tr._eval_scalar(t) for tr in self._unique]
        o = self._owner
        pos = np.concatenate([p[0] for p in parts])[o]
        vel = np.concatenate([p[1] for p in parts])[o]
        acc = np.concatenate([p[2] for p in parts])[o]
        yaw = np.concatenate([p[3] for p in parts])[o]
        yr = np.concatenate([p[4] for p in parts])[o]
        ya = np.concatenate([p[5] for p in parts])[o]
        return Reference(t, pos, vel, acc, yaw, yr, ya)


def batch_reference(trajectories: Sequence[Trajectory], t: float) -> Reference:
    """One-off :class:`TrajectoryBatch` evaluation (build the batch once when calling per tick)."""
    return TrajectoryBatch(trajectories)(t)


# ---------------------------------------------------------------------- builders
def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {value!r} must be finite and > 0")
    return v


def _nonneg(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} = {value!r} must be finite and >= 0")
    return v


class _Builder:
    """Chains segments and records phases."""

    def __init__(self, start: np.ndarray, yaw: float) -> None:
        self.pos = np.asarray(start, dtype=float)
        self.yaw = float(yaw)
        self.t = 0.0
        self.segments: list[_Segment] = []
        self.phases: list[Phase] = []

    def add(self, seg: _Segment, phase: str | None = None) -> None:
        self.segments.append(seg)
        t0 = self.t
        self.t += seg.duration
        self.pos, self.yaw = seg.end()
        if phase is not None:
            if self.phases and self.phases[-1].name == phase and self.phases[-1].t_end == t0:
                self.phases[-1] = Phase(phase, self.phases[-1].t_start, self.t)
            else:
                self.phases.append(Phase(phase, t0, self.t))

    def hold(self, duration: float, phase: str) -> None:
        if duration > 0:
            self.add(_Hold(self.pos, self.yaw, duration, name=phase), phase)


def _wrapped(name: str, manoeuvre: Callable[[_Builder], None], *, altitude: float,
             start_xy: Sequence[float], climb_rate: float, blend_s: float, settle_s: float,
             takeoff: bool, landing: bool, vehicle: VehicleParams,
             cls: type[Trajectory] = Trajectory, **extra: object) -> Trajectory:
    """Take-off -> settle -> manoeuvre -> settle -> landing."""
    altitude = _positive("altitude", altitude)
    climb_rate = _positive("climb_rate", climb_rate)
    blend_s = _positive("blend_s", blend_s)
    settle_s = _nonneg("settle_s", settle_s)
    if len(start_xy) != 2 or not np.isfinite(start_xy).all():
        raise ValueError(f"start_xy must be 2 finite numbers, got {start_xy!r}")
    z_landed = -vehicle.cm_height_landed
    if altitude <= vehicle.cm_height_landed:
        raise ValueError(f"altitude = {altitude} m must exceed cm_height_landed = "
                         f"{vehicle.cm_height_landed} m")
    hover = np.array([start_xy[0], start_xy[1], -altitude])
    if takeoff:
        b = _Builder(np.array([start_xy[0], start_xy[1], z_landed]), 0.0)
        b.add(_Cruise(b.pos, hover, climb_rate, blend_s, 0.0, name="takeoff"), "takeoff")
        b.hold(settle_s, "settle")
    else:
        b = _Builder(hover, 0.0)
    manoeuvre(b)
    if landing:
        b.hold(settle_s, "settle")
        ground = np.array([b.pos[0], b.pos[1], z_landed])
        b.add(_Cruise(b.pos, ground, climb_rate, blend_s, b.yaw, name="landing"), "landing")
    if not b.segments:
        b.add(_Hold(hover, 0.0, 1e-3, name="hover"), "hover")
    return cls(name, b.segments, b.phases, **extra)


def hover(hold_s: float = 30.0, *, altitude: float = 1.0, start_xy: Sequence[float] = (0.0, 0.0),
          climb_rate: float = 0.1, blend_s: float = 1.0, settle_s: float = 2.0,
          takeoff: bool = True, landing: bool = True, vehicle: VehicleParams = S500) -> Trajectory:
    """Hover at ``(x0, y0, -altitude)``, yaw 0, for ``hold_s`` s, wrapped by take-off/landing."""
    hold_s = _positive("hold_s", hold_s)

    def man(b: _Builder) -> None:
        b.hold(hold_s, "hover")

    return _wrapped("hover", man, altitude=altitude, start_xy=start_xy, climb_rate=climb_rate,
                    blend_s=blend_s, settle_s=settle_s, takeoff=takeoff, landing=landing,
                    vehicle=vehicle)


def rectangle(side_x: float = 0.3, side_y: float = 0.3, side_s: float = 3.0,
              corner_s: float = 1.0, laps: int = 2, *, altitude: float = 1.0,
              start_xy: Sequence[float] = (0.0, 0.0), climb_rate: float = 0.1,
              blend_s: float = 1.0, settle_s: float = 2.0, takeoff: bool = True,
              landing: bool = True, vehicle: VehicleParams = S500) -> Trajectory:
    """The paper's rectangle: corners (0,0), (+side_x, 0), (+side_x, +side_y), (0, +side_y)
    relative to the hover point (north first, clockwise seen from above), each side a
    minimum-jerk move of ``side_s`` s, ``corner_s`` s hover at every corner, yaw 0, ``laps``
    times."""
    side_x, side_y = _positive("side_x", side_x), _positive("side_y", side_y)
    side_s, corner_s = _positive("side_s", side_s), _nonneg("corner_s", corner_s)
    if int(laps) != laps or laps < 1:
        raise ValueError(f"laps = {laps!r} must be an integer >= 1")

    def man(b: _Builder) -> None:
        c0 = b.pos.copy()
        offsets = np.array([[side_x, 0, 0], [side_x, side_y, 0], [0, side_y, 0], [0, 0, 0]])
        corners = c0 + offsets
        for _ in range(int(laps)):
            for c in corners:
                b.add(_MinJerk(b.pos, c, b.yaw, b.yaw, side_s, name="side"), "rectangle")
                if corner_s > 0:
                    b.add(_Hold(b.pos, b.yaw, corner_s, name="corner"), "rectangle")

    return _wrapped("rectangle", man, altitude=altitude, start_xy=start_xy,
                    climb_rate=climb_rate, blend_s=blend_s, settle_s=settle_s, takeoff=takeoff,
                    landing=landing, vehicle=vehicle)


def figure8(radius: float = 0.3, period_s: float = 8.0, loops: int = 4, *,
            entry_s: float = 4.0, align_s: float = 3.0, altitude: float = 1.0,
            start_xy: Sequence[float] = (0.0, 0.0), climb_rate: float = 0.1,
            blend_s: float = 1.0, settle_s: float = 2.0, takeoff: bool = True,
            landing: bool = True, vehicle: VehicleParams = S500) -> Trajectory:
    """The paper's figure eight (lemniscate of Gerono, lobes 2R x 2R along x, one loop per
    ``period_s``, ``loops`` loops, yaw along the path), with smooth entry/exit and yaw alignment.
    """
    radius, period_s = _positive("radius", radius), _positive("period_s", period_s)
    entry_s, align_s = _positive("entry_s", entry_s), _positive("align_s", align_s)
    if int(loops) != loops or loops < 1:
        raise ValueError(f"loops = {loops!r} must be an integer >= 1")
    heading0 = float(_FigureEight.heading(np.array([0.0]))[0])  # pi / 4

    def man(b: _Builder) -> None:
        b.add(_MinJerk(b.pos, b.pos, b.yaw, heading0, align_s, name="align"), "align")
        b.add(_FigureEight(b.pos, radius, period_s, int(loops), entry_s), "figure8")
        b.add(_MinJerk(b.pos, b.pos, b.yaw, 0.0, align_s, name="align"), "align")

    return _wrapped("figure8", man, altitude=altitude, start_xy=start_xy, climb_rate=climb_rate,
                    blend_s=blend_s, settle_s=settle_s, takeoff=takeoff, landing=landing,
                    vehicle=vehicle)


STEP_SIZES = {"x": 0.5, "y": 0.5, "z": 0.3, "yaw": math.pi / 2.0}
"""Default step sizes of the paper (m; yaw rad). z is altitude *gain* (NED z decreases)."""


def step_test(axis: str = "x", size: float | None = None, hold_s: float = 10.0, *,
              transition_s: float = 0.0, pre_s: float | None = None, altitude: float = 1.0,
              start_xy: Sequence[float] = (0.0, 0.0), climb_rate: float = 0.1,
              blend_s: float = 1.0, settle_s: float = 2.0, takeoff: bool = True,
              landing: bool = True, vehicle: VehicleParams = S500) -> StepTest:
    """A step test on ``axis`` (``x``, ``y``, ``z`` or ``yaw``) from hover.

    Args:
        size: step size, m (x, y: along +x/+y NED; z: altitude gain, so NED z moves by -size)
            or rad (yaw: +size in NED, clockwise seen from above). Default: STEP_SIZES.
        hold_s: hold after the step, s.
        transition_s: 0 for a true step; > 0 for a minimum-jerk move of that duration.
        pre_s: hover before the step, s, counted from the end of the climb (default: settle_s
            with take-off, else 1 s from t = 0).
    """
    if axis not in STEP_SIZES:
        raise ValueError(f"unknown step axis {axis!r}; allowed: {', '.join(STEP_SIZES)}")
    size = STEP_SIZES[axis] if size is None else float(size)
    if not math.isfinite(size) or size == 0.0:
        raise ValueError(f"step size = {size!r} must be finite and non-zero")
    hold_s = _positive("hold_s", hold_s)
    transition_s = _nonneg("transition_s", transition_s)
    settle_s = _nonneg("settle_s", settle_s)
    pre = (settle_s if takeoff else 1.0) if pre_s is None else _nonneg("pre_s", pre_s)
    already = settle_s if takeoff else 0.0  # the settle hold after take-off counts as hover
    if pre < already:
        raise ValueError(f"pre_s = {pre_s!r} s must be >= settle_s = {settle_s} s with take-off")
    info: dict[str, float] = {}

    def man(b: _Builder) -> None:
        b.hold(pre - already, "settle" if takeoff else "pre")
        info["step_time"] = b.t
        target, yaw1 = b.pos.copy(), b.yaw
        if axis == "yaw":
            yaw1 = b.yaw + size
        else:
            target[{"x": 0, "y": 1, "z": 2}[axis]] += -size if axis == "z" else size
        if transition_s > 0:
            b.add(_MinJerk(b.pos, target, b.yaw, yaw1, transition_s, name="step"), "step")
        b.add(_Hold(target, yaw1, hold_s, name="step"), "step")

    def build(name: str, segments: Sequence[_Segment], phases: Sequence[Phase]) -> StepTest:
        return StepTest(name, segments, phases, axis, size, info["step_time"])

    tr = _wrapped(f"step_{axis}", man, altitude=altitude, start_xy=start_xy,
                  climb_rate=climb_rate, blend_s=blend_s, settle_s=settle_s, takeoff=takeoff,
                  landing=landing, vehicle=vehicle, cls=build)  # type: ignore[arg-type]
    assert isinstance(tr, StepTest)
    return tr


_REGISTRY: dict[str, Callable[..., Trajectory]] = {
    "hover": hover,
    "rectangle": rectangle,
    "figure8": figure8,
    "step": step_test,
}
TRAJECTORY_NAMES = tuple(_REGISTRY)


def make_trajectory(name: str, **kwargs: object) -> Trajectory:
    """Build a trajectory by name: ``hover``, ``rectangle``, ``figure8`` or ``step`` (with
    ``axis="x" | "y" | "z" | "yaw"``); keyword arguments go to the builder."""
    try:
        builder = _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown trajectory {name!r}; valid names: "
                         f"{', '.join(TRAJECTORY_NAMES)}") from None
    return builder(**kwargs)


class ReferenceTable:
    """A trajectory at the control ticks ``k`` (``t = k / control_hz``) as rows
    ``[pos (3), vel (3), acc (3), yaw, yaw_rate, yaw_acc]``: the numbers ``trajectory(t)`` gives
    (``Trajectory.sample`` runs the same arithmetic elementwise; tested bit for bit), without a
    trajectory evaluation per tick.

    ``block=None`` tabulates the whole flight once (``0 ... max_steps + 1``; later ticks hold the
    final point, as the trajectory does); an int keeps only ``block`` ticks from the last one
    :meth:`row` missed (a single env's sequential ticks, or a flight too long to tabulate:
    small memory), and :meth:`rows` then evaluates the distinct ticks asked for.
    """

    FULL_MAX_TICKS = 1 << 16
    """Longest flight tabulated whole (65536 ticks, 262 s at 250 Hz: 6.3 MB)."""

    def __init__(self, trajectory: Trajectory, control_hz: float, max_steps: int,
                 block: int | None = None) -> None:
        self.trajectory = trajectory
        self.control_hz = float(control_hz)
        self._last = int(max_steps) + 1  # every tick beyond is after the end: the final point
        if block is None and self._last >= self.FULL_MAX_TICKS:
            block = 4096
        self._block = block
        self._k0 = 0
        self._rows = self._sample(np.arange(0, self._last + 1 if block is None else block))

    def _sample(self, ticks: np.ndarray) -> np.ndarray:
        smp = self.trajectory.sample(ticks / self.control_hz)
        return np.concatenate([smp.pos, smp.vel, smp.acc, smp.yaw[:, None],
                               smp.yaw_rate[:, None], smp.yaw_acc[:, None]], axis=1)

    def row(self, k: int) -> np.ndarray:
        """The reference of tick ``k`` as a fresh (1, 12) array."""
        table, j = self.locate(k)
        return table[j:j + 1].copy()

    def locate(self, k: int) -> tuple[np.ndarray, int]:
        """Where the reference of tick ``k`` is: ``(table, j)`` with the row ``table[j]`` (12,)
        (a table is never written after it is made; read it, do not modify it)."""
        j = k - self._k0
        if self._block is None:
            return self._rows, min(j, self._last)
        if not 0 <= j < self._block:
            self._k0 = k
            self._rows = self._sample(np.arange(k, k + self._block))
            j = 0
        return self._rows, j

    def rows(self, ticks: np.ndarray) -> np.ndarray:
        """The references of ticks ``ticks`` (N,) int as a fresh (N, 12) array."""
        if self._block is None:
            return self._rows[np.minimum(ticks, self._last)]
        uniq, inv = np.unique(ticks, return_inverse=True)
        return self._sample(uniq)[inv]


def reference_from_rows(t: float, rows: np.ndarray) -> Reference:
    """The :class:`~quadsmc_gym.contracts.Reference` of reference rows (N, 12)
    (:data:`REF_COLUMNS`): views of ``rows`` for one vehicle, contiguous copies for several."""
    if rows.shape[0] == 1:
        return reference_from_arrays(t, rows[:, 0:3], rows[:, 3:6], rows[:, 6:9], rows[:, 9],
                                     rows[:, 10], rows[:, 11])
    c = np.ascontiguousarray
    return Reference(t, c(rows[:, 0:3]), c(rows[:, 3:6]), c(rows[:, 6:9]), c(rows[:, 9]),
                     c(rows[:, 10]), c(rows[:, 11]))
