"""Stage 2 of the paper's hybrid tuning: axis-by-axis fine-tuning in MuJoCo, in the lab world.

The paper tunes in two stages (section 3): "First, a PSO simulation-based tuning was performed as
a coarse controller tuning approach ... Then, a manual finetuning was performed through a series
of experiments on the real UAV", and of that second stage: "The inner attitude loop is tuned
first, then the outer loop". Here the real UAV is the MuJoCo scene in the lab world
(:mod:`quadsmc_gym.world.lab`: the real thrust curve, the estimate's bias and latency, the
chamber's air) and the hand is a small PSO per axis:

1. stage 1 (:func:`quadsmc_gym.tune.pso.run_pso`) gives a gain set on the analytic model;
2. :func:`fine_tune` walks the axes of :data:`AXIS_BLOCKS` in the paper's order (attitude, yaw,
   altitude, horizontal); for each it searches only that axis's gains
   (:class:`~quadsmc_gym.control.gains.GainSpace` with ``search=``, every other gain held at the
   current set) with a PSO whose particle 0 is the current set, on the step tests of every
   scenario of :data:`FINETUNE_SCENARIOS` (the mean cost, :class:`~quadsmc_gym.tune.objective.
   MixedObjective`) under the chatter limit; the axis's best set becomes the current one.

**The guard.** A set fine-tuned on one vehicle should still fly the model it was designed on:
the first stage-2 SMC, tuned on the lab world alone, took the lab cost from 6.1 to 0.22 but
crashed the Z step with the offset payload in the ideal world (its attitude slope fell from 26
to 1.2 /s). So the
stage-2 cost adds, by default, ``CRASH_COST`` for each step test that crashes in the *ideal*
world's MuJoCo scene over the same scenarios (:class:`GuardedObjective`, averaged like the
main cost): it vetoes a set that crashes there, and is 0 for every set that flies.

**Rounds.** The axes are walked ``rounds`` times (default 2). The stage-1 SMC crashes the lab's
step tests (its attitude law is near bang-bang: eps_roll = 0.003 rad/s; the paper saw the same
on its vehicle: "SMC suffered from chattering issues and caused oscillations in the attitude"),
so in the first round the early axes are tuned while the later ones still crash, and a cost
dominated by crashes does not see chatter: one round left the yaw law at eps_yaw = 0.07 rad/s
and 80-150 us of chatter. The second round re-tunes every axis around sets that fly.

**The trajectory gate.** The step tests are the training set; the paper validated on "a
complex trajectory" (section 3.3). A block's result is kept only if :class:`TrajectoryGate`
passes it: the paper's Tables 2-4 cells (:data:`~quadsmc_gym.trajectories.PAPER_TABLES`, short
flights of each trajectory) on at least two noise seeds, in the lab world's MuJoCo scene, plus
stress points at the edges of the report's sensitivity sweeps (400 g payloads centred and
offset, the fan at 13 m/s), must not crash or lose the heading where the current set did not,
no cell's eq.-16 position may get worse by more than ``tolerance``, and their geometric mean
must not get worse. Without the gate, stage 2 made the SMC worse than stage 1 in every table
cell (figure eight 1.62 -> 2.08 cm, hover in the wind 0.90 -> 1.90 cm, 10 seeds) and crashed it
hovering with 300-400 g under the offset leg, which stage 1 flew.

Particle 0 is the current set, so no axis ever makes the cost worse. The SMC's observer gains
stay at the paper's k_f = k_t = 5 /s ("k_f = 5 is selected in the experiments", after A35; "we
chose k_t = 5", after A38); they belong to no block. Every block's result is saved under
``out_dir/<index>_<axis>/`` as it finishes; a re-run with the same settings loads the finished
blocks instead of flying them again (a long job is resumable), and a block saved with other
settings is refused (ValueError naming the directory).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym._io import atomic_write
from quadsmc_gym.control import PIDGains, SMCGains
from quadsmc_gym.control.gains import GainSpace
from quadsmc_gym.tune.objective import (
    CHATTER_LIMIT_US,
    CRASH_COST,
    CompositeObjective,
    MixedObjective,
    StepObjective,
)
from quadsmc_gym.validation import positive_int

__all__ = ["AXIS_BLOCKS", "FINETUNE_SCENARIOS", "GATE_STRESS", "GATE_TRAJECTORIES",
           "HEADING_LOST_DEG", "FineTuneResult", "GuardedObjective", "SubspaceObjective",
           "TrajectoryGate", "fine_tune", "finetune_objective"]

FINETUNE_SCENARIOS = ("nominal", "weight_cm", "weight_offset", "wind", "wind_weight")
"""The paper's five scenarios (Table 2's columns): the fine-tuning's step tests fly in each."""

AXIS_BLOCKS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    "smc": (
        ("attitude", ("a3", "k5", "eps[3]", "eps[4]")),
        ("yaw", ("a4", "k7", "eps[5]")),
        ("altitude", ("a2", "k3", "b3", "b4", "eps[2]")),
        ("horizontal", ("a1", "k1", "b1", "b2", "c", "eps[0]", "eps[1]")),
    ),
    "pid": (
        ("attitude", ("att_p[0]", "att_p[1]", "rate_p[0]", "rate_p[1]", "rate_i[0]",
                      "rate_i[1]", "rate_d[0]", "rate_d[1]")),
        ("yaw", ("att_p[2]", "rate_p[2]", "rate_i[2]", "rate_d[2]")),
        ("altitude", ("z_p", "z_vel_p", "z_vel_i", "z_vel_d")),
        ("horizontal", ("xy_p", "xy_vel_p", "xy_vel_i", "xy_vel_d")),
    ),
}
"""Per controller, the axes in the paper's fine-tuning order (inner attitude loop first, then
the outer loops) with the free coordinates each one adjusts. The SMC's dependent gains (k2, k4,
k6, k8) follow their slopes (A5, A12, A19, A26), as the paper adjusted k6 with a3 "to maintain
the stability condition"; its observer gains belong to no block."""


GATE_TRAJECTORIES: dict[str, dict[str, Any]] = {
    "hover": {"hold_s": 10.0}, "rectangle": {"laps": 1}, "figure8": {"loops": 2},
}
"""The gate's short flights of the paper's trajectories (airborne at the hover point, no
take-off or landing): builder arguments per trajectory."""
GATE_STRESS: tuple[tuple[str, str, dict[str, float]], ...] = (
    ("hover", "weight_offset", {"payload_mass": 0.4}),
    ("hover", "weight_cm", {"payload_mass": 0.4}),
    ("hover", "wind", {"fan_speed": 13.0}),
)
"""Stress points the gate requires a set to fly (no crash, heading kept) where the current set
does: the largest payloads and fan speed of the report's sensitivity sweeps
(``custom_scenario`` arguments)."""
HEADING_LOST_DEG = 20.0
"""RMS yaw error, deg, above which a gate flight counts as having lost its heading (the paper's
worst yaw RMS is 7.5 deg, the PID on the offset-payload figure eight)."""


@dataclass
class TrajectoryGate:
    """Stage 2's acceptance test on the paper's trajectories (module docstring).

    Args:
        controller: ``"smc"`` or ``"pid"``.
        seeds: noise seeds, at least two.
        world, plant: where the gate flies (default the lab world's MuJoCo scene).
        tolerance: the largest relative worsening of one cell's eq.-16 position (seed mean)
            that a kept change may cause, in [0, 1).
        controller_kwargs: extra controller arguments.
    """

    controller: str
    seeds: tuple[int, ...] = (0, 1)
    world: Any = "lab"
    plant: str = "mujoco"
    tolerance: float = 0.05
    controller_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from quadsmc_gym.trajectories import PAPER_TABLES
        from quadsmc_gym.tune.validation import TrackingValidation
        from quadsmc_gym.validation import finite_float
        from quadsmc_gym.world.scenarios import custom_scenario

        self.seeds = tuple(int(x) for x in self.seeds)
        if len(set(self.seeds)) < 2:
            raise ValueError(f"TrajectoryGate.seeds = {self.seeds!r}; allowed: at least two "
                             "distinct noise seeds")
        self.tolerance = finite_float("TrajectoryGate.tolerance", self.tolerance, 0.0, 1.0,
                                      high_open=True)
        cells: list[tuple[str, str, Any, bool]] = []
        for traj, scenarios in PAPER_TABLES.values():
            cells += [(traj, sc, sc, False) for sc in scenarios]
        for traj, sc, kw in GATE_STRESS:
            label = sc + "+" + "+".join(f"{k}={v:g}" for k, v in kw.items())
            cells.append((traj, label, custom_scenario(sc, **kw), True))
        self.cells = [(traj, label, stress) for traj, label, _, stress in cells]
        """(trajectory, scenario label, stress point) per cell, in order."""
        self._flights = [[TrackingValidation(
            controller=self.controller, plant=self.plant, scenario=scen, trajectory=traj,
            trajectory_kwargs=GATE_TRAJECTORIES[traj], seed=seed, world=self.world,
            controller_kwargs=dict(self.controller_kwargs)) for seed in self.seeds]
            for traj, _, scen, _ in cells]

    def figures(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """One set's gate figures, each (cells, seeds): ``pos_cm`` (eq. 16, crashed:
        :data:`~quadsmc_gym.tune.validation.CRASH_POS_CM`), ``yaw_deg`` (RMS) and ``failed``
        (crashed or heading lost)."""
        pos = np.empty((len(self.cells), len(self.seeds)))
        yaw = np.empty_like(pos)
        crashed = np.zeros(pos.shape, dtype=bool)
        for c, row in enumerate(self._flights):
            for k, v in enumerate(row):
                f = v.evaluate_gains(gains)
                pos[c, k], yaw[c, k] = f["pos_total_cm"][0], f["yaw_deg"][0]
                crashed[c, k] = bool(f["crashed"][0])
        failed = crashed | ~(np.nan_to_num(yaw, nan=np.inf) <= HEADING_LOST_DEG)
        return {"pos_cm": pos, "yaw_deg": yaw, "failed": failed}

    def verdict(self, before: dict[str, np.ndarray], after: dict[str, np.ndarray]
                ) -> tuple[bool, str]:
        """Whether ``after`` (a candidate's :meth:`figures`) may replace ``before``, and why."""
        new_fail = after["failed"] & ~before["failed"]
        if new_fail.any():
            bad = sorted({"/".join(self.cells[c][:2]) for c in np.argwhere(new_fail)[:, 0]})
            return False, "crashes or loses its heading in " + ", ".join(bad)
        table = np.array([not stress for _, _, stress in self.cells])
        ratio = after["pos_cm"][table].mean(axis=1) / before["pos_cm"][table].mean(axis=1)
        worst = int(np.argmax(ratio))
        if ratio[worst] > 1.0 + self.tolerance:
            traj, label, _ = [c for c in self.cells if not c[2]][worst]
            return False, f"{traj}/{label} eq.-16 position {ratio[worst]:.3f}x"
        gmean = float(np.exp(np.mean(np.log(ratio))))
        if gmean > 1.0:
            return False, f"table cells' geometric mean {gmean:.3f}x"
        return True, f"table cells' geometric mean {gmean:.3f}x, worst {ratio[worst]:.3f}x"

    def spec(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"kind": "trajectory_gate", "seeds": list(self.seeds),
                "world": self.world if isinstance(self.world, str) else repr(self.world),
                "plant": self.plant, "tolerance": self.tolerance,
                "cells": [list(c) for c in self.cells], "trajectories": GATE_TRAJECTORIES,
                "heading_lost_deg": HEADING_LOST_DEG}


class SubspaceObjective(CompositeObjective):
    """An objective searched over a :class:`GainSpace` of its own (e.g. one axis's gains).

    ``SubspaceObjective(obj, space)(x)`` flies ``space.gains(x)`` through ``obj`` and returns its
    costs (P,); the rest of the optimisers' interface (``bounds``, ``dimension``, ``space``,
    ``gains_cls``, ``controller``, ``vehicle``, ``spec``, ``evaluations``, ``evaluate_gains``)
    follows the space and the wrapped objective.
    """

    def __init__(self, objective: StepObjective | MixedObjective | GuardedObjective,
                 space: GainSpace) -> None:
        if space.gains_cls is not objective.gains_cls:
            raise ValueError(f"the space is over {space.gains_cls.__name__}, the objective "
                             f"flies {objective.gains_cls.__name__}")
        self.objective = objective
        self.adopt(objective, space)

    def spec(self) -> dict[str, Any]:
        """JSON-ready description: the wrapped objective's and the space's."""
        return {"kind": "subspace", "space": self.space.spec(),
                "objective": self.objective.spec()}

    def evaluate_gains(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """The wrapped objective's scores of a gain set or batch (not counted)."""
        return self.objective.evaluate_gains(gains)


class GuardedObjective(CompositeObjective):
    """``objective``'s cost plus a crash veto: ``CRASH_COST`` times the fraction of the guard's
    step tests that crash (module docstring). Same interface as ``objective``.

    Args:
        objective: the cost being minimised (a StepObjective or MixedObjective).
        guard: step objectives (same controller and fixed gains) whose crashes are vetoed.
    """

    def __init__(self, objective: StepObjective | MixedObjective,
                 guard: Sequence[StepObjective]) -> None:
        self.guard = list(guard)
        if not self.guard or any(g.controller != objective.controller for g in self.guard):
            raise ValueError("the guard needs step objectives of the objective's controller")
        self.objective = objective
        self.adopt(objective, objective.space)

    def spec(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"kind": "guarded", "objective": self.objective.spec(),
                "guard": [g.spec() for g in self.guard]}

    def evaluate_gains(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """``cost`` (P,) with the veto, ``objective_cost`` (P,) without it and
        ``guard_crashed`` (P,) the number of crashed guard tests."""
        main = self.objective.evaluate_gains(gains)["cost"]
        crashed = np.zeros_like(main)
        tests = 0
        for g in self.guard:
            c = g.evaluate_gains(gains)["crashed"]
            crashed = crashed + c.sum(axis=1)
            tests += c.shape[1]
        return {"cost": main + CRASH_COST * crashed / tests, "objective_cost": main,
                "guard_crashed": crashed}


def finetune_objective(controller: str, *, scenarios: Sequence[str] = FINETUNE_SCENARIOS,
                       world: str = "lab", plant: str = "mujoco", seed: int = 0,
                       n_noise: int = 1, hold_s: float = 5.0,
                       chatter_limit_us: float | None = CHATTER_LIMIT_US,
                       fixed_gains: dict[str, Any] | None = None,
                       guard_world: str | None = "ideal", gain_limits: Any = None,
                       ) -> StepObjective | MixedObjective | GuardedObjective:
    """The stage-2 objective: the four step tests in every scenario (mean cost), in the lab
    world's MuJoCo scene by default, the fan acting on the airspeed; with ``guard_world``
    (default ``"ideal"``; None or the same world: no guard) the same tests there veto crashes
    (:class:`GuardedObjective`); ``gain_limits`` narrows the search box as in
    :class:`~quadsmc_gym.tune.objective.StepObjective`."""
    scen = list(scenarios)
    if not scen:
        raise ValueError("scenarios must name at least one scenario")

    def tests(w: str) -> list[StepObjective]:
        return [StepObjective(controller=controller, plant=plant, scenario=s, world=w,
                              seed=seed, n_noise=n_noise, hold_s=hold_s, drag="airspeed",
                              chatter_limit_us=chatter_limit_us,
                              fixed_gains=dict(fixed_gains or {}), gain_limits=gain_limits)
                for s in scen]

    comps = tests(world)
    main = comps[0] if len(comps) == 1 else MixedObjective(comps)
    if guard_world is None or guard_world == world:
        return main
    return GuardedObjective(main, tests(guard_world))


@dataclass
class FineTuneResult:
    """The outcome of :func:`fine_tune`.

    Attributes:
        controller: ``"smc"`` or ``"pid"``.
        start_gains, best_gains: the stage-1 set and the fine-tuned one.
        start_cost, best_cost: their stage-2 costs.
        blocks: one record per axis and round, in order: ``round`` (1, 2, ...), ``axis``,
            ``names`` (its coordinates), ``cost_before``, ``cost_after``, ``candidate_cost``
            (the block's best), ``kept`` and ``why`` (the gate's verdict), ``evaluations``,
            ``wall_s``, ``loaded`` (True: read from a finished block directory).
        settings: the run's settings (objective spec, particles, iterations, seed).
    """

    controller: str
    start_gains: SMCGains | PIDGains
    best_gains: SMCGains | PIDGains
    start_cost: float
    best_cost: float
    blocks: list[dict[str, Any]] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no gain arrays)."""
        return {"controller": self.controller, "start_cost": self.start_cost,
                "best_cost": self.best_cost, "blocks": self.blocks, "settings": self.settings}

    def save(self, out_dir: str | Path) -> Path:
        """Write ``finetune.json`` and ``best_gains.json`` under ``out_dir`` (atomically)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.best_gains.save(out / "best_gains.json")
        self.start_gains.save(out / "start_gains.json")
        path = out / "finetune.json"
        with atomic_write(path) as fh:
            json.dump(self.summary(), fh, indent=2)
            fh.write("\n")
        return path


def fine_tune(start: SMCGains | PIDGains, *,
              objective: StepObjective | MixedObjective | GuardedObjective | None = None,
              particles: int = 12, iters: int = 10, rounds: int = 2, seed: int = 0,
              workers: int = 1,
              blocks: Sequence[tuple[str, Sequence[str]]] | None = None,
              out_dir: str | Path | None = None, progress: bool = False,
              on_block: Callable[[dict[str, Any]], None] | None = None,
              gate: TrajectoryGate | None = None) -> FineTuneResult:
    """Stage 2: fine-tune ``start`` axis by axis (module docstring).

    Args:
        start: the stage-1 gain set (one set).
        objective: the stage-2 objective (default :func:`finetune_objective` of the set's
            controller, with the set's observer gains held if it is an SMC).
        particles, iters: each axis's PSO size (particle 0: the current set).
        rounds: how many times the axes are walked (module docstring).
        seed: PSO seed (the i-th block flown uses seed + i).
        workers: evaluation processes.
        blocks: ``(axis, coordinates)`` pairs (default :data:`AXIS_BLOCKS` of the controller).
        out_dir: where each block's result is saved (and loaded from on a re-run).
        progress: a progress bar per block.
        on_block: called with each block's record when it is done.
        gate: a :class:`TrajectoryGate` of the set's controller: a block's result is kept only
            if it passes (its record says why); None: kept on the step-test cost alone.

    Returns:
        A :class:`FineTuneResult` (also saved under ``out_dir`` when given).
    """
    from quadsmc_gym.tune.pso import run_pso
    from quadsmc_gym.tune.result import TuneResult

    if not isinstance(start, (SMCGains, PIDGains)) or start.batch_size is not None:
        raise ValueError(f"start must be one SMCGains or PIDGains set, got {start!r:.60}")
    controller = start.KIND
    particles = positive_int("particles", particles)
    iters = positive_int("iters", iters)
    rounds = positive_int("rounds", rounds)
    if objective is None:
        held = {"k_f": start.k_f, "k_t": start.k_t} if controller == "smc" else {}
        objective = finetune_objective(controller, fixed_gains=held)
    if objective.controller != controller:
        raise ValueError(f"the objective flies {objective.controller!r}, start is a "
                         f"{controller!r} set")
    axes = list(blocks if blocks is not None else AXIS_BLOCKS[controller])
    plan = [(r, a, n) for r in range(rounds) for a, n in axes]
    if gate is not None and gate.controller != controller:
        raise ValueError(f"the gate flies {gate.controller!r}, start is a {controller!r} set")
    settings = {"particles": particles, "iters": iters, "rounds": rounds, "seed": int(seed),
                "blocks": [[a, list(n)] for a, n in axes], "objective": objective.spec(),
                "gate": None if gate is None else gate.spec()}
    current = start
    start_cost = float(objective.evaluate_gains(start)["cost"][0])
    cost = start_cost
    current_figures = None if gate is None else gate.figures(start)
    records: list[dict[str, Any]] = []
    for i, (rnd, axis, names) in enumerate(plan):
        space = GainSpace(type(start), objective.space.fixed, base=current, search=names,
                          limits=objective.space.limits)
        sub = SubspaceObjective(objective, space)
        block_dir = None if out_dir is None else Path(out_dir) / f"{i}_{axis}"
        t0 = time.perf_counter()
        res, loaded = None, False
        if block_dir is not None and (block_dir / "result.json").exists():
            res = TuneResult.load(block_dir)
            if res.settings.get("objective") != json.loads(json.dumps(sub.spec())):
                raise ValueError(f"{block_dir}: a block saved with other settings (objective, "
                                 f"start gains or earlier blocks differ); remove it to re-run")
            loaded = True
        if res is None:
            res = run_pso(controller, n_particles=particles, iters=iters, seed=int(seed) + i,
                          objective=sub, workers=workers, init=current, progress=progress,
                          out_dir=block_dir, plots=False)
        before = cost
        kept, why = False, "the step-test cost did not improve"
        if res.best_cost <= cost:
            kept, why = True, "step-test cost"
            if gate is not None:
                figures = gate.figures(res.best_gains)
                kept, why = gate.verdict(current_figures, figures)
                if kept:
                    current_figures = figures
            if kept:
                current, cost = res.best_gains, float(res.best_cost)
        rec = {"round": rnd + 1, "axis": axis, "names": list(space.names), "cost_before": before,
               "cost_after": cost, "candidate_cost": float(res.best_cost), "kept": kept,
               "why": why, "evaluations": int(res.evaluations),
               "wall_s": time.perf_counter() - t0, "loaded": loaded}
        records.append(rec)
        if on_block is not None:
            on_block(rec)
    result = FineTuneResult(controller=controller, start_gains=start, best_gains=current,
                            start_cost=start_cost, best_cost=cost, blocks=records,
                            settings=settings)
    if out_dir is not None:
        result.save(out_dir)
    return result
