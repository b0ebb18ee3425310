"""The two worlds a flight can run in: ``"ideal"`` (the controllers' own model) and ``"lab"``.

``"ideal"`` is the plant the package had before the lab world: thrust ``T = Tmax u`` at each
rotor, the reaction torque ``Qmax u``, drag on the airspeed at the CM, the paper's fan placed on
the vehicle, quiet room air and a bias-free estimate. It is kept for comparison and for fast
tuning, bit for bit.

``"lab"`` (the default of every env id, of ``quadsmc paper`` and of ``quadsmc compare``) is what
the paper's S500 met in its 2.15 x 2.20 x 2.30 m acrylic chamber, as far as physics and the
paper's observer readings (section 4.3) say. The controllers still use the paper's model
(eq. 1-2, Table 1); only the world changes. Four parts, each a frozen dataclass with documented
defaults and ranges:

* :class:`RotorAero` -- per-rotor aerodynamics (:mod:`quadsmc_gym.world.rotors`): each rotor sees
  the air at its own hub relative to the hub's motion; axial inflow changes the thrust (momentum
  theory + blade element), in-plane airspeed gives rotor drag (the H-force) and a
  blade-flapping moment; the reaction torque follows the thrust; airframe drag is split between
  the central body (at the CM) and the four arms (at the hubs).
* :class:`RealVehicle` -- the vehicle is not its model: the thrust curve in the motor factor
  (real full thrust, a residual curvature, the ESC's dead band), battery sag over the flight,
  per-motor thrust spread and a CM offset from the geometric centre.
* :class:`EstimateErrors` -- the VIO + IMU estimate: an attitude bias and the VIO latency of
  the position.
* :class:`LabAir` -- the chamber air: the paper's fan at its calibrated place (its axis passing
  beside the vehicle) and room turbulence scaled by the rotors' induced velocity.

Calibration (only to the paper's observer readings and to physical sources, never to Tables 2-4;
``experiments/lab_world.py`` flies every reading beside the parameter it fixes):

==============================  ======================================  =======================
observer reading (sec. 4.3)     mechanism                                fixes
==============================  ======================================  =======================
Z -3 N in nominal hover         real thrust exceeds the model's Tmax u   ``RealVehicle.
(constant)                      at the commanded factor (the secant)     hover_offset_z``
centred payload read ~1 N       the observer scales a thrust change by   ``RealVehicle.
(true 1.29 N)                   4 Tmax / (dT/du): the real slope         curvature``,
                                                                         ``dead_band``
X +0.75 N, Y -0.2 N nominal     attitude bias of the estimate            ``EstimateErrors.
(constant)                      (d = T_model sin(bias))                  hover_offset_xy``
offset payload ~0.2 N m         the same slope on the torque             (prediction)
(true 0.2278 N m)
wind -0.5 N X, -0.2 N Y,        the jet's axis passes beside the         ``LabAir.jet_miss``
~21 deg, surge then settle      vehicle (frame and hubs in its flank)    (and the 21 deg axis)
positive yaw torque in wind     the rotors on the jet's side feel more   (prediction: sign)
                                rotor drag than the others
==============================  ======================================  =======================

The flown numbers (SMC with k_f = k_t = 5 /s, MuJoCo, three seeds) are in ``docs/lab/`` and
``experiments/lab_world.py`` reproduces them. Where the lab world still misses the paper is
stated there.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from quadsmc_gym.validation import choice, finite_float, finite_vector
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.aero import ROTOR_RADIUS
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.sensors import SensorConfig
from quadsmc_gym.world.turbulence import ChamberTurbulence, induced_velocity
from quadsmc_gym.world.wind import SumField, WindField

__all__ = ["DEFAULT_WORLD", "IDEAL", "LAB", "WORLD_NAMES", "EstimateErrors", "LabAir",
           "RealVehicle", "RotorAero", "World", "estimate_config", "get_world", "world_air",
           "world_attitude_bias"]

WORLD_NAMES = ("lab", "ideal")
DEFAULT_WORLD = "lab"
"""The world of every env id, ``quadsmc paper`` and ``quadsmc compare`` unless told otherwise.
The plants and the tuning objectives default to ``"ideal"`` (the model the gains are designed
on; the paper tuned on "a purely mathematical model", section 3.4)."""


@dataclass(frozen=True)
class RotorAero:
    """Per-rotor aerodynamics of a 10-inch (1045) propeller on a 2212 920 KV motor.

    Attributes:
        inflow_slope: ``s = sigma a / (8 lambda_h)``, the blade-element slope of the thrust at a
            fixed rotor speed against the inflow, in hover units: ``T / T_static = 1 - s (l - 1)``
            with ``l`` the total inflow over the hover induced velocity. Derived: solidity
            ``sigma = 0.10`` (two blades, 20 mm mean chord, R = 127 mm), lift slope
            ``a = 5.7 /rad``, ``lambda_h = sqrt(C_T / 2) = 0.084`` from the static thrust
            coefficient of a 10 x 4.5 propeller (``C_T = 0.11`` in ``T = C_T rho n^2 D^4``,
            UIUC propeller database; ``0.0142`` in rotor units): ``s = 0.85``. Range 0.5-1.2.
        rotor_drag: linear rotor drag (H-force) at the hover rotor speed, mass-normalised:
            ``F_H = -rotor_drag m / 4 (Omega / Omega_h) v_inplane`` per rotor, 1/s. The linear
            rotor-drag model of Faessler, Franchi & Scaramuzza (IEEE RA-L 3(2), 2018) and of
            RotorPy, with a coefficient of the order they identify for small quadrotors (a few
            tenths of 1/s). Default 0.2 /s, range 0.1-0.6: at 0.35 /s the jet's flank rotors
            carry a yaw torque that turns the SMC off its heading, which the paper's vehicle
            did not do (docs/lab).
        flap_moment: blade-flapping moment per rotor at the hover rotor speed, N m per m/s of
            in-plane airspeed: the disk tilts away from the oncoming air and the hub's
            stiffness carries the moment ``k_flap (Omega / Omega_h) e_z x v_inplane`` (FRD: a
            vehicle flying forward pitches nose up). Assumption, 0.002 N m/(m/s) (the order of
            the H-force's own moment about the CM, 0.065 N/(m/s) x 0.04 m), range 0-0.005.
        body_drag_area: Cd A of the central body (plates, battery, flight controller, camera),
            m^2, applied at the CM: about 0.10 x 0.07 m frontal at Cd ~ 1.1 (a bluff box).
        arm_drag_area: Cd A of one arm with its motor and landing-gear leg, m^2, applied at its
            hub: a 0.2 x 0.025 m arm seen at 45 deg plus the motor bell, Cd ~ 1.
        vortex_ring_limit: lowest axial inflow used, in units of the hover induced velocity:
            descents faster than ``vortex_ring_limit v_h`` are held there (the vortex-ring
            state is not modelled).
        rotor_radius: m.
    """

    inflow_slope: float = 0.85
    rotor_drag: float = 0.2
    flap_moment: float = 0.002
    body_drag_area: float = 0.008
    arm_drag_area: float = 0.005
    vortex_ring_limit: float = -1.0
    rotor_radius: float = ROTOR_RADIUS

    def __post_init__(self) -> None:
        for name, lo in (("inflow_slope", 0.0), ("rotor_drag", 0.0), ("flap_moment", 0.0),
                         ("body_drag_area", 0.0), ("arm_drag_area", 0.0)):
            finite_float(f"RotorAero.{name}", getattr(self, name), lo)
        finite_float("RotorAero.vortex_ring_limit", self.vortex_ring_limit, -2.0, 0.0)
        finite_float("RotorAero.rotor_radius", self.rotor_radius, 0.0, low_open=True)

    @property
    def disk_area(self) -> float:
        """One rotor disk, m^2."""
        return math.pi * self.rotor_radius**2


@dataclass(frozen=True)
class RealVehicle:
    """How the flown S500 differs from the controllers' model (eq. 2's ``T = Tmax u``).

    Attributes:
        hover_offset_z: the observer's nominal-hover Z reading this vehicle reproduces, N (NED;
            paper: -3 N). It fixes :meth:`full_thrust`, the real thrust of one rotor at u = 1.
        curvature: residual curvature of the thrust in the motor factor after PX4's
            linearisation (``THR_MDL_FAC``'s model ``(1 - k) x + k x^2``); range 0-0.5.
        dead_band: motor factor below which the ESC does not turn the motor (the idle offset;
            ``x = (u - dead_band) / (1 - dead_band)``); range 0-0.1.

            Both are fixed by the centred-payload reading: the observer reads a thrust change
            through the model's slope 4 Tmax, so it reads the payload's 1.29 N times 4 Tmax /
            (dT/du) at hover. "About 1 N" needs the real slope close to the secant that the
            -3 N fixes, i.e. a thrust nearly proportional to the command (PX4's linearisation
            doing its job): curvature 0.05 and no dead band read 0.97 N; curvature 0.1 with a
            3 % dead band would read 0.84 N.
        battery_start_v, battery_sag_v_per_min: 4S pack voltage at take-off and its fall under
            the hover load (5000 mAh at about 12 A: 0.12 V/min in the flat part of the
            discharge curve); the thrust at a fixed motor factor scales with ``(V / V0)^2``
            (rotor speed proportional to voltage). Sag range 0-0.4 V/min.
        motor_spread: per-motor thrust factors (PX4 order), mean 1; default a fixed
            +-2 % pattern (the spread of one set of motors and propellers).
        cm_offset: CM minus geometric centre, body FRD, m (battery placement); default
            (4, -3, 0) mm, range +-10 mm.

    With domain randomisation on (:mod:`quadsmc_gym.world.randomization`) every vehicle draws
    its own motor spread, CM offset, battery sag and curvature each episode around these
    values; ``hover_offset_z``, ``dead_band`` and ``battery_start_v`` stay fixed.
    """

    hover_offset_z: float = -3.0
    curvature: float = 0.05
    dead_band: float = 0.0
    battery_start_v: float = 16.4
    battery_sag_v_per_min: float = 0.12
    motor_spread: tuple[float, float, float, float] = (1.02, 0.985, 1.01, 0.985)
    cm_offset: tuple[float, float, float] = (0.004, -0.003, 0.0)

    def __post_init__(self) -> None:
        finite_float("RealVehicle.hover_offset_z", self.hover_offset_z, -6.0, 6.0)
        finite_float("RealVehicle.curvature", self.curvature, 0.0, 1.0)
        finite_float("RealVehicle.dead_band", self.dead_band, 0.0, 0.5, high_open=True)
        finite_float("RealVehicle.battery_start_v", self.battery_start_v, 0.0, low_open=True)
        finite_float("RealVehicle.battery_sag_v_per_min", self.battery_sag_v_per_min, 0.0)
        object.__setattr__(self, "motor_spread", tuple(finite_vector(
            "RealVehicle.motor_spread", self.motor_spread, (4,), 0.5, 1.5).tolist()))
        object.__setattr__(self, "cm_offset", tuple(finite_vector(
            "RealVehicle.cm_offset", self.cm_offset, (3,), -0.05, 0.05).tolist()))

    def curve(self, u: float | np.ndarray) -> float | np.ndarray:
        """Thrust over full thrust at motor factor ``u`` in [0, 1] (fresh battery, no spread)."""
        x = np.clip((np.asarray(u, dtype=float) - self.dead_band) / (1.0 - self.dead_band),
                    0.0, 1.0)
        return (1.0 - self.curvature) * x + self.curvature * x * x

    def hover_command(self, vehicle: VehicleParams = S500) -> float:
        """The motor factor the model's observer sees in hover: ``4 Tmax u = m g + offset``."""
        return (vehicle.weight + self.hover_offset_z) / (4.0 * vehicle.Tmax)

    def full_thrust(self, vehicle: VehicleParams = S500) -> float:
        """Real thrust of one rotor at u = 1, N: the one that hovers at :meth:`hover_command`."""
        return vehicle.weight / (4.0 * float(self.curve(self.hover_command(vehicle))))

    def thrust_slope(self, vehicle: VehicleParams = S500) -> float:
        """dT/du of the four rotors at the hover command, N per unit motor factor."""
        u = self.hover_command(vehicle)
        x = (u - self.dead_band) / (1.0 - self.dead_band)
        dx = 1.0 / (1.0 - self.dead_band)
        k = self.curvature
        return 4.0 * self.full_thrust(vehicle) * ((1.0 - k) + 2.0 * k * x) * dx


@dataclass(frozen=True)
class EstimateErrors:
    """Errors of the VIO + IMU state estimate beyond its noise (:mod:`~quadsmc_gym.world.sensors`).

    Attributes:
        hover_offset_xy: the observer's nominal-hover X and Y readings this bias reproduces, N
            (paper: +0.75, -0.2). A constant attitude bias ``b`` makes the model's thrust
            ``T_model`` seem tilted, and the observer reads ``d_x = T_model sin(b_pitch)``,
            ``d_y = -T_model sin(b_roll)`` (:meth:`attitude_bias`). Chosen over a mean room flow
            through the rotor drag because the reading stayed constant while the vehicle moved
            through a flow that varies over centimetres; the alternative would need a 1.6 m/s
            steady draught at the hover point. The bias is fixed in the world's level
            (``SensorConfig.bias_frame = "level"``: the VIO's gravity alignment, not the
            airframe), so the force it causes keeps its world direction when the vehicle turns,
            as the paper's reading of it ("airflow synthesized from forward, leftward, and
            downward winds", section 4.3.1) implies. Fixed in the body instead, it turns with
            the heading at up to 2.5 rad/s on the figure eight, and PX4's default PID, whose
            horizontal loop gain (0.95 x 2.5 /s^2) leaves 0.58 m/s^2 / 2.4 /s^2 = 24 cm of a
            rotating 0.75 N, hits the chamber wall at 22 s; fixed in the level it flies the
            figure eight at 10.5 cm eq.-16 position (the paper's PID: 10.5-11.7 cm).
        vio_latency_s: delay of the VIO position, s (20-60 ms for a RealSense T265 fused by
            PX4's EKF, which carries the velocity forward with the IMU); the velocity, attitude
            and rates keep the one-tick hand-over.

    With domain randomisation on (:mod:`quadsmc_gym.world.randomization`) every vehicle's
    roll and pitch bias is the bias above plus its own U(-1 deg, 1 deg) each episode; the VIO
    latency stays fixed (one VIO + EKF pipeline).
    """

    hover_offset_xy: tuple[float, float] = (0.75, -0.2)
    vio_latency_s: float = 0.032

    def __post_init__(self) -> None:
        object.__setattr__(self, "hover_offset_xy", tuple(finite_vector(
            "EstimateErrors.hover_offset_xy", self.hover_offset_xy, (2,), -3.0, 3.0).tolist()))
        finite_float("EstimateErrors.vio_latency_s", self.vio_latency_s, 0.0, 0.2)

    def attitude_bias(self, model_hover_thrust: float) -> tuple[float, float, float]:
        """(roll, pitch, yaw) bias of the estimate, rad, for the model's hover thrust (N)."""
        dx, dy = self.hover_offset_xy
        return (math.asin(-dy / model_hover_thrust), math.asin(dx / model_hover_thrust), 0.0)


@dataclass(frozen=True)
class LabAir:
    """The chamber's air in the lab world.

    Attributes:
        jet_miss: distance, m, by which the paper's fan jet axis passes beside the hover point
            (to the jet's left looking downstream: east of the vehicle for the paper's jet, which
            blows south-south-west), so that the vehicle sits in the jet's flank, as the paper
            says ("a misalignment of the center of the UAV and the center curve of the wind",
            section 4.3.1, with the positive yaw torque it reports). Meant to be fixed by the
            wind reading (0.54 N at about 21 deg); in this model the rotors on the jet's side
            then carry a yaw torque the SMC cannot hold: at 0.30-0.31 m it reads 1.1 N and
            turns 35-40 deg off its heading, which the paper's vehicle did not. 0.33 m is the
            smallest miss at which it keeps its heading; it then reads 0.32 N from 12 deg
            (docs/lab). A fan you place yourself is left where you put it.
        turbulence_per_induced: room turbulence rms per axis over the rotors' hover induced
            velocity (5.1 m/s for the S500): the vehicle's own downwash, recirculating in the
            closed box, is the room's turbulence. Assumption 0.10 (0.51 m/s), range 0.05-0.2.
    """

    jet_miss: float = 0.33
    turbulence_per_induced: float = 0.10

    def __post_init__(self) -> None:
        finite_float("LabAir.jet_miss", self.jet_miss, -0.5, 0.5)
        finite_float("LabAir.turbulence_per_induced", self.turbulence_per_induced, 0.0, 0.5)


@dataclass(frozen=True)
class World:
    """A world: the physics a plant adds to the controllers' model. ``None`` parts are ideal.

    Attributes:
        name: ``"lab"``, ``"ideal"`` or a user's name (recorded in every log).
        rotors, vehicle, estimate, air: the four parts (module docstring).
    """

    name: str
    rotors: RotorAero | None = None
    vehicle: RealVehicle | None = None
    estimate: EstimateErrors | None = None
    air: LabAir | None = None

    @property
    def is_ideal(self) -> bool:
        """True when every part is the controllers' model."""
        return self.rotors is None and self.vehicle is None and self.estimate is None \
            and self.air is None

    def replace(self, **changes: object) -> World:
        """A copy with some parts or fields replaced (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> dict[str, object]:
        """Plain data: every part's fields (None for an ideal part)."""
        out: dict[str, object] = {"name": self.name}
        for part in ("rotors", "vehicle", "estimate", "air"):
            p = getattr(self, part)
            out[part] = None if p is None else dataclasses.asdict(p)
        return out


IDEAL = World("ideal")
"""The controllers' model (the package's plant before the lab world)."""
LAB = World("lab", rotors=RotorAero(), vehicle=RealVehicle(), estimate=EstimateErrors(),
            air=LabAir())
"""The paper's chamber and vehicle (module docstring)."""

_WORLDS = {"lab": LAB, "ideal": IDEAL}


def get_world(world: str | World) -> World:
    """The :class:`World` named ``world`` (``"lab"``, ``"ideal"``) or ``world`` itself."""
    if isinstance(world, World):
        return world
    return _WORLDS[choice("world", world, WORLD_NAMES)]


def estimate_config(world: str | World, base: SensorConfig,
                    vehicle: VehicleParams = S500) -> SensorConfig:
    """The scenario's sensor configuration ``base`` with the world's estimate errors: the
    attitude bias of :func:`world_attitude_bias` and the VIO latency in control ticks (of
    ``base.sample_hz``). The ideal world returns ``base`` unchanged."""
    w = get_world(world)
    e = w.estimate
    if e is None:
        return base
    ticks = round(e.vio_latency_s * base.sample_hz)
    return dataclasses.replace(base, euler_bias=world_attitude_bias(w, vehicle),
                               vio_latency_ticks=ticks, bias_frame="level")


def world_attitude_bias(world: str | World, vehicle: VehicleParams = S500
                        ) -> tuple[float, float, float]:
    """The world's attitude bias of the estimate, (roll, pitch, yaw) rad:
    :meth:`EstimateErrors.attitude_bias` for the model's hover thrust ``m g +
    RealVehicle.hover_offset_z`` (``m g`` without a real vehicle); zero without estimate
    errors. The bias :func:`estimate_config` sets, and the centre of the domain randomisation's
    per-vehicle draw (:mod:`quadsmc_gym.world.randomization`)."""
    w = get_world(world)
    e = w.estimate
    if e is None:
        return (0.0, 0.0, 0.0)
    thrust = vehicle.weight + (w.vehicle.hover_offset_z if w.vehicle is not None else 0.0)
    return e.attitude_bias(thrust)


def world_air(world: str | World, air: WindField, vehicle: VehicleParams = S500) -> WindField:
    """The scenario's air ``air`` as the world has it: in the lab world the paper's fan (a
    :class:`~quadsmc_gym.world.fan.FanJet` at the default placement) is moved sideways by
    ``LabAir.jet_miss`` and the room turbulence of a default
    :class:`~quadsmc_gym.world.turbulence.ChamberTurbulence` is scaled to
    ``turbulence_per_induced`` times the hover induced velocity. Fans placed elsewhere and
    turbulence with a non-default ``sigma`` are left as given. The ideal world returns ``air``."""
    a = get_world(world).air
    if a is None:
        return air
    return _adapt(air, a, vehicle, {})


_DEFAULT_FAN = FanJet()
_DEFAULT_SIGMA = ChamberTurbulence().sigma


def _lab_fan(fan: FanJet, a: LabAir) -> FanJet:
    if (fan.position, fan.target) != (_DEFAULT_FAN.position, _DEFAULT_FAN.target):
        return fan
    axis = np.subtract(fan.target, fan.position)
    axis = axis / np.linalg.norm(axis)
    left = np.cross(axis, (0.0, 0.0, 1.0))  # NED: axis x down = the jet's left, horizontal
    left /= np.linalg.norm(left)
    shift = a.jet_miss * left
    return dataclasses.replace(fan, position=tuple(np.add(fan.position, shift).tolist()),
                               target=tuple(np.add(fan.target, shift).tolist()))


def _adapt(air: WindField, a: LabAir, vehicle: VehicleParams, done: dict[int, WindField]
           ) -> WindField:
    key = id(air)
    if key in done:  # a fan shared by a jet and its turbulence stays one object
        return done[key]
    out: WindField = air
    if type(air) is FanJet:
        out = _lab_fan(air, a)
    elif type(air) is ChamberTurbulence:
        changes: dict[str, object] = {}
        if air.jet is not None:
            changes["jet"] = _adapt(air.jet, a, vehicle, done)
        if air.sigma == _DEFAULT_SIGMA:
            changes["sigma"] = a.turbulence_per_induced * induced_velocity(vehicle.weight)
        if changes:
            out = dataclasses.replace(air, **changes)
    elif type(air) is SumField:
        out = SumField(tuple(_adapt(f, a, vehicle, done) for f in air.fields))
    done[key] = out
    return out
