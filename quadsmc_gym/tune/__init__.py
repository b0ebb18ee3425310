"""Gain tuning, the search science: the step-test objective, PSO and the other optimisers,
scheduling and its dwell-time bound (sweeps and the CLI: :mod:`quadsmc_gym.jobs`).

Public names (imported lazily, so ``import quadsmc_gym.tune`` pulls in neither pyswarms nor
stable-baselines3):

* :func:`run_pso` (:mod:`.pso`) -> :class:`TuneResult` (:mod:`.result`);
* :func:`run_optimizer` and :data:`OPTIMIZERS` (:mod:`.optimizers`: pso, cmaes, de, random,
  ppo, sac at an equal evaluation budget, one counting wrapper);
* :func:`fine_tune` (:mod:`.finetune`): stage 2 of the paper's hybrid tuning, axis by axis in
  MuJoCo in the lab world;
* :class:`StepObjective` (:mod:`.objective`), :class:`TrackingValidation` (:mod:`.validation`),
  :class:`CountingObjective`, :class:`ParallelObjective` (:mod:`.evaluation`);
* :class:`GainTuningEnv` (:mod:`.gym_env`, gym id ``quadsmc_gym/S500GainTuning-v0``),
  :class:`GainSchedulingEnv`, :class:`ScheduledSMC` (:mod:`.schedule`).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "run_pso": "pso", "TuneResult": "result", "run_optimizer": "optimizers",
    "fine_tune": "finetune",
    "OPTIMIZERS": "optimizers", "StepObjective": "objective", "TrackingValidation": "validation",
    "CountingObjective": "evaluation", "ParallelObjective": "evaluation",
    "BudgetExhausted": "evaluation", "GainTuningEnv": "gym_env",
    "GainSchedulingEnv": "schedule", "ScheduledSMC": "schedule",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'quadsmc_gym.tune' has no attribute {name!r}")
    return getattr(importlib.import_module(f"quadsmc_gym.tune.{mod}"), name)


def __dir__() -> list[str]:
    return __all__
