"""Cost per call of the per-tick world paths: SensorModel.measure and the wind fields' velocity.

Usage:
    python benchmarks/bench_world.py [--quick] [--out FILE]

Prints one JSON document (also written to --out): the machine, the first-call time of the
compiled world code (compiled or loaded from numba's cache) and, per component and N, the best
and median of ``repeats`` timed runs in microseconds per call and per vehicle-call (after an
untimed warm-up). Components:

* ``sensors``: :class:`SensorModel` with the default VIO + IMU configuration, one
  ``measure(state)`` per 250 Hz tick on a slowly moving truth;
* ``turbulence``: the nominal scenario's air, ``ChamberTurbulence()``, one ``velocity(t, pos)``
  per tick (t += 4 ms);
* ``wind``: the wind scenario's air, ``FanJet() + ChamberTurbulence(jet=fan)``;
* ``fan``: the ``FanJet`` alone.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from typing import Any

import numpy as np
from _common import machine, package_info  # benchmarks/_common.py

from quadsmc_gym.contracts import State
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.sensors import SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence

DT = 0.004  # s, one control tick


def _states(n: int, k: int = 16) -> list[State]:
    """k truth states of n vehicles hovering near (0, 0, -1) with small motions."""
    rng = np.random.default_rng(0)
    out = []
    for j in range(k):
        out.append(State(
            t=j * DT,
            pos=np.array([0.0, 0.0, -1.0]) + 0.05 * rng.standard_normal((n, 3)),
            vel=0.1 * rng.standard_normal((n, 3)),
            euler=0.05 * rng.standard_normal((n, 3)) + np.array([0.0, 0.0, 3.1]),
            rates=0.2 * rng.standard_normal((n, 3)),
            motors=np.full((n, 4), 0.33)))
    return out


def _make(component: str, n: int) -> tuple[Any, Any]:
    """(object, call(k)) for one component at n vehicles, reset and warm."""
    if component == "sensors":
        sm = SensorModel()
        sm.reset(n, seed=1)
        states = _states(n)

        def call_s(k: int) -> Any:
            return sm.measure(states[k & 15])

        return sm, call_s
    if component == "turbulence":
        f: Any = ChamberTurbulence()
    elif component == "wind":
        fan = FanJet()
        f = fan + ChamberTurbulence(jet=fan)
    elif component == "fan":
        f = FanJet()
    else:
        raise ValueError(component)
    f.reset(n, seed=1)
    pos = [s.pos for s in _states(n)]
    clock = [0.0]

    def call_w(k: int) -> Any:
        clock[0] += DT
        return f.velocity(clock[0], pos[k & 15])

    return f, call_w


def time_call(component: str, n: int, min_time: float, repeats: int) -> dict[str, Any]:
    _, call = _make(component, n)
    for k in range(20):  # warm-up
        call(k)
    t0 = time.perf_counter()
    for k in range(20):
        call(k)
    per = (time.perf_counter() - t0) / 20
    calls = max(20, int(min_time / max(per, 1e-9)))
    us = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(calls):
            call(k)
        us.append((time.perf_counter() - t0) / calls * 1e6)
    best, med = min(us), float(np.median(us))
    return {"component": component, "n": n, "calls_per_run": calls,
            "repeats": repeats, "us_per_call_best": best, "us_per_call_median": med,
            "us_per_vehicle_best": best / n, "us_per_vehicle_median": med / n}


_COMPILE_SNIPPET = """
import time
t0 = time.perf_counter()
from quadsmc_gym.world.sensors import SensorModel
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.turbulence import ChamberTurbulence
from quadsmc_gym.contracts import State
import numpy as np
t1 = time.perf_counter()
sm = SensorModel(); sm.reset(1, seed=0)
z = np.zeros((1, 3))
sm.measure(State(0.0, z, z, z, z, np.zeros((1, 4))))
t2 = time.perf_counter()
fan = FanJet(); f = fan + ChamberTurbulence(jet=fan); f.reset(1, seed=0)
f.velocity(0.0, np.array([[0.0, 0.0, -1.0]])); f.velocity(0.004, np.array([[0.0, 0.0, -1.0]]))
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2)
"""


def first_call_seconds() -> dict[str, Any]:
    """Import + first measure() / first wind velocity() in a fresh process: the compile time
    on a cold numba cache, the cache load time on a warm one."""
    proc = subprocess.run([sys.executable, "-c", _COMPILE_SNIPPET], capture_output=True,
                          text=True, cwd=os.getcwd(), timeout=900)
    if proc.returncode != 0:
        return {"error": proc.stderr[-500:]}
    imp, meas, vel = (float(v) for v in proc.stdout.split())
    return {"import_s": imp, "first_measure_s": meas, "first_wind_velocity_s": vel}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny smoke run for CI")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        ns, comps = (1, 8), ("sensors", "turbulence", "wind")
        min_time, repeats = 0.02, 1
    else:
        ns, comps = (1, 50, 1024), ("sensors", "turbulence", "wind", "fan")
        min_time, repeats = 0.5, 3
    first = first_call_seconds()
    results = [time_call(c, n, min_time, repeats) for c in comps for n in ns]
    doc: dict[str, Any] = {
        "benchmark": "world",
        "machine": machine(),
        "package": package_info(),
        "quick": args.quick,
        "first_call": first,
        "results": results,
    }
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
