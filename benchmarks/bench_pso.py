"""Throughput of the paper-sized PSO (50 particles x 100 iterations, four step tests).

Reports, as JSON on stdout (and in ``--out`` if given), for each case the wall time of the PSO
run, the evaluations per second (one evaluation = one gain set flying the four 5.5 s step tests)
and the wall time extrapolated to the paper's 100 iterations:

* ``analytic``: the analytic plant, nominal scenario, SMC (and PID), ``--iters`` iterations
  (default the full 100: measured, not estimated), with 1 and 2 evaluation workers;
* ``mujoco_wind_weight``: the MuJoCo plant with the payload and the fan wind, SMC, only
  ``--mujoco-iters`` iterations (default 3), extrapolated linearly to 100 iterations
  (``"estimated": true``; per-iteration cost is flat: every iteration flies the same 200
  vehicles for the same time).

Run: ``python benchmarks/bench_pso.py [--quick] [--out FILE]``. ``--quick`` (CI smoke): 10
particles, 2 iterations, 1 s hold, one worker setting. The machine's load average is recorded:
timings on a shared machine are noisy, compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, package_info  # benchmarks/_common.py

from quadsmc_gym.tune.pso import run_pso


def _case(controller: str, plant: str, scenario: str, particles: int, iters: int,
          paper_iters: int, workers: int, hold_s: float) -> dict[str, Any]:
    t0 = time.perf_counter()
    res = run_pso(controller, n_particles=particles, iters=iters, plant=plant,
                  scenario=scenario, seed=0, workers=workers,
                  objective_kwargs={"hold_s": hold_s})
    wall = time.perf_counter() - t0
    per_iter = wall / iters
    return {"controller": controller, "plant": plant, "scenario": scenario,
            "particles": particles, "iters": iters, "workers": workers, "hold_s": hold_s,
            "wall_s": round(wall, 2), "evaluations": res.evaluations,
            "evaluations_per_s": round(res.evaluations / wall, 2),
            "s_per_iteration": round(per_iter, 3),
            "paper_size_wall_s": round(per_iter * paper_iters, 1),
            "estimated": iters < paper_iters, "best_cost": res.best_cost,
            "load_avg_before": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke: tiny swarm, 2 iterations")
    ap.add_argument("--iters", type=int, default=100, help="analytic iterations (measured)")
    ap.add_argument("--mujoco-iters", type=int, default=3,
                    help="MuJoCo iterations (extrapolated to 100)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--controllers", nargs="+", default=["smc", "pid"])
    ap.add_argument("--no-mujoco", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    particles, paper_iters, hold = 50, 100, 5.0
    iters, mj_iters, workers = args.iters, args.mujoco_iters, args.workers
    if args.quick:
        particles, iters, mj_iters, hold, workers = 10, 2, 1, 1.0, [1]
    rows = []
    for w in workers:
        for c in args.controllers:
            rows.append(_case(c, "analytic", "nominal", particles, iters, paper_iters, w, hold))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    if not args.no_mujoco:
        for w in workers:
            rows.append(_case("smc", "mujoco", "wind_weight", particles, mj_iters, paper_iters,
                              w, hold))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    doc = {"benchmark": "bench_pso", "quick": args.quick, "paper_size": {
        "particles": 50, "iterations": 100, "step_tests": 4, "flight_s": 5.5},
        "target": "analytic, SMC: paper-sized wall <= 45 s",
        "machine": machine(), "package": package_info(), "results": rows}
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
