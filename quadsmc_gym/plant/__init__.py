"""Plants: the physics behind one interface (:class:`~quadsmc_gym.plant.base.Plant`)."""

from quadsmc_gym.plant.base import Plant, State, check_motor_command

__all__ = ["Plant", "State", "check_motor_command"]
