"""Gymnasium registration of the versioned env ids (run on ``import quadsmc_gym``).

Bump an id's version on any change that alters results (dynamics, reward, spaces, defaults).
``-v1`` (``S500Hover-v1``, ...) flies the lab world by default (:mod:`quadsmc_gym.world.lab`);
the ``-v0`` ids stay registered with ``world="ideal"``, the package's flights before the lab
world, so results made with them can be reproduced. ``S500GainTuning-v0`` tunes on the ideal
world as before.

Each flight id fixes its task (``S500Hover-v1`` flies ``hover``, ...) and its time limit covers
that task's flight: ``gym.make(id, task=...)`` with another task is refused (ValueError naming
the id for it), and a build whose flight outlasts the id's limit (``trajectory_kwargs`` making
it longer) warns that the limit will cut it. ``S500FlightEnv(task=...)`` builds any task.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium as gym

__all__ = ["ENV_IDS", "IDEAL_ENV_IDS", "register_envs"]

_TASKS = {"S500Hover-v1": "hover", "S500Rectangle-v1": "rectangle",
          "S500Figure8-v1": "figure8", "S500Step-v1": "step"}
_IDEAL = {name.replace("-v1", "-v0"): task for name, task in _TASKS.items()}
ENV_IDS = tuple(f"quadsmc_gym/{name}" for name in (*_TASKS, "S500GainTuning-v0"))
"""The current ids: the four flights (lab world by default) and the gain-tuning env."""
IDEAL_ENV_IDS = tuple(f"quadsmc_gym/{name}" for name in _IDEAL)
"""The earlier flight ids, kept: the same envs with ``world="ideal"`` by default."""
_STEP_AXES = ("x", "y", "z", "yaw")


def _max_steps(task: str) -> int:
    """The id's time limit in control ticks: the task's flight (for ``step``, the longest of its
    axes, the z step)."""
    from quadsmc_gym.trajectories import make_trajectory
    from quadsmc_gym.vehicle import S500

    kws = [{"axis": a} for a in _STEP_AXES] if task == "step" else [{}]
    return max(math.ceil(make_trajectory(task, **kw).duration * S500.control_hz - 1e-9)
               for kw in kws)


class _TaskEntryPoint:
    """The entry point of one registered id: builds ``target`` (``"module:Class"``) with the
    id's task, refusing a ``task=`` that contradicts it.

    Gymnasium merges ``gym.make``'s keywords over the spec's, so the spec's ``task`` arrives
    here replaced by the caller's; this is the one place that can tell them apart.
    """

    def __init__(self, env_id: str, task: str, target: str, max_steps: int) -> None:
        self.env_id, self.task, self.target, self.max_steps = env_id, task, target, max_steps

    def _cls(self) -> Any:
        from gymnasium.envs.registration import load_env_creator

        return load_env_creator(self.target)

    @property
    def metadata(self) -> dict[str, Any]:
        """The env class's metadata (gymnasium reads the render modes from it)."""
        return self._cls().metadata

    def __call__(self, **kwargs: Any) -> Any:
        given = kwargs.get("task", self.task)
        if given != self.task:
            other = [f"quadsmc_gym/{n}" for n, t in _TASKS.items() if t == given]
            hint = f"use {other[0]!r}" if other else "the allowed tasks have their own ids"
            raise ValueError(f"{self.env_id} flies task {self.task!r}; task = {given!r} "
                             f"contradicts it ({hint}, or S500FlightEnv(task=...) directly)")
        kwargs["task"] = self.task
        env = self._cls()(**kwargs)
        steps = getattr(env, "max_steps", None)
        if steps is not None and steps > self.max_steps:
            warnings.warn(f"{self.env_id}: this flight lasts {steps} ticks, longer than the id's "
                          f"time limit of {self.max_steps}; pass max_episode_steps={steps} to "
                          "gym.make, or the TimeLimit truncates it early", stacklevel=3)
        return env

    def __repr__(self) -> str:
        return f"{self.target} (task={self.task!r})"


def register_envs() -> None:
    """Register every id once (re-importing is harmless)."""
    for name, task, kwargs in ([(n, t, {"task": t}) for n, t in _TASKS.items()]
                               + [(n, t, {"task": t, "world": "ideal"})
                                  for n, t in _IDEAL.items()]):
        env_id = f"quadsmc_gym/{name}"
        if env_id in gym.registry:
            continue
        steps = _max_steps(task)
        gym.register(
            id=env_id,
            entry_point=_TaskEntryPoint(env_id, task, "quadsmc_gym.envs.flight:S500FlightEnv",
                                        steps),
            vector_entry_point=_TaskEntryPoint(env_id, task,
                                               "quadsmc_gym.envs.vector:S500FlightVectorEnv",
                                               steps),
            max_episode_steps=steps,
            kwargs=kwargs,
        )
    if "quadsmc_gym/S500GainTuning-v0" not in gym.registry:
        gym.register(id="quadsmc_gym/S500GainTuning-v0",
                     entry_point="quadsmc_gym.tune.gym_env:GainTuningEnv")
