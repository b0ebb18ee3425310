"""The step-test objective: common random numbers, batch independence, finite crash costs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc_gym.control import PIDGains, SMCGains, default_smc_gains, load_gains
from quadsmc_gym.tune.evaluation import ParallelObjective
from quadsmc_gym.tune.objective import CRASH_COST, SUBSCORE_CAP, StepObjective
from quadsmc_gym.tune.validation import CRASH_POS_CM, TrackingValidation

SHORT = {"hold_s": 1.0, "pre_s": 0.25}  # 1.25 s flights: a few tenths of a second per batch


def _near_default(cls: type, n: int, seed: int, spread: float = 0.3) -> np.ndarray:
    """n free vectors between the defaults and random points of the box (mostly flyable)."""
    lo, hi = cls.free_bounds()
    x = np.random.default_rng(seed).uniform(lo, hi, (n, cls.free_size()))
    return (1 - spread) * cls().to_free() + spread * x


@pytest.mark.parametrize("controller,scenario,drag", [("smc", "nominal", "paper"),
                                                      ("pid", "wind_weight", "paper"),
                                                      ("smc", "wind_weight", "airspeed")])
def test_cost_does_not_depend_on_the_batch(controller: str, scenario: str, drag: str) -> None:
    # Common random numbers: a gain set meets the same noise alone, in any slot of a batch and
    # in any chunk, so its cost is bit-identical (the optimisers compare particles fairly and
    # the best cost reproduces when the best set is re-flown alone). Alone is the hard case:
    # 4 vehicles, where row-wise sums may round differently (see objective._itae_rows).
    obj = StepObjective(controller=controller, scenario=scenario, drag=drag, **SHORT)
    x = _near_default(obj.gains_cls, 6, seed=3)
    whole = obj(x)
    alone = np.concatenate([obj(x[i:i + 1]) for i in range(6)])
    assert np.array_equal(whole, alone)
    alone = alone[[0, 5]]
    split = np.concatenate([obj(x[:2]), obj(x[2:])])
    shuffled = obj(x[::-1])[::-1]
    assert np.array_equal(whole[[0, 5]], alone)
    assert np.array_equal(whole, split)
    assert np.array_equal(whole, shuffled)
    same = obj(np.repeat(x[:1], 3, axis=0))
    assert np.all(same == same[0])


def test_parallel_workers_give_identical_costs() -> None:
    obj = StepObjective(controller="smc", tests=("x", "yaw"), **SHORT)
    x = _near_default(SMCGains, 5, seed=4)
    with ParallelObjective(obj, workers=2) as par:
        c2 = par(x)
        assert par.evaluations == 5
    assert np.array_equal(c2, obj(x))


def test_noise_seed_changes_the_cost_but_not_the_determinism() -> None:
    # the hand-tuned baseline: the default SMC is stage 1 (the trajectory gate kept none of its
    # stage-2 changes), whose near-bang-bang attitude law makes these 1.25 s step costs depend
    # on the noise seed by tens of percent (1.26 vs 0.76), which is its property, not the
    # objective's; the objective's determinism and its small noise term are what is tested
    g = load_gains("smc", "baseline")
    a = StepObjective(seed=0, **SHORT).evaluate_gains(g)["cost"]
    b = StepObjective(seed=0, **SHORT).evaluate_gains(g)["cost"]
    c = StepObjective(seed=1, **SHORT).evaluate_gains(g)["cost"]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)  # the noise matters (VIO noise, turbulence) ...
    assert abs(a[0] - c[0]) < 0.1 * a[0]  # ... but only a little for a sane set (5 % band)


def test_crashes_cost_a_finite_worst_case() -> None:
    obj = StepObjective(controller="pid", hold_s=1.0)
    lo, hi = obj.bounds()
    x = np.random.default_rng(0).uniform(lo, hi, (12, obj.dimension))
    sc = obj.score(obj.fly(PIDGains.from_free(x)))
    assert np.isfinite(sc["cost"]).all()
    assert sc["crashed"].any(), "the random PID gains are expected to crash some test"
    # a crashed test costs CRASH_COST, worse than any flown one (sub-scores capped)
    assert np.all(sc["test_cost"][sc["crashed"]] == CRASH_COST)
    assert np.all(sc["test_cost"][~sc["crashed"]] <= SUBSCORE_CAP)


def test_scores_shapes_noise_realisations_and_counting() -> None:
    obj = StepObjective(tests=("x", "z"), n_noise=2, **SHORT)
    g = SMCGains.stack([default_smc_gains(), SMCGains()])
    sc = obj.evaluate_gains(g)
    assert obj.evaluations == 0  # evaluate_gains is not a search evaluation
    assert sc["test_cost"].shape == (2, 2) and sc["cost"].shape == (2,)
    assert np.allclose(sc["cost"], sc["test_cost"].mean(axis=1))
    fl = obj.fly(g)
    assert fl["y"].shape[1] == 4  # 2 tests x 2 noise realisations
    assert obj.evaluations == 2
    # the two realisations of a test differ (independent noise) but are finite
    assert not np.array_equal(fl["y"][0, 0], fl["y"][0, 2])
    obj(g.to_free())
    assert obj.evaluations == 4


def test_a_good_set_scores_better_than_a_sluggish_one() -> None:
    # physics sanity: slowing every sliding surface (a1, a2 at the bottom of their box) must
    # make the step responses slower and the ITAE worse
    obj = StepObjective(tests=("x", "z"), **SHORT)
    slow = SMCGains(a1=(0.25, 0.25), a2=0.25)
    sc = obj.evaluate_gains(SMCGains.stack([default_smc_gains(), slow]))
    assert sc["sub_itae"][1].min() > sc["sub_itae"][0].max()


@pytest.mark.parametrize("kw", [{"controller": "lqr"}, {"plant": "gazebo"}, {"tests": ("w",)},
                                {"tests": ()}, {"hold_s": 0.0}, {"hold_s": math.nan},
                                {"n_noise": 0}, {"settle_band": 1.5}, {"seed": -1},
                                {"scenario": "hurricane"}])
def test_bad_objective_arguments(kw: dict) -> None:
    with pytest.raises(ValueError):
        StepObjective(**kw)


def test_out_of_box_vector_is_refused() -> None:
    obj = StepObjective(**SHORT)
    x = obj.gains_cls().to_free()
    x[0] = obj.bounds()[1][0] + 1.0
    with pytest.raises(ValueError, match="outside its bounds"):
        obj(x)


def test_figure8_validation_is_batch_independent_and_finite() -> None:
    # a short figure eight (one 4 s loop): 8 s of flight
    val = TrackingValidation("smc", trajectory="figure8", trajectory_kwargs={
        "loops": 1, "period_s": 4.0, "entry_s": 2.0, "align_s": 1.0})
    g = default_smc_gains()
    one = val.evaluate_gains(g)
    two = val.evaluate_gains(SMCGains.stack([SMCGains(), g]))
    assert one["pos_total_cm"][0] == two["pos_total_cm"][1]
    assert one["pwm_chatter_us"][0] == two["pwm_chatter_us"][1]  # chatter: batch-free too
    assert 5.0 < one["pwm_chatter_us"][0] < 200.0  # us; a real command, neither 0 nor a wall
    assert not one["crashed"][0]
    # the default SMC tracks the (here twice as fast) 30 cm figure eight to within 10 cm
    # (paper, real flight at 8 s per loop: 4.7 cm in x)
    assert 0.1 < one["pos_total_cm"][0] < 10.0
    assert CRASH_POS_CM > 10.0


def test_mujoco_objective_is_batch_independent_too() -> None:
    # the MuJoCo plant with the swinging payload and the fan: same common-random-number scheme
    obj = StepObjective(plant="mujoco", scenario="wind_weight", tests=("x", "z"),
                        hold_s=0.5, pre_s=0.25)
    x = _near_default(SMCGains, 3, seed=5)
    whole = obj(x)
    assert np.isfinite(whole).all()
    assert np.array_equal(whole[1:], obj(x[1:]))


def test_drag_model_decides_whether_the_wind_acts_on_the_analytic_plant() -> None:
    g = default_smc_gains()
    kw = {"tests": ("x",), "hold_s": 1.0, "pre_s": 0.25}
    # the paper's model: K1 drag on the ground velocity, the fan jet never touches the vehicle
    # (the wind scenario differs only in its air, which then acts on nothing)
    paper = [StepObjective(scenario=s, **kw).evaluate_gains(g)["cost"][0]
             for s in ("nominal", "wind")]
    assert paper[0] == paper[1]
    # drag on airspeed (as the MuJoCo plant): the 9 m/s jet pushes and the cost changes
    air = [StepObjective(scenario=s, drag="airspeed", **kw).evaluate_gains(g)["cost"][0]
           for s in ("nominal", "wind")]
    assert air[0] != air[1]
    with pytest.raises(ValueError, match="drag"):
        StepObjective(drag="stokes")


def test_mixed_objective_is_the_mean_of_its_components() -> None:
    from quadsmc_gym.tune.objective import MixedObjective
    from quadsmc_gym.tune.pso import make_objective

    kw = {"tests": ("z",), "hold_s": 0.5, "pre_s": 0.25}
    mix = make_objective("smc", "analytic", ["nominal", "weight_cm"], **kw)
    assert isinstance(mix, MixedObjective) and mix.dimension == SMCGains.free_size()
    x = _near_default(SMCGains, 2, seed=1)
    parts = [StepObjective(scenario=s, **kw)(x) for s in ("nominal", "weight_cm")]
    assert np.allclose(mix(x), 0.5 * (parts[0] + parts[1]), rtol=1e-15)
    assert mix.evaluations == 2
    with pytest.raises(ValueError):
        MixedObjective([StepObjective(**kw), StepObjective(controller="pid", **kw)])


def test_itae_rows_is_batch_independent_and_equals_the_metric() -> None:
    from quadsmc_gym.metrics import itae
    from quadsmc_gym.tune.objective import _itae_rows

    t = np.arange(1376) / 250.0
    e = np.random.default_rng(0).normal(size=(40, t.size))
    batch = _itae_rows(t, e, 0.5)
    # a row scored alone rounds exactly as inside the batch (np.trapezoid's row sums do not:
    # 38 of these 40 rows differ in the last bits between the two layouts)
    assert all(_itae_rows(t, e[i:i + 1], 0.5)[0] == batch[i] for i in range(40))
    assert np.allclose(batch, itae(t, e, t0=0.5), rtol=1e-12, atol=0.0)


def test_chatter_term_prices_a_bang_bang_yaw_law() -> None:
    # eps_yaw = 0.01 rad/s makes sat(s/eps) a sign function: the yaw command switches every tick
    # and the PWM chatters far above the 60 us limit; eps_yaw = 1 rad/s (the default) does not.
    # The chatter term is exactly chatter / limit - 1 per test above the limit, 0 below.
    obj = StepObjective(tests=("yaw",), **SHORT)
    smooth = default_smc_gains().replace(eps=np.r_[default_smc_gains().eps[:5], 1.0])
    bang = smooth.replace(eps=np.r_[smooth.eps[:5], 0.01])
    s, b = (obj.evaluate_gains(g) for g in (smooth, bang))
    assert s["chatter_us"][0, 0] < obj.chatter_limit_us < b["chatter_us"][0, 0]
    assert s["sub_chatter"][0, 0] == 0.0
    np.testing.assert_allclose(b["sub_chatter"][0, 0],
                               b["chatter_us"][0, 0] / obj.chatter_limit_us - 1.0, rtol=1e-12)
    free = StepObjective(tests=("yaw",), chatter_limit_us=None, **SHORT).evaluate_gains(bang)
    np.testing.assert_allclose(b["cost"] - free["cost"], b["sub_chatter"][:, 0], rtol=1e-9)
    with pytest.raises(ValueError, match="chatter_limit_us"):
        StepObjective(chatter_limit_us=-1.0)


def test_fixed_gains_shrink_the_search_and_hold_in_every_flown_set() -> None:
    obj = StepObjective(fixed_gains={"k_f": 5.0, "k_t": 5.0}, tests=("z",), **SHORT)
    assert obj.dimension == SMCGains.free_size() - 6
    assert obj.spec()["space"]["fixed"] == {"k_f": [5.0, 5.0, 5.0], "k_t": [5.0, 5.0, 5.0]}
    lo, hi = obj.bounds()
    x = np.random.default_rng(1).uniform(lo, hi, (3, obj.dimension))
    cost = obj(x)
    g = obj.space.gains(x)
    assert np.array_equal(g.k_f, np.full((3, 3), 5.0))
    full = StepObjective(tests=("z",), **SHORT)
    assert np.array_equal(cost, full.evaluate_gains(g)["cost"])  # the same flights
