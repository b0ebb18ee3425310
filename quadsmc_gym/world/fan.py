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

Implementation: :meth:`FanJet.velocity` runs the compiled kernels of
:mod:`quadsmc_gym.kernels.world` (around numpy's ``exp`` and ``tanh``, so the numbers are
bit-identical), or the vectorised numpy methods below when ``QUADSMC_KERNELS=numpy`` was set at
construction; unusual inputs (other dtypes, lists) always take the numpy path, which raises the
errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.kernels import world as _kw
from quadsmc_gym.world.chamber import CHAMBER, Chamber
from quadsmc_gym.world.wind import WindField, check_pos, check_time, kernel_times

__all__ = ["CORE_LENGTH_RATIO", "SPREAD_RATE", "FanJet"]

_F64 = np.dtype(np.float64)

CORE_LENGTH_RATIO = 6.2
"""Potential-core length over nozzle diameter, K (Albertson et al. 1950); also the 1/x decay
constant: U_c / U0 = K D / x beyond the core."""

SPREAD_RATE = 0.081
"""Growth of the Gaussian profile's standard deviation with axial distance, C (Albertson et al.
1950): sigma = C x."""


@dataclass(frozen=True)
class FanJet(WindField):
    """A stationary round fan blowing a free jet (see the module docstring for the model).

    Attributes:
        position: nozzle centre, world NED, m.
        target: a point on the jet axis downstream (the aim point), world NED, m.
        diameter: nozzle (fan) diameter D, m.
        speed_at_target: mean centreline speed at ``target``, m/s (paper: up to 9 m/s at the
            vehicle); the exit speed follows from the model (:attr:`exit_speed`).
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
        for name in ("position", "target"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.isfinite(v).all():
                raise ValueError(f"FanJet.{name} must be 3 finite components, got "
                                 f"{getattr(self, name)!r}")
        if np.linalg.norm(np.subtract(self.target, self.position)) < 1e-6:
            raise ValueError("FanJet.target must differ from FanJet.position (it sets the axis)")
        for name in ("diameter", "wall_layer", "core_length_ratio", "spread_rate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"FanJet.{name} = {v!r} must be finite and > 0")
        if not (math.isfinite(self.speed_at_target) and self.speed_at_target >= 0):
            raise ValueError(f"FanJet.speed_at_target = {self.speed_at_target!r} must be finite "
                             "and >= 0 m/s")
        if not (math.isfinite(self.ramp_time) and self.ramp_time >= 0):
            raise ValueError(f"FanJet.ramp_time = {self.ramp_time!r} must be finite and >= 0")
        if math.isnan(self.t_on) or math.isnan(self.t_off) or not self.t_on < self.t_off:
            raise ValueError(f"need FanJet.t_on < t_off, got {self.t_on!r}, {self.t_off!r}")
        if self.chamber is not None and not bool(
                self.chamber.contains(np.asarray(self.position, dtype=float))):
            raise ValueError(f"FanJet.position {self.position} is outside the chamber")
        object.__setattr__(self, "_kern", kernels_enabled())

    @cached_property
    def _kernel_params(self) -> np.ndarray:
        """The parameter vector of the kernels (layout: ``quadsmc_gym.kernels.world.FAN_PARAMS``),
        every entry computed as the numpy methods compute it."""
        e = self.axis
        ch = self.chamber
        hx, hy = (ch.half_extents if ch is not None else (0.0, 0.0))
        v = {"px": self.position[0], "py": self.position[1], "pz": self.position[2],
             "e0": e[0], "e1": e[1], "e2": e[2], "diameter": self.diameter,
             "core_length": self.core_length, "spread_rate": self.spread_rate,
             "min_width": 0.02 * self.diameter, "exit_speed": self.exit_speed,
             "has_chamber": float(ch is not None), "hx": hx, "hy": hy,
             "height": ch.height if ch is not None else 0.0, "wall_layer": self.wall_layer,
             "t_on": self.t_on, "t_off": self.t_off, "ramp_time": self.ramp_time,
             "four_minus_pi": 4.0 - math.pi, "sqrt_pi": math.sqrt(math.pi),
             "half_diameter": 0.5 * self.diameter}
        fp = np.array([float(v[k]) for k in _kw.FAN_PARAMS], dtype=np.float64)
        fp.setflags(write=False)
        return fp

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
        return self.speed_at_target / float(self.centreline_ratio(self.target_distance))

    def local_coords(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axial distance x (N,) and radial distance r (N,) from the jet axis, m."""
        d = np.asarray(pos, dtype=float) - np.asarray(self.position, dtype=float)
        e = self.axis
        # fixed-order sum (not d @ e: BLAS sums in an N-dependent order), so that a vehicle's
        # wind does not depend on the batch size
        x = d[..., 0] * e[0] + d[..., 1] * e[1] + d[..., 2] * e[2]
        r = np.linalg.norm(d - x[..., None] * self.axis, axis=-1)
        return x, r

    # ------------------------------------------------------------------ the model
    def centreline_ratio(self, x: np.ndarray | float) -> np.ndarray:
        """U_c(x) / U0 on the axis: 1 in the core, x_c / x beyond; 0 behind the nozzle."""
        x = np.asarray(x, dtype=float)
        xc = self.core_length
        return np.where(x < 0.0, 0.0, xc / np.maximum(x, xc))

    def gaussian_width(self, x: np.ndarray | float) -> np.ndarray:
        """Gaussian standard deviation sigma(x) = C x of the radial profile, m (floor 0.02 D)."""
        return np.maximum(self.spread_rate * np.asarray(x, dtype=float), 0.02 * self.diameter)

    def core_radius(self, x: np.ndarray | float) -> np.ndarray:
        """Radius of the potential core r_c(x), m (0 from the end of the core on).

        Chosen so that the momentum flux of the core plus its Gaussian shear layer equals the
        nozzle's: ``r_c^2 + sqrt(pi) sigma r_c + sigma^2 = D^2 / 4``, i.e. ``r_c = (sqrt(D^2 -
        (4 - pi) sigma^2) - sqrt(pi) sigma) / 2``: D/2 at the nozzle, shrinking almost linearly
        to 0 at x = 0.99 x_c (Albertson et al. 1950 draw it linear).
        """
        x = np.asarray(x, dtype=float)
        d = self.diameter
        sig = self.gaussian_width(x)
        disc = np.maximum(d * d - (4.0 - math.pi) * sig * sig, 0.0)
        rc = 0.5 * (np.sqrt(disc) - math.sqrt(math.pi) * sig)
        return np.where(x >= self.core_length, 0.0, np.clip(rc, 0.0, 0.5 * d))

    def half_width(self, x: np.ndarray | float) -> np.ndarray:
        """Radius where the speed is half the centreline speed, m."""
        return self.core_radius(x) + math.sqrt(2.0 * math.log(2.0)) * self.gaussian_width(x)

    def profile(self, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Mean speed / U0 at axial x and radial r (steady, free jet, no walls), (N,)."""
        x = np.asarray(x, dtype=float)
        excess = np.maximum(np.asarray(r, dtype=float) - self.core_radius(x), 0.0)
        sig = self.gaussian_width(x)
        arg = np.minimum(0.5 * (excess / sig) ** 2, 300.0)  # no underflow far outside the jet
        return self.centreline_ratio(x) * np.exp(-arg)

    def switch(self, t: float | np.ndarray) -> float | np.ndarray:
        """On/off envelope in [0, 1] at time t (linear spin-up/down over ramp_time): a float for
        a float t, (N,) for (N,) per-vehicle times."""
        t = check_time(t)
        s = self._switch(np.atleast_1d(t))
        return s if isinstance(t, np.ndarray) else float(s[0])

    def _switch(self, t: np.ndarray) -> np.ndarray:
        on = (t >= self.t_on) & (t < self.t_off + self.ramp_time)
        if self.ramp_time == 0.0:
            return (on & (t < self.t_off)).astype(float)
        up = np.minimum((t - self.t_on) / self.ramp_time, 1.0)  # t_on = -inf: inf -> 1
        down = np.clip((self.t_off + self.ramp_time - t) / self.ramp_time, 0.0, 1.0)
        return np.where(on, np.minimum(up, down), 0.0)

    def steady_velocity(self, pos: np.ndarray) -> np.ndarray:
        """Mean jet velocity (N, 3), NED m/s, with the fan fully on (walls applied)."""
        p = check_pos(pos)
        x, r = self.local_coords(p)
        v = (self.exit_speed * self.profile(x, r))[:, None] * self.axis
        if self.chamber is not None:
            d = self.chamber.surface_distances(p)                       # (N, 6)
            damp = np.tanh(np.maximum(d, 0.0) / self.wall_layer)        # 0 on / beyond a wall
            # surfaces come in opposite pairs along x, y, z (SURFACE_NORMALS): the normal
            # component along each axis is scaled by both of its walls' factors
            v *= damp[:, 0::2] * damp[:, 1::2]
            v[np.min(d, axis=1) < 0.0] = 0.0                            # outside the chamber
        return v

    def velocity(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        if self.__dict__.get("_kern", False):
            v = self._velocity_kernel(t, pos)
            if v is not None:
                return v
        return self._velocity_numpy(t, pos)

    def _velocity_kernel(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray | None:
        """:meth:`velocity` through the kernels; None where the input needs the numpy path
        (other types, non-finite values: it raises the errors)."""
        if type(pos) is not np.ndarray or pos.dtype is not _F64 or pos.ndim != 2 \
                or pos.shape[1] != 3:
            return None
        n = pos.shape[0]
        times = kernel_times(t, n)
        if times is None:
            return None
        tf, tt = times
        p = np.ascontiguousarray(pos)
        fp = self._kernel_params
        w = (np.empty if self.chamber is not None else np.zeros)((_kw.FAN_ROWS, n))
        code = _kw.fan_prep(p, tt, tf, fp, w)
        if code < 0:
            return None
        if code == 0:
            return np.zeros_like(pos)
        np.exp(w[0], out=w[0])
        if self.chamber is not None:
            np.tanh(w[1:7], out=w[1:7])
        out = np.empty((n, 3))
        _kw.fan_out(p, fp, w, out)
        return out

    def _velocity_numpy(self, t: float | np.ndarray, pos: np.ndarray) -> np.ndarray:
        """:meth:`velocity`, the vectorised numpy reference."""
        p = check_pos(pos)
        tt = check_time(t, p.shape[0])
        s = self._switch(np.atleast_1d(tt))
        if not s.any():
            return np.zeros_like(p)
        if (s == 1.0).all():
            return self.steady_velocity(p)
        return np.broadcast_to(s, p.shape[:1])[:, None] * self.steady_velocity(p)
