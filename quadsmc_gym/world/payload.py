"""Hanging payloads of the paper (section 4.1): a 131.7 g ball on a 0.35 m string.

The string hangs from the bottom of the frame under the CM (``"cm"``) or from the foot of the
right-rear landing-gear leg, under motor 4 (``"offset"``). Hanging still, the offset ball's weight
(1.292 N) at a lever of l / sqrt(2) = 0.1768 m gives 0.2284 N m on roll and on pitch, both positive
in NED/FRD; the paper quotes 0.2278 N m.
"""

from __future__ import annotations

import math
from dataclasses import InitVar, dataclass

import numpy as np

from quadsmc_gym.validation import ArgumentTypeError, finite_float, finite_vector
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.chamber import CHAMBER

__all__ = ["MAX_DRAG_COEFFICIENT", "PAYLOAD_NAMES", "Payload", "max_payload_mass",
           "payload_from_name"]

PAYLOAD_NAMES = ("cm", "offset")
MAX_DRAG_COEFFICIENT = 2.0
"""The largest drag coefficient a hanging payload may have over its cross-section pi r^2 (a
sphere has 0.47, a flat plate 1.2, a cup facing the flow 1.4-2.3): ``drag_area`` <= 2 pi r^2."""


def max_payload_mass(vehicle: VehicleParams = S500) -> float:
    """The heaviest payload ``vehicle`` can still hold up at full thrust, kg:
    ``4 Tmax / g - m`` (2.61 kg for the S500); a heavier one could never leave the floor."""
    return 4.0 * vehicle.Tmax / vehicle.g - vehicle.m


@dataclass(frozen=True)
class Payload:
    """A point-mass ball on a massless string.

    Every value is checked against what can hang from the vehicle in the chamber (a clear
    ValueError naming the field, the value and the bounds, for a physically impossible payload
    that the plants could not integrate):

    Attributes:
        mass: ball mass, kg (paper: 131.7 g); > 0 and at most :func:`max_payload_mass` (2.61
            kg: what the S500 holds up at full thrust).
        length: string length from attachment point to ball centre, m (paper: 0.35 m); longer
            than the ball's radius and at most the chamber's height (2.3 m).
        attach_frd: attachment point in body FRD relative to the CM, m, (3,), a tuple of
            floats; on the airframe (:meth:`~quadsmc_gym.vehicle.VehicleParams.frame_contains`:
            within ``l`` of the body z axis, between the rotor plane and the landing gear's
            feet).
        radius: ball radius for collisions and drawing, m (a 131.7 g steel ball: 16 mm); > 0.
        drag_area: ball drag area Cd*A, m^2 (sphere, Cd 0.47, radius 16 mm); between 0 and
            :data:`MAX_DRAG_COEFFICIENT` pi radius^2.
        name: label, a non-empty string.
        vehicle: (init only) the vehicle it hangs from, default the S500: the bounds of
            ``mass`` and ``attach_frd`` are its.
    """

    mass: float = 0.1317
    length: float = 0.35
    attach_frd: tuple[float, float, float] = (0.0, 0.0, 0.05)
    radius: float = 0.016
    drag_area: float = 0.47 * np.pi * 0.016**2
    name: str = "cm"
    vehicle: InitVar[VehicleParams] = S500

    def __post_init__(self, vehicle: VehicleParams) -> None:
        if not isinstance(vehicle, VehicleParams):
            raise ArgumentTypeError(f"Payload vehicle = {vehicle!r} is not a VehicleParams")
        put = object.__setattr__
        put(self, "mass", finite_float("Payload.mass (kg)", self.mass, 0.0,
                                       round(max_payload_mass(vehicle), 4), low_open=True))
        put(self, "radius", finite_float("Payload.radius (m)", self.radius, 0.0,
                                         low_open=True))
        put(self, "length", finite_float("Payload.length (m)", self.length, self.radius,
                                         CHAMBER.height, low_open=True))
        put(self, "drag_area", finite_float(
            "Payload.drag_area (m^2)", self.drag_area, 0.0,
            MAX_DRAG_COEFFICIENT * math.pi * self.radius ** 2))
        attach = finite_vector("Payload.attach_frd (m)", self.attach_frd, (3,))
        if not vehicle.frame_contains(attach):
            r, top, bottom = vehicle.frame_extent
            raise ValueError(f"Payload.attach_frd = {attach.tolist()} m is not on the airframe; "
                             f"allowed: body FRD points within {r:g} m of the body z axis and "
                             f"{top:g} <= z <= {bottom:g} m (rotor plane to landing-gear feet)")
        put(self, "attach_frd", tuple(attach.tolist()))
        if not isinstance(self.name, str) or not self.name:
            raise ArgumentTypeError(f"Payload.name = {self.name!r}; allowed: a non-empty string")

    @property
    def attach(self) -> np.ndarray:
        """Attachment point, body FRD, m, (3,)."""
        return np.asarray(self.attach_frd, dtype=float)

    def static_torque(self, g: float = S500.g) -> np.ndarray:
        """Torque about the CM (body FRD, N m) of the ball hanging still under a level vehicle."""
        return np.cross(self.attach, np.array([0.0, 0.0, self.mass * g]))


def payload_from_name(name: str | Payload | None, vehicle: VehicleParams = S500) -> Payload | None:
    """``None``, ``"cm"`` or ``"offset"`` (or a :class:`Payload`) -> the payload, or None."""
    if name is None:
        return name
    if isinstance(name, Payload):
        if vehicle is not S500:  # checked against the S500 when it was made
            Payload(name.mass, name.length, name.attach_frd, name.radius, name.drag_area,
                    name.name, vehicle=vehicle)
        return name
    gear = vehicle.cm_height_landed
    if name == "cm":
        return Payload(attach_frd=(0.0, 0.0, 0.05), name="cm", vehicle=vehicle)
    if name == "offset":
        a = vehicle.arm_offset
        # right-rear leg (under motor 4): x aft, y right, foot at the floor when landed
        return Payload(attach_frd=(-a, a, gear), name="offset", vehicle=vehicle)
    allowed = ", ".join(map(repr, PAYLOAD_NAMES))
    raise ValueError(f"unknown payload {name!r}; allowed: None, {allowed} or a Payload instance")
