"""The S500 quadcopter: every physical parameter of the vehicle, defined once.

Conventions (see also :mod:`quadsmc_gym.frames`):

* body frame FRD (x forward, y right, z down), world frame NED, ZYX Euler angles;
* PX4 quad-x motor order: 1 front-right (CCW), 2 rear-left (CCW), 3 front-left (CW),
  4 rear-right (CW), seen from above;
* a motor factor ``v`` in [0, 1] gives thrust ``T = Tmax v`` along body -z and an anti-torque
  ``Q = Qmax v`` (paper eq. 2); a CCW propeller (seen from above) pushes the airframe clockwise
  seen from above, which is a positive torque about body +z (down).

Everything derived from these numbers (hover throttle, the allocation matrix of eq. 3, the MJCF
inertia, the control effectiveness of each SMC channel) is computed from :data:`S500`; nothing else
in the package types them again.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from quadsmc_gym.validation import finite_float

__all__ = ["S500", "VehicleParams"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _p(default: float, unit: str, source: str, doc: str) -> float:
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc})


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of a quad-x multirotor, SI units.

    Each field's ``metadata`` carries ``unit``, ``source`` and ``doc``;
    :meth:`describe` prints them as a table.
    """

    m: float = _p(1.300, "kg", "Table 1", "mass of the vehicle (without payload)")
    g: float = _p(9.810, "m/s^2", "Table 1", "gravitational acceleration")
    l: float = _p(0.250, "m", "Table 1", "motor centre to body centre (arm length, X frame)")  # noqa: E741
    Jx: float = _p(0.015, "kg m^2", "Table 1", "moment of inertia about body x")
    Jy: float = _p(0.016, "kg m^2", "Table 1", "moment of inertia about body y")
    Jz: float = _p(0.029, "kg m^2", "Table 1", "moment of inertia about body z")
    K1: float = _p(
        1.00, "N/(m/s)^2", "Table 1, eq. 1",
        "the controller's model drag-force coefficient on ground velocity (K1 v|v| per axis). "
        "It is a model term only: taken as an aerodynamic drag it would give 81 N in a 9 m/s "
        "fan jet. The plants' drag on airspeed uses drag_area instead (paper-notes.md).",
    )
    K2: float = _p(
        0.025, "N m/(rad/s)^2", "Table 1, eq. 1",
        "rotational drag torque coefficient (K2 w|w| per body axis); used by the controller's "
        "model and by both plants",
    )
    Tmax: float = _p(9.600, "N", "Table 1, eq. 2", "full thrust of one motor")
    Qmax: float = _p(0.150, "N m", "Table 1, eq. 2", "anti-torque of one motor at full thrust")
    motor_tau: float = _p(
        0.030, "s", "assumption",
        "first-order time constant of motor + propeller thrust response. Not given by the paper "
        "(section 1 only says the actuators have a response time); 30 ms is typical of a 2212 "
        "920 KV motor with a 10-inch propeller on a 400 Hz ESC.",
    )
    pwm_min_us: float = _p(1000.0, "us", "section 3.2", "PWM at motor factor 0")
    pwm_max_us: float = _p(2000.0, "us", "section 3.2", "PWM at motor factor 1")
    pwm_idle_us: float = _p(
        1075.0, "us", "assumption (section 3.2: 'idle-speed terms')",
        "lowest PWM sent to an armed motor: propellers keep spinning; the mixer's PWM stage floors "
        "commands here (PX4's PWM_MAIN_MIN idea)",
    )
    pwm_rate_hz: float = _p(400.0, "Hz", "section 1", "rate at which the ESC latches a new PWM")
    control_hz: float = _p(250.0, "Hz", "section 1", "flight-control loop rate")
    drag_area: float = _p(
        0.0110, "m^2", "calibrated: paper sec. 4.1, 4.3.1, Fig. 22",
        "effective drag area Cd*A of the airframe on airspeed, F = -1/2 rho Cd A |v_air| v_air "
        "(world.aero.drag_force). Calibrated so that the default fan (world.fan.FanJet: 9 m/s "
        "at the hover point, sec. 4.1) pushes a vehicle held still there with the paper's "
        "observer reading, about 0.5 N in -X and 0.2 N in -Y (sec. 4.3.1, Fig. 22: 0.54 N from "
        "the north-east at about 21 deg): Cd A = 0.5385 N / (0.5 * 1.204 kg/m^3 * (9 m/s)^2) = "
        "0.0110 m^2, giving 0.536 N = (-0.501, -0.192) N along the 21.0 deg jet axis "
        "(tests/test_world_calibration.py). It is an effective area: the S500's frontal area with "
        "propellers (about 0.05 m^2 at Cd ~ 1) would read 2.4 N; the jet (half-speed radius "
        "0.12 m) covers only part of the 0.5 m airframe, and the observer reads the mean force.",
    )
    rotor_z: float = _p(
        -0.040, "m", "assumption (S500 geometry)", "rotor plane above the CM (body z, FRD)"
    )
    cm_height_landed: float = _p(
        0.120, "m", "assumption (S500 landing gear)",
        "height of the CM above the floor when the vehicle stands on its landing gear",
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            finite_float(f"VehicleParams.{f.name}", getattr(self, f.name))
        for name in ("m", "g", "l", "Jx", "Jy", "Jz", "Tmax", "Qmax", "motor_tau",
                     "pwm_rate_hz", "control_hz"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"VehicleParams.{name} = {getattr(self, name)!r} must be > 0")
        for name in ("K1", "K2", "drag_area", "cm_height_landed"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"VehicleParams.{name} = {getattr(self, name)!r} must be >= 0")
        if not self.pwm_min_us <= self.pwm_idle_us < self.pwm_max_us:
            raise ValueError(
                f"need pwm_min_us <= pwm_idle_us < pwm_max_us, got {self.pwm_min_us}, "
                f"{self.pwm_idle_us}, {self.pwm_max_us}"
            )

    # ------------------------------------------------------------------ derived quantities
    @property
    def weight(self) -> float:
        """m g, N."""
        return self.m * self.g

    @property
    def hover_throttle(self) -> float:
        """Motor factor that holds the vehicle in hover, m g / (4 Tmax) (0.332 for the S500)."""
        return self.weight / (4.0 * self.Tmax)

    @property
    def arm_offset(self) -> float:
        """Motor offset along body x and y, l / sqrt(2), m."""
        return self.l / math.sqrt(2.0)

    @property
    def inertia(self) -> np.ndarray:
        """Diagonal of the inertia tensor (Jx, Jy, Jz), kg m^2, shape (3,)."""
        return np.array([self.Jx, self.Jy, self.Jz])

    @property
    def motor_positions_frd(self) -> np.ndarray:
        """Rotor hub positions in body FRD relative to the CM, m, shape (4, 3), PX4 order."""
        a = self.arm_offset
        xy = np.array([[a, a], [-a, -a], [a, -a], [-a, a]])
        return np.column_stack([xy, np.full(4, self.rotor_z)])

    @property
    def motor_spin(self) -> np.ndarray:
        """+1 for a CCW propeller (seen from above), -1 for CW; the sign of its yaw reaction
        torque about body +z (FRD). Shape (4,), PX4 order."""
        return np.array([1.0, 1.0, -1.0, -1.0])

    @property
    def frame_extent(self) -> tuple[float, float, float]:
        """The airframe about the CM, body FRD, m: ``(radius, top, bottom)``. Every point of
        the frame lies within ``radius = l`` of the body z axis (the motor hubs are the
        farthest), from ``top = rotor_z`` (the rotor plane, above the CM) down to
        ``bottom = cm_height_landed`` (the landing gear's feet). A payload hangs from a point
        of this cylinder (:meth:`frame_contains`)."""
        return self.l, self.rotor_z, self.cm_height_landed

    def frame_contains(self, point: np.ndarray) -> bool:
        """True where the body-FRD point (3,) (m, relative to the CM) lies on the airframe's
        cylinder :attr:`frame_extent` (1 um of rounding allowed)."""
        r, top, bottom = self.frame_extent
        p = np.asarray(point, dtype=float)
        tol = 1e-6
        return bool(math.hypot(p[0], p[1]) <= r + tol and top - tol <= p[2] <= bottom + tol)

    @property
    def idle_factor(self) -> float:
        """Motor factor of the idle PWM, (pwm_idle - pwm_min) / (pwm_max - pwm_min)."""
        return (self.pwm_idle_us - self.pwm_min_us) / (self.pwm_max_us - self.pwm_min_us)

    @cached_property
    def wrench_matrix(self) -> np.ndarray:
        """The allocation matrix: motor factors v (4,) -> body wrench (4,).

        Rows: collective thrust along body -z (N, positive lifts), roll moment Mx, pitch moment
        My, yaw moment Mz (N m, FRD). Derived from the rotor positions and spins: a thrust
        T along -z at r gives r x (0, 0, -T) = (-r_y T, r_x T, 0). Shape (4, 4).
        """
        r = self.motor_positions_frd
        return _frozen(np.vstack([
            np.full(4, self.Tmax),
            -r[:, 1] * self.Tmax,
            r[:, 0] * self.Tmax,
            self.motor_spin * self.Qmax,
        ]))

    @cached_property
    def channel_effectiveness(self) -> np.ndarray:
        """Wrench per unit of the normalised signals (tau_T, tau_R, tau_P, tau_Y) of eq. 3.

        (4 Tmax [N], 2 sqrt(2) l Tmax [N m], 2 sqrt(2) l Tmax [N m], 4 Qmax [N m]), shape (4,).
        """
        a4 = 4.0 * self.arm_offset * self.Tmax
        return _frozen(np.array([4.0 * self.Tmax, a4, a4, 4.0 * self.Qmax]))

    @cached_property
    def mix_matrix(self) -> np.ndarray:
        """Eq. 3: motor factors v (4,) -> normalised signals (tau_T, tau_R, tau_P, tau_Y).

        Entries are +-1/4. Derived from :attr:`wrench_matrix`, shape (4, 4).
        """
        return _frozen(self.wrench_matrix / self.channel_effectiveness[:, None])

    @cached_property
    def unmix_matrix(self) -> np.ndarray:
        """Inverse of :attr:`mix_matrix`: (tau_T, tau_R, tau_P, tau_Y) -> motor factors."""
        return _frozen(np.linalg.inv(self.mix_matrix))

    def replace(self, **changes: float) -> VehicleParams:
        """A copy with some fields changed (domain randomisation, what-if studies)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def describe(cls) -> str:
        """A plain-text table of every field with its default, unit and source."""
        rows = [f"{'name':<18}{'default':>12}  {'unit':<14}source"]
        for f in dataclasses.fields(cls):
            rows.append(f"{f.name:<18}{f.default!s:>12}  {f.metadata['unit']:<14}"
                        f"{f.metadata['source']}")
        return "\n".join(rows)


S500 = VehicleParams()
"""The paper's S500 (Table 1 plus the documented assumptions)."""
