"""The paper's stationary fan as a turbulent round free jet (mean flow only).

Model (Albertson, Dai, Jensen & Rouse 1950, "Diffusion of submerged jets", Trans. ASCE 115,
639-697; the classic two-zone round-jet model). A nozzle of diameter ``D`` at ``position`` blows
with a uniform exit speed ``U0`` along the unit axis ``e`` towards ``target``. For a point at axial
distance ``x = (p - p0) . e`` and radial distance ``r`` from the axis:

* zone of flow establishment, ``0 <= x < x_c = K D`` (the potential core, ``K = 6.2``): a core of
  radius ``r_c(x)`` keeps ``U0``; outside it a Gaussian shear layer,
  ``U = U0 exp(-(r - r_c)^2 / (2 sigma^2))``. Albertson et al. shrink ``r_c`` linearly from
  ``D/2`` to 0; here ``r_c`` is the radius that conserves the momentum flux exactly (it is
  within 0.02 D of the linear one, see :meth:`FanJet.core_radius`);
* zone of established flow, ``x >= x_c``: centreline decay ``U_c = U0 x_c / x`` (the 1/x law,
  ``U_c / U0 = K D / x``) and a Gaussian profile ``U = U_c exp(-r^2 / (2 sigma^2))``;
* in both zones the Gaussian width spreads linearly, ``sigma = C x`` with ``C = 0.081``.

Both zones meet continuously at ``x_c`` (``r_c = 0``, ``U_c = U0``). The constants agree with the
modern round-jet data collected by Pope (2000, *Turbulent Flows*, Table 5.1): decay constant
``B = 5.7-6.1`` (here ``K = 6.2``) and half-velocity spreading rate ``S = d r_1/2 / dx =
0.086-0.102`` (here ``S = sqrt(2 ln 2) C = 0.095``). The far-field momentum flux,
``rho U_c^2 pi sigma^2 = rho U0^2 pi D^2 (K C)^2``, equals the nozzle's ``rho U0^2 pi D^2 / 4``
to 1 % (``(K C)^2 = 0.252``), so the model conserves momentum.

The air moves along the axis (the jet's entrainment inflow, a few per cent of ``U_c``, and its
swirl are neglected); behind the nozzle plane (``x < 0``) the fan's intake flow is neglected
(a point sink of the fan's volume flux gives under 0.2 m/s beyond 0.3 m). Small-scale jet
turbulence is not part of this mean field: :class:`~quadsmc_gym.world.turbulence.ChamberTurbulence`
adds it (``jet=`` argument). Confinement (``chamber=``): the velocity component normal to each
chamber surface is scaled by ``tanh(d / wall_layer)`` (``d`` the distance to that surface), so no
air flows through a wall, and the field is zero outside the chamber. Nothing divides by a
distance: the Gaussian width has a floor of ``0.02 D`` at the nozzle lip.

Default placement: near the north wall, in front of the vehicle, at NED (0.9, 0.345, -1.0), aimed
at the hover point (0, 0, -1): the air arrives at the hover point from the north-east, 21.0 deg
off -X, the direction of the paper's observer reading (section 4.3.1, Fig. 22: "north-east ...
approximately 21 degrees"), 0.964 m downstream of the nozzle. The fan is an 8-inch (D = 0.20 m)
air circulator; the hover point is then inside its potential core (x / D = 4.8 < 6.2), so the
speed there equals the exit speed, 9 m/s ("the maximum wind speed at the position of the UAV was
9 m/s", section 4.1). The speed falls off within about 0.1 m to the side of the axis (half-speed
radius 0.12 m at the hover point): as the paper says, the wind felt depends on the position.

Implementation: the per-point model is written once, as compiled functions (:func:`fan_point`,
:func:`fan_switch`, :func:`fan_velocity`) reading the fan's parameters from one named record
(:data:`FAN_RECORD`, :attr:`FanJet.record`); :meth:`FanJet.velocity` is one compiled call, and
the analytic methods (centreline ratio, width, core radius, profile, switch) call the same
functions on arrays. ``NUMBA_DISABLE_JIT=1`` runs them as plain Python.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from quadsmc_gym.jit import inline, njit
from quadsmc_gym.validation import ArgumentTypeError, finite_float, finite_vector
from quadsmc_gym.world.chamber import CHAMBER, Chamber
from quadsmc_gym.world.wind import WindField, as_pos, as_times, check_pos, check_time, npmax, npmin

__all__ = ["CORE_LENGTH_RATIO", "FAN_RECORD", "MAX_FAN_SPEED_MPS", "SPREAD_RATE", "FanJet",
           "fan_point", "fan_switch", "fan_velocity"]

CORE_LENGTH_RATIO = 6.2
"""Potential-core length over nozzle diameter, K (Albertson et al. 1950); also the 1/x decay
constant: U_c / U0 = K D / x beyond the core."""

MAX_FAN_SPEED_MPS = 40.0
"""The fastest air a fan may blow, m/s, at its nozzle and at its aim point: 40 m/s (144 km/h)
is beyond any room fan or air circulator (the strongest give 10-20 m/s; the paper's 9 m/s) and
beyond the flight envelope of a 1.3 kg quadcopter (its drag at 40 m/s, 10.6 N, is 83 % of its
weight). Faster "fans" are input errors that make the integration diverge (1e6 m/s moved the
analytic vehicle 2e49 m in one tick)."""

SPREAD_RATE = 0.081
"""Growth of the Gaussian profile's standard deviation with axial distance, C (Albertson et al.
1950): sigma = C x."""

FAN_RECORD = np.dtype([
    ("position", np.float64, (3,)),   # nozzle centre p0, world NED, m
    ("axis", np.float64, (3,)),       # unit jet direction e, world NED
    ("diameter", np.float64),         # D, m
    ("core_length", np.float64),      # x_c = K D, m
    ("spread_rate", np.float64),      # C
    ("min_width", np.float64),        # floor of sigma, 0.02 D, m
    ("exit_speed", np.float64),       # U0, m/s
    ("has_chamber", np.bool_),        # walls confine the flow
    ("half_extents", np.float64, (2,)),  # chamber half length x, half width y, m
    ("height", np.float64),           # chamber height, m (floor at z = 0, NED up is -z)
    ("wall_layer", np.float64),       # wall-normal damping thickness, m
    ("t_on", np.float64),             # switch-on time, s
    ("t_off", np.float64),            # switch-off time, s
    ("ramp_time", np.float64),        # spin-up / spin-down time, s
], align=True)
"""One fan's parameters as the compiled functions read them (:attr:`FanJet.record`)."""


@inline
def fan_switch(t, f):  # type: ignore[no-untyped-def]
    """On/off envelope in [0, 1] of fan record ``f`` at time t (s): 1 between t_on and t_off,
    linear spin-up / spin-down over ramp_time (0: a step)."""
    ramp = f.ramp_time
    on = (t >= f.t_on) and (t < f.t_off + ramp)
    if ramp == 0.0:
        return 1.0 if (on and t < f.t_off) else 0.0
    up = npmin((t - f.t_on) / ramp, 1.0)  # t_on = -inf: inf -> 1
    down = (f.t_off + ramp - t) / ramp
    down = 0.0 if down < 0.0 else (1.0 if down > 1.0 else down)
    return npmin(up, down) if on else 0.0


@inline
def fan_profile(x, r, f):  # type: ignore[no-untyped-def]
    """The free-jet model at axial x, radial r (m) of fan record ``f``: (centreline ratio
    U_c / U0, Gaussian width sigma (m), core radius r_c (m), speed / U0)."""
    xc = f.core_length
    dia = f.diameter
    cr = 0.0 if x < 0.0 else xc / npmax(x, xc)             # 1 in the core, x_c / x beyond
    sig = npmax(f.spread_rate * x, f.min_width)             # sigma = C x, floor 0.02 D
    # core radius: r_c^2 + sqrt(pi) sigma r_c + sigma^2 = D^2 / 4 (momentum flux conserved)
    disc = npmax(dia * dia - (4.0 - math.pi) * sig * sig, 0.0)
    rc = 0.5 * (math.sqrt(disc) - math.sqrt(math.pi) * sig)
    if x >= xc:
        rc = 0.0
    else:
        rc = 0.0 if rc < 0.0 else (0.5 * dia if rc > 0.5 * dia else rc)
    excess = npmax(r - rc, 0.0)
    q = excess / sig
    arg = npmin(0.5 * (q * q), 300.0)  # no underflow far outside the jet
    return cr, sig, rc, cr * math.exp(-arg)


@inline
def _damp(d, wl):  # type: ignore[no-untyped-def]
    """Wall factor tanh(max(d, 0) / wl); 1.0 from 20 layers on, where tanh rounds to 1 anyway
    (1 - tanh(20) = 8e-18 < half an ulp of 1), skipping the libm call."""
    x = npmax(d, 0.0) / wl
    return 1.0 if x >= 20.0 else math.tanh(x)


@inline
def fan_point(p0, p1, p2, f):  # type: ignore[no-untyped-def]
    """Steady jet velocity (3 floats, world NED, m/s) at the point (p0, p1, p2) (NED, m), fan
    fully on, walls applied: ``U0 profile(x, r) e``, each component scaled by
    ``tanh(d / wall_layer)`` of its two walls, zero outside the chamber."""
    d0 = p0 - f.position[0]
    d1 = p1 - f.position[1]
    d2 = p2 - f.position[2]
    e0 = f.axis[0]
    e1 = f.axis[1]
    e2 = f.axis[2]
    x = d0 * e0 + d1 * e1 + d2 * e2  # axial distance
    q0 = d0 - x * e0
    q1 = d1 - x * e1
    q2 = d2 - x * e2
    r = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)  # radial distance
    sp = f.exit_speed * fan_profile(x, r, f)[3]
    v0 = sp * e0
    v1 = sp * e1
    v2 = sp * e2
    if f.has_chamber:
        hx = f.half_extents[0]
        hy = f.half_extents[1]
        wl = f.wall_layer
        v0 *= _damp(hx - p0, wl) * _damp(hx + p0, wl)
        v1 *= _damp(hy - p1, wl) * _damp(hy + p1, wl)
        v2 *= _damp(-p2, wl) * _damp(f.height + p2, wl)
        dmin = npmin(npmin(npmin(npmin(npmin(hx - p0, hx + p0), hy - p1), hy + p1), -p2),
                     f.height + p2)
        if dmin < 0.0:  # outside the chamber
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
    return v0, v1, v2


@njit
def fan_velocity(rec, pos, times, t, steady, out):  # type: ignore[no-untyped-def]
    """:meth:`FanJet.velocity` into out (N, 3), NED m/s, for fan record array ``rec`` (1,) at
    positions pos (N, 3) NED m and times ``times`` (N,) s, or, ``times`` empty, ``t`` for all
    (``steady``: the switch ignored). Returns 0, or -1 (a position is not finite) / -2 (a time
    is not finite) before writing anything."""
    f = rec[0]
    n = pos.shape[0]
    per_row = times.shape[0] > 0
    for i in range(n):
        if not (math.isfinite(pos[i, 0]) and math.isfinite(pos[i, 1])
                and math.isfinite(pos[i, 2])):
            return -1
        if per_row and not math.isfinite(times[i]):
            return -2
    for i in range(n):
        s = 1.0 if steady else fan_switch(times[i] if per_row else t, f)
        if s == 0.0:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0
        else:
            v0, v1, v2 = fan_point(pos[i, 0], pos[i, 1], pos[i, 2], f)
            out[i, 0] = s * v0
            out[i, 1] = s * v1
            out[i, 2] = s * v2
    return 0


@njit
def _fan_profiles(rec, x, r, out):  # type: ignore[no-untyped-def]
    """out[:, i] = :func:`fan_profile` of (x[i], r[i]): ratio, sigma, r_c, speed / U0."""
    f = rec[0]
    for i in range(x.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i] = fan_profile(x[i], r[i], f)


@njit
def _fan_switches(rec, t, out):  # type: ignore[no-untyped-def]
    f = rec[0]
    for i in range(t.shape[0]):
        out[i] = fan_switch(t[i], f)


@dataclass(frozen=True)
class FanJet(WindField):
    """A stationary round fan blowing a free jet (see the module docstring for the model).

    Attributes:
        position: nozzle centre, world NED, m.
        target: a point on the jet axis downstream (the aim point), world NED, m.
        diameter: nozzle (fan) diameter D, m (at most the chamber's smallest extent).
        speed_at_target: mean centreline speed at ``target``, m/s (paper: up to 9 m/s at the
            vehicle); the exit speed follows from the model (:attr:`exit_speed`); both at most
            :data:`MAX_FAN_SPEED_MPS` (40 m/s).
        t_on: switch-on time, s (default -inf: running before take-off, as in the paper).
        ramp_time: spin-up (and spin-down) time of the fan, s: the speed scales linearly from 0
            to full over this time after ``t_on`` (0: a step).
        t_off: switch-off time, s (default inf).
        chamber: walls that confine the flow, or None for a free jet in unbounded air.
        wall_layer: thickness over which the wall-normal velocity goes to zero at a wall, m.
        core_length_ratio: K, potential core length / D (and 1/x decay constant).
        spread_rate: C, Gaussian standard deviation / axial distance.
    """

    position: tuple[float, float, float] = (0.9, 0.345, -1.0)
    target: tuple[float, float, float] = (0.0, 0.0, -1.0)
    diameter: float = 0.20
    speed_at_target: float = 9.0
    t_on: float = -math.inf
    ramp_time: float = 0.0
    t_off: float = math.inf
    chamber: Chamber | None = CHAMBER
    wall_layer: float = 0.05
    core_length_ratio: float = CORE_LENGTH_RATIO
    spread_rate: float = SPREAD_RATE

    def __post_init__(self) -> None:
        put = object.__setattr__
        for name in ("position", "target"):
            put(self, name, tuple(finite_vector(f"FanJet.{name} (m, NED)", getattr(self, name),
                                                (3,)).tolist()))
        if np.linalg.norm(np.subtract(self.target, self.position)) < 1e-6:
            raise ValueError("FanJet.target must differ from FanJet.position (it sets the axis)")
        if self.chamber is not None and not isinstance(self.chamber, Chamber):
            raise ArgumentTypeError(f"FanJet.chamber = {self.chamber!r}; allowed: a Chamber or "
                                    "None")
        room = (None if self.chamber is None else
                min(self.chamber.length_x, self.chamber.width_y, self.chamber.height))
        put(self, "diameter", finite_float("FanJet.diameter (m)", self.diameter, 0.0, room,
                                           low_open=True))
        for name in ("wall_layer", "core_length_ratio", "spread_rate"):
            put(self, name, finite_float(f"FanJet.{name}", getattr(self, name), 0.0,
                                         low_open=True))
        put(self, "speed_at_target", finite_float("FanJet.speed_at_target (m/s)",
                                                  self.speed_at_target, 0.0, MAX_FAN_SPEED_MPS))
        put(self, "ramp_time", finite_float("FanJet.ramp_time (s)", self.ramp_time, 0.0))
        for name in ("t_on", "t_off"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) \
                    or math.isnan(v):
                raise ArgumentTypeError(f"FanJet.{name} = {v!r}; allowed: a number of seconds "
                                        "(-inf / inf: always on)")
            put(self, name, float(v))
        if not self.t_on < self.t_off:
            raise ValueError(f"need FanJet.t_on < t_off, got {self.t_on!r}, {self.t_off!r}")
        if self.chamber is not None and not bool(
                self.chamber.contains(np.asarray(self.position, dtype=float))):
            raise ValueError(f"FanJet.position {self.position} is outside the chamber")
        if self.exit_speed > MAX_FAN_SPEED_MPS:
            raise ValueError(f"FanJet: speed_at_target = {self.speed_at_target:g} m/s at "
                             f"{self.target_distance:.3g} m from the nozzle needs an exit speed "
                             f"of {self.exit_speed:.3g} m/s; allowed: at most "
                             f"MAX_FAN_SPEED_MPS = {MAX_FAN_SPEED_MPS:g} m/s (a faster target "
                             "speed, or a nearer target)")

    @cached_property
    def record(self) -> np.ndarray:
        """The fan's parameters as a (1,) :data:`FAN_RECORD` array (read-only): what the
        compiled functions read."""
        rec = np.zeros(1, dtype=FAN_RECORD)
        r = rec[0]
        ch = self.chamber
        r["position"] = self.position
        r["axis"] = self.axis
        r["diameter"] = self.diameter
        r["core_length"] = self.core_length
        r["spread_rate"] = self.spread_rate
        r["min_width"] = 0.02 * self.diameter
        r["has_chamber"] = ch is not None
        r["half_extents"] = ch.half_extents if ch is not None else (0.0, 0.0)
        r["height"] = ch.height if ch is not None else 0.0
        r["wall_layer"] = self.wall_layer
        r["t_on"] = self.t_on
        r["t_off"] = self.t_off
        r["ramp_time"] = self.ramp_time
        # U0 from the model itself: speed_at_target / (centreline ratio at the target)
        terms = np.empty((4, 1))
        _fan_profiles(rec, np.array([self.target_distance]), np.zeros(1), terms)
        r["exit_speed"] = self.speed_at_target / float(terms[0, 0])
        rec.setflags(write=False)
        return rec

    def _terms(self, x: np.ndarray | float, r: np.ndarray | float = 0.0) -> np.ndarray:
        """(4, *shape) compiled :func:`fan_profile` terms at axial x, radial r: centreline ratio,
        sigma, r_c, speed / U0 (``exit_speed`` is not used)."""
        xa, ra = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(r, dtype=float))
        out = np.empty((4, xa.size))
        _fan_profiles(self.record, np.ascontiguousarray(xa).reshape(-1),
                      np.ascontiguousarray(ra).reshape(-1), out)
        return out.reshape((4, *xa.shape))

    # ------------------------------------------------------------------ geometry
    @cached_property
    def axis(self) -> np.ndarray:
        """Unit jet direction e (3,), world NED (the direction the air moves)."""
        d = np.subtract(self.target, self.position).astype(float)
        e = d / np.linalg.norm(d)
        e.setflags(write=False)
        return e

    @property
    def target_distance(self) -> float:
        """Axial distance from the nozzle to the aim point, m."""
        return float(np.linalg.norm(np.subtract(self.target, self.position)))

    @property
    def core_length(self) -> float:
        """Potential-core length x_c = K D, m."""
        return self.core_length_ratio * self.diameter

    @property
    def exit_speed(self) -> float:
        """Nozzle exit speed U0, m/s, such that the centreline speed at the target is
        :attr:`speed_at_target`."""
        return float(self.record[0]["exit_speed"])

    # ------------------------------------------------------------------ the model
    def centreline_ratio(self, x: np.ndarray | float) -> np.ndarray:
        """U_c(x) / U0 on the axis: 1 in the core, x_c / x beyond; 0 behind the nozzle."""
        return self._terms(x)[0]

    def gaussian_width(self, x: np.ndarray | float) -> np.ndarray:
        """Gaussian standard deviation sigma(x) = C x of the radial profile, m (floor 0.02 D)."""
        return self._terms(x)[1]

    def core_radius(self, x: np.ndarray | float) -> np.ndarray:
        """Radius of the potential core r_c(x), m (0 from the end of the core on).

        Chosen so that the momentum flux of the core plus its Gaussian shear layer equals the
        nozzle's: ``r_c^2 + sqrt(pi) sigma r_c + sigma^2 = D^2 / 4``, i.e. ``r_c = (sqrt(D^2 -
        (4 - pi) sigma^2) - sqrt(pi) sigma) / 2``: D/2 at the nozzle, shrinking almost linearly
        to 0 at x = 0.99 x_c (Albertson et al. 1950 draw it linear).
        """
        return self._terms(x)[2]

    def half_width(self, x: np.ndarray | float) -> np.ndarray:
        """Radius where the speed is half the centreline speed, m."""
        t = self._terms(x)
        return t[2] + math.sqrt(2.0 * math.log(2.0)) * t[1]

    def profile(self, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Mean speed / U0 at axial x and radial r (steady, free jet, no walls), (N,)."""
        return self._terms(x, r)[3]

    def switch(self, t: float | np.ndarray) -> float | np.ndarray:
        """On/off envelope in [0, 1] at time t (linear spin-up/down over ramp_time): a float for
        a float t, (N,) for (N,) per-vehicle times."""
        t = check_time(t)
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        s = np.empty(tt.shape[0])
        _fan_switches(self.record, tt, s)
        return s if isinstance(t, np.ndarray) else float(s[0])

    def steady_velocity(self, pos: np.ndarray) -> np.ndarray:
        """Mean jet velocity (N, 3), NED m/s, with the fan fully on (walls applied)."""
        p = check_pos(pos)
        out = np.empty((p.shape[0], 3))
        fan_velocity(self.record, p, _NO_TIMES, 0.0, True, out)
        return out

    def velocity(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        p = as_pos(pos)
        tf, tt = as_times(t, p.shape[0])
        out = np.empty((p.shape[0], 3))
        if fan_velocity(self.record, p, tt, tf, False, out) != 0:
            check_pos(p)  # raises the error
            check_time(t, p.shape[0])
        return out


_NO_TIMES = np.zeros(0)
