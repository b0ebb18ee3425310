"""``quadsmc_gym/S500GainTuning-v0``: gain search as a one-step Gymnasium episode.

The action is a point of ``[-1, 1]^D`` mapped affinely onto the free box of
:meth:`SMCGains.free_bounds` (or :class:`PIDGains`'), hence through ``from_free`` to a gain set
that satisfies every stability condition by construction. The episode flies the configured
evaluation (the step tests of :class:`~quadsmc_gym.tune.objective.StepObjective` by default) and
ends: reward = -cost, ``terminated = True``, the scores in ``info``. This is the interface through
which stable-baselines3 agents search gains.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from quadsmc_gym.tune.objective import StepObjective

__all__ = ["GainTuningEnv", "free_from_unit", "unit_from_free"]


def free_from_unit(a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """[-1, 1]^D -> the free box [lo, hi] (affine; clipped to the box)."""
    a = np.clip(np.asarray(a, dtype=float), -1.0, 1.0)
    return lo + (a + 1.0) * 0.5 * (hi - lo)


def unit_from_free(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The free box -> [-1, 1]^D (inverse of :func:`free_from_unit`)."""
    return 2.0 * (np.asarray(x, dtype=float) - lo) / (hi - lo) - 1.0


class GainTuningEnv(gym.Env):
    """One step per episode: choose a gain vector, fly the step tests, receive -cost.

    ## Action space
    ``Box(-1, 1, (D,), float32)``: D = ``SMCGains.free_size()`` for the SMC, the PID's
    size for ``controller="pid"``; mapped onto the free box (log10 of positive gains).

    ## Observation space
    ``Box(0, 1, (1,), float32)``, always 0: the task has no state (a contextual bandit).

    ## Reward
    ``-cost`` of :class:`~quadsmc_gym.tune.objective.StepObjective` (finite; a crash costs
    ``CRASH_COST``).

    ## Episode end
    Terminated after the single step. ``info``: ``cost``, ``test_cost`` (per step test),
    sub-scores, ``crashed``, the free vector ``x``.

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | controller | ``"smc"`` | ``smc`` or ``pid`` |
    | backend | ``"analytic"`` | ``analytic`` (eq. 1) or ``mujoco``, as in every env id |
    | scenario | ``"nominal"`` | a registered name or a ``Scenario`` |
    | objective | ``None`` | a prebuilt StepObjective (then no other argument is allowed) |
    | world | ``"ideal"`` | ``ideal``, ``lab`` or a ``World`` (below) |
    | tests, pre_s, hold_s, seed, ... | | the other ``StepObjective`` fields |

    Worlds (:mod:`quadsmc_gym.world.lab`): unlike the flight ids (default ``DEFAULT_WORLD``,
    ``"lab"``: the paper's chamber and real vehicle), this id tunes in
    :data:`~quadsmc_gym.tune.batchflight.TUNING_WORLD`, ``"ideal"`` (the controllers' own model,
    as the paper tuned), unless told otherwise.

    An unknown argument, or ``plant`` (the objective's name for ``backend``), is refused with
    the allowed list.

    ## Version history
    * v0: initial release.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(self, controller: str = "smc", backend: str = "analytic",
                 scenario: Any = "nominal", objective: StepObjective | None = None,
                 **objective_kwargs: Any) -> None:
        super().__init__()
        allowed = sorted({"controller", "backend", "scenario", "objective"}
                         | {f.name for f in dataclasses.fields(StepObjective)
                            if f.init and f.name not in ("plant", "controller", "scenario")})
        unknown = sorted(set(objective_kwargs) - set(allowed))
        if unknown:
            hint = " (the plant is chosen with backend=)" if "plant" in unknown else ""
            raise ValueError(f"unknown argument(s) {unknown}{hint}; allowed: "
                             f"{', '.join(allowed)}")
        if objective is not None and objective_kwargs:
            raise ValueError("objective= takes a prebuilt StepObjective: pass no other "
                             f"objective argument, got {sorted(objective_kwargs)}")
        self.objective = objective or StepObjective(controller=controller, plant=backend,
                                                    scenario=scenario, **objective_kwargs)
        self.lo, self.hi = self.objective.bounds()
        d = self.objective.dimension
        self.action_space = spaces.Box(-1.0, 1.0, (d,), np.float32)
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self._obs = np.zeros(1, dtype=np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self._obs.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("action contains a non-finite value")
        x = free_from_unit(a, self.lo, self.hi)
        scores = self.objective.score(self.objective.fly(
            self.objective.space.gains(x[None])))
        cost = float(scores["cost"][0])
        info = {k: np.asarray(v)[0] for k, v in scores.items()}
        info["x"] = x
        return self._obs.copy(), -cost, True, False, info
