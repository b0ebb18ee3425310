"""Gymnasium registration of the versioned env ids (run on ``import quadsmc_gym``).

Bump an id's version on any change that alters results (dynamics, reward, spaces, defaults).
"""

from __future__ import annotations

import math

import gymnasium as gym

__all__ = ["ENV_IDS", "register_envs"]

_TASKS = {"S500Hover-v0": "hover", "S500Rectangle-v0": "rectangle",
          "S500Figure8-v0": "figure8", "S500Step-v0": "step"}
ENV_IDS = tuple(f"quadsmc_gym/{name}" for name in (*_TASKS, "S500GainTuning-v0"))


def _max_steps(task: str) -> int:
    from quadsmc_gym.trajectories import make_trajectory
    from quadsmc_gym.vehicle import S500

    kw = {"axis": "x"} if task == "step" else {}
    return math.ceil(make_trajectory(task, **kw).duration * S500.control_hz - 1e-9)


def register_envs() -> None:
    """Register every id once (re-importing is harmless)."""
    for name, task in _TASKS.items():
        env_id = f"quadsmc_gym/{name}"
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="quadsmc_gym.envs.flight:S500FlightEnv",
            vector_entry_point="quadsmc_gym.envs.vector:S500FlightVectorEnv",
            max_episode_steps=_max_steps(task),
            kwargs={"task": task},
        )
    if "quadsmc_gym/S500GainTuning-v0" not in gym.registry:
        gym.register(id="quadsmc_gym/S500GainTuning-v0",
                     entry_point="quadsmc_gym.tune.gym_env:GainTuningEnv")
