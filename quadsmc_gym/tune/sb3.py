"""stable-baselines3 agents as gain optimisers: PPO and SAC on the batched S500GainTuning-v0.

:class:`GainTuningVecEnv` is the native vector version of ``quadsmc_gym/S500GainTuning-v0``
(:class:`~quadsmc_gym.tune.gym_env.GainTuningEnv`): the same spaces (action ``[-1, 1]^D`` mapped
affinely onto the free box, a constant observation), the same one-step episodes and reward
``-cost``; but the ``n_envs`` actions of one ``step`` are flown as one batch of the objective
(one plant with n_envs x 4 vehicles), exactly like a PSO iteration of ``n_envs`` particles. So an
RL agent gets the same evaluations per second as PSO, and its evaluations pass through the same
:class:`~quadsmc_gym.tune.evaluation.CountingObjective` (budget, history).

The task is a contextual bandit without context: the policy's mean is the search point and its
(state-independent) standard deviation the search width, so PPO acts like a natural-gradient
evolution strategy and SAC like a model-based (Q-function) optimiser. Settings (documented in
:data:`PPO_DEFAULTS`, :data:`SAC_DEFAULTS`) are SB3's defaults except where a one-step task
needs otherwise; nothing was tuned on the benchmark.

Requires the ``rl`` extra (stable-baselines3, torch).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from quadsmc_gym.tune.evaluation import BudgetExhausted
from quadsmc_gym.tune.gym_env import free_from_unit
from quadsmc_gym.tune.isolation import isolated_global_rng

__all__ = ["PPO_DEFAULTS", "SAC_DEFAULTS", "GainTuningVecEnv", "sb3_search"]

PPO_DEFAULTS: dict[str, Any] = {
    "n_steps": 2,            # 2 x n_envs evaluations per update (one-step episodes)
    "batch_size": 50,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.0,            # one-step episodes: the return is the reward
    "gae_lambda": 1.0,
    "ent_coef": 0.0,
    "policy_kwargs": {"log_std_init": -1.0},  # initial std 0.37 of the [-1, 1] action range
}
SAC_DEFAULTS: dict[str, Any] = {
    "learning_starts": 100,
    "batch_size": 256,
    "buffer_size": 100_000,
    "train_freq": 1,          # every vector step (n_envs evaluations)
    "gradient_steps": 10,
    "gamma": 0.0,
    "learning_rate": 3e-4,
}


class GainTuningVecEnv(VecEnv):
    """``n_envs`` one-step gain-tuning episodes per step, evaluated as one batch.

    Args:
        evaluate: callable (B, D) free vectors -> (B,) costs (a CountingObjective).
        lo, hi: the free box (D,).
        n_envs: parallel episodes (the batch size of one evaluation).
    """

    render_mode: str | None = None

    def __init__(self, evaluate: Any, lo: np.ndarray, hi: np.ndarray, n_envs: int) -> None:
        d = int(np.asarray(lo).shape[0])
        super().__init__(int(n_envs), spaces.Box(0.0, 1.0, (1,), np.float32),
                         spaces.Box(-1.0, 1.0, (d,), np.float32))
        self.evaluate = evaluate
        self.lo = np.asarray(lo, dtype=float)
        self.hi = np.asarray(hi, dtype=float)
        self._actions: np.ndarray | None = None
        self._obs = np.zeros((self.num_envs, 1), dtype=np.float32)

    def reset(self) -> np.ndarray:
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=float).reshape(self.num_envs, -1)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        assert self._actions is not None
        x = free_from_unit(self._actions, self.lo, self.hi)
        cost = np.asarray(self.evaluate(x), dtype=float)
        rewards = (-cost).astype(np.float32)
        dones = np.ones(self.num_envs, dtype=bool)
        infos = [{"terminal_observation": self._obs[i].copy(), "cost": float(cost[i])}
                 for i in range(self.num_envs)]
        return self._obs.copy(), rewards, dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._idx(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None,
                   **kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._idx(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: Any = None) -> list[bool]:
        return [False] * len(self._idx(indices))

    def _idx(self, indices: Any) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)


def sb3_search(algo: str, counter: Any, lo: np.ndarray, hi: np.ndarray, seed: int,
               n_envs: int = 50, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train ``algo`` (``"ppo"`` or ``"sac"``) on the batched gain-tuning env until the
    counter's budget is exhausted. NumPy / Python / torch global RNG states are seeded from
    ``seed`` and restored; torch runs single-threaded during the search (restored after).

    Returns a dict with the agent's final deterministic action mapped to the free box
    (``policy_x``), for information (the search result is the counter's best).
    """
    import torch
    from stable_baselines3 import PPO, SAC

    if algo not in ("ppo", "sac"):
        raise ValueError(f"unknown SB3 algorithm {algo!r}; allowed: ppo, sac")
    kw = dict(PPO_DEFAULTS if algo == "ppo" else SAC_DEFAULTS)
    kw.update(options or {})
    if algo == "ppo":
        kw["batch_size"] = min(int(kw["batch_size"]), int(kw["n_steps"]) * int(n_envs))
    env = GainTuningVecEnv(counter, lo, hi, n_envs)
    threads = torch.get_num_threads()
    out: dict[str, Any] = {}
    total = int(counter.remaining) + 2 * int(n_envs) * int(kw.get("n_steps", 1))
    with isolated_global_rng(int(seed), python=True, torch=True):
        torch.set_num_threads(1)
        try:
            cls = PPO if algo == "ppo" else SAC
            model = cls("MlpPolicy", env, seed=int(seed), verbose=0, device="cpu", **kw)
            try:
                model.learn(total_timesteps=total)
            except BudgetExhausted:
                pass
            a, _ = model.predict(np.zeros((1, 1), dtype=np.float32), deterministic=True)
            out["policy_x"] = free_from_unit(np.asarray(a).reshape(-1), lo, hi)
        finally:
            torch.set_num_threads(threads)
    return out
