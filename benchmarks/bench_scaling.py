"""How the cost scales: closed-loop vehicle-ticks/s against N, PSO evaluation time against the
swarm size, and a Dask LocalCluster sweep on 1 and 2 workers.

Three sections, as JSON on stdout (and ``--out``), plus a figure (``--plot``, default
``runs/bench_scaling.png``):

* ``closed_loop``: :func:`~quadsmc_gym.tune.batchflight.fly_batch` of the default SMC (observer,
  improved mixer) on N vehicles, nominal scenario (sensor noise, chamber turbulence), a 1 s hover
  step test: everything a tuning evaluation does per tick (reference sampling, sensors,
  controller, plant, crash checks, recording). Vehicle-ticks/s for N = 1 ... 10,000 on the
  analytic plant and N = 1 ... 1024 on MuJoCo (payload and wind: ``wind_weight``).
* ``particles``: one call of the paper's step-test objective (four 5.5 s step tests, analytic
  plant) for P = 10 ... 200 gain sets: seconds per call and evaluations/s.
* ``dask``: the same sweep of 4 equal PSO jobs (SMC, analytic plant, 80 iterations of 8
  particles = 640 evaluations of the four 2.5 s step tests each, no validation flight) on a
  ``distributed.LocalCluster`` of 1 and of 2 single-threaded workers; wall time and the
  speed-up, the cluster's start included (as a user sees it). Skipped with a note if
  ``distributed`` is not installed.

Run: ``python benchmarks/bench_scaling.py [--quick] [--out FILE] [--plot FILE]``. ``--quick``
(CI smoke): tiny sizes, no Dask. Timings on a shared machine are noisy: compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, package_info  # benchmarks/_common.py

from quadsmc_gym.control import default_smc_gains
from quadsmc_gym.trajectories import step_test
from quadsmc_gym.tune.batchflight import fly_batch
from quadsmc_gym.tune.objective import StepObjective


def _closed_loop(plant: str, scenario: str, n: int, duration: float) -> dict[str, Any]:
    gains = default_smc_gains().take([0] * n) if n > 1 else default_smc_gains()
    traj = step_test("x", hold_s=duration, pre_s=0.1, takeoff=False, landing=False)
    fly_batch(gains.take([0, 0]), [traj], plant=plant, scenario=scenario, duration=0.1)  # warm
    t0 = time.perf_counter()
    fl = fly_batch(gains, [traj], plant=plant, scenario=scenario, duration=duration)
    wall = time.perf_counter() - t0
    vt = n * fl.ticks_flown
    return {"plant": plant, "scenario": scenario, "n": n, "ticks": fl.ticks_flown,
            "wall_s": round(wall, 4), "vehicle_ticks_per_s": round(vt / wall, 1),
            "us_per_vehicle_tick": round(1e6 * wall / vt, 3),
            "crashed": int(fl.crashed.sum())}


def _particles(p: int, hold_s: float) -> dict[str, Any]:
    obj = StepObjective("smc", "analytic", "nominal", hold_s=hold_s)
    lo, hi = obj.bounds()
    x = lo + (hi - lo) * np.random.default_rng(0).random((p, lo.shape[0]))
    obj(x[:2])  # warm-up (compilation, imports)
    t0 = time.perf_counter()
    obj(x)
    wall = time.perf_counter() - t0
    return {"particles": p, "vehicles": 4 * p, "hold_s": hold_s, "wall_s": round(wall, 3),
            "evaluations_per_s": round(p / wall, 2)}


def _dask_case(workers: int, out: Path) -> dict[str, Any]:
    from quadsmc_gym.jobs.sweep import expand_grid, run_sweep

    specs = expand_grid({"controller": "smc", "scenario": "nominal", "trajectory": "none",
                         "seed": [0, 1, 2, 3], "optimizer": "pso", "budget": 640, "batch": 8,
                         "plant": "analytic", "hold_s": 2.0})
    t0 = time.perf_counter()
    rep = run_sweep(specs, out, dask_local=workers, progress=False)
    wall = time.perf_counter() - t0
    return {"workers": workers, "jobs": len(specs), "wall_s": round(wall, 2),
            "failed": len(rep.failed)}


def _plot(doc: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    ax = axes[0]
    for plant, mark in (("analytic", "o-"), ("mujoco", "s-")):
        rows = [r for r in doc["closed_loop"] if r["plant"] == plant]
        if rows:
            ax.loglog([r["n"] for r in rows], [r["vehicle_ticks_per_s"] for r in rows], mark,
                      label=f"{plant} ({rows[0]['scenario']})")
    ax.axhline(250.0, color="grey", ls=":", lw=1)
    ax.text(1.1, 280.0, "real time, N = 1", color="grey", fontsize=8)
    ax.set_xlabel("vehicles N")
    ax.set_ylabel("closed-loop vehicle-ticks / s")
    ax.set_title("SMC + DOB closed loop vs N")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    rows = doc["particles"]
    if rows:
        ax.plot([r["particles"] for r in rows], [r["wall_s"] for r in rows], "o-")
    ax.set_xlabel("particles P (4 step tests each)")
    ax.set_ylabel("s per objective call")
    ax.set_title("PSO iteration cost vs swarm size")
    ax.grid(True, alpha=0.3)
    ax = axes[2]
    rows = doc["dask"]
    if rows:
        ax.bar([str(r["workers"]) for r in rows], [r["wall_s"] for r in rows])
        base = rows[0]["wall_s"]
        for i, r in enumerate(rows):
            ax.text(i, r["wall_s"], f"{base / r['wall_s']:.2f}x", ha="center", va="bottom")
    ax.set_xlabel("Dask LocalCluster workers")
    ax.set_ylabel("sweep wall time, s")
    ax.set_title("4-job PSO sweep")
    fig.suptitle(f"quadsmc_gym scaling on {os.cpu_count()} CPU cores "
                 f"({platform.machine()}, Python {platform.python_version()})", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke: tiny sizes, no Dask")
    ap.add_argument("--out", default=None, help="write the JSON here too")
    ap.add_argument("--plot", default="runs/bench_scaling.png", help="figure path ('' for none)")
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        ns_a, ns_m, ps, dur, hold, dask_workers = [1, 8], [1, 4], [2, 4], 0.2, 0.5, []
    else:
        ns_a = [1, 10, 100, 1000, 10000]
        ns_m = [1, 10, 100, 1024]
        ps, dur, hold, dask_workers = [10, 25, 50, 100, 200], 1.0, 5.0, [1, 2]
    if args.no_dask:
        dask_workers = []
    doc: dict[str, Any] = {"benchmark": "bench_scaling", "quick": args.quick,
                           "machine": machine(), "package": package_info(),
                           "load_avg_before": os.getloadavg()[0],
                           "closed_loop": [], "particles": [], "dask": []}
    for n in ns_a:
        doc["closed_loop"].append(_closed_loop("analytic", "nominal", n, dur))
        print(json.dumps(doc["closed_loop"][-1]), file=sys.stderr, flush=True)
    for n in ns_m:
        doc["closed_loop"].append(_closed_loop("mujoco", "wind_weight", n, dur))
        print(json.dumps(doc["closed_loop"][-1]), file=sys.stderr, flush=True)
    for p in ps:
        doc["particles"].append(_particles(p, hold))
        print(json.dumps(doc["particles"][-1]), file=sys.stderr, flush=True)
    if dask_workers:
        try:
            import distributed  # noqa: F401
        except ImportError:
            doc["dask_note"] = "distributed is not installed (pip install quadsmc_gym[dist])"
        else:
            with tempfile.TemporaryDirectory() as tmp:
                for w in dask_workers:
                    doc["dask"].append(_dask_case(w, Path(tmp) / f"w{w}"))
                    print(json.dumps(doc["dask"][-1]), file=sys.stderr, flush=True)
            doc["dask_speedup"] = round(doc["dask"][0]["wall_s"] / doc["dask"][-1]["wall_s"], 3)
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    if args.plot:
        _plot(doc, Path(args.plot))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
