"""Cost per control tick of the lab world against the ideal one, through the public API.

Usage:
    python benchmarks/bench_lab_world.py [--quick] [--out FILE]

Prints one JSON document (also written to --out): the machine, then per case the best and the
median of ``repeats`` timed runs in microseconds per tick, for ``world="ideal"`` and
``world="lab"`` measured in turn in the same process, and their ratio (the issue's bound: lab at
most 1.25x ideal). Cases:

* ``mujoco_plant``: ``make_plant("mujoco", 1, "wind", ...)`` stepped open loop from the hover
  point at each world's hover command (the lab vehicle's is 0.78 of the model's), 250 ticks
  (1 s, before the open-loop vehicle strays far) per timed run;
* ``analytic_plant_1024``: ``make_plant("analytic", 1024, "wind", ...)``, the same, per
  vehicle-tick;
* ``rollout``: ``quadsmc_gym.rollout`` of the SMC in ``gym.make("quadsmc_gym/S500Hover-v1",
  scenario="wind", world=...)``, per tick, FlightLog recorded.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import numpy as np
from _common import machine, package_info  # benchmarks/_common.py

import quadsmc_gym  # noqa: F401  (registers the ids)
from quadsmc_gym.control.smc import SMCController
from quadsmc_gym.flightlog import rollout
from quadsmc_gym.plant.factory import make_plant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.lab import get_world

WORLDS = ("ideal", "lab")


def _plant_runner(backend: str, n: int, world: str, ticks: int) -> Any:
    plant = make_plant(backend, n, "wind", S500, ground_effect=True, world=world)
    real = get_world(world).vehicle
    hover = S500.hover_throttle if real is None else real.hover_command(S500)
    u = np.full((n, 4), hover)

    def run() -> float:
        plant.reset(seed=0, pos=np.tile([0.0, 0.0, -1.0], (n, 1)), motors=u)
        t0 = time.perf_counter()
        for _ in range(ticks):
            plant.step(u)
        return (time.perf_counter() - t0) / ticks / n

    return run


def _rollout_runner(world: str, ticks: int) -> Any:
    env = gym.make("quadsmc_gym/S500Hover-v1", scenario="wind", world=world)
    ctrl = SMCController()

    def run() -> float:
        t0 = time.perf_counter()
        log = rollout(env, ctrl, seed=0, max_steps=ticks)
        return (time.perf_counter() - t0) / (len(log.t) - 1)

    return run


def _case(make: Any, repeats: int) -> dict[str, Any]:
    runs = {w: make(w) for w in WORLDS}
    for r in runs.values():  # compile / load from the cache, warm up
        r()
    times: dict[str, list[float]] = {w: [] for w in WORLDS}
    for _ in range(repeats):  # alternate, so a slow minute of the machine hits both
        for w in WORLDS:
            times[w].append(runs[w]())
    out: dict[str, Any] = {}
    for w in WORLDS:
        out[w] = {"best_us": 1e6 * min(times[w]), "median_us": 1e6 * float(np.median(times[w]))}
    out["lab_over_ideal_best"] = out["lab"]["best_us"] / out["ideal"]["best_us"]
    out["lab_over_ideal_median"] = out["lab"]["median_us"] / out["ideal"]["median_us"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny smoke run for CI")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args(argv)
    ticks, big, flight, repeats = (50, 5, 50, 2) if a.quick else (250, 100, 2000, 9)
    doc = {"benchmark": "lab_world", "quick": a.quick, "machine": machine(),
           "package": package_info(),
           "cases": {
               "mujoco_plant": _case(lambda w: _plant_runner("mujoco", 1, w, ticks), repeats),
               "analytic_plant_1024": _case(
                   lambda w: _plant_runner("analytic", 1024, w, big), repeats),
               "rollout": _case(lambda w: _rollout_runner(w, flight), repeats),
           }}
    text = json.dumps(doc, indent=2)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
