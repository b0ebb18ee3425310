"""Wrappers for agents that want flat vectors and symmetric actions (stable-baselines3)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["FlatObservation", "SymmetricAction"]

_KEYS = ("state", "reference", "motors")


class FlatObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The Dict observation of :class:`~quadsmc_gym.envs.flight.S500FlightEnv` as one float32
    vector of 28: ``state`` (12), ``reference`` (12), ``motors`` (4), in that order.

    With ``relative=True`` (default) the position and velocity parts of ``state`` become the
    tracking errors (estimate minus reference) and the absolute reference position is kept, so
    a policy sees the error directly.
    """

    def __init__(self, env: gym.Env, relative: bool = True) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, relative=relative)
        gym.ObservationWrapper.__init__(self, env)
        if not isinstance(env.observation_space, spaces.Dict) or set(
                env.observation_space.spaces) != set(_KEYS):
            raise ValueError("FlatObservation needs the Dict(state, reference, motors) space of "
                             f"S500FlightEnv, got {env.observation_space}")
        self.relative = bool(relative)
        from quadsmc_gym.task import REF_HIGH, STATE_HIGH

        high_state = STATE_HIGH.copy()
        if self.relative:
            high_state[0:6] += REF_HIGH[0:6]
        high = np.concatenate([high_state, REF_HIGH, np.ones(4)]).astype(np.float32)
        low = np.concatenate([-high_state, -REF_HIGH, np.zeros(4)]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        state = np.array(observation["state"], dtype=float)
        ref = np.asarray(observation["reference"], dtype=float)
        if self.relative:
            state[0:6] = state[0:6] - ref[0:6]
        flat = np.concatenate([state, ref, observation["motors"]])
        return np.clip(flat, self.observation_space.low, self.observation_space.high).astype(
            np.float32)


class SymmetricAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Actions in ``Box(-1, 1, (4,), float32)`` mapped linearly to the env's motor box [0, 1]."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        space = env.action_space
        if not isinstance(space, spaces.Box) or space.shape != (4,):
            raise ValueError(f"SymmetricAction needs a Box of shape (4,), got {space}")
        self._low = np.asarray(space.low, dtype=float)
        self._high = np.asarray(space.high, dtype=float)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

    def action(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=float)
        return self._low + (a + 1.0) * 0.5 * (self._high - self._low)
