"""Domain randomisation: per-episode draws of the vehicle and sensor parameters (optional).

Off by default (scenarios carry ``randomization=None``). When used, each episode draws, for every
vehicle independently and from one seeded generator, uniformly within the documented ranges:

==================  ===================  =====================================================
parameter           default range        why
==================  ===================  =====================================================
m                   x (1 +- 0.05)        battery (the largest single mass) and its placement;
                                         +-65 g on 1.3 kg
Jx, Jy, Jz          x (1 +- 0.10) each   CAD vs. swing-test inertia of a small frame differ by
                                         about 10 %
Tmax (and Qmax)     x (1 +- 0.05)        battery voltage sag over a flight (16.8 -> 14.8 V) and
                                         propeller spread; Qmax scales with Tmax (same props)
motor_tau           0.020 - 0.050 s      spread of 2212-class motors with 10-inch props on
                                         400 Hz ESCs (the default 0.030 s is an assumption)
drag_area           x (1 +- 0.30)        the effective area is calibrated from one observer
                                         reading (paper Fig. 22); +-30 % covers its spread
sensor noise        x [0.5, 2] (log)     scale on every noise level of the sensor model
==================  ===================  =====================================================

In a world with a real vehicle and estimate errors (the lab world,
:mod:`quadsmc_gym.world.lab`; ``sample(..., world=...)``), each vehicle also draws the parts of
its :class:`~quadsmc_gym.world.lab.RealVehicle` and its attitude bias that differ from one
airframe (or one calibration) to the next, after the draws above (so those stay what they are
for a seed, and a world without these parts draws exactly the numbers above):

==================  ===================  =====================================================
parameter           default range        why
==================  ===================  =====================================================
motor_spread        1 + U(-0.03, 0.03)   one set of 2212 motors + 10-inch props differs by a
                    per motor, then      few percent in static thrust (magnet, winding and
                    divided by the       balance tolerances; the world's fixed pattern is
                    four's mean: each    +-2 %). Renormalised to mean 1: the set's mean thrust
                    in [0.97 / 1.015,    is what ``hover_offset_z`` fixes (and m, Tmax draw
                    1.03 / 0.985], i.e.  its level), so the spread only redistributes it
                    -4.4 to +4.6 %
cm_offset           x, y U(-8, 8) mm;    battery strap position and the camera / cable
                    z 0 (replaces the    placement from flight to flight; the height of the CM
                    world's (4, -3) mm)  is not randomised (the frame stacks are fixed)
battery_sag         0.05 - 0.25 V/min    pack age, temperature and charge state change the
                                         sag under the ~12 A hover load (the world's 0.12 V/min
                                         is a fresh 5000 mAh 4S pack in the flat part of its
                                         discharge curve); the range spans a fresh to a worn
                                         pack
curvature           0.00 - 0.15          how well PX4's ``THR_MDL_FAC`` linearises the thrust
                                         curve of this motor / prop / ESC set; over the range
                                         the centred payload reads 0.99-0.95 N (the world's
                                         0.05: 0.97 N), all "about 1 N" as the paper saw. The
                                         full thrust is re-derived from ``hover_offset_z``
                                         (the -3 N hover reading stays)
attitude bias       world's + U(-1, 1)   the VIO camera / IMU misalignment differs with each
(roll, pitch)       deg each; yaw as     mounting and level calibration (about a degree); the
                    the world's          world's bias (from the paper's hover readings) is the
                                         centre
==================  ===================  =====================================================

Fixed (not drawn): ``RealVehicle.dead_band``, ``battery_start_v`` and ``hover_offset_z`` (the
ESC's idle setting and the take-off charge are one setting of one flight stack, and the hover
offset is the reading that defines the full thrust), and ``EstimateErrors.vio_latency_s`` (one
VIO + EKF pipeline, whose delay is a property of the software, not of the airframe). A lab
draw set to None keeps the world's value; :data:`NO_RANDOMIZATION` keeps them all.

The vehicles come back as :class:`~quadsmc_gym.vehicle.VehicleParams` made with ``.replace`` (plants
take a list of N of them via ``set_vehicles``); the noise scale as an (N,) array for
:meth:`quadsmc_gym.world.sensors.SensorModel.reset`; the real vehicles as a list of N
:class:`~quadsmc_gym.world.lab.RealVehicle` (``set_vehicles(vehicles, real)``) and the attitude
biases as an (N, 3) array (``SensorModel.reset(..., euler_bias=...)``), each None in a world
without that part.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsmc_gym.validation import finite_float
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.lab import RealVehicle, World, get_world, world_attitude_bias

__all__ = ["NO_RANDOMIZATION", "DomainRandomization", "RandomDraw"]


@dataclass(frozen=True)
class RandomDraw:
    """One episode's draw: ``vehicles`` (list of N VehicleParams), ``noise_scale`` (N,);
    ``real`` (list of N :class:`~quadsmc_gym.world.lab.RealVehicle`, or None in a world without
    a real vehicle) and ``euler_bias`` ((N, 3) rad, the estimate's attitude bias per vehicle, or
    None in a world without estimate errors)."""

    vehicles: list[VehicleParams]
    noise_scale: np.ndarray
    real: list[RealVehicle] | None = None
    euler_bias: np.ndarray | None = None


def _check_range(name: str, value: Any, low: float, high: float | None, *,
                 low_open: bool = False) -> None:
    """A ``(low, high)`` range: both ends finite within [low, high] (low excluded with
    ``low_open``) and in order; ValueError naming ``name`` otherwise."""
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}; allowed: a (low, high) pair") from None
    finite_float(f"{name}[0]", lo, low, high, low_open=low_open)
    finite_float(f"{name}[1]", hi, low, high, low_open=low_open)
    if lo > hi:
        raise ValueError(f"{name} = {value!r}; allowed: low <= high")


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges of the per-episode parameter draws (see the module docstring). The last five are
    drawn only in a world that has the part they change (``World.vehicle``,
    ``World.estimate``).

    Attributes:
        mass_rel: relative half-range of the mass (0.05: +-5 %), in [0, 1).
        inertia_rel: relative half-range of each of Jx, Jy, Jz, in [0, 1).
        tmax_rel: relative half-range of Tmax (Qmax follows), in [0, 1).
        motor_tau_range: (low, high) motor time constant, s, 0 < low <= high.
        drag_area_rel: relative half-range of drag_area, in [0, 1).
        noise_scale_range: (low, high) sensor-noise multiplier, 0 < low <= high, drawn
            log-uniformly.
        motor_spread_rel: half-range r of each motor's thrust factor ``1 + U(-r, r)`` before the
            four are divided by their mean, in [0, 0.2]; None keeps the world's pattern.
        cm_offset_max: half-range of the CM offset's x and y, m, in [0, 0.05] (z 0); None
            keeps the world's offset.
        battery_sag_range: (low, high) battery sag, V/min, 0 <= low <= high; None keeps the
            world's.
        curvature_range: (low, high) thrust-curve curvature, 0 <= low <= high <= 1; None keeps
            the world's.
        attitude_bias_max: half-range added to the world's roll and pitch bias, rad, in
            [0, 0.05] (default 1 deg); None keeps the world's bias.
    """

    mass_rel: float = 0.05
    inertia_rel: float = 0.10
    tmax_rel: float = 0.05
    motor_tau_range: tuple[float, float] = (0.020, 0.050)
    drag_area_rel: float = 0.30
    noise_scale_range: tuple[float, float] = (0.5, 2.0)
    motor_spread_rel: float | None = 0.03
    cm_offset_max: float | None = 0.008
    battery_sag_range: tuple[float, float] | None = (0.05, 0.25)
    curvature_range: tuple[float, float] | None = (0.0, 0.15)
    attitude_bias_max: float | None = math.radians(1.0)

    def __post_init__(self) -> None:
        name = "DomainRandomization."
        for k in ("mass_rel", "inertia_rel", "tmax_rel", "drag_area_rel"):
            finite_float(name + k, getattr(self, k), 0.0, 1.0, high_open=True)
        for k in ("motor_tau_range", "noise_scale_range"):
            _check_range(name + k, getattr(self, k), 0.0, None, low_open=True)
        for k, top in (("motor_spread_rel", 0.2), ("cm_offset_max", 0.05),
                       ("attitude_bias_max", 0.05)):
            if getattr(self, k) is not None:  # None keeps the world's value
                finite_float(name + k, getattr(self, k), 0.0, top)
        for k, top in (("battery_sag_range", None), ("curvature_range", 1.0)):
            if getattr(self, k) is not None:
                _check_range(name + k, getattr(self, k), 0.0, top)

    def sample(self, n: int, seed: int | np.random.Generator | None,
               base: VehicleParams = S500, world: str | World | None = None) -> RandomDraw:
        """Draw N vehicles around ``base`` and N noise scales from ``seed``; in ``world`` (None:
        the ideal world) also N real vehicles around ``world.vehicle`` and N attitude biases
        around the world's (:func:`~quadsmc_gym.world.lab.world_attitude_bias` of ``base``),
        drawn after the others from the same generator."""
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n = {n!r} must be a positive integer")
        rng = np.random.default_rng(seed)

        def rel(half: float, size: int | tuple[int, ...] = n) -> np.ndarray:
            return 1.0 + rng.uniform(-half, half, size)

        m = rel(self.mass_rel)
        j = rel(self.inertia_rel, (n, 3))
        # A rigid body needs Jx + Jy >= Jz (and the other two triangle inequalities); the S500
        # sits close to that edge (0.015 + 0.016 vs 0.029), so independent draws can leave it.
        # Project each draw back: scale Jz down to at most Jx + Jy (the others hold easily).
        jx, jy, jz = base.Jx * j[:, 0], base.Jy * j[:, 1], base.Jz * j[:, 2]
        j[:, 2] = np.minimum(jz, (jx + jy) * (1.0 - 1e-9)) / base.Jz
        t = rel(self.tmax_rel)
        tau = rng.uniform(*self.motor_tau_range, n)
        cda = rel(self.drag_area_rel)
        lo, hi = self.noise_scale_range
        noise = np.exp(rng.uniform(math.log(lo), math.log(hi), n))
        vehicles = [
            base.replace(m=base.m * m[i], Jx=base.Jx * j[i, 0], Jy=base.Jy * j[i, 1],
                         Jz=base.Jz * j[i, 2], Tmax=base.Tmax * t[i], Qmax=base.Qmax * t[i],
                         motor_tau=float(tau[i]), drag_area=base.drag_area * cda[i])
            for i in range(n)
        ]
        w = None if world is None else get_world(world)
        real = None if w is None or w.vehicle is None else self._sample_real(n, rng, w.vehicle)
        bias = None
        if w is not None and w.estimate is not None:
            bias = np.tile(np.array(world_attitude_bias(w, base)), (n, 1))
            if self.attitude_bias_max is not None:
                bias[:, :2] += rng.uniform(-self.attitude_bias_max, self.attitude_bias_max,
                                           (n, 2))
        return RandomDraw(vehicles=vehicles, noise_scale=noise, real=real, euler_bias=bias)

    def _sample_real(self, n: int, rng: np.random.Generator, rv: RealVehicle
                     ) -> list[RealVehicle]:
        """N copies of ``rv`` with the drawn motor spread, CM offset, battery sag and curvature
        (in that order, each over all N vehicles; a None range keeps ``rv``'s value)."""
        changes: list[dict[str, object]] = [{} for _ in range(n)]
        if self.motor_spread_rel is not None:
            f = 1.0 + rng.uniform(-self.motor_spread_rel, self.motor_spread_rel, (n, 4))
            f /= f.mean(axis=1, keepdims=True)
            for i in range(n):
                changes[i]["motor_spread"] = tuple(f[i].tolist())
        if self.cm_offset_max is not None:
            c = rng.uniform(-self.cm_offset_max, self.cm_offset_max, (n, 2))
            for i in range(n):
                changes[i]["cm_offset"] = (float(c[i, 0]), float(c[i, 1]), 0.0)
        if self.battery_sag_range is not None:
            sag = rng.uniform(*self.battery_sag_range, n)
            for i in range(n):
                changes[i]["battery_sag_v_per_min"] = float(sag[i])
        if self.curvature_range is not None:
            k = rng.uniform(*self.curvature_range, n)
            for i in range(n):
                changes[i]["curvature"] = float(k[i])
        return [dataclasses.replace(rv, **ch) if ch else rv for ch in changes]


NO_RANDOMIZATION = DomainRandomization(mass_rel=0.0, inertia_rel=0.0, tmax_rel=0.0,
                                       motor_tau_range=(S500.motor_tau, S500.motor_tau),
                                       drag_area_rel=0.0, noise_scale_range=(1.0, 1.0),
                                       motor_spread_rel=None, cm_offset_max=None,
                                       battery_sag_range=None, curvature_range=None,
                                       attitude_bias_max=None)
"""Ranges of zero width: every draw is the base vehicle (motor_tau: the S500's), the world's
real vehicle and the world's attitude bias."""
