"""Single-env closed loop on MuJoCo (issue 8, target 1): ticks/s, x real time, and where the time
goes, beside the raw ``mj_step`` replay of the same scene; plus the peak RSS of a 1024-vehicle
MuJoCo vector env (target 4).

The closed loop is what :func:`quadsmc_gym.rollout` flies, without its recording:
``gym.make(ENV_ID, scenario="wind_weight", backend="mujoco")`` (the fan jet, room turbulence,
the ball on its string under the CM, VIO/IMU sensors, ground effect, 250 Hz control and
2 x 2 ms physics substeps), and every tick ``controller.act(env.unwrapped.controller_observation)``
then ``env.step(action)``, with the SMC + disturbance observer + improved mixer
(:class:`~quadsmc_gym.control.SMCController` defaults) and with the PX4-style PID.

Rows per controller:

* ``full_tick``: the closed loop above, timed over ``--ticks`` ticks (episode from its reset,
  take-off included; an episode end resets env and controller, not timed). The env takes its
  fused tick (``quadsmc_gym/envs/fused.py``: one compiled call per step); ``path`` says which
  path ran.
* ``full_tick_per_component``: the same with ``env.fuse_ticks = False``: the plant's, wind
  field's, sensors' and bookkeeping's own kernel calls and the Python between them (the same
  numbers, bit for bit).
* ``fused_kernel``: the fused tick's kernel call alone, timed inside the closed loop, and
  ``rest_of_tick_us``: the env's Python, the wrappers and the controller.
* ``layers_per_component_path``: each layer of the per-component path timed *alone*,
  replaying what the closed loop recorded:
  ``plant.step`` (a second env's plant fed the recorded commands; it flies the same states),
  ``of_which_wind`` (a copy of the wind field, taken at reset, fed the recorded clocks and
  positions), ``sensors`` (a copy of the sensor model fed the recorded truth),
  ``controller_act`` (a fresh controller fed the recorded observations) and
  ``env_bookkeeping`` (``env.step`` through the Gymnasium wrappers with the plant and the sensors
  replaced by stubs that hand back the recorded states, copied with their arrays' layout so
  that the env takes its closed-loop paths, plus ``controller_observation``: the action check,
  reference, crash test, reward, observation and info).
* ``raw_physics``: the same compiled model from the same start, ``mj_step`` x substeps per tick
  with ``ctrl = Tmax u`` of the recorded applied motor factors (no drag, wind or Python per
  substep beyond the call): the physical limit of the tick.

Usage::

    python benchmarks/bench_single_env.py                 # JSON on stdout
    python benchmarks/bench_single_env.py --out runs/bench_single_env.json
    python benchmarks/bench_single_env.py --quick         # CI smoke: few ticks, a 16-vehicle RSS
    python benchmarks/bench_single_env.py --task figure8 --controllers smc

Timings depend on the machine and its load (the JSON records both): compare rows of one run.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine  # benchmarks/_common.py

import quadsmc_gym  # noqa: F401  (registers the ids)
from quadsmc_gym.control import PIDController, SMCController

ENV_IDS = {"hover": "quadsmc_gym/S500Hover-v0", "figure8": "quadsmc_gym/S500Figure8-v0"}
SCENARIO = "wind_weight"
CONTROLLERS = {"smc": SMCController, "pid": PIDController}


def fused_kernel(task: str, ctrl_name: str, ticks: int, repeats: int,
                 seed: int = 0) -> dict[str, Any]:
    """The fused tick's one kernel call (``kernels.tick.mujoco_env_tick``: wind, loads, both
    ``mj_step``, State, sensors, bookkeeping), timed inside the closed loop (a timer around
    each call; the best of ``repeats`` runs), and what is left of the full tick: the Python of
    ``env.step`` and the controller."""
    import quadsmc_gym.envs.fused as fused_mod

    env = _make(task)
    base = env.unwrapped
    ctrl = CONTROLLERS[ctrl_name]()
    real = fused_mod._tick
    spent = [0.0]
    clock = time.perf_counter

    def timed_tick(*a: Any) -> int:
        t0 = clock()
        rc = real(*a)
        spent[0] += clock() - t0
        return rc

    fused_mod._tick = timed_tick
    best = None
    try:
        for _ in range(repeats + 1):  # the first run warms up
            env.reset(seed=seed)
            ctrl.reset(1)
            spent[0] = 0.0
            t0 = clock()
            k = 0
            while k < ticks:
                a = ctrl.act(base.controller_observation)
                _, _, te, tr, _ = env.step(a.reshape(4))
                k += 1
                if te or tr:
                    break
            total = clock() - t0
            if base._fused is None or base._fused.ticks != k:
                return {"layer": "fused_kernel", "error": "the fused tick did not run"}
            if best is None or spent[0] < best[0]:
                best = (spent[0], total, k)
    finally:
        fused_mod._tick = real
    env.close()
    assert best is not None
    kern, total, k = best
    return {"layer": "fused_kernel", **_rate(k, kern, base.control_hz),
            "rest_of_tick_us": round(1e6 * (total - kern) / k, 2),
            "note": "rest_of_tick: env.step's Python, Gymnasium's wrappers, "
                    "controller_observation and controller.act"}


def _make(task: str) -> gym.Env:
    return gym.make(ENV_IDS[task], scenario=SCENARIO, backend="mujoco")


def _rate(ticks: int, seconds: float, control_hz: float,
          runs: list[float] | None = None) -> dict[str, Any]:
    tps = ticks / seconds if seconds > 0 else 0.0
    out: dict[str, Any] = {"ticks": ticks, "seconds": round(seconds, 5),
                           "ticks_per_s": round(tps, 1),
                           "us_per_tick": round(1e6 * seconds / max(ticks, 1), 2),
                           "x_real_time": round(tps / control_hz, 2)}
    if runs is not None and len(runs) > 1:
        out["us_per_tick_all_runs"] = [round(1e6 * r / max(ticks, 1), 2) for r in runs]
    return out


def _best_of(setup: Any, items: list[Any], repeats: int, warm: int = 8) -> tuple[float, list]:
    """Best (lowest) of ``repeats`` timings of ``fn(x)`` over ``items``, ``fn = setup()`` fresh
    for every run (a layer's state from the start); one untimed warm-up run over the first
    ``warm`` items first (first-call costs: dispatch, caches)."""
    fn = setup()
    for x in items[:warm]:
        fn(x)
    runs = []
    for _ in range(repeats):
        fn = setup()
        t0 = time.perf_counter()
        for x in items:
            fn(x)
        runs.append(time.perf_counter() - t0)
    return min(runs), runs


def _copy_state(s: Any) -> Any:
    """A deep copy of a State that keeps its arrays' layout: views of one block (the compiled
    plant's and sensors' States) become views of one copied block, so that the replay takes the
    same env paths as the closed loop."""
    blocks: dict[int, np.ndarray] = {}
    fields: dict[str, Any] = {}
    for k, v in vars(s).items():
        b = v.base if isinstance(v, np.ndarray) else None
        if isinstance(b, np.ndarray) and b.base is None and b.flags.c_contiguous:
            c = blocks.setdefault(id(b), b.copy())
            off = (v.__array_interface__["data"][0] - b.__array_interface__["data"][0])
            fields[k] = np.ndarray(v.shape, v.dtype, c, off, v.strides)
        else:
            fields[k] = copy.deepcopy(v)
    out = object.__new__(type(s))
    out.__dict__.update(fields)
    return out


class _Recorder:
    """What the closed loop saw, tick by tick (for the layer replays)."""

    def __init__(self) -> None:
        self.actions: list[np.ndarray] = []
        self.obs: list[Any] = []
        self.truth: list[Any] = []
        self.estimate: list[Any] = []
        self.wind_in: list[tuple[Any, np.ndarray]] = []
        self.last_wind: list[np.ndarray] = []
        self.substeps: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # ctrl, qfrc, xfrc


def closed_loop(task: str, ctrl_name: str, ticks: int, warmup: int, repeats: int,
                seed: int = 0, fused: bool = True,
                ) -> tuple[dict[str, Any], _Recorder, dict[str, Any]]:
    """Time the full tick (best of ``repeats`` runs of ``ticks`` ticks, each from the episode's
    reset; ``fused``: the env's fused tick where it applies, else ``fuse_ticks = False``, the
    per-component path); then fly one episode again on the per-component path (the same
    numbers), recording every layer's inputs."""
    env = _make(task)
    base = env.unwrapped
    base.fuse_ticks = fused
    ctrl = CONTROLLERS[ctrl_name]()
    control_hz = base.control_hz

    def episode_start() -> None:
        env.reset(seed=seed)
        ctrl.reset(1)

    episode_start()
    for _ in range(warmup):
        a = ctrl.act(base.controller_observation)
        _, _, te, tr, _ = env.step(a.reshape(4))
        if te or tr:
            episode_start()
    runs = []
    ends = 0
    for _ in range(repeats):
        episode_start()
        elapsed = 0.0
        done = 0
        while done < ticks:
            t0 = time.perf_counter()
            n = 0
            while done + n < ticks:
                a = ctrl.act(base.controller_observation)
                _, _, te, tr, _ = env.step(a.reshape(4))
                n += 1
                if te or tr:
                    break
            elapsed += time.perf_counter() - t0
            done += n
            if done < ticks:
                ends += 1
                episode_start()
        runs.append(elapsed)
    plan = base._fused
    full = {"layer": "full_tick", **_rate(ticks, min(runs), control_hz, runs),
            "episode_ends": ends,
            "path": "fused" if plan is not None and plan.ticks > 0 else "per-component"}

    # the recording pass: one episode from reset (at most `ticks` ticks)
    base.fuse_ticks = False  # the spies below sit on the per-component path
    rec = _Recorder()
    episode_start()
    plant = base.plant
    start = {"wind": copy.deepcopy(plant.wind), "sensors": copy.deepcopy(base.sensors),
             "qpos": plant.get_data(0).qpos.copy(), "qvel": plant.get_data(0).qvel.copy(),
             "env_seed": seed}
    wind = plant.wind

    class _Spy:  # records what the plant asks the wind field (a frozen dataclass)
        def velocity(self, t: Any, pos: np.ndarray) -> np.ndarray:
            rec.wind_in.append((copy.copy(t), np.array(pos, copy=True)))
            return wind.velocity(t, pos)

        def __getattr__(self, name: str) -> Any:
            return getattr(wind, name)

    plant.wind = _Spy()
    start["data"] = copy.copy(plant.get_data(0))  # the MjData at the episode's start

    def spy_step(m: Any, d: Any) -> None:  # the inputs of every mj_step
        rec.substeps.append((d.ctrl.copy(), d.qfrc_applied.copy(), d.xfrc_applied.copy()))
        mujoco.mj_step(m, d)

    import quadsmc_gym.plant.mujoco_plant as mp

    class _MujocoSpy:  # the numpy path calls mujoco.mj_step through the plant module
        mj_step = staticmethod(spy_step)

        def __getattr__(self, name: str) -> Any:
            return getattr(mujoco, name)

    mp.mujoco = _MujocoSpy()  # type: ignore[assignment]
    if getattr(plant, "_step_fn", None) is not None:  # the compiled path's bound mj_step
        plant._step_fn = lambda: spy_step(plant.model, plant._data)
    for _ in range(ticks):
        ob = base.controller_observation
        rec.obs.append(copy.deepcopy(ob))
        a = np.asarray(ctrl.act(ob), dtype=float).reshape(4)
        rec.actions.append(a.copy())
        _, _, te, tr, _ = env.step(a)
        rec.truth.append(_copy_state(plant.state))
        rec.estimate.append(_copy_state(base._estimate))
        rec.last_wind.append(plant.last_wind)
        if te or tr:
            break
    plant.wind = wind
    mp.mujoco = mujoco
    start["final_qpos"] = plant.get_data(0).qpos.copy()
    env.close()
    return full, rec, start


class _PlantStub:
    """Hands back the recorded truth: env.step's plant with no physics."""

    def __init__(self, rec: _Recorder, real: Any) -> None:
        self._truth, self._wind = rec.truth, rec.last_wind
        self._k = 0
        self._real = real
        self.n, self.dt = 1, real.dt

    def step(self, motors: np.ndarray) -> Any:
        s = self._truth[self._k]
        self._wind_now = self._wind[self._k]
        self._k += 1
        return s

    @property
    def state(self) -> Any:
        return self._truth[max(self._k - 1, 0)]

    @property
    def last_wind(self) -> np.ndarray:
        return self._wind_now.copy()

    def __getattr__(self, name: str) -> Any:  # anything else: the real plant's
        return getattr(self._real, name)


class _SensorStub:
    def __init__(self, rec: _Recorder) -> None:
        self._est = rec.estimate
        self._k = 0

    def measure(self, state: Any, ids: Any = None) -> Any:
        e = self._est[self._k]
        self._k += 1
        return e


def layers(task: str, ctrl_name: str, rec: _Recorder, start: dict[str, Any],
           repeats: int) -> dict[str, Any]:
    """Each layer timed alone on the recorded inputs (module docstring), best of ``repeats``."""
    k = len(rec.actions)
    env = _make(task)
    base = env.unwrapped
    control_hz = base.control_hz
    seed = start["env_seed"]
    out: dict[str, Any] = {}

    def timed(name: str, setup: Any, items: list[Any]) -> None:
        best, runs = _best_of(setup, items, repeats)
        out[name] = _rate(k, best, control_hz, runs)

    # plant.step: the env's plant from the same reset, fed the recorded commands
    plant = base.plant

    def plant_setup() -> Any:
        env.reset(seed=seed)
        return plant.step

    timed("plant_step", plant_setup, [a[None, :] for a in rec.actions])
    out["plant_step"]["replay_matches_closed_loop"] = bool(
        np.array_equal(plant.state.pos, rec.truth[-1].pos))

    def wind_setup() -> Any:
        w = copy.deepcopy(start["wind"])
        return lambda tp: w.velocity(*tp)

    timed("of_which_wind", wind_setup, rec.wind_in)
    timed("sensors", lambda: copy.deepcopy(start["sensors"]).measure, rec.truth)

    def ctrl_setup() -> Any:
        ctrl = CONTROLLERS[ctrl_name]()
        ctrl.reset(1)
        return ctrl.act

    timed("controller_act", ctrl_setup, rec.obs)

    # env bookkeeping: env.step with stub plant and sensors (+ controller_observation)
    real_plant, real_sensors = base.plant, base.sensors

    def book_setup() -> Any:
        base.plant, base.sensors = real_plant, real_sensors
        env.reset(seed=seed)
        base.plant = _PlantStub(rec, real_plant)
        base.sensors = _SensorStub(rec)

        def book(a: np.ndarray) -> None:
            base.controller_observation  # noqa: B018  (what the loop reads every tick)
            env.step(a)

        return book

    timed("env_bookkeeping", book_setup, rec.actions)
    env.close()
    out["sum_of_layers_us_per_tick"] = round(sum(
        out[x]["us_per_tick"] for x in ("plant_step", "sensors", "controller_act",
                                        "env_bookkeeping")), 2)
    return out


def raw_physics(task: str, rec: _Recorder, start: dict[str, Any],
                repeats: int) -> dict[str, Any]:
    """The same physics with nothing around it: the closed loop's own ``mj_step`` inputs
    (``ctrl``, ``qfrc_applied``, ``xfrc_applied`` of every substep) replayed from its start
    ``MjData``, so the replay flies the very same states (checked). Two rows: a Python loop of
    ``mj_step`` (three array copies + the call per substep: the limit of any Python plant that
    steps per substep) and ``mujoco.rollout`` (the same steps in one C call)."""
    from mujoco import rollout

    env = _make(task)
    base = env.unwrapped
    plant = base.plant
    m = plant.model
    nsub = plant.n_substeps
    ticks = len(rec.substeps) // nsub
    step = mujoco.mj_step
    holder: dict[str, Any] = {}

    def setup() -> Any:
        d = copy.copy(start["data"])
        holder["d"] = d
        ctrl, qfrc, xfrc = d.ctrl, d.qfrc_applied, d.xfrc_applied

        def substep(x: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
            ctrl[:] = x[0]
            qfrc[:] = x[1]
            xfrc[:] = x[2]
            step(m, d)

        return substep

    best, runs = _best_of(setup, rec.substeps, repeats, warm=2 * nsub)
    same = bool(np.array_equal(holder["d"].qpos, start["final_qpos"]))
    out: dict[str, Any] = {"layer": "raw_physics", "substeps_per_tick": nsub,
                           "physics_dt_s": plant.physics_dt,
                           "mj_step_loop": {**_rate(ticks, best, base.control_hz, runs),
                                            "replay_matches_closed_loop": same}}
    # mujoco.rollout: the same inputs as control vectors, one C call
    spec = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED
            | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
    controls = np.array([np.concatenate([c, q, x.ravel()]) for c, q, x in rec.substeps])
    d0 = start["data"]
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, full))
    mujoco.mj_getState(m, d0, state0, full)
    data = mujoco.MjData(m)
    runs = []
    for _ in range(repeats + 1):  # the first run warms up
        t0 = time.perf_counter()
        states, _ = rollout.rollout(m, data, state0[None], controls[None], control_spec=spec,
                                    initial_warmstart=d0.qacc_warmstart[None])
        runs.append(time.perf_counter() - t0)
    qpos_end = states[0, -1, 1:1 + m.nq]  # FULLPHYSICS: time, qpos, qvel, ...
    out["rollout"] = {**_rate(ticks, min(runs[1:]), base.control_hz, runs[1:]),
                      "replay_matches_closed_loop": bool(np.array_equal(qpos_end,
                                                                         start["final_qpos"]))}
    out.update({k: out["mj_step_loop"][k] for k in ("ticks", "ticks_per_s", "us_per_tick",
                                                     "x_real_time")})
    env.close()
    return out


# ------------------------------------------------------------------ memory (target 4)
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
    """Run inside a fresh process: build, reset and step an N-vehicle MuJoCo vector env; peak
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
            "peak_rss_MiB": round(hwm / 1024, 1)}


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
    ap.add_argument("--quick", action="store_true", help="CI smoke run (few ticks, N = 16 RSS)")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--task", default="hover", choices=sorted(ENV_IDS))
    ap.add_argument("--controllers", default="smc,pid")
    ap.add_argument("--ticks", type=int, default=None, help="timed ticks per controller")
    ap.add_argument("--repeats", type=int, default=None,
                    help="timed runs per row, the best is reported (default 3; --quick 1)")
    ap.add_argument("--rss-n", type=int, default=None, help="vehicles of the RSS row (1024)")
    ap.add_argument("--rss-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--rss-steps", type=int, default=20, help=argparse.SUPPRESS)
    ap.add_argument("--rss-scenario", default=SCENARIO, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.rss_child is not None:
        r = rss_child(args.rss_child, args.rss_steps, args.rss_scenario)
        print(json.dumps(r))
        return r
    ticks = args.ticks if args.ticks is not None else (60 if args.quick else 3000)
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 3)
    warmup = 10 if args.quick else 200
    rss_n = args.rss_n if args.rss_n is not None else (16 if args.quick else 1024)
    from quadsmc_gym.kernels import kernels_enabled

    result: dict[str, Any] = {
        "benchmark": "bench_single_env", "env_id": ENV_IDS[args.task], "scenario": SCENARIO,
        "backend": "mujoco", "quick": args.quick, "machine": machine(),
        "kernels": "numba" if kernels_enabled() else "numpy",
        "target": "full tick >= 25k ticks/s (100x real time), within ~2x raw physics",
        "timing": "each row: the best of --repeats runs (all runs listed), after a warm-up",
        "controllers": {}}
    for name in [c for c in args.controllers.split(",") if c]:
        full, _, _ = closed_loop(args.task, name, ticks, warmup, repeats)
        general, rec, start = closed_loop(args.task, name, ticks, warmup, repeats, fused=False)
        kern = fused_kernel(args.task, name, ticks, repeats)
        lay = layers(args.task, name, rec, start, repeats)
        raw = raw_physics(args.task, rec, start, repeats)
        row = {"full_tick": full, "full_tick_per_component": general, "fused_kernel": kern,
               "layers_per_component_path": lay, "raw_physics": raw,
               "full_over_raw": round(full["us_per_tick"] / raw["us_per_tick"], 2)
               if raw["us_per_tick"] else None,
               "controller": f"{CONTROLLERS[name].__name__} (defaults: "
                             f"{'observer, ' if name == 'smc' else ''}improved mixer)"}
        result["controllers"][name] = row
        print(f"# {name}: full {full['ticks_per_s']:.0f} ticks/s ({full['x_real_time']:.1f}x "
              f"real time, {full['path']} path; per-component path "
              f"{general['x_real_time']:.1f}x), fused kernel "
              f"{kern.get('us_per_tick')} us, raw {raw['ticks_per_s']:.0f}; per-component layers:"
              f" plant {lay['plant_step']['us_per_tick']}"
              f" us (wind {lay['of_which_wind']['us_per_tick']}), sensors "
              f"{lay['sensors']['us_per_tick']}, act {lay['controller_act']['us_per_tick']}, env "
              f"{lay['env_bookkeeping']['us_per_tick']}", file=sys.stderr)
    result["memory"] = memory(rss_n, 3 if args.quick else 20, SCENARIO)
    print(f"# memory: {result['memory']}", file=sys.stderr)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return result


if __name__ == "__main__":
    main()
