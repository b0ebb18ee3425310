"""Throughput of MujocoPlant beside raw MuJoCo stepping of the same scene (the physical limit).

Reports control ticks per second for N = 1 and vehicle-ticks per second for N = 50 and 1024, bare
and with the offset payload (tendon string, and the rigid-rod variant), as JSON on stdout (and in
``--out`` if given).

* ``plant``: ``MujocoPlant.step`` only (a batched attitude/altitude PD keeps the vehicles
  hovering so that the scene stays representative; its cost is excluded from the timing).
* ``raw``: the same compiled model and start state, replaying the plant run's motor factors open
  loop with no Python per substep: ``mj_step`` twice per tick for N = 1, ``Batch.step(nstep=2)``
  for N > 1 (so both rows fly about the same states: same contacts, same taut string).

Every plant takes one untimed step first (first-call costs). ``first_call`` (a full run, or
``--compile-time``) times import and the first steps of N = 1 and N = 4 plants with the payload
in a fresh process, with an empty numba cache (the compile time) and with the cache it wrote.

Run: ``python benchmarks/bench_mujoco_plant.py [--quick] [--out FILE] [--nthread K]
[--compile-time]``. Timings on a shared machine are noisy: compare rows of one run, not runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from _common import first_call_times, machine, package_info  # benchmarks/_common.py

from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500

SEGMENT_TICKS = 250  # 1 s of flight between resets (keeps the vehicles inside the chamber)


def _pd(state, base: float) -> np.ndarray:
    """A crude batched hover controller: (N, 4) motor factors (not timed)."""
    e, w = state.euler, state.rates
    tau = np.empty((state.n, 4))
    tau[:, 0] = base + 0.1 * (state.pos[:, 2] + 1.0) + 0.05 * state.vel[:, 2]
    tau[:, 1] = -0.08 * e[:, 0] - 0.012 * w[:, 0]
    tau[:, 2] = -0.08 * e[:, 1] - 0.012 * w[:, 1]
    tau[:, 3] = -0.05 * e[:, 2] - 0.01 * w[:, 2]
    return np.clip(tau @ S500.unmix_matrix.T, 0.0, 1.0)


def _start(n: int, payload: str | None) -> tuple[np.ndarray, float]:
    base = S500.hover_throttle * (1.0 + (0.1317 / S500.m if payload else 0.0))
    return np.tile([0.0, 0.0, -1.0], (n, 1)), base


def _bench_plant(n: int, payload: str | None, string: str, ticks: int, nthread: int) -> dict:
    """Time MujocoPlant.step; record the applied motor factors for the raw replay."""
    p = MujocoPlant(n=n, payload=payload, string=string, nthread=nthread)
    start, base = _start(n, payload)
    p.reset(seed=0, pos=start, motors=np.full((n, 4), base))
    p.step(np.full((n, 4), base))  # untimed: first-call costs
    elapsed = 0.0
    motors = np.empty((ticks, n, 4))
    for done in range(0, ticks, SEGMENT_TICKS):
        s = p.reset(seed=0, pos=start, motors=np.full((n, 4), base))
        for k in range(done, min(done + SEGMENT_TICKS, ticks)):
            u = _pd(s, base)
            t0 = time.perf_counter()
            s = p.step(u)
            elapsed += time.perf_counter() - t0
            motors[k] = s.motors
    ok = bool(s.is_finite().all() and (s.pos[:, 2] < -0.3).all())
    return {"seconds": elapsed, "ticks": ticks, "hovering_at_end": ok, "motors": motors}


def _bench_raw(n: int, payload: str | None, string: str, ticks: int, nthread: int,
               motors: np.ndarray) -> dict:
    """The same model and start, replaying the plant run's motor factors open loop (ctrl set
    once per tick, no drag or wind): mj_step x substeps (N = 1) or Batch.step(nstep) (N > 1)."""
    p = MujocoPlant(n=n, payload=payload, string=string, nthread=nthread)
    start, base = _start(n, payload)
    p.reset(pos=start, motors=np.full((n, 4), base))
    m = p.model
    nsub = p.n_substeps
    q0 = p.get_data(0).qpos.copy()
    ctrl_seq = motors * S500.Tmax
    elapsed = 0.0
    if n == 1:
        d = mujoco.MjData(m)
        for done in range(0, ticks, SEGMENT_TICKS):
            mujoco.mj_resetData(m, d)
            d.qpos[:] = q0
            t0 = time.perf_counter()
            for k in range(done, min(done + SEGMENT_TICKS, ticks)):
                d.ctrl[:] = ctrl_seq[k, 0]
                for _ in range(nsub):
                    mujoco.mj_step(m, d)
            elapsed += time.perf_counter() - t0
    else:
        from mujoco.batch import Batch

        b = Batch(m, n, nthread)
        qpos, ctrl = b.bind("qpos"), b.bind("ctrl")
        for done in range(0, ticks, SEGMENT_TICKS):
            b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
            qpos[:] = q0
            t0 = time.perf_counter()
            for k in range(done, min(done + SEGMENT_TICKS, ticks)):
                ctrl[:] = ctrl_seq[k]
                b.step(nstep=nsub)
            elapsed += time.perf_counter() - t0
    return {"seconds": elapsed, "ticks": ticks}


_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
t1 = time.perf_counter()
for n in (1, 4):
    p = MujocoPlant(n=n, payload="offset", ground_effect=True)
    p.step(np.zeros((n, 4)))
print(t1 - t0, time.perf_counter() - t1)
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes for a CI smoke run")
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    ap.add_argument("--nthread", type=int, default=0, help="Batch threads (0: all CPUs)")
    ap.add_argument("--compile-time", action="store_true",
                    help="measure the first-call compile time (default in a full run)")
    args = ap.parse_args(argv)

    if args.quick:
        sizes = {1: 100, 4: 50, 16: 20}
    else:
        sizes = {1: 2500, 50: 750, 1024: 100}
    rows = []
    for payload, string in ((None, "tendon"), ("offset", "tendon"), ("offset", "rod")):
        for n, ticks in sizes.items():
            plant = _bench_plant(n, payload, string, ticks, args.nthread)
            raw = _bench_raw(n, payload, string, ticks, args.nthread, plant.pop("motors"))
            for kind, r in (("plant", plant), ("raw", raw)):
                tick_rate = r["ticks"] / r["seconds"]
                row = {
                    "kind": kind,
                    "payload": payload,
                    "string": string if payload else None,
                    "n": n,
                    "ticks": ticks,
                    "seconds": round(r["seconds"], 4),
                    "ticks_per_s": round(tick_rate, 1),
                    "vehicle_ticks_per_s": round(tick_rate * n, 1),
                    "us_per_vehicle_tick": round(1e6 / (tick_rate * n), 3),
                }
                if "hovering_at_end" in r:
                    row["hovering_at_end"] = r["hovering_at_end"]
                rows.append(row)
                label = f"{payload}/{string}" if payload else "none"
                print(f"# {kind:5s} payload={label:13s} n={n:5d}: {row['ticks_per_s']:10.1f} "
                      f"ticks/s, {row['vehicle_ticks_per_s']:11.1f} vehicle-ticks/s",
                      file=sys.stderr)
    for row in rows:
        if row["kind"] == "plant":
            raw = next(r for r in rows if r["kind"] == "raw" and r["n"] == row["n"]
                       and r["payload"] == row["payload"] and r["string"] == row["string"])
            row["fraction_of_raw"] = round(row["ticks_per_s"] / raw["ticks_per_s"], 3)
    result = {
        "benchmark": "bench_mujoco_plant",
        "quick": args.quick,
        "machine": {**machine(), "batch_nthread": args.nthread},
        "package": package_info(),
        "scene": {"physics_dt_s": 0.002, "substeps_per_tick": 2, "control_hz": S500.control_hz,
                  "integrator": "Euler"},
        "results": rows,
    }
    if args.compile_time or not args.quick:
        result["first_call"] = first_call_times(_FIRST_CALL)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
