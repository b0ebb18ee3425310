"""Hanging payloads of the paper (section 4.1): a 131.7 g ball on a 0.35 m string.

The string hangs from the bottom of the frame under the CM (``"cm"``) or from the foot of the
right-rear landing-gear leg, under motor 4 (``"offset"``). Hanging still, the offset ball's weight
(1.292 N) at a lever of l / sqrt(2) = 0.1768 m gives 0.2284 N m on roll and on pitch, both positive
in NED/FRD; the paper quotes 0.2278 N m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["PAYLOAD_NAMES", "Payload", "payload_from_name"]

PAYLOAD_NAMES = ("cm", "offset")


@dataclass(frozen=True)
class Payload:
    """A point-mass ball on a massless string.

    Attributes:
        mass: ball mass, kg (paper: 131.7 g).
        length: string length from attachment point to ball centre, m (paper: 0.35 m).
        attach_frd: attachment point in body FRD relative to the CM, m, (3,).
        radius: ball radius for collisions and drawing, m (a 131.7 g steel ball: 16 mm).
        drag_area: ball drag area Cd*A, m^2 (sphere, Cd 0.47, radius 16 mm).
        name: label.
    """

    mass: float = 0.1317
    length: float = 0.35
    attach_frd: tuple[float, float, float] = (0.0, 0.0, 0.05)
    radius: float = 0.016
    drag_area: float = 0.47 * np.pi * 0.016**2
    name: str = "cm"

    def __post_init__(self) -> None:
        for k in ("mass", "length", "radius"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Payload.{k} = {v!r} must be finite and > 0")
        if not (np.isfinite(self.drag_area) and self.drag_area >= 0):
            raise ValueError(f"Payload.drag_area = {self.drag_area!r} must be finite and >= 0")
        if len(self.attach_frd) != 3 or not np.isfinite(self.attach_frd).all():
            raise ValueError(f"Payload.attach_frd must be 3 finite numbers, got {self.attach_frd}")

    @property
    def attach(self) -> np.ndarray:
        """Attachment point, body FRD, m, (3,)."""
        return np.asarray(self.attach_frd, dtype=float)

    def static_torque(self, g: float = S500.g) -> np.ndarray:
        """Torque about the CM (body FRD, N m) of the ball hanging still under a level vehicle."""
        return np.cross(self.attach, np.array([0.0, 0.0, self.mass * g]))


def payload_from_name(name: str | Payload | None, vehicle: VehicleParams = S500) -> Payload | None:
    """``None``, ``"cm"`` or ``"offset"`` (or a :class:`Payload`) -> the payload, or None."""
    if name is None or isinstance(name, Payload):
        return name
    gear = vehicle.cm_height_landed
    if name == "cm":
        return Payload(attach_frd=(0.0, 0.0, 0.05), name="cm")
    if name == "offset":
        a = vehicle.arm_offset
        # right-rear leg (under motor 4): x aft, y right, foot at the floor when landed
        return Payload(attach_frd=(-a, a, gear), name="offset")
    allowed = ", ".join(map(repr, PAYLOAD_NAMES))
    raise ValueError(f"unknown payload {name!r}; allowed: None, {allowed} or a Payload instance")
