"""Gymnasium environments of the S500 (registered on ``import quadsmc_gym``).

:class:`S500FlightEnv` is the single env (``gym.make``); :class:`S500FlightVectorEnv` the native
vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``). Wrappers for agents
(:class:`FlatObservation`, :class:`SymmetricAction`) and :func:`policy_controller` (a policy
trained on a wrapped env, flown as a controller) are in :mod:`quadsmc_gym.envs.wrappers`.
"""

from quadsmc_gym.envs.flight import S500FlightEnv
from quadsmc_gym.envs.vector import S500FlightVectorEnv
from quadsmc_gym.envs.wrappers import FlatObservation, SymmetricAction, policy_controller
from quadsmc_gym.task import RewardWeights

__all__ = ["FlatObservation", "RewardWeights", "S500FlightEnv", "S500FlightVectorEnv",
           "SymmetricAction", "policy_controller"]
