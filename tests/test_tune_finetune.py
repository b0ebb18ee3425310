"""Stage 2 of the hybrid tuning (tune.finetune): axis blocks, monotone costs, resumable runs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from quadsmc_gym.control import PIDGains, SMCGains, load_gains
from quadsmc_gym.tune.finetune import (
    AXIS_BLOCKS,
    GuardedObjective,
    fine_tune,
    finetune_objective,
)
from quadsmc_gym.tune.objective import CRASH_COST, StepObjective

FAST = {"plant": "analytic", "scenarios": ("nominal", "wind"), "hold_s": 1.0,
        "guard_world": None}


@pytest.mark.parametrize("controller,cls", [("smc", SMCGains), ("pid", PIDGains)])
def test_axis_blocks_cover_every_gain_once_but_the_observer(controller: str, cls: type) -> None:
    names = [n for _, block in AXIS_BLOCKS[controller] for n in cls.space(search=block).names]
    assert len(names) == len(set(names))
    expected = [n for n in cls.free_names() if not n.startswith(("k_f", "k_t"))]
    assert sorted(names) == sorted(expected)
    # the paper's order: the inner attitude loop first, then the outer loops
    assert next(a for a, _ in AXIS_BLOCKS[controller]) == "attitude"


def _start() -> SMCGains:
    return load_gains("smc", "pso_paper").replace(k_f=np.full(3, 5.0), k_t=np.full(3, 5.0))


@pytest.mark.slow  # a fine-tuning run: flights per axis block
def test_each_axis_only_lowers_the_cost_and_moves_only_its_gains(tmp_path) -> None:
    start = _start()
    obj = finetune_objective("smc", fixed_gains={"k_f": 5.0, "k_t": 5.0}, **FAST)
    res = fine_tune(start, objective=obj, particles=4, iters=2, out_dir=tmp_path)
    costs = [res.start_cost] + [b["cost_after"] for b in res.blocks]
    assert all(b <= a for a, b in itertools.pairwise(costs))
    assert res.best_cost == costs[-1] < res.start_cost
    assert [b["cost_before"] for b in res.blocks] == costs[:-1]
    # re-flown alone, the best set gives the reported cost (common random numbers)
    assert obj.evaluate_gains(res.best_gains)["cost"][0] == res.best_cost
    assert np.array_equal(res.best_gains.k_f, np.full(3, 5.0))
    moved = {n for n, a, b in zip(SMCGains.free_names(), start.to_free(),
                                  res.best_gains.to_free(), strict=True) if abs(a - b) > 1e-12}
    searched = {n for b in res.blocks if b["cost_after"] < b["cost_before"] for n in b["names"]}
    assert moved and moved <= searched
    assert (tmp_path / "best_gains.json").exists() and (tmp_path / "finetune.json").exists()


def test_a_rerun_loads_the_finished_blocks_and_refuses_other_settings(tmp_path) -> None:
    obj = finetune_objective("smc", fixed_gains={"k_f": 5.0, "k_t": 5.0}, **FAST)
    blocks = AXIS_BLOCKS["smc"][:2]
    first = fine_tune(_start(), objective=obj, particles=3, iters=1, blocks=blocks,
                      out_dir=tmp_path)
    again = fine_tune(_start(), objective=obj, particles=3, iters=1, blocks=blocks,
                      out_dir=tmp_path)
    assert all(b["loaded"] for b in again.blocks)
    assert np.array_equal(again.best_gains.to_free(), first.best_gains.to_free())
    other = _start().replace(a4=np.asarray(2.0))
    with pytest.raises(ValueError, match=r"0_attitude: a block saved with other settings"):
        fine_tune(other, objective=obj, particles=3, iters=1, blocks=blocks, out_dir=tmp_path)


def test_bad_inputs_are_refused() -> None:
    obj = finetune_objective("pid", **FAST)
    with pytest.raises(ValueError, match="the objective flies 'pid'"):
        fine_tune(_start(), objective=obj)
    with pytest.raises(ValueError, match="start must be one SMCGains or PIDGains set"):
        fine_tune(SMCGains.stack([_start(), _start()]), objective=obj)
    with pytest.raises(ValueError, match="particles"):
        fine_tune(load_gains("pid", "baseline"), objective=obj, particles=0)
    with pytest.raises(ValueError, match="at least one scenario"):
        finetune_objective("smc", scenarios=())


def test_the_guard_adds_the_crash_cost_of_each_crashed_guard_test_and_nothing_else() -> None:
    main = StepObjective(tests=("z",), hold_s=1.0)
    guard = [StepObjective(tests=("x", "z"), hold_s=1.0, world="lab", scenario=s)
             for s in ("nominal", "wind")]
    obj = GuardedObjective(main, guard)
    lo, hi = obj.bounds()
    x = np.random.default_rng(4).uniform(lo, hi, (8, obj.dimension))  # random sets: some crash
    out = obj.evaluate_gains(obj.space.gains(x))
    assert 0 < np.count_nonzero(out["guard_crashed"]) < 8
    np.testing.assert_array_equal(out["cost"] - out["objective_cost"],
                                  CRASH_COST * out["guard_crashed"] / 4)
    flies = out["guard_crashed"] == 0
    assert np.array_equal(out["cost"][flies], main(x)[flies])
    assert np.array_equal(obj(x), out["cost"])


# ------------------------------------------------------------------ the trajectory gate
def _figures(gate, pos, failed=None):
    pos = np.asarray(pos, dtype=float)
    shape = (len(gate.cells), len(gate.seeds))
    pos = np.broadcast_to(pos[:, None] if pos.ndim == 1 else pos, shape).copy()
    fail = np.zeros(shape, dtype=bool) if failed is None else np.asarray(failed, dtype=bool)
    return {"pos_cm": pos, "yaw_deg": np.ones(shape), "failed": fail}


def test_the_gate_keeps_a_change_only_where_no_table_cell_gets_worse():
    from quadsmc_gym.tune.finetune import GATE_STRESS, TrajectoryGate

    gate = TrajectoryGate("smc", tolerance=0.05)
    n = len(gate.cells)
    table = [not stress for _, _, stress in gate.cells]
    assert sum(table) == 11 and n == 11 + len(GATE_STRESS)  # Tables 2-4 and the stress points
    before = _figures(gate, np.full(n, 2.0))
    ok, why = gate.verdict(before, _figures(gate, np.full(n, 1.8)))
    assert ok, why
    # one table cell 10 % worse: refused even though the others improve
    worse = np.full(n, 1.5)
    worse[table.index(True) + 3] = 2.2
    ok, why = gate.verdict(before, _figures(gate, worse))
    assert not ok and "1.100x" in why
    # within the tolerance per cell, but worse on the geometric mean: refused
    ok, why = gate.verdict(before, _figures(gate, np.full(n, 2.06)))
    assert not ok and "geometric mean" in why
    # a stress point that the current set flies and the candidate crashes: refused, named
    fail = np.zeros((n, 2), dtype=bool)
    fail[n - 1, 1] = True
    ok, why = gate.verdict(before, _figures(gate, np.full(n, 1.0), fail))
    assert not ok and gate.cells[n - 1][1] in why
    # ... unless the current set failed there too
    ok, _ = gate.verdict(_figures(gate, np.full(n, 2.0), fail), _figures(gate, np.full(n, 1.0),
                                                                         fail))
    assert ok


@pytest.mark.parametrize("kw, match", [({"seeds": (0,)}, "two"), ({"seeds": (3, 3)}, "two"),
                                       ({"tolerance": -0.1}, "tolerance"),
                                       ({"tolerance": 1.0}, "tolerance")])
def test_a_gate_needs_two_noise_seeds_and_a_sane_tolerance(kw, match):
    from quadsmc_gym.tune.finetune import TrajectoryGate

    with pytest.raises(ValueError, match=match):
        TrajectoryGate("smc", **kw)


def test_fine_tune_refuses_the_step_cost_winner_that_the_gate_rejects(tmp_path):
    # a gate that refuses every change: the result is the start set, each block says why
    from quadsmc_gym.tune.finetune import TrajectoryGate

    class Never(TrajectoryGate):
        def figures(self, gains):
            return {"pos_cm": np.ones((1, 2)), "yaw_deg": np.ones((1, 2)),
                    "failed": np.zeros((1, 2), dtype=bool)}

        def verdict(self, before, after):
            return False, "refused by the test's gate"

    start = _start()
    obj = finetune_objective("smc", fixed_gains={"k_f": 5.0, "k_t": 5.0}, **FAST)
    res = fine_tune(start, objective=obj, particles=4, iters=2, rounds=1,
                    blocks=AXIS_BLOCKS["smc"][:2], gate=Never("smc"))
    np.testing.assert_array_equal(res.best_gains.to_free(), start.to_free())
    assert all(not b["kept"] for b in res.blocks)
    assert any(b["candidate_cost"] < b["cost_before"] for b in res.blocks)  # it did find better
    assert all(b["why"] in ("refused by the test's gate", "the step-test cost did not improve")
               for b in res.blocks)
    with pytest.raises(ValueError, match="gate flies"):
        fine_tune(start, objective=obj, gate=Never("pid"))
