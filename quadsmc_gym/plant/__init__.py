"""Plants: the physics behind one interface (:class:`~quadsmc_gym.plant.base.Plant`).

:class:`~quadsmc_gym.plant.mujoco_plant.MujocoPlant` (the MJCF scene) and
:class:`~quadsmc_gym.plant.analytic.AnalyticPlant` (the paper's eq. 1) are imported lazily:
``from quadsmc_gym.plant import MujocoPlant`` works without paying for both.
"""

from __future__ import annotations

from typing import Any

from quadsmc_gym.contracts import State
from quadsmc_gym.plant.base import Plant, check_motor_command

__all__ = ["AnalyticPlant", "MujocoPlant", "Plant", "State", "check_motor_command"]


def __getattr__(name: str) -> Any:
    if name == "MujocoPlant":
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant

        return MujocoPlant
    if name == "AnalyticPlant":
        from quadsmc_gym.plant.analytic import AnalyticPlant

        return AnalyticPlant
    raise AttributeError(f"module 'quadsmc_gym.plant' has no attribute {name!r}")
