"""The optimiser benchmark plumbing: one counting wrapper, exact budgets, isolation, errors."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from quadsmc_gym.control import SMCGains, default_smc_gains
from quadsmc_gym.tune.evaluation import BudgetExhausted, CountingObjective
from quadsmc_gym.tune.gym_env import GainTuningEnv, unit_from_free
from quadsmc_gym.tune.objective import StepObjective
from quadsmc_gym.tune.optimizers import OPTIMIZERS, run_optimizer

FAST = {"hold_s": 0.5, "pre_s": 0.25, "tests": ("z",)}  # 0.75 s flights


class Sphere:
    """A cheap stand-in objective with the StepObjective interface (bounds, gains_cls, space)."""

    controller = "smc"
    gains_cls = SMCGains
    space = SMCGains.space()

    def __init__(self) -> None:
        self.lo, self.hi = SMCGains.free_bounds()
        self.target = default_smc_gains().to_free()
        self.calls: list[int] = []

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lo, self.hi

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        self.calls.append(x.shape[0])
        return (((x - self.target) / (self.hi - self.lo)) ** 2).sum(axis=1)


@pytest.mark.parametrize("name", [n for n in OPTIMIZERS if n not in ("ppo", "sac")])
def test_exact_budget_and_wrapper_bookkeeping(name: str) -> None:
    if name == "cmaes":
        pytest.importorskip("cma")  # the 'opt' extra
    obj = Sphere()
    res = run_optimizer(name, budget=37, seed=2, batch=8, objective=obj)
    assert res.evaluations == 37 == sum(obj.calls) == len(res.history["cost"])
    assert res.best_cost == res.history["cost"].min()
    assert np.array_equal(res.best_x, res.history["x"][np.argmin(res.history["cost"])])
    lo, hi = obj.bounds()
    assert np.all((res.history["x"] >= lo) & (res.history["x"] <= hi))
    again = run_optimizer(name, budget=37, seed=2, batch=8, objective=Sphere())
    assert np.array_equal(again.history["x"], res.history["x"])  # deterministic per seed


def test_optimisers_beat_random_search_on_a_smooth_bowl() -> None:
    # the adapters really drive their optimisers: on a 30-D quadratic bowl CMA-ES, DE and PSO
    # must beat the median of random search at 600 evaluations (random search: ~2.5)
    pytest.importorskip("cma")
    rnd = [run_optimizer("random", budget=600, seed=s, batch=20, objective=Sphere()).best_cost
           for s in range(3)]
    for name in ("cmaes", "pso", "de"):
        best = run_optimizer(name, budget=600, seed=0, batch=20, objective=Sphere()).best_cost
        assert best < np.median(rnd), name


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_sb3_agents_on_the_real_objective(name: str) -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    np.random.seed(5)  # noqa: NPY002 (caller state that must survive)
    random.seed(5)
    torch.manual_seed(5)
    np_state, py_state = np.random.get_state(), random.getstate()  # noqa: NPY002
    th_state = torch.random.get_rng_state()
    res = run_optimizer(name, budget=12, seed=0, batch=4, objective_kwargs=FAST)
    assert res.evaluations == 12
    assert np.isfinite(res.best_cost)
    assert len(res.extra["policy_x"]) == SMCGains.free_size()
    assert np.array_equal(np.random.get_state()[1], np_state[1])  # noqa: NPY002
    assert random.getstate() == py_state
    assert torch.equal(torch.random.get_rng_state(), th_state)
    again = run_optimizer(name, budget=12, seed=0, batch=4, objective_kwargs=FAST)
    assert np.array_equal(again.history["x"], res.history["x"])


def test_counting_wrapper_truncates_at_the_budget() -> None:
    obj = Sphere()
    c = CountingObjective(obj, obj.bounds(), budget=5)
    x = np.tile(obj.target, (3, 1))
    assert c(x).shape == (3,)
    with pytest.raises(BudgetExhausted):
        c(np.tile(obj.target, (4, 1)))  # only 2 of these are evaluated
    assert c.evaluations == 5 and obj.calls == [3, 2]
    with pytest.raises(BudgetExhausted):
        c(x)
    assert obj.calls == [3, 2]
    h = c.history()
    assert np.array_equal(h["iter_evaluations"], [3, 5])
    bad = obj.target.copy()
    bad[0] = obj.hi[0] + 1.0
    with pytest.raises(ValueError, match="outside the search box"):
        CountingObjective(obj, obj.bounds())(bad)


def test_batched_vec_env_matches_the_registered_single_env() -> None:
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    import quadsmc_gym  # noqa: F401
    from quadsmc_gym.tune.sb3 import GainTuningVecEnv

    obj = StepObjective(**FAST)
    env = gym.make("quadsmc_gym/S500GainTuning-v0", objective=obj)
    lo, hi = obj.bounds()
    a = np.stack([unit_from_free(default_smc_gains().to_free(), lo, hi),
                  np.zeros(obj.dimension)]).astype(np.float32)
    single = []
    for row in a:
        env.reset(seed=0)
        single.append(env.step(row)[1])
    venv = GainTuningVecEnv(CountingObjective(obj, (lo, hi)), lo, hi, n_envs=2)
    venv.reset()
    _, rewards, dones, infos = venv.step(a)
    assert np.allclose(rewards, single, rtol=1e-6)  # float32 rewards
    assert dones.all() and "terminal_observation" in infos[0]


@pytest.mark.parametrize("kw,match", [({"optimizer": "adam"}, "unknown optimizer"),
                                      ({"budget": 0}, "budget"), ({"budget": -5}, "budget"),
                                      ({"batch": 0}, "batch"), ({"seed": -1}, "seed"),
                                      ({"controller": "lqr"}, "controller")])
def test_bad_input_is_a_clear_error_and_writes_nothing(kw: dict, match: str,
                                                       tmp_path: Path) -> None:
    args = {"optimizer": "random", "controller": "smc", "budget": 4, "batch": 2,
            "objective_kwargs": FAST, "out_dir": tmp_path / "never", **kw}
    with pytest.raises(ValueError, match=match):
        run_optimizer(**args)
    assert not (tmp_path / "never").exists()


def test_initial_gains_are_evaluated_first() -> None:
    pytest.importorskip("cma")
    g = default_smc_gains()
    for name in ("random", "pso", "cmaes", "de"):
        res = run_optimizer(name, budget=6, seed=0, batch=3, objective=Sphere(), initial_gains=g)
        d = np.abs(res.history["x"] - g.to_free()).max(axis=1)
        assert d.min() < 1e-12, name
    with pytest.raises(ValueError, match="does not take"):
        run_optimizer("ppo", budget=4, objective=Sphere(), initial_gains=g)


def test_gym_env_still_reports_scores() -> None:
    env = GainTuningEnv(objective=StepObjective(**FAST))
    env.reset(seed=0)
    _, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert term and not trunc and np.isfinite(r) and r == -info["cost"]
