"""Gymnasium environments of the S500 (registered on ``import quadsmc_gym``)."""

from quadsmc_gym.envs.flight import RewardWeights, S500FlightEnv

__all__ = ["RewardWeights", "S500FlightEnv"]
