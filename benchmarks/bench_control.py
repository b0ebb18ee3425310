"""Cost per control tick of the controllers: SMC + DOB (improved mixer) and the PX4-style PID.

For N = 1, 50 and 1024 vehicles it reports the wall time of one ``act()`` (one 250 Hz tick of
every vehicle), in microseconds per tick and per vehicle-tick, as JSON on stdout (and in ``--out``
if given). The observations come from an AnalyticPlant batch flying the controller itself around
a hover with a different small offset per vehicle (so the mixer's branches are exercised); only
``act()`` is timed. A ``closed_loop`` row adds ``AnalyticPlant.step`` for the same batch: the cost
of one simulated tick, controller included, as the PSO tuner sees it. ``status_us_per_tick`` is
the cost of one ``status()`` call after an act() (paid only by callers that log the status), and
``first_act_s`` the first act() of the process for that controller (numba compilation or cache
load).

Run: ``python benchmarks/bench_control.py [--quick] [--out FILE]``. ``--quick`` (CI smoke) times
fewer ticks and only N = 1 and 50. Timings on a shared machine are noisy: compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, package_info  # benchmarks/_common.py

from quadsmc_gym.contracts import Observation, Reference
from quadsmc_gym.control import PIDController, SMCController
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.vehicle import S500


def _reference(n: int, rng: np.random.Generator) -> Reference:
    pos = np.tile([0.0, 0.0, -1.0], (n, 1)) + rng.uniform(-0.2, 0.2, size=(n, 3))
    return Reference(0.0, pos, np.zeros((n, 3)), np.zeros((n, 3)), rng.uniform(-0.5, 0.5, n),
                     np.zeros(n), np.zeros(n))


def _bench(make, n: int, ticks: int, warm: int = 20) -> dict:
    rng = np.random.default_rng(0)
    plant = AnalyticPlant(n)
    st = plant.reset(pos=np.array([0.0, 0.0, -1.0]), motors=np.full((n, 4), S500.hover_throttle))
    ctrl = make()
    ctrl.reset(n)
    ref = _reference(n, rng)
    t0 = time.perf_counter()
    st = plant.step(ctrl.act(Observation(st, ref)))
    first = time.perf_counter() - t0
    for _ in range(warm):
        st = plant.step(ctrl.act(Observation(st, ref)))
    t_act = t_step = t_status = 0.0
    for _ in range(ticks):
        obs = Observation(st, ref)
        t0 = time.perf_counter()
        m = ctrl.act(obs)
        t1 = time.perf_counter()
        st = plant.step(m)
        t2 = time.perf_counter()
        ctrl.status()
        t3 = time.perf_counter()
        t_act += t1 - t0
        t_step += t2 - t1
        t_status += t3 - t2
    assert np.isfinite(st.pos).all()
    act_us = 1e6 * t_act / ticks
    loop_us = 1e6 * (t_act + t_step) / ticks
    return {"n": n, "ticks": ticks, "first_act_s": round(first, 3),
            "act_us_per_tick": round(act_us, 2),
            "act_us_per_vehicle_tick": round(act_us / n, 3),
            "closed_loop_us_per_tick": round(loop_us, 2),
            "closed_loop_us_per_vehicle_tick": round(loop_us / n, 3),
            "act_ticks_per_s": round(1e6 / act_us, 1),
            "status_us_per_tick": round(1e6 * t_status / ticks, 2)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke run: few ticks, N = 1, 50")
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args(argv)
    sizes = (1, 50) if args.quick else (1, 50, 1024)
    ticks = {1: 100, 50: 50, 1024: 10} if args.quick else {1: 2000, 50: 1000, 1024: 200}
    controllers = {"smc_dob": lambda: SMCController(observer=True, mixer="improved"),
                   "smc_no_dob": lambda: SMCController(observer=False, mixer="improved"),
                   "pid": lambda: PIDController(mixer="improved")}
    rows = []
    for name, make in controllers.items():
        for n in sizes:
            row = {"controller": name, **_bench(make, n, ticks[n])}
            rows.append(row)
            print(f"{name:<11} N={n:<5} act {row['act_us_per_tick']:>9.1f} us/tick "
                  f"({row['act_us_per_vehicle_tick']:.3f} us/vehicle), closed loop "
                  f"{row['closed_loop_us_per_tick']:.1f} us/tick, status() "
                  f"{row['status_us_per_tick']:.1f} us", file=sys.stderr)
    result = {"benchmark": "bench_control", "quick": args.quick, "machine": machine(),
              "package": package_info(), "rows": rows}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return result


if __name__ == "__main__":
    main()
