"""The closed-loop driver (quadsmc_gym/closed_loop.py) and rollout on top of it."""

from __future__ import annotations

import gc
import subprocess
import sys
import weakref

import gymnasium as gym
import numpy as np
import pytest

import quadsmc_gym
from quadsmc_gym.closed_loop import fly
from quadsmc_gym.control import PIDController, SMCController
from quadsmc_gym.jit import bundle, njit
from quadsmc_gym.task import FlightTask


class _Constant:
    """A controller that commands the same motor factors every tick."""

    def __init__(self, motors) -> None:
        self.motors = np.asarray(motors, dtype=float)

    def reset(self, n: int = 1) -> None:
        self.n = n

    def act(self, obs):
        return np.broadcast_to(self.motors, (obs.state.pos.shape[0], 4)).copy()

    def status(self):
        return {}


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
@pytest.mark.parametrize("controller", [SMCController, PIDController])
def test_rollout_is_stepping_the_env_bit_for_bit(backend, controller):
    env = gym.make("quadsmc_gym/S500Hover-v1", scenario="wind_weight", backend=backend)
    log = quadsmc_gym.rollout(env, controller(), seed=4, max_steps=300)
    ctrl = controller()
    _, info = env.reset(seed=4)
    ctrl.reset(1)
    base = env.unwrapped
    rewards = [0.0]
    pos = [info["truth"]["pos"]]
    for _ in range(300):
        _, r, _, _, info = env.step(ctrl.act(base.controller_observation)[0])
        rewards.append(r)
        pos.append(info["truth"]["pos"])
    np.testing.assert_array_equal(log.pos, np.array(pos))
    np.testing.assert_array_equal(log.reward, np.array(rewards))
    np.testing.assert_array_equal(log.est_pos[-1], base.estimate.pos[0])
    np.testing.assert_array_equal(log.wind[-1], info["wind"])
    assert log.meta["steps"] == 300 and not log.crashed


def test_a_flip_ends_the_rollout_where_the_env_terminates():
    """Full thrust on the left motors only rolls the vehicle right past 60 deg: the rollout ends
    on the tick the env terminates, with the env's reason and crash reward."""
    flip = np.array([0.0, 1.0, 1.0, 0.0])   # motors 2, 3 (left): +roll (eq. 3)
    env = gym.make("quadsmc_gym/S500Hover-v1", backend="analytic",
                   trajectory_kwargs={"takeoff": False})
    log = quadsmc_gym.rollout(env, _Constant(flip), seed=0)
    env.reset(seed=0)
    k = 0
    te = False
    while not te and k < 1000:
        _, r, te, _, info = env.step(flip)
        k += 1
    assert info["termination"] == "tilt" and log.meta["termination"] == "tilt"
    assert log.meta["steps"] == k and log.crashed
    assert log.reward[-1] == r and r < -100.0
    assert log.euler[-1, 0] > np.radians(60.0)


def test_stop_all_holds_the_last_rows_and_stop_any_cuts_the_series():
    from quadsmc_gym.plant.factory import make_plant
    from quadsmc_gym.vehicle import S500
    from quadsmc_gym.world.sensors import SensorModel

    def run(stop: str):
        pl = make_plant("analytic", 2, "nominal", S500)
        pos0 = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
        st = pl.reset(seed=[1, 2], pos=pos0, motors=np.full((2, 4), S500.hover_throttle))
        sens = SensorModel.ideal()
        sens.reset(2, [1, 2])
        rows = np.zeros((401, 2, 12))
        rows[:, :, 2] = -1.0
        ctrl = _Constant([[S500.hover_throttle] * 4, [0.0, 1.0, 1.0, 0.0]])
        return fly(pl, sens, ctrl, rows, FlightTask(S500), st, ticks=400, dt=1 / 250,
                   stop=stop)

    any_ = run("any")
    assert any_.reasons == ["", "tilt"] and any_.end_tick[1] == any_.ticks
    assert any_.t.size == any_.ticks + 1 < 401
    all_ = run("all")   # vehicle 0 hovers on: nothing stops early
    assert all_.ticks == 400 and all_.t.size == 401
    k = int(all_.end_tick[1])
    assert k == any_.ticks
    # after its crash, vehicle 1 is commanded 0 and keeps falling; vehicle 0 is untouched
    np.testing.assert_array_equal(all_.cmd[k + 1:, 1], 0.0)
    np.testing.assert_array_equal(all_.truth["pos"][: k + 1], any_.truth["pos"])
    # (open loop at the hover throttle: within 5 cm after 1.6 s; vehicle 1 fell)
    assert abs(all_.truth["pos"][-1, 0, 2] + 1.0) < 0.05
    assert all_.truth["pos"][-1, 1, 2] > -0.5


@pytest.mark.slow  # a fresh interpreter imports the package and flies
def test_same_seed_same_log_in_a_fresh_process():
    code = ("import gymnasium as gym, hashlib, numpy as np, quadsmc_gym\n"
            "from quadsmc_gym.control import SMCController\n"
            "env = gym.make('quadsmc_gym/S500Figure8-v1', scenario='wind_weight')\n"
            "log = quadsmc_gym.rollout(env, SMCController(), seed=11, max_steps=400)\n"
            "a = np.concatenate([log.pos.ravel(), log.motors.ravel(), log.est_pos.ravel()])\n"
            "print(hashlib.sha256(a.tobytes()).hexdigest())\n")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout.strip() for _ in range(2)]
    env = gym.make("quadsmc_gym/S500Figure8-v1", scenario="wind_weight")
    log = quadsmc_gym.rollout(env, SMCController(), seed=11, max_steps=400)
    import hashlib

    here = hashlib.sha256(np.concatenate([log.pos.ravel(), log.motors.ravel(),
                                          log.est_pos.ravel()]).tobytes()).hexdigest()
    assert runs[0] == runs[1] == here


def test_bad_reference_rows_are_refused():
    from quadsmc_gym.plant.factory import make_plant
    from quadsmc_gym.vehicle import S500
    from quadsmc_gym.world.sensors import SensorModel

    pl = make_plant("analytic", 2, "nominal", S500)
    st = pl.reset(seed=[0, 1])
    with pytest.raises(ValueError, match="ref_rows must have shape"):
        fly(pl, SensorModel.ideal(), _Constant([0.0] * 4), np.zeros((5, 3, 12)),
            FlightTask(S500), st, ticks=4, dt=0.004)
    with pytest.raises(ValueError, match="stop"):
        fly(pl, SensorModel.ideal(), _Constant([0.0] * 4), np.zeros((5, 1, 12)),
            FlightTask(S500), st, ticks=4, dt=0.004, stop="never")


@pytest.mark.slow  # flights under NUMBA_DISABLE_JIT=1 (plain Python)
@pytest.mark.parametrize("world", ["ideal", "lab"])
def test_the_debugging_path_runs_the_same_code_to_the_same_numbers(world):
    """``NUMBA_DISABLE_JIT=1`` runs every per-tick function as Python (pdb, coverage): the same
    flights (``rollout`` and an ``env.step`` + ``act`` loop) on both plants with both
    controllers (40 ticks each, in a subprocess): bit for bit
    in the ideal world; in the lab world within 1e-12 m, m/s (the analytic plant's lab tick,
    compiled, differs from its Python run in the last bit of values near 1e-17 after take-off,
    from code generation, not from a second implementation)."""
    code = ("import gymnasium as gym, numpy as np, quadsmc_gym, sys, warnings\n"
            "from quadsmc_gym.control import SMCController, PIDController\n"
            "parts = []\n"
            "for be in ('analytic', 'mujoco'):\n"
            "    for C in (SMCController, PIDController):\n"
            "        env = gym.make('quadsmc_gym/S500Hover-v1', scenario='wind_weight',\n"
            f"                       backend=be, world={world!r})\n"
            "        log = quadsmc_gym.rollout(env, C(), seed=0, max_steps=40)\n"
            "        parts += [log.pos.ravel(), log.vel.ravel(), log.motors.ravel(),\n"
            "                  log.est_pos.ravel()]\n"
            "        c = C(); env.reset(seed=1); c.reset(1)\n"  # env.step + act, live inputs
            "        for _ in range(40):\n"
            "            o, _, _, _, info = env.step(c.act(env.unwrapped.controller_observation))\n"
            "            parts += [o['state'], info['truth']['pos'], c.status()['pwm'].ravel()]\n"
            "np.save(sys.argv[1], np.concatenate(parts))\n")
    import os
    import tempfile

    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for jit_off in ("1", "0"):
            env = dict(os.environ, NUMBA_DISABLE_JIT=jit_off)
            path = os.path.join(tmp, f"jit_off_{jit_off}.npy")
            out = subprocess.run([sys.executable, "-c", code, path], capture_output=True,
                                 text=True, env=env, timeout=600)
            assert out.returncode == 0, out.stderr[-2000:]
            assert "Warning" not in out.stderr, out.stderr[-2000:]
            runs.append(np.load(path))
    if world == "ideal":
        np.testing.assert_array_equal(runs[0], runs[1])
    else:
        np.testing.assert_allclose(runs[0], runs[1], rtol=0.0, atol=1e-12)


@pytest.mark.slow  # two fresh interpreters compose and fly
def test_a_second_process_loads_the_composed_programs_from_the_cache():
    """The driver's compositions are closures over the components' compiled functions; their
    cache key must not change between processes (quadsmc_gym/jit.py), or every process compiles
    them again and the cache grows by a file per process."""
    code = ("import gymnasium as gym, quadsmc_gym\n"
            "from quadsmc_gym.closed_loop import _PROGRAMS\n"
            "from quadsmc_gym.control import SMCController\n"
            "env = gym.make('quadsmc_gym/S500Hover-v1', scenario='wind_weight')\n"
            "quadsmc_gym.rollout(env, SMCController(), seed=0, max_steps=5)\n"
            "c = SMCController(); env.reset(seed=0); c.reset(1)\n"
            "env.step(c.act(env.unwrapped.controller_observation))\n"
            "fns = [f for p in _PROGRAMS.values() for f in (p if isinstance(p, tuple) else (p,))]\n"
            "hits = sum(sum(f.stats.cache_hits.values()) for f in fns)\n"
            "misses = sum(sum(f.stats.cache_misses.values()) for f in fns)\n"
            "print(len(fns), hits, misses)\n")
    runs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, out.stderr[-2000:]
        runs.append([int(x) for x in out.stdout.split()])
    n_programs, hits, misses = runs[1]
    assert n_programs >= 6  # the plant phases, the rollout's tick/last, the env's begin/finish
    # every program called from Python was loaded (the phases are only called from the others)
    assert misses == 0 and hits >= n_programs - 2, runs


@njit
def _add_step(b):  # type: ignore[no-untyped-def]
    """Add the bundle's step to its array and count the call in its record; the array's sum."""
    a, (rec,), step = b.items
    for i in range(a.shape[0]):
        a[i] += step
    rec[0].calls += 1.0
    return a.sum()


def test_a_bundle_hands_its_arrays_by_reference_and_keeps_them_alive():
    """The compiled programs read and write a flight's arrays through one bundle
    (quadsmc_gym/jit.py): writes land in the caller's arrays, and the bundle alone keeps them
    alive (the programs hold only the bundle)."""
    a = np.zeros(3)
    rec = np.zeros(1, np.dtype([("calls", np.float64)]))
    b = bundle(a, (rec,), 2.5)
    assert _add_step(b) == 7.5
    np.testing.assert_array_equal(a, [2.5, 2.5, 2.5])
    assert rec["calls"][0] == 1.0
    alive = weakref.ref(a)
    del a
    gc.collect()
    assert alive() is not None
    assert _add_step(b) == 15.0
    del b
    gc.collect()
    assert alive() is None
