"""Transitional re-export: ``kernels/mujoco.py`` (being dissolved by the envs layer) still imports
``motor_command_ok`` from here. The function lives in :mod:`quadsmc_gym.plant.motors`; delete
this file together with ``kernels/mujoco.py``."""

from quadsmc_gym.plant.motors import motor_command_ok

__all__ = ["motor_command_ok"]
