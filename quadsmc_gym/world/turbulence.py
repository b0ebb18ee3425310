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

**Implementation.** :meth:`ChamberTurbulence.velocity` runs the compiled kernels of
:mod:`quadsmc_gym.kernels.world` (three phases around numpy's ``exp``, ``tanh`` and ``log``, so
that the numbers are bit-identical to the numpy code; a few microseconds per call at N = 1), or
the vectorised numpy methods below when ``QUADSMC_KERNELS=numpy`` was set at :meth:`reset`.
Unusual inputs (other dtypes, lists, non-finite values, time going backwards) always take the
numpy path, which raises the errors. The parameters are read at every call on both paths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.kernels import world as _kw
from quadsmc_gym.random_streams import VehicleStreams
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.aero import AIR_DENSITY
from quadsmc_gym.world.chamber import CHAMBER, Chamber
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.wind import WindField, check_ids, check_pos, check_time, kernel_times

__all__ = ["ChamberTurbulence", "OrnsteinUhlenbeck", "induced_velocity"]


_F64 = np.dtype(np.float64)
_NO_FAN = np.zeros(len(_kw.FAN_PARAMS))


def induced_velocity(thrust: float, rotor_radius: float = 0.127, n_rotors: int = 4,
                     rho: float = AIR_DENSITY) -> float:
    """Momentum-theory hover induced velocity v_h = sqrt(T / (2 rho A)), m/s, A = n pi R^2."""
    if not (math.isfinite(thrust) and thrust >= 0):
        raise ValueError(f"thrust = {thrust!r} must be finite and >= 0 N")
    if not (math.isfinite(rotor_radius) and rotor_radius > 0) or n_rotors < 1:
        raise ValueError(f"need rotor_radius > 0 and n_rotors >= 1, got {rotor_radius}, "
                         f"{n_rotors}")
    return math.sqrt(thrust / (2.0 * rho * n_rotors * math.pi * rotor_radius**2))


class OrnsteinUhlenbeck:
    """Unit-variance OU processes, shape (N, 3), advanced exactly over any step.

    ``advance(dt, tau)`` maps xi to ``a xi + sqrt(1 - a^2) n`` with ``a = exp(-dt / tau)``: the
    exact transition of ``d xi = -xi / tau dt + sqrt(2 / tau) dW``, stationary N(0, 1). Row i
    draws its ``n`` from stream i of ``rng`` (any seed :class:`VehicleStreams` takes: a
    ``Generator`` or an int is turned into N per-vehicle streams).
    """

    def __init__(self, n: int, rng: Any) -> None:
        self.streams = VehicleStreams.from_seed(rng, n)
        self.xi = self.streams.normal(3)  # start in the stationary distribution

    def advance(self, dt: float | np.ndarray, tau: np.ndarray,
                rows: np.ndarray | None = None) -> np.ndarray:
        """Advance by ``dt`` [s, scalar or (N,)] with time constants ``tau`` (N,) [s]; only the
        rows of the bool mask ``rows`` (None: all) move and draw. Returns xi (N, 3)."""
        a = np.exp(-dt / np.asarray(tau, dtype=float))
        if a.shape != self.xi.shape[:1]:
            a = np.broadcast_to(a, self.xi.shape[:1])
        if rows is None:
            noise = self.streams.normal(3)
            self.xi = a[:, None] * self.xi + np.sqrt(np.maximum(1.0 - a * a, 0.0))[:, None] * noise
            return self.xi
        idx = np.flatnonzero(rows)
        noise = self.streams.normal(3, rows=idx)
        ai = a[idx]
        self.xi[idx] = (ai[:, None] * self.xi[idx]
                        + np.sqrt(np.maximum(1.0 - ai * ai, 0.0))[:, None] * noise)
        return self.xi

    def reset_rows(self, ids: np.ndarray, streams: VehicleStreams) -> None:
        """Restart rows ``ids`` on ``streams`` (len(ids) rows) with a fresh stationary xi."""
        fresh = streams.copy()
        self.xi[ids] = fresh.normal(3)
        self.streams.reseed(ids, fresh)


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
    _room: OrnsteinUhlenbeck | None = field(default=None, init=False, repr=False)
    _jet: OrnsteinUhlenbeck | None = field(default=None, init=False, repr=False)
    _t_last: np.ndarray | None = field(default=None, init=False, repr=False)  # (N,), NaN: fresh
    _t_common: float | None = field(default=None, init=False, repr=False)  # shared last t
    _kern: bool = field(default=False, init=False, repr=False)  # the kernels (set at reset)
    _kp: tuple[Any, ...] | None = field(default=None, init=False, repr=False)  # kernel plan

    def __post_init__(self) -> None:
        o = "ChamberTurbulence"
        for name in ("sigma", "wall_gain", "low_gain", "jet_intensity", "hover_thrust"):
            _positive(o, name, getattr(self, name))
        for name in ("length_scale", "min_convection_speed", "wall_scale", "low_altitude",
                     "jet_length_scale", "rotor_radius", "recirculation_layer"):
            _positive(o, name, getattr(self, name), allow_zero=False)
        if self.jet is not None and not isinstance(self.jet, FanJet):
            raise ValueError(f"{o}.jet must be a FanJet or None, got {self.jet!r}")

    def __getstate__(self) -> dict[str, Any]:
        # the kernel plan holds views of the work block: a copy (pickle, deepcopy) rebuilds it
        state = dict(self.__dict__)
        state["_kp"] = None
        return state

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        if not name.startswith("_"):  # a parameter changed: rebuild the kernels' plan
            object.__setattr__(self, "_kp", None)

    def _kernel_plan(self) -> tuple[Any, ...]:
        """The kernels' parameter vectors and the views of the work block that numpy's ufuncs
        run on: (turbulence parameters (layout ``quadsmc_gym.kernels.world.TURB_PARAMS``, each
        entry as the numpy methods compute it), the fan's, the exp rows, the tanh rows or None,
        the OU exp rows, the log rows). Cached until a parameter is set or the field reset."""
        hx, hy = self.chamber.half_extents
        fan = self.jet
        v = {"sigma": self.sigma, "length_scale": self.length_scale,
             "min_convection_speed": self.min_convection_speed,
             "wall_gain": self.wall_gain, "wall_scale": self.wall_scale,
             "low_gain": self.low_gain, "low_altitude": self.low_altitude,
             "jet_intensity": self.jet_intensity, "jet_length_scale": self.jet_length_scale,
             "recirculation": float(bool(self.recirculation)),
             "recirculation_speed": self.recirculation_speed,
             "recirculation_layer": self.recirculation_layer, "hx": hx, "hy": hy,
             "height": self.chamber.height, "has_jet": float(fan is not None)}
        tp = np.array([float(v[k]) for k in _kw.TURB_PARAMS], dtype=np.float64)
        w = self._work
        j = fan is not None
        plan = (tp, fan._kernel_params if j else _NO_FAN,
                w[_kw.TW_EXP:_kw.TW_EXP + (3 if j else 2)],
                w[_kw.TW_FAN + 1:_kw.TW_FAN + 7] if j and fan.chamber is not None else None,
                w[_kw.TW_A:_kw.TW_A + (2 if j else 1)], w[_kw.TW_LOG:_kw.TW_LOG + (4 if j else 2)])
        object.__setattr__(self, "_kp", plan)
        return plan

    # ------------------------------------------------------------------ deterministic parts
    @property
    def recirculation_speed(self) -> float:
        """U_rec = A_disk v_h / (P b): upward speed at a side wall, m/s."""
        vh = induced_velocity(self.hover_thrust, self.rotor_radius)
        q = 4.0 * math.pi * self.rotor_radius**2 * vh
        perimeter = 2.0 * (self.chamber.length_x + self.chamber.width_y)
        return q / (perimeter * self.recirculation_layer)

    def mean_flow(self, pos: np.ndarray) -> np.ndarray:
        """Recirculation mean flow m(p) (N, 3), NED m/s (zero if recirculation is off)."""
        return self._mean_flow(check_pos(pos))

    def _mean_flow(self, p: np.ndarray) -> np.ndarray:
        out = np.zeros_like(p)
        if self.recirculation:
            d = np.maximum(self.chamber.side_wall_distance(p), 0.0)
            out[:, 2] = -self.recirculation_speed * np.exp(-d / self.recirculation_layer)
        return out

    def room_intensity(self, pos: np.ndarray) -> np.ndarray:
        """sigma_room(p), m/s rms per axis, (N,)."""
        return self._room_intensity(check_pos(pos))

    def _room_intensity(self, p: np.ndarray) -> np.ndarray:
        dist = self.chamber.surface_distances(p)
        d_wall = np.maximum(np.min(dist[:, [0, 1, 2, 3, 5]], axis=1), 0.0)  # sides + ceiling
        h = np.maximum(self.chamber.altitude(p), 0.0)
        low = np.maximum(1.0 - h / self.low_altitude, 0.0)
        return self.sigma * (1.0 + self.wall_gain * np.exp(-d_wall / self.wall_scale)
                             + self.low_gain * low)

    def _jet_speed(self, t: float | np.ndarray, p: np.ndarray) -> np.ndarray:
        if self.jet is None:
            return np.zeros(p.shape[0])
        return np.linalg.norm(self.jet.velocity(t, p), axis=1)

    def jet_intensity_at(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        """sigma_jet(p), m/s rms per axis, (N,)."""
        return self.jet_intensity * self._jet_speed(check_time(t), check_pos(pos))

    def room_time_constant(self, pos: np.ndarray) -> np.ndarray:
        """tau_room = L / max(V_min, |m(p)|), s, (N,)."""
        v = np.linalg.norm(self.mean_flow(pos), axis=1)
        return self.length_scale / np.maximum(v, self.min_convection_speed)

    def jet_time_constant(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        """tau_jet = L_jet / max(V_min, |U_jet(p)|), s, (N,)."""
        v = self._jet_speed(check_time(t), check_pos(pos))
        return self.jet_length_scale / np.maximum(v, self.min_convection_speed)

    # ------------------------------------------------------------------ WindField
    def reset(self, n: int, seed: Any = None, ids: np.ndarray | None = None) -> None:
        """Restart all ``n`` rows (``ids=None``) or only rows ``ids`` (the others untouched):
        per-vehicle streams from ``seed`` (one per reset row; an int seeds them all), fresh
        stationary xi, and the row's clock restarts (its next call does not advance it)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n = {n!r} must be a positive integer")
        if ids is None:
            streams = VehicleStreams.from_seed(seed, int(n))
            self._n = int(n)
            self._room = OrnsteinUhlenbeck(self._n, streams.spawn(0))
            self._jet = OrnsteinUhlenbeck(self._n, streams.spawn(1))
            self._t_last = np.full(self._n, np.nan)
            self._t_common = math.nan  # every row fresh
            self._kern = kernels_enabled()
            # the kernels' work block (quadsmc_gym.kernels.world.TW_ROWS) and flags
            self._work = np.zeros((_kw.TW_ROWS, self._n))
            self._flags = np.zeros(4, dtype=np.int64)
            self._kp = None
            return
        if self._room is None or self._jet is None or self._t_last is None or self._n != n:
            raise RuntimeError("ChamberTurbulence: a partial reset (ids) needs a full "
                               f"reset(n={n}, seed) first")
        rows = check_ids(ids, self._n)
        if rows.size == 0:
            return
        streams = VehicleStreams.from_seed(seed, rows.size)
        self._room.reset_rows(rows, streams.spawn(0))
        self._jet.reset_rows(rows, streams.spawn(1))
        self._t_last[rows] = np.nan
        self._t_common = math.nan if rows.size == self._n else None

    def velocity(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        if self._kern:
            v = self._velocity_kernel(t, pos)
            if v is not None:
                return v
        return self._velocity_numpy(t, pos)

    def _velocity_kernel(self, t: float | np.ndarray, pos: np.ndarray,
                         add_fan: bool = False) -> np.ndarray | None:
        """:meth:`velocity` through the kernels; None where the call needs the numpy path
        (unusual or bad input: it raises the errors, no state was touched). ``add_fan`` (with
        a jet): return ``0 + jet.velocity(t, pos) + velocity(t, pos)``, the numbers of
        ``jet + self`` (:class:`~quadsmc_gym.world.wind.SumField`), from the jet evaluation
        the turbulence makes anyway."""
        n = self._n
        room, jet = self._room, self._jet
        if (type(pos) is not np.ndarray or pos.dtype is not _F64 or pos.shape != (n, 3)
                or room is None or jet is None or self._t_last is None):
            return None
        times = kernel_times(t, n)
        if times is None:
            return None
        tf, tt = times
        plan = self._kp if self._kp is not None else self._kernel_plan()
        tp, fp, e, th, a, lu = plan
        common = self._t_common
        per_row = common is None or tt.shape[0] > 0
        p = pos if pos.flags.c_contiguous else np.ascontiguousarray(pos)
        w, flags = self._work, self._flags
        rs, js = room.streams, jet.streams
        _kw.turb_prep(p, tt, tf, per_row, math.nan if common is None else common, self._t_last,
                      tp, fp, rs.keys, rs.counters, js.keys, js.counters, w, flags)
        code, _, moving, same = flags.tolist()
        if code != 0:
            return None  # the numpy path raises (bad position or time, time going back)
        # (straight into __dict__: __setattr__ is the parameters' cache invalidation)
        self.__dict__["_t_common"] = ((tf if not tt.shape[0] else float(tt[0])) if same
                                      else None)
        np.exp(e, out=e)
        if th is not None:
            np.tanh(th, out=th)
        _kw.turb_mid(p, tp, fp, w)
        advance = moving > 0
        if advance:
            np.exp(a, out=a)
            np.log(lu, out=lu)
        out = np.empty((n, 3))
        _kw.turb_finish(tp, w, room.xi, rs.keys, rs.counters, jet.xi, js.keys, js.counters,
                        advance, add_fan, out)
        return out

    def _velocity_numpy(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        """:meth:`velocity`, the vectorised numpy reference."""
        p = check_pos(pos)
        if self._room is None or self._jet is None or self._t_last is None:
            raise RuntimeError("ChamberTurbulence.velocity called before reset(n, seed)")
        if p.shape[0] != self._n:
            raise ValueError(f"positions have {p.shape[0]} rows, the field was reset for "
                             f"n = {self._n}")
        t = check_time(t, self._n)
        mean = self._mean_flow(p)
        u_jet = self._jet_speed(t, p) if self.jet is not None else None
        # the time step of every row: a float while every row shares its clock (the common
        # case), else per row; NaN on a row's first call after its reset (no advance)
        common = self._t_common
        if common is not None and not isinstance(t, np.ndarray):
            dt: float | np.ndarray = t - common if not math.isnan(common) else math.nan
            if dt < 0.0:
                raise ValueError(f"time went backwards: t = {t} after {common}; t must be "
                                 "non-decreasing between resets")
            moving: np.ndarray | None = None
            advance = dt > 0.0
            self._t_common = t
            self._t_last[...] = t
        else:
            tt = t if isinstance(t, np.ndarray) else np.full(self._n, t)
            dt = tt - self._t_last
            back = dt < 0.0
            if back.any():
                k = int(np.argmax(back))
                raise ValueError(f"time went backwards: t = {tt[k]} after {self._t_last[k]} "
                                 f"(row {k}); t must be non-decreasing between resets")
            mv = dt > 0.0
            advance = bool(mv.any())
            moving = None if mv.all() else mv
            if moving is not None:
                dt = np.where(mv, dt, 0.0)
            self._t_last = np.array(tt, dtype=float)
            self._t_common = float(tt[0]) if (tt == tt[0]).all() else None
        if advance:
            # the recirculation is vertical: |m| = |m_z|
            v_room = np.maximum(np.abs(mean[:, 2]), self.min_convection_speed)
            self._room.advance(dt, self.length_scale / v_room, moving)
            if u_jet is not None:
                v_jet = np.maximum(u_jet, self.min_convection_speed)
                self._jet.advance(dt, self.jet_length_scale / v_jet, moving)
        out = mean + self._room_intensity(p)[:, None] * self._room.xi
        if u_jet is not None:
            out += (self.jet_intensity * u_jet)[:, None] * self._jet.xi
        return out
