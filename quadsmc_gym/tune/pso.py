"""Particle swarm optimisation of the gains in the stability-constrained free space (pyswarms).

The swarm searches the free box of :meth:`SMCGains.free_bounds` (or :class:`PIDGains`'): log10
of every strictly positive gain, the value of the others. Every point of that box maps through
``from_free`` to a gain set that satisfies the paper's Lyapunov conditions (A5, A12, A19, A26;
eq. 8, 9; A35, A38) exactly, so every particle the swarm ever flies is stabilising by
construction -- no penalty terms, no rejected particles.

Settings (defaults): pyswarms ``GlobalBestPSO`` with 50 particles x 100 iterations (the paper's
size), ndarray bounds = the free box, Clerc-Kennedy constriction coefficients ``w = 0.7298``,
``c1 = c2 = 1.49618``, the non-periodic boundary strategy ``reflective`` (a particle that
leaves the box is mirrored back in; ``nearest`` clips it onto the face), and a velocity clamp of
+-20 % of each coordinate's range. The initial swarm is drawn uniformly in the box from
``isolation.stream(seed, "pso")`` (``init="default"`` / ``"baseline"`` put particle 0 at the
package's default / the untuned baseline gains).

pyswarms draws its random numbers from NumPy's *global* state and configures logging on import
(a ``report.log`` in the working directory): :mod:`quadsmc_gym.tune.isolation` seeds and restores
the former around the run and silences the latter. The cost evaluations can run in worker
processes (``workers``); the result does not depend on their number.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from quadsmc_gym.tune.evaluation import CountingObjective, ParallelObjective, check_budget
from quadsmc_gym.tune.isolation import (
    import_pyswarms,
    isolated_global_rng,
    quiet_pyswarms,
    stream,
)
from quadsmc_gym.tune.objective import StepObjective
from quadsmc_gym.tune.result import TuneResult, provenance
from quadsmc_gym.validation import choice, finite_float

__all__ = ["BH_STRATEGIES", "DEFAULT_OPTIONS", "PSO_OPTIONS", "check_option_values",
           "clip_start", "make_objective", "pso_search", "run_pso"]

DEFAULT_OPTIONS = {"c1": 1.49618, "c2": 1.49618, "w": 0.7298}
"""Clerc-Kennedy constriction coefficients (pyswarms' ``options``)."""
BH_STRATEGIES = ("reflective", "nearest", "shrink", "random", "intermediate")
"""pyswarms' non-periodic boundary strategies (``periodic`` would wrap log-gains around)."""
INITS = ("random", "default", "baseline")

OptionCheck = Callable[[str, Any], Any]
"""``check(label, value) -> value``: one option's test (ValueError / TypeError if refused)."""


def _nonneg(label: str, v: Any) -> float:
    return finite_float(label, v, 0.0)


def _fraction(label: str, v: Any) -> float:
    return finite_float(label, v, 0.0, 1.0, low_open=True)


PSO_OPTIONS: dict[str, OptionCheck] = {
    "c1": _nonneg, "c2": _nonneg, "w": _nonneg,
    "bh_strategy": lambda label, v: choice(label, v, BH_STRATEGIES),
    "velocity_clamp": _fraction,
}
"""PSO's options and their checks: pyswarms' c1, c2, w (finite, >= 0), the boundary strategy
(:data:`BH_STRATEGIES`) and the velocity clamp (a fraction of each range, in (0, 1])."""


def check_option_values(optimizer: str, options: Mapping[str, Any] | None,
                        checks: Mapping[str, OptionCheck]) -> dict[str, Any]:
    """``options`` checked against ``checks`` (name -> test): an unknown name is a ValueError
    listing the allowed ones; each value passes its test (finite, in range, one of ...)."""
    out: dict[str, Any] = {}
    given = dict(options or {})
    unknown = sorted(set(given) - set(checks))
    if unknown:
        raise ValueError(f"unknown {optimizer} option(s) {unknown}; allowed: "
                         f"{', '.join(checks) or 'none'}")
    for k, v in given.items():
        out[k] = checks[k](f"{optimizer} option {k}", v)
    return out


def clip_start(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, names: list[str],
               what: str) -> np.ndarray:
    """A start point (D,) in free coordinates, clipped into the box [lo, hi] with a warning
    naming every coordinate that lay outside (and its bounds)."""
    x = np.asarray(x, dtype=float)
    out = (x < lo) | (x > hi)
    if out.any():
        items = ", ".join(f"{names[j]} = {x[j]:.4g} not in [{lo[j]:.4g}, {hi[j]:.4g}]"
                          for j in np.flatnonzero(out))
        warnings.warn(f"{what} lie outside the search box (free coordinates: log10 of log-scaled "
                      f"gains): {items}; the search starts from them clipped into the box",
                      UserWarning, stacklevel=3)
    return np.clip(x, lo, hi)


def make_objective(controller: str = "smc", plant: str = "analytic",
                   scenario: Any = "nominal", **objective_kwargs: Any) -> Any:
    """The step-test objective for a controller / plant / scenario (keywords of StepObjective).

    A list of scenarios gives a :class:`~quadsmc_gym.tune.objective.MixedObjective` (equal
    weights) of one StepObjective per scenario.
    """
    if isinstance(scenario, (list, tuple)):
        from quadsmc_gym.tune.objective import MixedObjective

        return MixedObjective([StepObjective(controller=controller, plant=plant, scenario=s,
                                             **objective_kwargs) for s in scenario])
    return StepObjective(controller=controller, plant=plant, scenario=scenario,
                         **objective_kwargs)


def pso_search(counter: Any, lo: np.ndarray, hi: np.ndarray, seed: int, n_particles: int,
               iters: int, options: dict[str, float] | None = None,
               bh_strategy: str = "reflective", velocity_clamp: float = 0.2,
               init_pos: np.ndarray | None = None) -> None:
    """Run pyswarms' GlobalBestPSO on ``counter`` (a CountingObjective) in the box [lo, hi].

    The global NumPy RNG is seeded from ``seed`` and restored afterwards; pyswarms' logging is
    silenced. ``init_pos`` (P, D) defaults to a uniform draw from ``default_rng(seed)``. Stops
    after ``iters`` iterations or when the counter's budget is exhausted.
    """
    from quadsmc_gym.tune.evaluation import BudgetExhausted

    opts = dict(DEFAULT_OPTIONS, **(options or {}))
    if init_pos is None:
        init_pos = stream(seed, "pso").uniform(lo, hi, size=(n_particles, lo.shape[0]))
    vmax = float(velocity_clamp) * (hi - lo)
    GlobalBestPSO = import_pyswarms()
    with isolated_global_rng(int(seed)), quiet_pyswarms():
        opt = GlobalBestPSO(n_particles=int(n_particles), dimensions=int(lo.shape[0]),
                            options=opts, bounds=(lo, hi), bh_strategy=bh_strategy,
                            velocity_clamp=(-vmax, vmax), init_pos=init_pos)
        try:
            opt.optimize(counter, iters=int(iters), verbose=False)
        except BudgetExhausted:
            pass


def _plot_objective(obj: Any) -> StepObjective | None:
    """The StepObjective that draws the step-response figure (a mix: its first component)."""
    if isinstance(obj, StepObjective):
        return obj
    comps = getattr(obj, "components", None)
    return comps[0] if comps else None


def _shipped_free(obj: Any, name: str) -> np.ndarray:
    from quadsmc_gym.control import DEFAULT_GAIN_SET, load_gains

    g = load_gains(obj.controller, DEFAULT_GAIN_SET if name == "default" else name)
    return np.asarray(obj.space.free(g), dtype=float)


def run_pso(controller: str = "smc", n_particles: int = 50, iters: int = 100,
            plant: str = "analytic", scenario: Any = "nominal", seed: int = 0, *,
            objective: Any = None, objective_kwargs: dict[str, Any] | None = None,
            workers: int = 1, options: dict[str, float] | None = None,
            bh_strategy: str = "reflective", velocity_clamp: float = 0.2,
            init: Any = "random", progress: bool = False, out_dir: Any = None,
            plots: bool = True, command: str | None = None) -> TuneResult:
    """Tune ``controller``'s gains by PSO on the step tests; see the module docstring.

    Args:
        controller: ``"smc"`` or ``"pid"``.
        n_particles, iters: swarm size and iterations (evaluations = their product).
        plant: ``"analytic"`` or ``"mujoco"``; scenario: a scenario name (payload, wind).
        seed: seed of the swarm (initial positions, the r1/r2 draws); the objective's noise
            seed is ``objective_kwargs["seed"]`` (default 0, the same for every PSO seed).
        objective: a prebuilt objective (callable (P, D) -> (P,) with ``bounds()``,
            ``controller``); overrides controller/plant/scenario/objective_kwargs.
        objective_kwargs: extra StepObjective keywords (``hold_s``, ``tests``, ``n_noise`` ...).
        workers: processes evaluating the swarm (1: in this process).
        options: pyswarms ``{"c1", "c2", "w"}`` (default :data:`DEFAULT_OPTIONS`).
        bh_strategy: boundary strategy, one of :data:`BH_STRATEGIES`.
        velocity_clamp: |velocity| limit per coordinate as a fraction of its range, in (0, 1].
        init: ``"random"``, ``"default"`` (particle 0 at the package's default gains,
            ``DEFAULT_GAIN_SET``), ``"baseline"`` (particle 0 at the untuned baseline:
            hand-tuned SMC, PX4's PID defaults) or a gain set (particle 0 there).
        progress: show a tqdm bar (best cost, ETA).
        out_dir: if given, :meth:`TuneResult.save` the result there (with plots if ``plots``).
        command: the command line recorded in the provenance (default ``sys.argv``).

    Returns:
        A :class:`TuneResult` (``optimizer="pso"``).
    """
    if isinstance(n_particles, bool) or not isinstance(n_particles, (int, np.integer)) \
            or n_particles < 1:
        raise ValueError(f"n_particles = {n_particles!r} must be an integer >= 1")
    if isinstance(iters, bool) or not isinstance(iters, (int, np.integer)) or iters < 1:
        raise ValueError(f"iters = {iters!r} must be an integer >= 1")
    budget = check_budget(int(n_particles) * int(iters), "n_particles x iters")
    checked = check_option_values("pso", options, {k: PSO_OPTIONS[k] for k in DEFAULT_OPTIONS})
    bh_strategy = PSO_OPTIONS["bh_strategy"]("bh_strategy", bh_strategy)
    velocity_clamp = PSO_OPTIONS["velocity_clamp"]("velocity_clamp", velocity_clamp)
    if isinstance(init, str) and init not in INITS:
        raise ValueError(f"init = {init!r}; allowed: {', '.join(INITS)} or a gain set")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    opts = dict(DEFAULT_OPTIONS, **checked)
    obj = objective if objective is not None else make_objective(
        controller, plant, scenario, **(objective_kwargs or {}))
    controller = getattr(obj, "controller", controller)
    lo, hi = (np.asarray(b, dtype=float) for b in obj.bounds())
    d = lo.shape[0]
    p = int(n_particles)

    rng = stream(int(seed), "pso")
    init_pos = rng.uniform(lo, hi, size=(p, d))
    if isinstance(init, str):
        if init != "random":
            init_pos[0] = clip_start(_shipped_free(obj, init), lo, hi, obj.space.names,
                                     f"the {init!r} gains")
        init_label: Any = init
    else:
        if not isinstance(init, obj.gains_cls) or init.batch_size is not None:
            raise ValueError(f"init must be 'random', 'default' or one {obj.gains_cls.__name__} "
                             f"set, got {type(init).__name__}")
        init_pos[0] = clip_start(obj.space.free(init), lo, hi, obj.space.names,
                                 "the initial gains")
        init_label = init.to_dict(False)

    bar: Any = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=int(iters), desc=f"PSO {controller}", unit="it")

    def on_batch(c: CountingObjective) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(best=f"{c.best_cost:.4f}")

    prov = provenance(command)  # at the start: the code that ran
    t0 = time.perf_counter()
    par = ParallelObjective(obj, workers=workers)
    try:
        counter = CountingObjective(par, (lo, hi), budget=budget, callback=on_batch)
        pso_search(counter, lo, hi, seed=int(seed), n_particles=p, iters=int(iters),
                   options=opts, bh_strategy=bh_strategy, velocity_clamp=float(velocity_clamp),
                   init_pos=init_pos)
    finally:
        par.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    if counter.best_x is None:  # pragma: no cover - budget >= 1 guarantees one evaluation
        raise RuntimeError("PSO evaluated nothing")
    gains = obj.space.gains(counter.best_x)
    import pyswarms

    settings = {"optimizer": "pso", "controller": controller, "n_particles": p,
                "iters": int(iters), "seed": int(seed), "options": opts,
                "bh_strategy": bh_strategy, "velocity_clamp": float(velocity_clamp),
                "init": init_label, "workers": int(workers), "budget": budget,
                "space": obj.space.spec(),
                "objective": obj.spec() if hasattr(obj, "spec") else repr(obj),
                "pyswarms": pyswarms.__version__}
    result = TuneResult(controller=controller, optimizer="pso", best_cost=counter.best_cost,
                        best_x=counter.best_x, best_gains=gains, history=counter.history(),
                        evaluations=counter.evaluations, wall_time_s=wall, settings=settings,
                        provenance=prov)
    if out_dir is not None:
        result.save(out_dir, plots=plots, objective=_plot_objective(obj))
    return result
