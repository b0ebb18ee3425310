"""Gain optimisers at an equal budget of evaluations, behind one counting wrapper.

``run_optimizer(name, controller, budget, seed, ...) -> TuneResult`` for

==========  ==============================================================================
name        method (package)
==========  ==============================================================================
``pso``     global-best PSO, ``batch`` particles (pyswarms; :mod:`quadsmc_gym.tune.pso`)
``cmaes``   CMA-ES with IPOP restarts in the unit-scaled box, default population
            4 + 3 ln D, sigma0 = 0.3 of the box, started at its centre (``cma``)
``de``      differential evolution ``best1bin``, population ~``batch`` (scipy), Latin
            hypercube start, vectorised (one batch per generation), no polishing
``random``  uniform random search in the box, batches of ``batch``
``ppo``     PPO on the batched S500GainTuning-v0 (stable-baselines3; :mod:`.sb3`)
``sac``     SAC on the same env
==========  ==============================================================================

Every optimiser sees the objective only through one
:class:`~quadsmc_gym.tune.evaluation.CountingObjective`: the budget is enforced there (the last
batch is cut to the exact budget), and the best cost, the best vector and the convergence history
are the wrapper's -- the same bookkeeping for all. All search in the free box of the stability-
constrained parameterisation, so every evaluated point is stabilising. Each optimiser's own
randomness comes from ``seed`` (global RNG states that a library uses are isolated).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from quadsmc_gym.tune.evaluation import (
    BudgetExhausted,
    CountingObjective,
    ParallelObjective,
    check_budget,
)
from quadsmc_gym.tune.isolation import isolated_global_rng, stream
from quadsmc_gym.tune.pso import (
    PSO_OPTIONS,
    OptionCheck,
    _plot_objective,
    check_option_values,
    clip_start,
    make_objective,
    pso_search,
)
from quadsmc_gym.tune.result import TuneResult, provenance
from quadsmc_gym.validation import choice, finite_float, finite_vector, positive_int

__all__ = ["OPTIMIZERS", "OPTIMIZER_OPTIONS", "check_optimizer_options", "run_optimizer"]

OPTIMIZERS = ("pso", "cmaes", "de", "random", "ppo", "sac")
"""Names accepted by :func:`run_optimizer` (and ``quadsmc tune --optimizer``)."""

DE_STRATEGIES = ("best1bin", "best1exp", "rand1bin", "rand1exp", "rand2bin", "rand2exp",
                 "randtobest1bin", "randtobest1exp", "currenttobest1bin", "currenttobest1exp",
                 "best2exp", "best2bin")
"""scipy's ``differential_evolution`` strategies."""


def _de_mutation(label: str, v: Any) -> float | tuple[float, float]:
    """scipy's dithering range (lo, hi) with 0 <= lo <= hi < 2, or one constant in [0, 2)."""
    if isinstance(v, (list, tuple)):
        lo, hi = finite_vector(label, v, (2,), 0.0, 2.0, high_open=True)
        if lo > hi:
            raise ValueError(f"{label} = {list(v)}; allowed: (lo, hi) with lo <= hi")
        return float(lo), float(hi)
    return finite_float(label, v, 0.0, 2.0, high_open=True)


def _int_at_least(minimum: int) -> OptionCheck:
    return lambda label, v: positive_int(label, v, minimum)


OPTIMIZER_OPTIONS: dict[str, dict[str, OptionCheck]] = {
    "pso": PSO_OPTIONS,
    "cmaes": {"sigma0": lambda label, v: finite_float(label, v, 0.0, 1.0, low_open=True),
              "popsize": _int_at_least(2)},
    "de": {"popsize": _int_at_least(1), "mutation": _de_mutation,
           "recombination": lambda label, v: finite_float(label, v, 0.0, 1.0),
           "strategy": lambda label, v: choice(label, v, DE_STRATEGIES)},
    "random": {},
}
"""Per optimiser, its options (``run_optimizer(options=...)``, ``quadsmc tune --option``) and
their checks: pso ``c1, c2, w`` (finite >= 0), ``bh_strategy``, ``velocity_clamp`` in (0, 1];
cmaes ``sigma0`` in (0, 1] (fraction of the box), ``popsize`` >= 2; de ``popsize`` >= 1 (times
D), ``mutation`` in [0, 2) or a (lo, hi) range, ``recombination`` in [0, 1], ``strategy``;
random: none. PPO and SAC take the keywords of the stable-baselines3 constructor (refused there
if unknown)."""


def check_optimizer_options(optimizer: str, options: dict[str, Any] | None) -> dict[str, Any]:
    """``options`` of ``optimizer`` checked (:data:`OPTIMIZER_OPTIONS`): an unknown name or a
    bad value (NaN, out of range, wrong type) is a ValueError naming it and what is allowed."""
    choice("optimizer", optimizer, OPTIMIZERS)
    if optimizer in ("ppo", "sac"):
        return dict(options or {})
    return check_option_values(optimizer, options, OPTIMIZER_OPTIONS[optimizer])


def _search_random(counter: CountingObjective, lo: np.ndarray, hi: np.ndarray, seed: int,
                   batch: int, options: dict[str, Any]) -> dict[str, Any]:
    rng = stream(seed, "random")
    x0 = options.get("x0")
    first = True
    while counter.remaining > 0:
        b = int(min(batch, counter.remaining))
        x = rng.uniform(lo, hi, size=(b, lo.shape[0]))
        if first and x0 is not None:
            x[0] = x0
        first = False
        counter(x)
    return {}


def _search_cmaes(counter: CountingObjective, lo: np.ndarray, hi: np.ndarray, seed: int,
                  batch: int, options: dict[str, Any]) -> dict[str, Any]:
    try:
        import cma
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("optimizer 'cmaes' needs the 'cma' package: pip install "
                          "'quadsmc_gym[opt]'") from exc
    d = lo.shape[0]
    sigma0 = float(options.get("sigma0", 0.3))
    if not 0.0 < sigma0 <= 1.0:
        raise ValueError(f"cmaes sigma0 = {sigma0!r} must be in (0, 1] (fraction of the box)")
    popsize = int(options.get("popsize", 4 + int(3 * math.log(d))))
    restarts = 0
    rng = stream(seed, "cmaes")
    x0 = np.full(d, 0.5) if options.get("x0") is None else (
        (np.asarray(options["x0"], dtype=float) - lo) / (hi - lo))
    if options.get("x0") is not None:
        counter(np.asarray(options["x0"], dtype=float)[None])  # the start point itself
    # cma seeds and draws from numpy's global RNG: isolate it (seed 0 means "time" in cma)
    with isolated_global_rng(seed):
        while counter.remaining > 0:
            opts = {"bounds": [0.0, 1.0], "popsize": popsize, "seed": int(seed) + 1 + restarts,
                    "verbose": -9, "verb_log": 0, "verb_disp": 0, "maxfevals": math.inf,
                    "tolfun": 1e-9, "tolx": 1e-9}
            es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
            try:
                while not es.stop():
                    u = np.asarray(es.ask())
                    c = counter(lo + np.clip(u, 0.0, 1.0) * (hi - lo))
                    es.tell(list(u), list(np.minimum(c, 1e300)))
            except BudgetExhausted:
                break
            restarts += 1
            popsize *= 2  # IPOP
            x0 = rng.uniform(0.0, 1.0, size=d)
    return {"restarts": restarts}


def _search_de(counter: CountingObjective, lo: np.ndarray, hi: np.ndarray, seed: int,
               batch: int, options: dict[str, Any]) -> dict[str, Any]:
    from scipy.optimize import differential_evolution

    d = lo.shape[0]
    popsize = max(1, int(options.get("popsize", math.ceil(batch / d))))

    def f(x: np.ndarray) -> np.ndarray:  # vectorised: x (D, S) -> (S,)
        return counter(np.asarray(x).T)

    rng = stream(seed, "de")
    restarts = 0
    x0 = options.get("x0")
    while counter.remaining > 0:
        try:
            differential_evolution(
                f, bounds=list(zip(lo, hi, strict=True)), popsize=popsize,
                maxiter=10**9, tol=0.0, atol=0.0, polish=False, init="latinhypercube",
                mutation=options.get("mutation", (0.5, 1.0)),
                recombination=float(options.get("recombination", 0.7)),
                strategy=options.get("strategy", "best1bin"), rng=rng, vectorized=True,
                updating="deferred", x0=x0 if restarts == 0 else None)
        except BudgetExhausted:
            break
        restarts += 1  # converged before the budget: restart from a new population
    return {"restarts": restarts, "population": popsize * d}


def _search_pso(counter: CountingObjective, lo: np.ndarray, hi: np.ndarray, seed: int,
                batch: int, options: dict[str, Any]) -> dict[str, Any]:
    opts = {k: options[k] for k in ("c1", "c2", "w") if k in options}
    iters = math.ceil(counter.remaining / batch)
    init_pos = stream(seed, "pso").uniform(lo, hi, size=(batch, lo.shape[0]))
    if options.get("x0") is not None:
        init_pos[0] = options["x0"]
    pso_search(counter, lo, hi, seed=seed, n_particles=batch, iters=iters, options=opts,
               bh_strategy=options.get("bh_strategy", "reflective"),
               velocity_clamp=float(options.get("velocity_clamp", 0.2)), init_pos=init_pos)
    return {}


def _search_sb3(algo: str) -> Any:
    def run(counter: CountingObjective, lo: np.ndarray, hi: np.ndarray, seed: int,
            batch: int, options: dict[str, Any]) -> dict[str, Any]:
        try:
            from quadsmc_gym.tune.sb3 import sb3_search
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(f"optimizer {algo!r} needs stable-baselines3 and torch: pip "
                              "install 'quadsmc_gym[rl]'") from exc
        sb3_opts = {k: v for k, v in options.items() if k != "x0"}
        out = sb3_search(algo, counter, lo, hi, seed, n_envs=batch, options=sb3_opts)
        return {"policy_x": out["policy_x"].tolist()}

    return run


_SEARCHES = {"pso": _search_pso, "cmaes": _search_cmaes, "de": _search_de,
             "random": _search_random, "ppo": _search_sb3("ppo"), "sac": _search_sb3("sac")}


def run_optimizer(optimizer: str, controller: str = "smc", budget: int = 5000, seed: int = 0, *,
                  plant: str = "analytic", scenario: Any = "nominal", batch: int = 50,
                  objective: Any = None, objective_kwargs: dict[str, Any] | None = None,
                  workers: int = 1, options: dict[str, Any] | None = None,
                  initial_gains: Any = None, progress: bool = False, out_dir: Any = None,
                  plots: bool = True, command: str | None = None) -> TuneResult:
    """Search ``controller``'s gains with ``optimizer`` for exactly ``budget`` evaluations.

    Args:
        optimizer: one of :data:`OPTIMIZERS`.
        controller, plant, scenario, objective_kwargs: the StepObjective (as in ``run_pso``);
            ``objective`` overrides them.
        budget: evaluations (gain vectors flown), >= 1.
        seed: the optimiser's seed (the objective's noise seed is its own, default 0).
        batch: vectors per objective call where the method allows it (PSO particles, random
            search batch, DE population ~ batch, SB3 n_envs; CMA-ES uses its own population).
        workers: evaluation processes. options: method-specific settings
            (:data:`OPTIMIZER_OPTIONS`; an unknown name or a bad value is a ValueError).
        initial_gains: a gain set to start from, evaluated first (PSO: particle 0; CMA-ES: the
            first point and the initial mean; DE: in the first population; random search: the
            first point; PPO/SAC: not supported); outside the search box it is clipped into
            it with a UserWarning naming the coordinates.
        progress: tqdm bar over evaluations with the best cost and an ETA.
        out_dir: save the result there (:meth:`TuneResult.save`).

    Returns:
        A :class:`TuneResult`; ``extra`` holds method-specific information (restarts, ...).
    """
    if optimizer not in _SEARCHES:
        raise ValueError(f"unknown optimizer {optimizer!r}; allowed: {', '.join(OPTIMIZERS)}")
    if options is not None and "x0" in options:
        raise ValueError("give the start point as initial_gains, not options['x0']")
    opts = check_optimizer_options(optimizer, options)
    budget = check_budget(budget)
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch = {batch!r} must be an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    obj = objective if objective is not None else make_objective(
        controller, plant, scenario, **(objective_kwargs or {}))
    controller = getattr(obj, "controller", controller)
    lo, hi = (np.asarray(b, dtype=float) for b in obj.bounds())
    if initial_gains is not None:
        if optimizer in ("ppo", "sac"):
            raise ValueError(f"optimizer {optimizer!r} does not take initial gains")
        if not isinstance(initial_gains, obj.gains_cls) or initial_gains.batch_size is not None:
            raise ValueError(f"initial_gains must be one {obj.gains_cls.__name__} set")
        opts["x0"] = clip_start(obj.space.free(initial_gains), lo, hi, obj.space.names,
                                "the initial gains")

    bar: Any = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=budget, desc=f"{optimizer} {controller}", unit="eval")

    def on_batch(c: CountingObjective) -> None:
        if bar is not None:
            bar.n = c.evaluations
            bar.set_postfix(best=f"{c.best_cost:.4f}")
            bar.refresh()

    prov = provenance(command)  # at the start: the code that ran
    t0 = time.perf_counter()
    par = ParallelObjective(obj, workers=workers)
    try:
        counter = CountingObjective(par, (lo, hi), budget=budget, callback=on_batch)
        try:
            extra = _SEARCHES[optimizer](counter, lo, hi, int(seed), int(batch), opts)
        except BudgetExhausted:
            extra = {}
    finally:
        par.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    if counter.best_x is None:
        raise RuntimeError(f"optimizer {optimizer!r} evaluated nothing")
    gains = obj.space.gains(counter.best_x)
    settings = {"optimizer": optimizer, "controller": controller, "budget": budget,
                "space": obj.space.spec(),
                "seed": int(seed), "batch": int(batch), "options": opts,
                "initial_gains": None if initial_gains is None else initial_gains.to_dict(False),
                "workers": int(workers),
                "objective": obj.spec() if hasattr(obj, "spec") else repr(obj)}
    res = TuneResult(controller=controller, optimizer=optimizer, best_cost=counter.best_cost,
                     best_x=counter.best_x, best_gains=gains, history=counter.history(),
                     evaluations=counter.evaluations, wall_time_s=wall, settings=settings,
                     provenance=prov, extra=extra)
    if out_dir is not None:
        res.save(out_dir, plots=plots, objective=_plot_objective(obj))
    return res
