"""quadsmc_gym: the SMC + disturbance-observer quadcopter of Jing et al. (Drones 2023, 7, 328).

MuJoCo and analytic plants of the S500, the paper's controllers, Gymnasium environments, PSO
tuning and the paper's experiments. Conventions: world NED, body FRD, ZYX Euler angles, PX4
quad-x motor order (see :mod:`quadsmc_gym.vehicle` and :mod:`quadsmc_gym.frames`).
"""

from quadsmc_gym.vehicle import S500, VehicleParams

__version__ = "0.1.0"

__all__ = ["S500", "VehicleParams", "__version__"]
