"""Wrappers for agents that want flat vectors and symmetric actions (stable-baselines3), and
:func:`policy_controller`, which flies a policy trained on a wrapped env as a controller."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["FlatObservation", "SymmetricAction", "policy_controller"]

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
        """The env's action (float64) of a symmetric one: real numbers of shape (4,) (or
        (1, 4)), checked as the env checks its own (:func:`~quadsmc_gym.envs.flight.
        action_array`: strings, complex, other shapes refused)."""
        from quadsmc_gym.envs.flight import action_array

        a = action_array("action", action, ((4,), (1, 4)))
        return self._low + (a + 1.0) * 0.5 * (self._high - self._low)


def policy_controller(policy: Any, env: gym.Env) -> Any:
    """A :class:`~quadsmc_gym.control.PolicyController` that shows ``policy`` what ``env`` shows
    an agent and sends its actions back through ``env``'s action wrappers.

    ``env`` is the env the policy was trained on: an ``S500FlightEnv`` (from ``gym.make``)
    inside any chain of Gymnasium ``ObservationWrapper`` and ``ActionWrapper`` (e.g.
    :class:`FlatObservation`, :class:`SymmetricAction`, or the user's own). Each tick the
    controller's :class:`~quadsmc_gym.contracts.Observation` becomes the env's Dict observation
    (the task's clipped ``state``, ``reference``, ``motors``), then passes each observation
    wrapper's ``observation()`` from the innermost out; the policy's action passes each action
    wrapper's ``action()`` from the outermost in, giving motor factors in [0, 1]. So the
    policy flies :func:`quadsmc_gym.rollout` and ``quadsmc compare`` with the inputs it was
    trained on. Other wrapper kinds (reward, time limit, order) do not change what the policy
    sees and are passed over. ``policy``: a callable or an SB3-like model with ``predict``.
    """
    from quadsmc_gym.contracts import state_from_arrays
    from quadsmc_gym.control.base import PolicyController

    chain: list[gym.Env] = []
    e = env
    while isinstance(e, gym.Wrapper):
        chain.append(e)
        e = e.env
    base = e
    task = getattr(base, "task_rules", None)
    if task is None or getattr(base, "action_type", None) != "motors":
        raise ValueError(f"policy_controller needs an S500FlightEnv with action_type='motors' "
                         f"at the bottom of the wrappers, got {type(base).__name__}")
    obs_wrappers = [w for w in reversed(chain) if isinstance(w, gym.ObservationWrapper)]
    act_wrappers = [w for w in chain if isinstance(w, gym.ActionWrapper)]

    def features(o: Any) -> np.ndarray:
        est = state_from_arrays(o.t, o.pos, o.vel, o.euler, o.rates, o.motors)
        rows = np.column_stack([o.ref_pos, o.ref_vel, o.ref_acc, o.ref_yaw, o.ref_yaw_rate,
                                o.ref_yaw_acc])
        state, ref, motors = task.observation(est, rows)
        out = []
        for i in range(o.n):
            x: Any = {"state": state[i], "reference": ref[i], "motors": motors[i]}
            for w in obs_wrappers:
                x = w.observation(x)
            out.append(np.asarray(x, dtype=float).reshape(-1))
        return np.stack(out)

    def action_map(a: np.ndarray) -> np.ndarray:
        rows = []
        for i in range(a.shape[0]):
            x = a[i]
            for w in act_wrappers:
                x = w.action(x)
            rows.append(np.asarray(x, dtype=float).reshape(4))
        return np.stack(rows)

    return PolicyController(policy, features=features, action_map=action_map,
                            vehicle=base.vehicle)
