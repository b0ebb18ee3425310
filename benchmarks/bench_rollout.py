"""The user's single-env path on MuJoCo beside the raw physics of the same scene (issue 13,
item 5): ``quadsmc_gym.rollout`` and the bare ``env.step`` + ``controller.act`` loop, per tick,
as ratios to a Python ``mj_step`` loop and to one ``mujoco.rollout`` call over the same
substeps; plus the peak RSS of a 1024-vehicle MuJoCo vector env.

The scene is ``gym.make(ENV_ID, scenario="wind_weight", backend="mujoco")``: the fan jet, room
turbulence, the ball on its string under the CM, VIO/IMU sensors, 250 Hz control and 2 x 2 ms
physics substeps per tick. Rows (each timed once per round, in ``--rounds`` interleaved rounds
after an untimed warm-up round, so numba's compilation or cache load is not timed):

* ``raw_mj_step_loop``: the physical limit of a Python plant: per tick, the tick's recorded
  ``ctrl``, ``qfrc_applied`` and ``xfrc_applied`` written into an ``MjData`` of the env's own
  ``MjModel``, then ``mj_step`` once per substep. The closed loop's MuJoCo state is recorded
  every ``--segment`` ticks and the replay restarts from it (``mj_setState``, untimed), so the
  open-loop replay flies the closed loop's states (same contacts, same taut string).
* ``mujoco_rollout``: the same segments, states and inputs (held over each tick's substeps) in
  one ``mujoco.rollout.rollout`` call (one thread): the same substeps with no Python at all.
* ``rollout_smc`` / ``rollout_pid``: ``quadsmc_gym.rollout(env, controller, seed=...)`` (SMC +
  disturbance observer + improved mixer, the ``SMCController`` defaults; the PX4-style PID), the
  FlightLog recorded; the whole call is timed (its ``env.reset`` included, listed apart as
  ``reset_us``) and divided by the log's ticks.
* ``step_act_smc`` / ``step_act_pid``: ``a = controller.act(env.unwrapped.controller_observation);
  env.step(a)`` from a reset (not timed) over the same ticks (Gymnasium's wrappers included).

Each row gives the per-round µs per tick, their median and best, ticks/s and x real time of the
best; ``ratios`` divides every row by the raw loop and by ``mujoco.rollout`` (best / best, and
the median of the per-round ratios). Targets: rollout_smc and step_act_smc <= 2.0x the raw loop.

Only public API is used (``gym.make``, ``quadsmc_gym.rollout``, the controllers' ``act``, the
env's ``plant.model`` / ``plant.get_data`` / ``plant.n_substeps``, ``mujoco.*``), so the script
runs against any version of the package (``PYTHONPATH=/path/to/checkout``; the JSON records
which checkout ran).

Usage::

    python benchmarks/bench_rollout.py --out runs/bench_rollout.json
    python benchmarks/bench_rollout.py --quick          # CI smoke: 40 ticks, 1 round, N = 16
    python benchmarks/bench_rollout.py --task figure8 --rounds 7 --no-memory

Timings depend on the machine and its load (the JSON records both): compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, package_info  # benchmarks/_common.py

import quadsmc_gym
from quadsmc_gym.control import PIDController, SMCController

ENV_IDS = {"hover": "quadsmc_gym/S500Hover-v1", "figure8": "quadsmc_gym/S500Figure8-v1"}
SCENARIO = "wind_weight"
CONTROLLERS: dict[str, Callable[[], Any]] = {"smc": SMCController, "pid": PIDController}
_INPUTS = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED
           | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


def make_env(task: str) -> gym.Env:
    """The benchmark's scene: the single Gymnasium env on MuJoCo, ``wind_weight``."""
    return gym.make(ENV_IDS[task], scenario=SCENARIO, backend="mujoco")


# ------------------------------------------------------------------ the raw replay
class Replay:
    """What the closed loop fed MuJoCo, recorded through the public API for the raw rows.

    Flies one SMC episode (``act`` + ``step``) from ``reset(seed)`` and reads the plant's
    ``MjData`` (``plant.get_data(0)``) before every segment (its full physics state and warm
    start) and after every tick (the inputs the tick's last substep saw: ``ctrl``,
    ``qfrc_applied``, ``xfrc_applied``). ``nseg`` segments of ``seg`` ticks are kept.
    """

    def __init__(self, task: str, ticks: int, seg: int, seed: int) -> None:
        env = make_env(task)
        base = env.unwrapped
        plant = base.plant
        ctrl = SMCController()
        env.reset(seed=seed)
        ctrl.reset(1)
        self.model = m = plant.model
        self.nsub = int(plant.n_substeps)
        self.physics_dt = float(plant.physics_dt)
        self.control_hz = float(base.control_hz)
        self.seg = seg = max(1, min(seg, ticks))
        self.nseg = max(1, ticks // seg)
        self.states = np.empty((self.nseg, mujoco.mj_stateSize(m, _FULL)))
        self.warm = np.empty((self.nseg, m.nv))
        ninp = mujoco.mj_stateSize(m, _INPUTS)
        self.inputs = np.empty((self.nseg, seg, ninp))
        self.height = np.empty(self.nseg * seg)  # qpos[2]: the vehicle's height (z up), m
        k = 0
        for s in range(self.nseg):
            d = plant.get_data(0)
            mujoco.mj_getState(m, d, self.states[s], _FULL)
            self.warm[s] = d.qacc_warmstart
            for j in range(seg):
                a = ctrl.act(base.controller_observation)
                _, _, te, tr, _ = env.step(a)
                d = plant.get_data(0)
                mujoco.mj_getState(m, d, self.inputs[s, j], _INPUTS)
                self.height[k] = d.qpos[2]
                k += 1
                if (te or tr) and (j < seg - 1 or s < self.nseg - 1):
                    raise RuntimeError(f"the SMC episode ended after {k} ticks, before the "
                                       f"{self.nseg * seg} ticks of the replay")
        env.close()
        self.ticks = self.nseg * seg
        self._data = mujoco.MjData(m)
        self._ctrl = np.empty((self.nseg, seg, m.nu))
        self._qfrc = np.empty((self.nseg, seg, m.nv))
        self._xfrc = np.empty((self.nseg, seg, m.nbody, 6))
        d = self._data
        for s in range(self.nseg):  # the same vectors split into MjData's fields, once
            for j in range(seg):
                mujoco.mj_setState(m, d, self.inputs[s, j], _INPUTS)
                self._ctrl[s, j], self._qfrc[s, j] = d.ctrl, d.qfrc_applied
                self._xfrc[s, j] = d.xfrc_applied
        # mujoco.rollout: one control vector per substep (the tick's inputs held)
        self._controls = np.repeat(self.inputs, self.nsub, axis=1)

    def mj_step_loop(self) -> float:
        """Seconds of the Python loop over all segments (the state resets not timed)."""
        m, d, nsub = self.model, self._data, self.nsub
        step, clock = mujoco.mj_step, time.perf_counter
        ctrl, qfrc, xfrc = d.ctrl, d.qfrc_applied, d.xfrc_applied
        total = 0.0
        for s in range(self.nseg):
            mujoco.mj_setState(m, d, self.states[s], _FULL)
            d.qacc_warmstart[:] = self.warm[s]
            cs, qs, xs = self._ctrl[s], self._qfrc[s], self._xfrc[s]
            t0 = clock()
            for j in range(self.seg):
                ctrl[:] = cs[j]
                qfrc[:] = qs[j]
                xfrc[:] = xs[j]
                for _ in range(nsub):
                    step(m, d)
            total += clock() - t0
        self.loop_height = float(d.qpos[2])
        return total

    def rollout_call(self) -> float:
        """Seconds of one ``mujoco.rollout`` call over all segments (one thread)."""
        from mujoco import rollout

        t0 = time.perf_counter()
        out, _ = rollout.rollout(self.model, self._data, self.states, self._controls,
                                 control_spec=_INPUTS, initial_warmstart=self.warm)
        secs = time.perf_counter() - t0
        self.rollout_height = float(out[-1, -1, 3])  # FULLPHYSICS: time, qpos, ...
        return secs

    def describe(self) -> dict[str, Any]:
        h = self.height
        return {"segments": self.nseg, "segment_ticks": self.seg, "ticks": self.ticks,
                "substeps_per_tick": self.nsub, "physics_dt_s": self.physics_dt,
                "closed_loop_height_m_min_max": [round(float(h.min()), 3),
                                                 round(float(h.max()), 3)],
                "closed_loop_end_height_m": round(float(h[-1]), 3),
                "note": "inputs per tick read after the tick (its last substep's), held over "
                        "its substeps; state restored at every segment start"}


# ------------------------------------------------------------------ the package's rows
def rollout_row(task: str, name: str, seed: int, max_steps: int | None) -> Callable[[], float]:
    """A timer of one ``quadsmc_gym.rollout`` call; sets ``.ticks``, ``.reset_s``."""
    env = make_env(task)
    ctrl = CONTROLLERS[name]()

    def run() -> float:
        t0 = time.perf_counter()
        log = quadsmc_gym.rollout(env, ctrl, seed=seed, max_steps=max_steps)
        secs = time.perf_counter() - t0
        run.ticks = len(log.t) - 1  # type: ignore[attr-defined]
        run.termination = log.meta.get("termination", "")  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        env.reset(seed=seed)
        run.reset_s = time.perf_counter() - t0  # type: ignore[attr-defined]
        return secs

    return run


def step_act_row(task: str, name: str, seed: int, ticks: int) -> Callable[[], float]:
    """A timer of ``ticks`` bare ``act`` + ``step`` ticks from a reset (not timed)."""
    env = make_env(task)
    base = env.unwrapped
    ctrl = CONTROLLERS[name]()

    def run() -> float:
        env.reset(seed=seed)
        ctrl.reset(1)
        step, act = env.step, ctrl.act
        k = 0
        t0 = time.perf_counter()
        while k < ticks:
            _, _, te, tr, _ = step(act(base.controller_observation))
            k += 1
            if te or tr:
                break
        secs = time.perf_counter() - t0
        run.ticks = k  # type: ignore[attr-defined]
        return secs

    return run


def _row(secs: list[float], ticks: int, control_hz: float) -> dict[str, Any]:
    us = [1e6 * s / ticks for s in secs]
    best = min(us)
    return {"ticks": ticks, "us_per_tick_rounds": [round(u, 2) for u in us],
            "us_per_tick_median": round(float(np.median(us)), 2),
            "us_per_tick_best": round(best, 2),
            "spread_pct": round(100.0 * (max(us) - best) / best, 1),
            "ticks_per_s_best": round(1e6 / best, 1),
            "x_real_time_best": round(1e6 / best / control_hz, 1)}


def closed_loop_rows(task: str, controllers: list[str], ticks: int | None, rounds: int,
                     seg: int, seed: int) -> dict[str, Any]:
    """All rows of one task, interleaved: a warm-up round, then ``rounds`` timed rounds."""
    episode = rollout_row(task, "smc", seed, ticks)
    episode()  # warm-up and the episode's length
    n = int(episode.ticks)  # type: ignore[attr-defined]
    replay = Replay(task, n, seg, seed)
    timers: dict[str, tuple[Callable[[], float], int]] = {
        "raw_mj_step_loop": (replay.mj_step_loop, replay.ticks),
        "mujoco_rollout": (replay.rollout_call, replay.ticks)}
    for name in controllers:
        timers[f"rollout_{name}"] = (episode if name == "smc"
                                     else rollout_row(task, name, seed, ticks), 0)
        timers[f"step_act_{name}"] = (step_act_row(task, name, seed, n), 0)
    secs: dict[str, list[float]] = {k: [] for k in timers}
    counts: dict[str, int] = {}
    for r in range(rounds + 1):
        order = list(timers)
        order = order[r % len(order):] + order[:r % len(order)]  # rotate the order per round
        for key in order:
            fn, fixed = timers[key]
            s = fn()
            counts[key] = fixed or int(fn.ticks)  # type: ignore[attr-defined]
            if r > 0:  # round 0 warms up
                secs[key].append(s)
    hz = replay.control_hz
    rows: dict[str, Any] = {k: _row(secs[k], counts[k], hz) for k in timers}
    for name in controllers:
        fn = timers[f"rollout_{name}"][0]
        rows[f"rollout_{name}"]["reset_us"] = round(1e6 * fn.reset_s, 1)  # type: ignore
        rows[f"rollout_{name}"]["termination"] = fn.termination  # type: ignore[attr-defined]
    rows["raw_mj_step_loop"]["end_height_m"] = round(replay.loop_height, 3)
    rows["mujoco_rollout"]["end_height_m"] = round(replay.rollout_height, 3)
    ratios: dict[str, Any] = {}
    for key in timers:
        if key == "raw_mj_step_loop":
            continue
        entry = {}
        for base in ("raw_mj_step_loop", "mujoco_rollout"):
            if key == base:
                continue
            per_round = [(a / counts[key]) / (b / counts[base])
                         for a, b in zip(secs[key], secs[base], strict=True)]
            entry[f"over_{base}_best"] = round(
                rows[key]["us_per_tick_best"] / rows[base]["us_per_tick_best"], 3)
            entry[f"over_{base}_median_of_rounds"] = round(float(np.median(per_round)), 3)
        ratios[key] = entry
    return {"env_id": ENV_IDS[task], "scenario": SCENARIO, "backend": "mujoco", "seed": seed,
            "episode_ticks": n, "control_hz": hz, "replay": replay.describe(), "rows": rows,
            "ratios": ratios}


# ------------------------------------------------------------------ memory (N = 1024)
def _vm(field: str) -> int | None:
    """A /proc/self/status field in kB (Linux), else None."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def rss_child(n: int, steps: int, scenario: str) -> dict[str, Any]:
    """In a fresh process: build, reset and step an N-vehicle MuJoCo vector env; the peak
    resident memory (VmHWM) and the interpreter's own before building."""
    import resource

    before = _vm("VmRSS")
    env = gym.make_vec(ENV_IDS["hover"], num_envs=n, vectorization_mode="vector_entry_point",
                       backend="mujoco", scenario=scenario)
    env.reset(seed=0)
    a = np.full((n, 4), 0.4)
    for _ in range(steps):
        env.step(a)
    hwm = _vm("VmHWM")  # reset by exec, unlike ru_maxrss (which keeps the forked parent's)
    if hwm is None:
        hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    env.close()
    return {"num_envs": n, "scenario": scenario, "steps": steps,
            "rss_before_env_MiB": None if before is None else round(before / 1024, 1),
            "peak_rss_MiB": round(hwm / 1024, 1), "target": "< 300 MiB at N = 1024"}


def memory(n: int, steps: int, scenario: str) -> dict[str, Any]:
    """:func:`rss_child` in a subprocess (a clean peak)."""
    proc = subprocess.run([sys.executable, __file__, "--rss-child", str(n), "--rss-steps",
                           str(steps), "--rss-scenario", scenario],
                          capture_output=True, text=True, timeout=900, cwd=os.getcwd())
    if proc.returncode != 0:
        return {"num_envs": n, "error": proc.stderr[-1000:]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="CI smoke run (40 ticks, 1 round, an N = 16 RSS)")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--task", default="hover", choices=sorted(ENV_IDS))
    ap.add_argument("--controllers", default="smc,pid", help="comma list of smc, pid")
    ap.add_argument("--ticks", type=int, default=None,
                    help="ticks per row (default: the whole episode; --quick 40)")
    ap.add_argument("--rounds", type=int, default=None, help="timed rounds (default 5)")
    ap.add_argument("--segment", type=int, default=250,
                    help="ticks per segment of the raw replay (default 250 = 1 s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rss-n", type=int, default=None, help="vehicles of the RSS row (1024)")
    ap.add_argument("--no-memory", action="store_true", help="skip the RSS row")
    ap.add_argument("--rss-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--rss-steps", type=int, default=20, help=argparse.SUPPRESS)
    ap.add_argument("--rss-scenario", default=SCENARIO, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.rss_child is not None:
        r = rss_child(args.rss_child, args.rss_steps, args.rss_scenario)
        print(json.dumps(r))
        return r
    ticks = args.ticks if args.ticks is not None else (40 if args.quick else None)
    rounds = args.rounds if args.rounds is not None else (1 if args.quick else 5)
    seg = min(args.segment, 20) if args.quick else args.segment
    controllers = [c for c in args.controllers.split(",") if c]
    for c in controllers:
        if c not in CONTROLLERS:
            ap.error(f"unknown controller {c!r}; allowed: {', '.join(CONTROLLERS)}")
    result: dict[str, Any] = {
        "benchmark": "bench_rollout", "quick": args.quick, "machine": machine(),
        "package": package_info(),
        "targets": {"rollout_smc": "<= 2.0x raw_mj_step_loop",
                    "step_act_smc": "<= 2.0x raw_mj_step_loop",
                    "memory": "peak RSS < 300 MiB at N = 1024"},
        "timing": f"{rounds} interleaved rounds after a warm-up round; best and median per row",
    }
    result["load_average_before"] = result["machine"].get("load_average_1_5_15")
    res = closed_loop_rows(args.task, controllers, ticks, rounds, seg, args.seed)
    result.update(res)
    for key, row in res["rows"].items():
        ratio = res["ratios"].get(key, {}).get("over_raw_mj_step_loop_best")
        print(f"# {key:18s} {row['us_per_tick_best']:8.2f} us/tick best "
              f"(median {row['us_per_tick_median']:.2f}, {row['x_real_time_best']:.0f}x real "
              f"time){'' if ratio is None else f', {ratio:.2f}x raw loop'}", file=sys.stderr)
    if not args.no_memory:
        rss_n = args.rss_n if args.rss_n is not None else (16 if args.quick else 1024)
        result["memory"] = memory(rss_n, 3 if args.quick else 20, SCENARIO)
        print(f"# memory: {result['memory']}", file=sys.stderr)
    result["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return result


if __name__ == "__main__":
    main()
