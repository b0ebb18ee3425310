"""The world around the vehicle: wind fields, aerodynamic loads, payloads, sensors, scenarios.

Modules: :mod:`~quadsmc_gym.world.wind` (``WindField``, ``Constant``, ``Gust``, ``Sinusoid``,
sums), :mod:`~quadsmc_gym.world.fan` (``FanJet``), :mod:`~quadsmc_gym.world.turbulence`
(``ChamberTurbulence``), :mod:`~quadsmc_gym.world.aero` (drag, ground effect),
:mod:`~quadsmc_gym.world.payload`, :mod:`~quadsmc_gym.world.sensors`,
:mod:`~quadsmc_gym.world.scenarios` (the paper's five scenarios, ``register_scenario``),
:mod:`~quadsmc_gym.world.randomization` and :mod:`~quadsmc_gym.world.chamber`.
"""

from quadsmc_gym.world.chamber import CHAMBER, HOVER_POINT, Chamber
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.payload import Payload, payload_from_name
from quadsmc_gym.world.randomization import DomainRandomization
from quadsmc_gym.world.scenarios import (
    SCENARIO_NAMES,
    Scenario,
    get_scenario,
    list_scenarios,
    register_scenario,
)
from quadsmc_gym.world.sensors import IDEAL, VIO_IMU, SensorConfig, SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence
from quadsmc_gym.world.wind import Constant, Gust, NoWind, Sinusoid, SumField, WindField

__all__ = ["CHAMBER", "HOVER_POINT", "IDEAL", "SCENARIO_NAMES", "VIO_IMU", "Chamber",
           "ChamberTurbulence", "Constant", "DomainRandomization", "FanJet", "Gust", "NoWind",
           "Payload", "Scenario", "SensorConfig", "SensorModel", "Sinusoid", "SumField",
           "WindField", "get_scenario", "list_scenarios", "payload_from_name",
           "register_scenario"]
