"""Gymnasium environments of the S500 (registered on ``import quadsmc_gym``).

:class:`S500FlightEnv` is the single env (``gym.make``); :class:`S500FlightVectorEnv` the native
vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``).
"""

from quadsmc_gym.envs.flight import S500FlightEnv
from quadsmc_gym.envs.vector import S500FlightVectorEnv
from quadsmc_gym.task import RewardWeights

__all__ = ["RewardWeights", "S500FlightEnv", "S500FlightVectorEnv"]
