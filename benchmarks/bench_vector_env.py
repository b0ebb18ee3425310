"""Benchmark of the native vector env: steps/s for num_envs = 1, 64, 1024 on both backends.

Each configuration builds ``gym.make_vec("quadsmc_gym/S500Hover-v1", num_envs=N,
vectorization_mode="vector_entry_point", backend=...)`` in the default scenario (``nominal``:
room turbulence, VIO/IMU sensor noise), resets it with a seed, and steps it for a time budget
with (a) a fixed motor command (the hover throttle on every motor) and (b) random actions drawn
beforehand (uniform in the action space; they crash vehicles, so autoresets are part of the
work). Reported: vector steps per second and sub-env steps per second (N x vector steps/s).
As references: the single env (``gym.make``), Gymnasium's ``SyncVectorEnv`` of N single envs
(N <= 64), and for MuJoCo the raw physics of the same scene and states
(:func:`bench_raw_mujoco`: the plant's own ``mj_step`` inputs replayed with ``mujoco.batch`` /
``mj_step`` and nothing else, beside the vector env timed over the same window:
``fraction_of_raw``).

Usage::

    python benchmarks/bench_vector_env.py                 # full table, JSON on stdout
    python benchmarks/bench_vector_env.py --out bench.json
    python benchmarks/bench_vector_env.py --quick         # CI smoke: N = 1, 8, a few steps
    python benchmarks/bench_vector_env.py --profile mujoco:1024   # cProfile of the step

Timings depend on the machine and its load (the JSON records both): compare rows of one run.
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

import gymnasium as gym
import numpy as np
from _common import machine, package_info  # benchmarks/_common.py

import quadsmc_gym  # noqa: F401  (registers the ids)
from quadsmc_gym.vehicle import S500

ENV_ID = "quadsmc_gym/S500Hover-v1"


def _actions(kind: str, n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "fixed":
        return np.full((count, n, 4), S500.hover_throttle)
    return rng.uniform(0.0, 1.0, (count, n, 4))


def time_env(step: Any, actions: np.ndarray, budget_s: float, min_steps: int,
             warmup: int = 3) -> tuple[int, float]:
    """Call ``step(actions[k])`` for at least ``min_steps`` and until ``budget_s`` s have
    passed (or the actions run out); returns (steps, seconds)."""
    for k in range(min(warmup, len(actions))):
        step(actions[k])
    t0 = time.perf_counter()
    k = 0
    while k < len(actions):
        step(actions[k])
        k += 1
        if k >= min_steps and time.perf_counter() - t0 >= budget_s:
            break
    return k, time.perf_counter() - t0


def bench_vector(backend: str, n: int, kind: str, budget_s: float, min_steps: int,
                 max_steps: int) -> dict[str, Any]:
    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                       backend=backend)
    t0 = time.perf_counter()
    env.reset(seed=0)
    reset_s = time.perf_counter() - t0
    acts = _actions(kind, n, max_steps, np.random.default_rng(1))
    ended = [0]

    def step(a: np.ndarray) -> None:
        _, _, te, tr, _ = env.step(a)
        ended[0] += int(np.count_nonzero(te | tr))

    steps, secs = time_env(step, acts, budget_s, min_steps)
    env.close()
    return {"kind": "vector_entry_point", "backend": backend, "num_envs": n, "actions": kind,
            "steps": steps, "seconds": round(secs, 4),
            "vector_steps_per_s": round(steps / secs, 2),
            "env_steps_per_s": round(n * steps / secs, 1),
            "us_per_env_step": round(1e6 * secs / (n * steps), 2),
            "episodes_ended": ended[0], "reset_s": round(reset_s, 4)}


def _record(plant: Any, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every vehicle's ``qpos``, ``qvel``, ``ctrl``, ``qfrc_applied`` and ``xfrc_applied`` now,
    through the plant's public ``get_data(i)`` (N, ...)."""
    ds = [plant.get_data(i) for i in range(n)]
    return tuple(np.array([getattr(d, f) for d in ds])  # type: ignore[return-value]
                 for f in ("qpos", "qvel", "ctrl", "qfrc_applied", "xfrc_applied"))


def bench_raw_mujoco(n: int, steps: int, warmup: int = 3, rounds: int = 3,
                     max_reads: int = 10_000) -> dict[str, Any]:
    """The physics limit of a fixed-action MuJoCo row, over one window of ``steps`` vector
    steps after ``warmup`` (the timed row's window: same scene, same states), measured in
    ``rounds`` interleaved rounds (vector window, then each raw replay; a shared machine's load
    moves every figure by 10-30 % between runs, so the ratio is taken per round and its median
    reported as ``fraction_of_raw``; the rates are the rounds' medians, all rounds listed):

    * ``vector_same_window``: the vector env timed over exactly that window;
    * ``raw_per_substep``: the plant's own inputs in that window (``ctrl``, ``qfrc_applied``,
      ``xfrc_applied`` of every vehicle, read from a twin env through the plant's public
      ``get_data(i)`` after a tick: that tick's last substep's inputs) replayed from the
      window's start state, written before every substep, one ``Batch.step()`` per substep
      (``mj_step`` for N = 1), nothing else. ``get_data`` copies a vehicle's model and data
      (about 1 ms at N > 1), so the inputs are read every ``record_every`` ticks (at most
      ``max_reads`` reads in all; every tick for small N) and held in between: the fixed-action
      window is open loop, its inputs change slowly, and ``mj_step``'s cost does not depend on
      their values;
    * ``raw_nstep``: the same inputs written once per tick, one ``Batch.step(nstep=substeps)``
      per tick (N > 1).

    ``fraction_of_raw`` divides by ``raw_per_substep`` of the same round (the same substeps,
    the target's measure), ``fraction_of_raw_nstep`` by ``raw_nstep`` (fewer calls).
    Only public API: ``env.unwrapped.plants[0]`` (``model``, ``n_substeps``, ``get_data``) and
    ``mujoco.*``; the vehicles' own model values (domain randomisation) are not replayed."""
    import mujoco

    a = np.full((n, 4), S500.hover_throttle)

    def make() -> Any:
        env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                           backend="mujoco")
        env.reset(seed=0)
        for _ in range(warmup):
            env.step(a)
        return env

    def vector_window() -> float:
        env = make()
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(a)
        secs = time.perf_counter() - t0
        env.close()
        return secs

    env = make()  # the twin: record the plant's inputs of every tick of the window
    plants = env.unwrapped.plants
    if len(plants) != 1:
        raise RuntimeError(f"the replay expects one plant, the env has {len(plants)}")
    plant = plants[0]
    m, nsub = plant.model, int(plant.n_substeps)
    every = max(1, -(-steps // max(1, max_reads // n - 1)))  # ceil: the reads' budget
    q0, v0, c0, f0, x0 = _record(plant, n)
    inputs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    held = (c0, f0, x0)
    for k in range(steps):
        env.step(a)
        if k % every == 0:
            held = _record(plant, n)[2:]
        inputs.append(held)
    env.close()
    out: dict[str, Any] = {"kind": "raw mujoco", "backend": "mujoco", "num_envs": n,
                           "actions": "fixed (replayed)", "steps": steps, "substeps": nsub,
                           "warmup_steps": warmup, "rounds": rounds, "record_every": every}
    from mujoco.batch import Batch

    def raw(label: str) -> float:
        if n == 1:
            d = mujoco.MjData(m)
            d.qpos[:], d.qvel[:] = q0[0], v0[0]
            ctrl, qfrc, xfrc = d.ctrl, d.qfrc_applied, d.xfrc_applied
            t0 = time.perf_counter()
            for c, q, x in inputs:
                for _ in range(nsub):
                    ctrl[:] = c[0]
                    qfrc[:] = q[0]
                    xfrc[:] = x[0]
                    mujoco.mj_step(m, d)
            return time.perf_counter() - t0
        b = Batch(m, n, 0)
        qpos, qvel, ctrl, qfrc, xfrc = (b.bind(f) for f in ("qpos", "qvel", "ctrl",
                                                            "qfrc_applied", "xfrc_applied"))
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos[:], qvel[:] = q0, v0
        t0 = time.perf_counter()
        if label == "raw_per_substep":
            for c, q, x in inputs:
                for _ in range(nsub):
                    ctrl[:] = c
                    qfrc[:] = q
                    xfrc[:] = x
                    b.step()
        else:
            for c, q, x in inputs:
                ctrl[:] = c
                qfrc[:] = q
                xfrc[:] = x
                b.step(nstep=nsub)
        return time.perf_counter() - t0

    labels = ["vector_same_window", "raw_per_substep"] + ([] if n == 1 else ["raw_nstep"])
    secs: dict[str, list[float]] = {k: [] for k in labels}
    fractions: dict[str, list[float]] = {label: [] for label in labels[1:]}
    for _ in range(rounds):
        secs["vector_same_window"].append(vector_window())
        for label in labels[1:]:
            secs[label].append(raw(label))
            fractions[label].append(secs[label][-1] / secs["vector_same_window"][-1])
    for label in labels:
        med = float(np.median(secs[label]))
        out[f"{label}_env_steps_per_s"] = round(n * steps / med, 1)
        out[f"{label}_us_per_env_step"] = round(1e6 * med / (n * steps), 2)
        out[f"{label}_env_steps_per_s_rounds"] = [round(n * steps / x, 1) for x in secs[label]]
    for label, fr in fractions.items():
        key = "fraction_of_raw" if label == "raw_per_substep" else f"fraction_of_{label}"
        out[key] = round(float(np.median(fr)), 3)
        out[f"{key}_rounds"] = [round(f, 3) for f in fr]
    out["target"] = "fraction_of_raw >= 0.85 at N = 1024"
    return out


def bench_single(backend: str, kind: str, budget_s: float, min_steps: int,
                 max_steps: int) -> dict[str, Any]:
    env = gym.make(ENV_ID, backend=backend)
    env.reset(seed=0)
    acts = _actions(kind, 1, max_steps, np.random.default_rng(1))[:, 0]

    def step(a: np.ndarray) -> None:
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()

    steps, secs = time_env(step, acts, budget_s, min_steps)
    env.close()
    return {"kind": "single (gym.make)", "backend": backend, "num_envs": 1, "actions": kind,
            "steps": steps, "seconds": round(secs, 4),
            "vector_steps_per_s": round(steps / secs, 2),
            "env_steps_per_s": round(steps / secs, 1),
            "us_per_env_step": round(1e6 * secs / steps, 2)}


def bench_sync(backend: str, n: int, kind: str, budget_s: float, min_steps: int,
               max_steps: int) -> dict[str, Any]:
    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", backend=backend)
    env.reset(seed=0)
    acts = _actions(kind, n, max_steps, np.random.default_rng(1))
    steps, secs = time_env(env.step, acts, budget_s, min_steps)
    env.close()
    return {"kind": "SyncVectorEnv", "backend": backend, "num_envs": n, "actions": kind,
            "steps": steps, "seconds": round(secs, 4),
            "vector_steps_per_s": round(steps / secs, 2),
            "env_steps_per_s": round(n * steps / secs, 1),
            "us_per_env_step": round(1e6 * secs / (n * steps), 2)}


def profile_step(backend: str, n: int, steps: int, top: int = 25) -> dict[str, Any]:
    """cProfile of ``steps`` vector steps (fixed command); the top functions by own time."""
    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                       backend=backend)
    env.reset(seed=0)
    a = np.full((n, 4), S500.hover_throttle)
    for _ in range(3):
        env.step(a)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(steps):
        env.step(a)
    prof.disable()
    env.close()
    st = pstats.Stats(prof)
    total = st.total_tt  # type: ignore[attr-defined]
    rows = []
    for (fname, line, func), (_cc, nc, tt, ct, _callers) in st.stats.items():  # type: ignore
        rows.append({"function": f"{os.path.basename(fname)}:{line}({func})", "calls": nc,
                     "tottime_s": round(tt, 4), "cumtime_s": round(ct, 4),
                     "tottime_pct": round(100 * tt / total, 1) if total else 0.0})
    rows.sort(key=lambda r: r["tottime_s"], reverse=True)
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(top)
    print(buf.getvalue(), file=sys.stderr)
    return {"backend": backend, "num_envs": n, "steps": steps,
            "us_per_vector_step": round(1e6 * total / steps, 1), "top_by_tottime": rows[:top]}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    global ENV_ID
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke run (N = 1, 8; few steps)")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--backends", default="analytic,mujoco")
    ap.add_argument("--num-envs", default=None, help="comma list (default 1,64,1024)")
    ap.add_argument("--budget", type=float, default=None, help="seconds per configuration")
    ap.add_argument("--no-baselines", action="store_true", help="skip single / Sync rows")
    ap.add_argument("--profile", default=None,
                    help="backend:num_envs[,backend:num_envs] to cProfile (e.g. mujoco:1024)")
    ap.add_argument("--env-id", default=ENV_ID,
                    help=f"the registered id (default {ENV_ID}, the lab world; "
                         "quadsmc_gym/S500Hover-v0 flies the ideal world)")
    args = ap.parse_args(argv)
    ENV_ID = args.env_id
    backends = [b for b in args.backends.split(",") if b]
    if args.num_envs:
        sizes = [int(x) for x in args.num_envs.split(",")]
    else:
        sizes = [1, 8] if args.quick else [1, 64, 1024]
    budget = args.budget if args.budget is not None else (0.2 if args.quick else 3.0)
    min_steps = 3 if args.quick else 20
    max_steps = 20 if args.quick else 4000
    result: dict[str, Any] = {"benchmark": "bench_vector_env", "env_id": ENV_ID,
                              "scenario": "nominal", "machine": machine(),
                              "package": package_info(),
                              "budget_s_per_config": budget, "quick": args.quick, "rows": []}
    for backend in backends:
        for kind in ("fixed", "random"):
            if not args.no_baselines:
                result["rows"].append(bench_single(backend, kind, budget, min_steps, max_steps))
            for n in sizes:
                result["rows"].append(bench_vector(backend, n, kind, budget, min_steps,
                                                   max_steps))
                vec = result["rows"][-1]
                if not args.no_baselines and 1 < n <= 64 and not args.quick:
                    result["rows"].append(bench_sync(backend, n, kind, budget, min_steps,
                                                     max_steps))
                if backend == "mujoco" and kind == "fixed":
                    raw = bench_raw_mujoco(n, min(vec["steps"], 3 if args.quick else 300),
                                           rounds=1 if args.quick else 5)
                    result["rows"].append(raw)
                print(json.dumps(result["rows"][-1]), file=sys.stderr)
    if args.profile:
        result["profiles"] = []
        for spec in args.profile.split(","):
            b, n = spec.split(":")
            result["profiles"].append(profile_step(b, int(n), 5 if args.quick else 100))
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return result


if __name__ == "__main__":
    main()
