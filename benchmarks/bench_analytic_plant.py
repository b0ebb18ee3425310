"""Throughput of the AnalyticPlant (the PSO plant): control ticks/s and vehicle-ticks/s.

Usage:
    python benchmarks/bench_analytic_plant.py [--quick] [--out FILE] [--profile] [--compile-time]

Prints one JSON document (also written to --out): the machine, then per configuration and N the
best and median of ``repeats`` timed runs, in control ticks per second (one tick = 4 ms of flight
= 2 RK4 substeps) and vehicle-ticks per second (N x ticks/s). Vehicles hover at 1 m with small
precomputed motor perturbations (the plant's cost does not depend on the values). ``--profile``
adds the top functions of a cProfile run at N = 1024 (to stderr and under "profile").
Target (issue 13): >= 3M vehicle-ticks/s at N = 1024 (``default``). ``--compile-time`` (on
by default in a full run) measures, in fresh processes, the first plant construction + step
with an empty numba cache (compilation) and again with the cache just written (cache load).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import sys
import time
from typing import Any

import numpy as np
from _common import first_call_times, machine, package_info  # benchmarks/_common.py

from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.wind import Constant


def make_plant(n: int, config: str) -> AnalyticPlant:
    kw: dict[str, Any] = {}
    if config == "paper_drag":
        kw["drag"] = "paper"
    elif config == "wind":
        kw["wind"] = Constant((-3.0, 0.5, 0.0))
    elif config == "payload_quasistatic":
        kw["payload"] = "offset"
    elif config == "payload_pendulum":
        kw.update(payload="offset", payload_model="pendulum")
    elif config == "physics_dt_4ms":
        kw["physics_dt"] = 0.004
    elif config != "default":
        raise ValueError(config)
    plant = AnalyticPlant(n=n, **kw)
    plant.reset(pos=np.tile([0.0, 0.0, -1.0], (n, 1)), motors=np.full((n, 4), S500.hover_throttle))
    return plant


def time_plant(n: int, config: str, min_time: float, repeats: int) -> dict[str, Any]:
    plant = make_plant(n, config)
    rng = np.random.default_rng(0)
    cmds = S500.hover_throttle + rng.uniform(-0.01, 0.01, (16, n, 4))
    for k in range(20):  # warm-up
        plant.step(cmds[k % 16])
    # ticks per timed run: enough for min_time at the warm-up speed
    t0 = time.perf_counter()
    for k in range(20):
        plant.step(cmds[k % 16])
    per_tick = (time.perf_counter() - t0) / 20
    ticks = max(20, int(min_time / max(per_tick, 1e-9)))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(ticks):
            plant.step(cmds[k % 16])
        rates.append(ticks / (time.perf_counter() - t0))
    assert plant.state.is_finite().all()
    best, med = max(rates), float(np.median(rates))
    return {
        "config": config,
        "n": n,
        "ticks_per_run": ticks,
        "repeats": repeats,
        "ticks_per_s_best": best,
        "ticks_per_s_median": med,
        "vehicle_ticks_per_s_best": best * n,
        "vehicle_ticks_per_s_median": med * n,
        "us_per_vehicle_tick_best": 1e6 / (best * n),
        "realtime_factor_best": best * plant.dt,
    }


def profile(n: int = 1024, ticks: int = 300) -> list[dict[str, Any]]:
    plant = make_plant(n, "default")
    cmd = np.full((n, 4), S500.hover_throttle)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(ticks):
        plant.step(cmd)
    prof.disable()
    stats = pstats.Stats(prof)
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(12)
    print(buf.getvalue(), file=sys.stderr)
    total = sum(v[2] for v in stats.stats.values())  # type: ignore[attr-defined]
    rows = []
    for (file, line, func), (_, ncalls, tottime, cumtime, _) in sorted(
            stats.stats.items(), key=lambda kv: -kv[1][2])[:12]:  # type: ignore[attr-defined]
        rows.append({"function": f"{os.path.basename(file)}:{line}({func})", "calls": ncalls,
                     "tottime_s": tottime, "cumtime_s": cumtime,
                     "share_of_total": tottime / total if total else None})
    return rows


_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from quadsmc_gym.plant.analytic import AnalyticPlant
t1 = time.perf_counter()
for kw in ({}, {"payload": "offset", "payload_model": "pendulum"}):
    p = AnalyticPlant(n=2, **kw)
    p.step(np.zeros((2, 4)))
print(t1 - t0, time.perf_counter() - t1)
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny smoke run for CI")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--profile", action="store_true", help="cProfile the N = 1024 step")
    ap.add_argument("--compile-time", action="store_true",
                    help="measure the first-call compile time (default in a full run)")
    args = ap.parse_args(argv)
    if args.quick:
        cases = [("default", 1), ("default", 8), ("payload_pendulum", 8)]
        min_time, repeats = 0.05, 1
    else:
        cases = [("default", n) for n in (1, 50, 1024, 10000)]
        cases += [(c, 1024) for c in ("paper_drag", "wind", "payload_quasistatic",
                                      "payload_pendulum", "physics_dt_4ms")]
        min_time, repeats = 1.0, 3
    results = [time_plant(n, c, min_time, repeats) for c, n in cases]
    doc: dict[str, Any] = {
        "benchmark": "analytic_plant",
        "machine": machine(),
        "plant": make_plant(1, "default").describe(),
        "package": package_info(),
        "target": ">= 3M vehicle-ticks/s at N = 1024 (default config)",
        "quick": args.quick,
        "results": results,
    }
    if args.compile_time or not args.quick:
        doc["first_call"] = first_call_times(_FIRST_CALL)
    if args.profile:
        doc["profile"] = profile(ticks=30 if args.quick else 300)
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
