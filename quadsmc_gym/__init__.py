"""quadsmc_gym: the SMC + disturbance-observer quadcopter of Jing et al. (Drones 2023, 7, 328).

MuJoCo and analytic plants of the S500, the paper's controllers, Gymnasium environments, PSO
tuning and the paper's experiments. Conventions: world NED, body FRD, ZYX Euler angles, PX4
quad-x motor order (see :mod:`quadsmc_gym.vehicle` and :mod:`quadsmc_gym.frames`).

``import quadsmc_gym`` registers the Gymnasium ids ``quadsmc_gym/S500Hover-v1``,
``S500Rectangle-v1``, ``S500Figure8-v1``, ``S500Step-v1`` and ``S500GainTuning-v0``.
"""

import os as _os

# Headless rendering: MuJoCo picks its OpenGL backend when it is imported (envs/render.py).
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

from quadsmc_gym._version import __version__
from quadsmc_gym.envs.registration import ENV_IDS, register_envs
from quadsmc_gym.flightlog import FlightLog, rollout
from quadsmc_gym.vehicle import S500, VehicleParams

register_envs()


__all__ = ["ENV_IDS", "S500", "FlightLog", "VehicleParams", "__version__", "rollout"]
