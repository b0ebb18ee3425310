"""Evaluation plumbing shared by every optimiser: process-parallel batches and one counting wrapper.

* :class:`ParallelObjective` evaluates a batch of free vectors (B, D) in ``workers`` processes
  (:func:`quadsmc_gym._pool.process_pool`: spawned workers that die with their parent), each
  worker holding its own copy of the objective. The batch is cut into contiguous chunks;
  because the objective's cost of a vector does not depend on the batch it is flown in (common
  random numbers,
  :mod:`quadsmc_gym.tune.batchflight`), the costs are bit-identical for any number of workers
  (tested).
* :class:`CountingObjective` is the single door through which PSO, CMA-ES, DE, random search and
  the RL agents reach the objective: it counts evaluations, enforces the budget (raising
  :class:`BudgetExhausted` after evaluating exactly the remaining ones), refuses a vector outside
  the search box, and records every evaluated vector, its cost, and the best so far -- the
  history from which every convergence plot and table is drawn.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from quadsmc_gym._pool import process_pool

__all__ = ["BudgetExhausted", "CountingObjective", "ParallelObjective", "check_budget"]


class BudgetExhausted(Exception):
    """Raised by :class:`CountingObjective` once the evaluation budget is used up."""


def check_budget(budget: Any, name: str = "budget") -> int:
    """``budget`` as an int >= 1, else ValueError naming it."""
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ValueError(f"{name} = {budget!r} must be an integer >= 1 (evaluations)")
    return int(budget)


# ---------------------------------------------------------------------- parallel evaluation
_WORKER_OBJECTIVE: Any = None


def _worker_init(objective: Any) -> None:
    global _WORKER_OBJECTIVE
    _WORKER_OBJECTIVE = objective


def _worker_eval(x: np.ndarray) -> np.ndarray:
    return np.asarray(_WORKER_OBJECTIVE(x), dtype=float)


class ParallelObjective:
    """Evaluate batches of free vectors in worker processes.

    Args:
        objective: a picklable callable (B, D) -> (B,) (e.g. a StepObjective); each worker gets
            a copy at start-up.
        workers: processes (1: evaluate in this process, no pool).
        min_chunk: smallest chunk sent to a worker (a smaller batch uses fewer workers).

    Use as a context manager (or call :meth:`close`) to shut the pool down.
    """

    def __init__(self, objective: Any, workers: int = 1, min_chunk: int = 1) -> None:
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
            raise ValueError(f"workers = {workers!r} must be an integer >= 1")
        self.objective = objective
        self.workers = int(workers)
        self.min_chunk = max(1, int(min_chunk))
        self.evaluations = 0
        self._pool: ProcessPoolExecutor | None = None
        if self.workers > 1:
            self._pool = process_pool(self.workers, initializer=_worker_init,
                                      initargs=(objective,))

    def __getattr__(self, name: str) -> Any:
        # bounds(), dimension, spec(), gains_cls ... of the wrapped objective
        if name.startswith("_") or name == "objective":
            raise AttributeError(name)
        return getattr(self.objective, name)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Costs (B,) of x (B, D)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        b = x.shape[0]
        self.evaluations += b
        n_chunks = min(self.workers, max(1, b // self.min_chunk))
        if self._pool is None or n_chunks == 1:
            return np.asarray(self.objective(x), dtype=float)
        chunks = np.array_split(x, n_chunks)
        return np.concatenate(list(self._pool.map(_worker_eval, chunks)))

    def close(self) -> None:
        """Shut the worker pool down (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> ParallelObjective:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


# ---------------------------------------------------------------------- counting wrapper
class CountingObjective:
    """Budgeted, recording front of an objective (module docstring).

    Args:
        objective: callable (B, D) -> (B,) costs.
        bounds: the search box (lo, hi), each (D,); vectors farther than 1e-6 of its width
            outside raise ValueError (tiny overshoots are clipped, as ``from_free`` does).
        budget: maximal number of evaluations (None: unlimited).
        callback: called after every batch as ``callback(self)`` (progress bars).

    Attributes:
        evaluations: vectors evaluated so far; best_cost, best_x: the best so far (inf / None).
    """

    def __init__(self, objective: Callable[[np.ndarray], np.ndarray],
                 bounds: tuple[np.ndarray, np.ndarray], budget: int | None = None,
                 callback: Callable[[CountingObjective], None] | None = None) -> None:
        self.objective = objective
        self.lo = np.asarray(bounds[0], dtype=float)
        self.hi = np.asarray(bounds[1], dtype=float)
        if self.lo.shape != self.hi.shape or self.lo.ndim != 1 or not (self.lo < self.hi).all():
            raise ValueError("bounds must be two (D,) arrays with lo < hi")
        self.budget = None if budget is None else check_budget(budget)
        self.callback = callback
        self.evaluations = 0
        self.best_cost = math.inf
        self.best_x: np.ndarray | None = None
        self._x: list[np.ndarray] = []
        self._c: list[np.ndarray] = []
        self._batch: list[np.ndarray] = []
        self._t: list[float] = []
        self._t0 = time.perf_counter()

    @property
    def dimension(self) -> int:
        """D."""
        return int(self.lo.shape[0])

    @property
    def remaining(self) -> int | float:
        """Evaluations left (inf without a budget)."""
        return math.inf if self.budget is None else self.budget - self.evaluations

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Costs (B,) of x (B, D) (or (D,) -> (1,)).

        If the batch exceeds the remaining budget, only the first ``remaining`` vectors are
        evaluated and recorded, then :class:`BudgetExhausted` is raised; a call with no budget
        left raises it at once.
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.ndim != 2 or x.shape[1] != self.dimension:
            raise ValueError(f"x must have shape (B, {self.dimension}), got {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError("x contains a non-finite value")
        slack = 1e-6 * (self.hi - self.lo)
        out = (x < self.lo - slack) | (x > self.hi + slack)
        if out.any():
            i, j = np.argwhere(out)[0]
            raise ValueError(f"x[{i}, {j}] = {x[i, j]!r} is outside the search box "
                             f"[{self.lo[j]}, {self.hi[j]}]")
        x = np.clip(x, self.lo, self.hi)
        rem = self.remaining
        if rem <= 0:
            raise BudgetExhausted(f"budget of {self.budget} evaluations used up")
        truncated = x.shape[0] > rem
        if truncated:
            x = x[: int(rem)]
        c = np.asarray(self.objective(x), dtype=float).reshape(-1)
        if c.shape != (x.shape[0],):
            raise ValueError(f"objective returned shape {c.shape} for {x.shape[0]} vectors")
        c = np.where(np.isfinite(c), c, np.inf)
        self._x.append(x.copy())
        self._c.append(c.copy())
        self._batch.append(np.full(x.shape[0], len(self._batch)))
        self._t.append(time.perf_counter() - self._t0)
        self.evaluations += x.shape[0]
        k = int(np.argmin(c))
        if c[k] < self.best_cost:
            self.best_cost = float(c[k])
            self.best_x = x[k].copy()
        if self.callback is not None:
            self.callback(self)
        if truncated:
            raise BudgetExhausted(f"budget of {self.budget} evaluations used up")
        return c

    def history(self) -> dict[str, np.ndarray]:
        """The recorded history (see :class:`~quadsmc_gym.tune.result.TuneResult`)."""
        d = self.dimension
        if not self._x:
            empty = np.zeros(0)
            return {"x": np.zeros((0, d)), "cost": empty, "batch": empty.astype(int),
                    "best_so_far": empty, "iter_best_cost": empty, "iter_mean_cost": empty,
                    "iter_median_cost": empty, "iter_best_x": np.zeros((0, d)),
                    "iter_evaluations": empty.astype(int), "iter_wall_s": empty}
        x = np.concatenate(self._x)
        c = np.concatenate(self._c)
        batch = np.concatenate(self._batch)
        best_so_far = np.minimum.accumulate(c)
        ends = np.cumsum([len(b) for b in self._c])
        arg_best = np.empty(len(ends), dtype=int)
        best, best_i = math.inf, 0
        for i, (b, e) in enumerate(zip(self._c, ends, strict=True)):
            k = int(np.argmin(b))
            if b[k] < best:
                best, best_i = float(b[k]), int(e - len(b) + k)
            arg_best[i] = best_i
        finite = [b[np.isfinite(b)] for b in self._c]
        return {
            "x": x, "cost": c, "batch": batch, "best_so_far": best_so_far,
            "iter_best_cost": best_so_far[ends - 1],
            "iter_mean_cost": np.array([f.mean() if f.size else np.inf for f in finite]),
            "iter_median_cost": np.array([np.median(f) if f.size else np.inf for f in finite]),
            "iter_best_x": x[arg_best],
            "iter_evaluations": ends,
            "iter_wall_s": np.array(self._t),
        }
