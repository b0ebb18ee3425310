"""Turbulence and recirculation in the closed chamber (paper section 4.1).

:class:`ChamberTurbulence` is the air the vehicle meets in the 2.15 x 2.20 x 2.30 m box besides
the fan's mean jet: a random, band-limited velocity plus a steady recirculation of the vehicle's
own downwash. Per vehicle (every vehicle of a batch flies in its own chamber):

``w(t, p) = m(p) + sigma_room(p) xi_room(t) + sigma_jet(p) xi_jet(t)``

**Random part.** ``xi_room`` and ``xi_jet`` are independent unit-variance Ornstein-Uhlenbeck
(first-order Gauss-Markov) processes, one per vehicle per axis: the first-order shaping filter of
the Dryden longitudinal spectrum (MIL-F-8785C; Hoblit 1988, *Gust Loads on Aircraft*) applied to
every axis. With time constant ``tau`` the one-sided power spectral density of each component is
``S(f) = 4 sigma^2 tau / (1 + (2 pi f tau)^2)`` (m^2/s^2 per Hz), flat up to the corner frequency
``f_c = 1 / (2 pi tau)``; ``tau = L / V`` with ``L`` the integral length scale and ``V`` the speed
that convects the eddies past the vehicle (Taylor's frozen-turbulence hypothesis, as in Dryden).
A hovering vehicle has no airspeed of its own, so ``V`` is the local mean-flow speed with a floor
``min_convection_speed`` (the room's circulation speed). The update is the exact discretisation
``xi <- a xi + sqrt(1 - a^2) n, a = exp(-dt / tau), n ~ N(0, 1)``, with ``dt`` the time since the
previous call: the statistics do not depend on the caller's step. Within one episode ``t`` must be
non-decreasing; a second call at the same ``t`` reuses the same random state, so it returns the
same sample at the same positions, and a consistent one elsewhere (e.g. a plant may ask for the
wind at the payload ball after asking at the CM: same ``xi``, the local intensity and mean there).

**Per-vehicle streams.** Every vehicle draws its ``n`` from its own counter-based stream
(:class:`~quadsmc_gym.random_streams.VehicleStreams`; room and jet are two spawned children), and
keeps its own clock: ``t`` may be an (N,) array of per-vehicle times, ``dt`` is per vehicle, and a
vehicle whose ``dt`` is 0 draws nothing. A vehicle's turbulence therefore depends on its seed and
its own times only, not on the batch, and ``reset(n, seed, ids=...)`` restarts only rows ``ids``
(fresh stationary ``xi`` and streams from ``seed``, one seed per row); this is what makes a
vector env's sub-env equal a single env with the same seed.

* Room turbulence: ``sigma_room(p) = sigma (1 + wall_gain exp(-d_wall / wall_scale) +
  low_gain max(0, 1 - h / low_altitude))`` with ``d_wall`` the distance to the nearest side wall or
  the ceiling and ``h`` the altitude: the intensity grows near the walls and below 1 m, where the
  paper (section 4.1) says the turbulent inertial forces dominate; it doubles at a wall and at the
  floor with the default gains. Length scale ``length_scale`` = 0.5 m, about a quarter of the
  chamber's span (the paper's UAV/cage length ratio is 0.25: the eddies the box supports are of
  the vehicle's size).
* Jet turbulence (when ``jet`` is given): ``sigma_jet = jet_intensity |U_jet(p)|``; 0.12 is the
  axial turbulence intensity on the centreline of a round jet near the end of its potential core
  (x / D = 4-6; it rises to about 0.25 far downstream: Hussein, Capp & George 1994, JFM 258;
  Pope 2000, Fig. 5.8), ``L_jet = jet_length_scale`` (0.1 m, about the jet's half-width at the
  hover point) and ``V = |U_jet|``: at 9 m/s the corner is at 14 Hz.

**Recirculation** ``m(p)`` (``recirculation=True``). In a closed box the vehicle's downwash, the
volume flux ``Q = A_disk v_h`` of its four rotor disks (``v_h = sqrt(T / (2 rho A_disk))``, 5.1 m/s
for the S500 at hover), hits the floor, spreads to the walls and comes back up along them: by
continuity an upward wall layer of thickness ``b = recirculation_layer`` carries ``Q`` over the
chamber's perimeter ``P``, so ``m = -e_z U_rec exp(-d_side / b)`` with ``U_rec = Q / (P b)``
(0.39 m/s for the S500, 0.3 m layer). The floor outwash spreads radially from beneath the vehicle
itself, so its mean at the vehicle's own centre vanishes; what the vehicle feels of its own wake
near the floor is the re-ingested turbulence (the ``low_gain`` term) and the ground effect on
thrust (:func:`quadsmc_gym.world.aero.ground_effect_factor`).

**Implementation.** The per-vehicle arithmetic is written once, as compiled functions:
:func:`turbulence_point` (mean flow, intensities and time constants at one point) and
:func:`turbulence_velocity` (the whole call: validation, clocks, OU steps with the vehicle's own
streams, the sum). Parameters travel as one :data:`TURB_RECORD`, the per-vehicle state (OU
states, stream keys and counters, clocks) as an (N,) :data:`TURB_STATE` array. Bad input
(non-finite positions or times, time going backwards) raises ValueError before any state moves.
The analytic methods (:meth:`ChamberTurbulence.mean_flow`, ``room_intensity``, the time
constants) call :func:`turbulence_point` too.

**Fan + turbulence.** ``fan + ChamberTurbulence(jet=fan)`` (the wind scenarios) is one compiled
pass: the turbulence evaluates the jet anyway, and :meth:`ChamberTurbulence.velocity_after`
returns ``0 + fan + turbulence`` (the numbers of the field-by-field sum, bit for bit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from quadsmc_gym.jit import Kernel, inline, njit
from quadsmc_gym.random_streams import VehicleStreams, normals
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.aero import AIR_DENSITY
from quadsmc_gym.world.chamber import CHAMBER, Chamber
from quadsmc_gym.world.fan import FAN_RECORD, FanJet, fan_point, fan_switch
from quadsmc_gym.world.wind import (
    Time,
    WindField,
    as_pos,
    as_times,
    check_ids,
    check_pos,
    check_time,
    npmax,
    npmin,
)

__all__ = ["TURB_RECORD", "TURB_STATE", "ChamberTurbulence", "induced_velocity",
           "turbulence_point", "turbulence_velocity"]

TURB_RECORD = np.dtype([
    ("sigma", np.float64),                  # room rms per axis, m/s
    ("length_scale", np.float64),           # room L, m
    ("min_convection_speed", np.float64),   # floor of V, m/s
    ("wall_gain", np.float64),
    ("wall_scale", np.float64),             # m
    ("low_gain", np.float64),
    ("low_altitude", np.float64),           # m
    ("jet_intensity", np.float64),          # sigma_jet / |U_jet|
    ("jet_length_scale", np.float64),       # m
    ("recirculation", np.bool_),
    ("recirculation_speed", np.float64),    # U_rec, m/s
    ("recirculation_layer", np.float64),    # b, m
    ("half_extents", np.float64, (2,)),     # chamber half length x, half width y, m
    ("height", np.float64),                 # chamber height, m
    ("has_jet", np.bool_),
], align=True)
"""The parameters of one :class:`ChamberTurbulence` as the compiled functions read them."""

TURB_STATE = np.dtype([
    ("xi_room", np.float64, (3,)),   # unit-variance OU state of the room turbulence
    ("xi_jet", np.float64, (3,)),    # ... of the jet turbulence
    ("key_room", np.uint64),         # the room stream's key and counter (random_streams)
    ("ctr_room", np.uint64),
    ("key_jet", np.uint64),
    ("ctr_jet", np.uint64),
    ("t_last", np.float64),          # the vehicle's clock at its last call, s (NaN: fresh)
], align=True)
"""The per-vehicle state of :class:`ChamberTurbulence`, one record per vehicle."""


@inline
def turbulence_point(p0, p1, p2, t, f, fan):  # type: ignore[no-untyped-def]
    """At the point (p0, p1, p2) (NED, m), time t (s), turbulence record ``f`` and fan record
    ``fan`` (read only with ``f.has_jet``): (vertical mean flow m_z (m/s), room rms
    sigma_room (m/s), jet rms sigma_jet (m/s), room time constant tau_room (s), jet time
    constant tau_jet (s), the jet's velocity v0, v1, v2 (NED, m/s))."""
    hx = f.half_extents[0]
    hy = f.half_extents[1]
    mz = 0.0
    if f.recirculation:  # upward wall layer: -U_rec exp(-d_side / b)
        d = npmax(npmin(hx - abs(p0), hy - abs(p1)), 0.0)
        mz = -f.recirculation_speed * math.exp(-d / f.recirculation_layer)
    # room intensity: grows near the side walls / ceiling and below low_altitude
    dw = npmin(npmin(npmin(npmin(hx - p0, hx + p0), hy - p1), hy + p1), f.height + p2)
    wall = math.exp(-npmax(dw, 0.0) / f.wall_scale)
    low = npmax(1.0 - npmax(-p2, 0.0) / f.low_altitude, 0.0)
    s_room = f.sigma * (1.0 + f.wall_gain * wall + f.low_gain * low)
    vmin = f.min_convection_speed
    tau_room = f.length_scale / npmax(abs(mz), vmin)  # the recirculation is vertical
    v0 = v1 = v2 = 0.0
    u_jet = 0.0
    if f.has_jet:
        s = fan_switch(t, fan)
        if s != 0.0:
            v0, v1, v2 = fan_point(p0, p1, p2, fan)
            v0 *= s
            v1 *= s
            v2 *= s
        u_jet = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    tau_jet = f.jet_length_scale / npmax(u_jet, vmin)
    return mz, s_room, f.jet_intensity * u_jet, tau_room, tau_jet, v0, v1, v2


@inline
def _ou_step(xi, a, z):  # type: ignore[no-untyped-def]
    """xi (3,) <- a xi + sqrt(1 - a^2) z[0:3]: the exact OU transition (unit variance)."""
    s = math.sqrt(npmax(1.0 - a * a, 0.0))
    xi[0] = a * xi[0] + s * z[0]
    xi[1] = a * xi[1] + s * z[1]
    xi[2] = a * xi[2] + s * z[2]


@njit
def turbulence_velocity(rec, fan, state, pos, times, t, add_fan,
                        out):  # type: ignore[no-untyped-def]
    """:meth:`ChamberTurbulence.velocity` into out (N, 3), NED m/s: turbulence record array
    ``rec`` (1,), fan record array ``fan`` (1,), per-vehicle ``state`` (N,) TURB_STATE,
    positions pos (N, 3) NED m, times (N,) s or (empty) ``t`` for all. ``add_fan``: out =
    0 + jet velocity + turbulence. Returns (code, row): code 0 ok, 1 bad position, 2 bad time,
    3 time went backwards; on an error nothing was changed."""
    f = rec[0]
    fr = fan[0]
    n = pos.shape[0]
    per_row = times.shape[0] > 0
    for i in range(n):
        if not (math.isfinite(pos[i, 0]) and math.isfinite(pos[i, 1])
                and math.isfinite(pos[i, 2])):
            return 1, i
        if per_row and not math.isfinite(times[i]):
            return 2, i
    for i in range(n):
        if (times[i] if per_row else t) - state[i].t_last < 0.0:
            return 3, i
    z = np.empty(4)  # one Box-Muller draw: normals 0, 1, 2 used (the last sine unused)
    for i in range(n):
        s = state[i]
        ti = times[i] if per_row else t
        mz, s_room, s_jet, tau_room, tau_jet, v0, v1, v2 = turbulence_point(
            pos[i, 0], pos[i, 1], pos[i, 2], ti, f, fr)
        dt = ti - s.t_last  # NaN on a vehicle's first call after its reset: no step
        s.t_last = ti
        if dt > 0.0:
            normals(s.key_room, s.ctr_room, z)
            s.ctr_room += np.uint64(4)
            _ou_step(s.xi_room, math.exp(-dt / tau_room), z)
            if f.has_jet:
                normals(s.key_jet, s.ctr_jet, z)
                s.ctr_jet += np.uint64(4)
                _ou_step(s.xi_jet, math.exp(-dt / tau_jet), z)
        o0 = 0.0 + s_room * s.xi_room[0]
        o1 = 0.0 + s_room * s.xi_room[1]
        o2 = mz + s_room * s.xi_room[2]
        if f.has_jet:
            o0 += s_jet * s.xi_jet[0]
            o1 += s_jet * s.xi_jet[1]
            o2 += s_jet * s.xi_jet[2]
            if add_fan:
                o0 = (0.0 + v0) + o0
                o1 = (0.0 + v1) + o1
                o2 = (0.0 + v2) + o2
        out[i, 0] = o0
        out[i, 1] = o1
        out[i, 2] = o2
    return 0, -1


@njit
def turbulence_kernel(pos, times, t, out, rec, fan, state, add_fan):  # type: ignore[no-untyped-def]
    """:class:`ChamberTurbulence`'s kernel (:meth:`WindField.kernel`): :func:`turbulence_velocity`
    in the kernel convention."""
    code, _ = turbulence_velocity(rec, fan, state, pos, times, t, add_fan, out)
    return code


@njit
def _turbulence_terms(rec, fan, pos, times, t, out):  # type: ignore[no-untyped-def]
    """out[:, i] = :func:`turbulence_point`'s first five terms at pos[i] (times as above)."""
    f = rec[0]
    fr = fan[0]
    per_row = times.shape[0] > 0
    for i in range(pos.shape[0]):
        r = turbulence_point(pos[i, 0], pos[i, 1], pos[i, 2], times[i] if per_row else t, f, fr)
        for k in range(5):
            out[k, i] = r[k]


_NO_FAN = np.zeros(1, dtype=FAN_RECORD)


def induced_velocity(thrust: float, rotor_radius: float = 0.127, n_rotors: int = 4,
                     rho: float = AIR_DENSITY) -> float:
    """Momentum-theory hover induced velocity v_h = sqrt(T / (2 rho A)), m/s, A = n pi R^2."""
    if not (math.isfinite(thrust) and thrust >= 0):
        raise ValueError(f"thrust = {thrust!r} must be finite and >= 0 N")
    if not (math.isfinite(rotor_radius) and rotor_radius > 0) or n_rotors < 1:
        raise ValueError(f"need rotor_radius > 0 and n_rotors >= 1, got {rotor_radius}, "
                         f"{n_rotors}")
    return math.sqrt(thrust / (2.0 * rho * n_rotors * math.pi * rotor_radius**2))


def _positive(owner: str, name: str, v: float, allow_zero: bool = True) -> None:
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ValueError(f"{owner}.{name} = {v!r} must be finite and {'>=' if allow_zero else '>'}"
                         " 0")


@dataclass(eq=False)
class ChamberTurbulence(WindField):
    """Room turbulence, fan-jet turbulence and downwash recirculation (see the module doc).

    Attributes:
        sigma: room turbulence rms per axis at the chamber centre above 1 m, m/s.
        length_scale: room integral length scale L, m.
        min_convection_speed: floor of the eddy convection speed V (tau = L / V), m/s.
        wall_gain: extra relative intensity at a side wall or the ceiling (1: doubled).
        wall_scale: e-folding distance of the wall increase, m.
        low_gain: extra relative intensity at the floor (1: doubled), decreasing linearly to 0 at
            ``low_altitude``.
        low_altitude: altitude below which the intensity grows, m (paper: 1 m).
        jet: the fan whose mean jet carries turbulence, or None.
        jet_intensity: jet turbulence rms / local mean jet speed.
        jet_length_scale: jet integral length scale, m.
        recirculation: add the downwash recirculation mean flow.
        hover_thrust: thrust whose downwash recirculates, N (default: the S500's weight).
        rotor_radius: propeller radius, m (10-inch propeller).
        recirculation_layer: thickness b of the upward wall layer, m.
        chamber: the room.
    """

    sigma: float = 0.25
    length_scale: float = 0.5
    min_convection_speed: float = 0.5
    wall_gain: float = 1.0
    wall_scale: float = 0.3
    low_gain: float = 1.0
    low_altitude: float = 1.0
    jet: FanJet | None = None
    jet_intensity: float = 0.12
    jet_length_scale: float = 0.1
    recirculation: bool = True
    hover_thrust: float = S500.weight
    rotor_radius: float = 0.127
    recirculation_layer: float = 0.3
    chamber: Chamber = CHAMBER
    vehicle_streams: ClassVar[bool] = True
    _n: int | None = field(default=None, init=False, repr=False)
    _state: np.ndarray | None = field(default=None, init=False, repr=False)  # (N,) TURB_STATE

    def __post_init__(self) -> None:
        o = "ChamberTurbulence"
        for name in ("sigma", "wall_gain", "low_gain", "jet_intensity", "hover_thrust"):
            _positive(o, name, getattr(self, name))
        for name in ("length_scale", "min_convection_speed", "wall_scale", "low_altitude",
                     "jet_length_scale", "rotor_radius", "recirculation_layer"):
            _positive(o, name, getattr(self, name), allow_zero=False)
        if self.jet is not None and not isinstance(self.jet, FanJet):
            raise ValueError(f"{o}.jet must be a FanJet or None, got {self.jet!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        if not name.startswith("_"):  # a parameter changed: the record is rebuilt on next use
            self.__dict__.pop("_rec", None)

    @property
    def record(self) -> np.ndarray:
        """The parameters as a (1,) :data:`TURB_RECORD` array (rebuilt when one is set)."""
        rec = self.__dict__.get("_rec")
        if rec is None:
            rec = np.zeros(1, dtype=TURB_RECORD)
            r = rec[0]
            for name in ("sigma", "length_scale", "min_convection_speed", "wall_gain",
                         "wall_scale", "low_gain", "low_altitude", "jet_intensity",
                         "jet_length_scale", "recirculation_layer"):
                r[name] = getattr(self, name)
            r["recirculation"] = bool(self.recirculation)
            r["recirculation_speed"] = self.recirculation_speed
            r["half_extents"] = self.chamber.half_extents
            r["height"] = self.chamber.height
            r["has_jet"] = self.jet is not None
            self.__dict__["_rec"] = rec
        return rec

    def _fan_record(self) -> np.ndarray:
        return self.jet.record if self.jet is not None else _NO_FAN

    # ------------------------------------------------------------------ deterministic parts
    @property
    def recirculation_speed(self) -> float:
        """U_rec = A_disk v_h / (P b): upward speed at a side wall, m/s."""
        vh = induced_velocity(self.hover_thrust, self.rotor_radius)
        q = 4.0 * math.pi * self.rotor_radius**2 * vh
        perimeter = 2.0 * (self.chamber.length_x + self.chamber.width_y)
        return q / (perimeter * self.recirculation_layer)

    def _terms(self, t: Time, pos: np.ndarray) -> np.ndarray:
        """(5, N) compiled :func:`turbulence_point` terms: m_z, sigma_room, sigma_jet, tau_room,
        tau_jet."""
        p = check_pos(pos)
        tf, tt = as_times(t, p.shape[0])
        out = np.empty((5, p.shape[0]))
        _turbulence_terms(self.record, self._fan_record(), p, tt, tf, out)
        return out

    def mean_flow(self, pos: np.ndarray) -> np.ndarray:
        """Recirculation mean flow m(p) (N, 3), NED m/s (zero if recirculation is off)."""
        mz = self._terms(0.0, pos)[0]
        out = np.zeros((mz.shape[0], 3))
        out[:, 2] = mz
        return out

    def room_intensity(self, pos: np.ndarray) -> np.ndarray:
        """sigma_room(p), m/s rms per axis, (N,)."""
        return self._terms(0.0, pos)[1]

    def jet_intensity_at(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        """sigma_jet(p), m/s rms per axis, (N,)."""
        return self._terms(t, pos)[2]

    def room_time_constant(self, pos: np.ndarray) -> np.ndarray:
        """tau_room = L / max(V_min, |m(p)|), s, (N,)."""
        return self._terms(0.0, pos)[3]

    def jet_time_constant(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        """tau_jet = L_jet / max(V_min, |U_jet(p)|), s, (N,)."""
        return self._terms(t, pos)[4]

    # ------------------------------------------------------------------ WindField
    def reset(self, n: int, seed: Any = None, ids: np.ndarray | None = None) -> None:
        """Restart all ``n`` rows (``ids=None``) or only rows ``ids`` (the others untouched):
        per-vehicle streams from ``seed`` (one per reset row; an int seeds them all; room and
        jet are children 0 and 1), fresh stationary xi, and the row's clock restarts (its next
        call does not advance it)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n = {n!r} must be a positive integer")
        n = int(n)
        if ids is None:
            rows = np.arange(n)
            self._n = n
            self._state = np.zeros(n, dtype=TURB_STATE)
        else:
            if self._state is None or self._n != n:
                raise RuntimeError("ChamberTurbulence: a partial reset (ids) needs a full "
                                   f"reset(n={n}, seed) first")
            rows = check_ids(ids, n)
            if rows.size == 0:
                return
        streams = VehicleStreams.from_seed(seed, rows.size)
        st = self._state
        for name, child in (("room", 0), ("jet", 1)):
            s = streams.spawn(child)
            st[f"xi_{name}"][rows] = s.normal(3)  # start in the stationary distribution
            st[f"key_{name}"][rows] = s.keys
            st[f"ctr_{name}"][rows] = s.counters
        st["t_last"][rows] = np.nan

    def velocity(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        return self._velocity(t, pos, False)

    def velocity_after(self, other: WindField, t: Time, pos: np.ndarray) -> np.ndarray | None:
        """``0 + jet.velocity(t, pos) + self.velocity(t, pos)`` in one pass when ``other`` is
        this field's own jet (a plain :class:`FanJet`); else None."""
        if other is not self.jet or type(other) is not FanJet:
            return None
        return self._velocity(t, pos, True)

    def kernel(self) -> Kernel:
        """:meth:`WindField.kernel`: :func:`turbulence_kernel` on this field's records and
        per-vehicle state (bound after :meth:`reset`)."""
        return self._kernel(False)

    def kernel_after(self, other: WindField) -> Kernel | None:
        """The kernel of ``jet + self`` in one pass, where ``other`` is this field's own jet."""
        if other is not self.jet or type(other) is not FanJet:
            return None
        return self._kernel(True)

    def _kernel(self, add_fan: bool) -> Kernel:
        if self._state is None:
            raise RuntimeError("ChamberTurbulence.kernel called before reset(n, seed)")
        return Kernel(turbulence_kernel, (self.record, self._fan_record(), self._state,
                                          add_fan))

    def _velocity(self, t: Time, pos: np.ndarray, add_fan: bool) -> np.ndarray:
        st = self._state
        if st is None:
            raise RuntimeError("ChamberTurbulence.velocity called before reset(n, seed)")
        p = as_pos(pos)
        n = p.shape[0]
        if n != self._n:
            raise ValueError(f"positions have {n} rows, the field was reset for n = {self._n}")
        tf, tt = as_times(t, n)
        out = np.empty((n, 3))
        code, row = turbulence_velocity(self.record, self._fan_record(), st, p, tt, tf, add_fan,
                                        out)
        if code:
            check_pos(p)
            check_time(t, n)
            tr = float(tt[row]) if tt.shape[0] else tf
            raise ValueError(f"time went backwards: t = {tr} after {st['t_last'][row]} (row "
                             f"{row}); t must be non-decreasing between resets")
        return out
