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

The vehicles come back as :class:`~quadsmc_gym.vehicle.VehicleParams` made with ``.replace`` (plants
take a list of N of them via ``set_vehicles``); the noise scale as an (N,) array for
:meth:`quadsmc_gym.world.sensors.SensorModel.reset`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["NO_RANDOMIZATION", "DomainRandomization", "RandomDraw"]


@dataclass(frozen=True)
class RandomDraw:
    """One episode's draw: ``vehicles`` (list of N VehicleParams), ``noise_scale`` (N,)."""

    vehicles: list[VehicleParams]
    noise_scale: np.ndarray


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges of the per-episode parameter draws (see the module docstring).

    Attributes:
        mass_rel: relative half-range of the mass (0.05: +-5 %), in [0, 1).
        inertia_rel: relative half-range of each of Jx, Jy, Jz, in [0, 1).
        tmax_rel: relative half-range of Tmax (Qmax follows), in [0, 1).
        motor_tau_range: (low, high) motor time constant, s, 0 < low <= high.
        drag_area_rel: relative half-range of drag_area, in [0, 1).
        noise_scale_range: (low, high) sensor-noise multiplier, 0 < low <= high, drawn
            log-uniformly.
    """

    mass_rel: float = 0.05
    inertia_rel: float = 0.10
    tmax_rel: float = 0.05
    motor_tau_range: tuple[float, float] = (0.020, 0.050)
    drag_area_rel: float = 0.30
    noise_scale_range: tuple[float, float] = (0.5, 2.0)

    def __post_init__(self) -> None:
        for k in ("mass_rel", "inertia_rel", "tmax_rel", "drag_area_rel"):
            v = getattr(self, k)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise ValueError(f"DomainRandomization.{k} = {v!r} must be in [0, 1)")
        for k in ("motor_tau_range", "noise_scale_range"):
            lo, hi = getattr(self, k)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
                raise ValueError(f"DomainRandomization.{k} = {(lo, hi)!r} must satisfy "
                                 "0 < low <= high (finite)")

    def sample(self, n: int, seed: int | np.random.Generator | None,
               base: VehicleParams = S500) -> RandomDraw:
        """Draw N vehicles around ``base`` and N noise scales from ``seed``."""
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
        return RandomDraw(vehicles=vehicles, noise_scale=noise)


NO_RANDOMIZATION = DomainRandomization(mass_rel=0.0, inertia_rel=0.0, tmax_rel=0.0,
                                       motor_tau_range=(S500.motor_tau, S500.motor_tau),
                                       drag_area_rel=0.0, noise_scale_range=(1.0, 1.0))
"""Ranges of zero width: every draw is the base vehicle (motor_tau: the S500's)."""
