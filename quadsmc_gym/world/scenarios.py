"""The paper's five flight conditions (section 4.1, Fig. 11) as named, frozen scenarios.

A :class:`Scenario` composes a payload (None, ``"cm"`` or ``"offset"``), a wind-field factory
(called once per episode for a fresh, independently seeded field), a sensor configuration and an
optional domain randomisation. The registry holds:

==============  =========  ===========================================================
name            payload    air
==============  =========  ===========================================================
nominal         none       room turbulence + downwash recirculation (the paper: "the
                           diffused turbulent airflow within the small testing field")
weight_cm       cm         as nominal
weight_offset   offset     as nominal
wind            none       the fan jet (9 m/s at the hover point) + room and jet turbulence
wind_weight     cm         as wind
==============  =========  ===========================================================

Every scenario uses the VIO + IMU sensor model (:data:`~quadsmc_gym.world.sensors.VIO_IMU`).
Users add their own with :func:`register_scenario`, or vary one of the paper's with
:func:`custom_scenario` (another payload mass, string length or attachment; another fan speed
or position)::

    sc = custom_scenario("wind", payload=Payload(mass=0.3, length=0.5), fan_speed=12.0)
    env = gym.make("quadsmc_gym/S500Hover-v1", scenario=sc)

This module imports nothing from ``plant`` beyond the ``State`` type the sensors use.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from quadsmc_gym.validation import ArgumentTypeError, finite_float, finite_vector
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.fan import MAX_FAN_SPEED_MPS, FanJet
from quadsmc_gym.world.payload import PAYLOAD_NAMES, Payload, payload_from_name
from quadsmc_gym.world.randomization import DomainRandomization
from quadsmc_gym.world.sensors import VIO_IMU, SensorConfig, SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence
from quadsmc_gym.world.wind import WindField

__all__ = ["SCENARIO_NAMES", "FanWind", "Scenario", "custom_scenario", "fan_wind",
           "get_scenario", "list_scenarios", "register_scenario", "room_air",
           "unregister_scenario"]


def room_air() -> WindField:
    """The nominal chamber air: :class:`ChamberTurbulence` with its defaults (no fan)."""
    return ChamberTurbulence()


def fan_wind() -> WindField:
    """The wind scenario's air: the default :class:`FanJet` + chamber turbulence with the jet's
    own turbulence."""
    return FanWind()()


@dataclass(frozen=True)
class FanWind:
    """A wind factory (:attr:`Scenario.wind`) for a given fan: ``fan`` + chamber turbulence with
    the jet's own turbulence, as the paper's wind scenario, with any :class:`FanJet` (its speed
    at the aim point, position, aim, switch-on time, ...). Picklable (worker processes)."""

    fan: FanJet = field(default_factory=FanJet)

    def __post_init__(self) -> None:
        if not isinstance(self.fan, FanJet):
            raise ValueError(f"FanWind.fan must be a FanJet, got {self.fan!r}")

    def __call__(self) -> WindField:
        return self.fan + ChamberTurbulence(jet=self.fan)


@dataclass(frozen=True)
class Scenario:
    """A named flight condition.

    Attributes:
        name: registry key.
        payload: None, ``"cm"`` or ``"offset"`` (paper section 4.1), or a :class:`Payload`
            (any mass, string length, attachment point).
        wind: factory returning a fresh :class:`WindField` per episode (module-level functions
            keep scenarios picklable for worker processes).
        sensors: the state-estimate configuration.
        randomization: per-episode parameter draws, or None (off, the default).
        description: one line for listings.
    """

    name: str
    payload: str | Payload | None = None
    wind: Callable[[], WindField] = field(default=room_air)
    sensors: SensorConfig = VIO_IMU
    randomization: DomainRandomization | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Scenario.name must be a non-empty string, got {self.name!r}")
        if not (self.payload is None or isinstance(self.payload, Payload)
                or (isinstance(self.payload, str) and self.payload in PAYLOAD_NAMES)):
            raise ValueError(f"Scenario.payload = {self.payload!r}; allowed: None, "
                             f"{', '.join(map(repr, PAYLOAD_NAMES))} or a Payload")
        if not callable(self.wind):
            raise ValueError(f"Scenario.wind must be a callable returning a WindField, got "
                             f"{self.wind!r}")
        if not isinstance(self.sensors, SensorConfig):
            raise ValueError(f"Scenario.sensors must be a SensorConfig, got {self.sensors!r}")
        if self.randomization is not None and not isinstance(self.randomization,
                                                             DomainRandomization):
            raise ValueError("Scenario.randomization must be a DomainRandomization or None")
        if not isinstance(self.description, str):
            raise ArgumentTypeError(f"Scenario.description = {self.description!r}; allowed: a "
                                    "string")

    def make_wind(self) -> WindField:
        """A fresh wind field for one episode (call its ``reset(n, seed)`` before use)."""
        w = self.wind()
        if not isinstance(w, WindField):
            raise ValueError(f"scenario {self.name!r}: wind factory returned {w!r}, not a "
                             "WindField")
        return w

    def make_sensors(self) -> SensorModel:
        """A fresh sensor model (call its ``reset(n, seed)`` before use)."""
        return SensorModel(self.sensors)

    def make_payload(self, vehicle: VehicleParams = S500) -> Payload | None:
        """The payload, or None."""
        return payload_from_name(self.payload, vehicle)


_REGISTRY: dict[str, Scenario] = {}


def register_scenario(scenario: Scenario, overwrite: bool = False) -> Scenario:
    """Add ``scenario`` under its name; an existing name needs ``overwrite=True``."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"register_scenario needs a Scenario, got {scenario!r}")
    if scenario.name in _REGISTRY and not overwrite:
        raise ValueError(f"scenario {scenario.name!r} is already registered; pass "
                         "overwrite=True to replace it")
    _REGISTRY[scenario.name] = scenario
    return scenario


def custom_scenario(base: str | Scenario = "nominal", *,
                    payload: str | Payload | bool | None = True,
                    payload_mass: float | None = None, payload_length: float | None = None,
                    fan_speed: float | None = None,
                    fan_position: Sequence[float] | None = None,
                    name: str | None = None) -> Scenario:
    """One of the scenarios with another payload or fan.

    Args:
        base: the scenario to start from (a registered name or a Scenario).
        payload: True keeps the base's; None removes it; ``"cm"``, ``"offset"`` or a
            :class:`Payload` replaces it.
        payload_mass: ball mass, kg, and payload_length: string length, m, applied to the
            payload chosen above (the centred one, ``"cm"``, where the base has none).
        fan_speed: mean jet speed at the aim point, m/s, 0 to
            :data:`~quadsmc_gym.world.fan.MAX_FAN_SPEED_MPS` (40; 0: no fan, the base's
            turbulence kept); a base without a fan gets the paper's fan at this speed.
        fan_position: the nozzle centre, world NED, m (3,), aimed at the same point.
        name: the scenario's name; default the base's with the changes appended (e.g.
            ``wind+fan12+payload300g``), so that logs and caches tell them apart.

    The sensors and randomisation are the base's. The result is not registered (pass it to
    ``gym.make(..., scenario=...)``, or register it with :func:`register_scenario`).
    """
    sc = get_scenario(base)
    tags: list[str] = []
    if not (payload is True or payload is None or isinstance(payload, Payload)
            or (isinstance(payload, str) and payload in PAYLOAD_NAMES)):
        raise ValueError(f"payload = {payload!r}; allowed: True (the base's), None, "
                         f"{', '.join(map(repr, PAYLOAD_NAMES))} or a Payload")
    if name is not None and (not isinstance(name, str) or not name):
        raise ArgumentTypeError(f"name = {name!r}; allowed: None or a non-empty string")
    pl = sc.payload if payload is True else payload
    if payload_mass is not None or payload_length is not None:
        obj = payload_from_name("cm" if pl is None else pl, S500)
        changes: dict[str, float] = {}
        if payload_mass is not None:
            changes["mass"] = finite_float("payload_mass (kg)", payload_mass, 0.0,
                                           low_open=True)
        if payload_length is not None:
            changes["length"] = finite_float("payload_length (m)", payload_length, 0.0,
                                             low_open=True)
        pl = dataclasses.replace(obj, **changes)  # Payload checks the bounds
    new = payload_from_name(pl, S500)
    if new != payload_from_name(sc.payload, S500):
        tags.append("nopayload" if new is None else
                    f"payload-{new.name}-{1000 * new.mass:g}g-{100 * new.length:g}cm")
    wind = sc.wind
    if fan_speed is not None or fan_position is not None:
        speed = None if fan_speed is None else finite_float("fan_speed (m/s)", fan_speed, 0.0,
                                                            MAX_FAN_SPEED_MPS)
        fan = wind.fan if isinstance(wind, FanWind) else FanJet()
        if fan_position is not None:
            xyz = tuple(finite_vector("fan_position", fan_position, (3,)).tolist())
            fan = dataclasses.replace(fan, position=xyz)
            tags.append("fan@" + ",".join(f"{v:g}" for v in xyz))
        if speed == 0.0:
            wind = room_air
            tags.append("nofan")
        else:
            if speed is not None:
                fan = dataclasses.replace(fan, speed_at_target=speed)
                tags.append(f"fan{speed:g}")
            wind = FanWind(fan)
    label = name if name is not None else "+".join([sc.name, *tags])
    return dataclasses.replace(sc, name=label, payload=pl, wind=wind,
                               description=f"{sc.description} ({', '.join(tags) or 'as is'})")


def unregister_scenario(name: str) -> None:
    """Remove a user scenario; the paper's five cannot be removed."""
    if name in SCENARIO_NAMES:
        raise ValueError(f"scenario {name!r} is one of the paper's and cannot be removed")
    if name not in _REGISTRY:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(list_scenarios())}")
    del _REGISTRY[name]


def get_scenario(name: str | Scenario) -> Scenario:
    """The registered scenario ``name`` (a Scenario passes through); unknown names raise
    ValueError listing the known ones."""
    if isinstance(name, Scenario):
        return name
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(list_scenarios())}") \
            from None


def list_scenarios() -> list[str]:
    """Names of the registered scenarios, in registration order."""
    return list(_REGISTRY)


SCENARIO_NAMES: tuple[str, ...] = ()

for _s in (
    Scenario("nominal", None, room_air, description="no added disturbance; room turbulence"),
    Scenario("weight_cm", "cm", room_air,
             description="131.7 g ball on 0.35 m string under the CM"),
    Scenario("weight_offset", "offset", room_air,
             description="131.7 g ball on 0.35 m string under the right-rear leg"),
    Scenario("wind", None, fan_wind,
             description="fan jet, 9 m/s at the hover point from the north-east"),
    Scenario("wind_weight", "cm", fan_wind, description="fan jet + ball under the CM"),
):
    register_scenario(_s)

SCENARIO_NAMES = tuple(list_scenarios())
"""The paper's five scenarios, in the paper's order."""
