"""The fused single-env MuJoCo tick (``quadsmc_gym/envs/fused.py``, one compiled call per
``env.step``) gives the general path's numbers bit for bit, and steps aside whenever it cannot.

Every comparison flies the same closed loop twice in one process: once with the fused tick
(asserted to be the path taken), once with ``env.fuse_ticks = False`` (the per-component kernels
and the Python between them, themselves tested against the numpy reference elsewhere).
Observations, rewards, flags, infos (every key, dtype, shape and byte) and the controller's
status must be identical, and so must the final MuJoCo state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import assert_identical  # tests/helpers.py

import quadsmc_gym  # noqa: F401  (registers the ids)
from quadsmc_gym.control import PIDController, SMCController
from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.kernels.native import (
    AddressTable,
    call_unary,
    mj_step_address,
    native_loops,
    unary_loop_address,
)
from quadsmc_gym.world.turbulence import ChamberTurbulence

pytestmark = pytest.mark.skipif(not kernels_enabled(), reason="the fused tick is the kernels'")

HOVER = "quadsmc_gym/S500Hover-v0"


STILL = "still"  # the nominal scenario with the plant's wind field removed (plant.wind = None)


Hook = Callable[[Any, int], Any]  # (env.unwrapped, tick) -> action override or None


def _fly(fused: bool, ticks: int, env_id: str = HOVER, scenario: Any = "wind_weight",
         controller: type = SMCController, hook: Hook | None = None, seed: int = 3,
         **env_kw: Any) -> tuple[list[Any], Any, int]:
    """Closed loop of ``ticks`` ticks (reset with seed, seed + 1 after an episode end); returns
    every tick's (obs, reward, terminated, truncated, info, status), the final qpos/qvel and the
    number of ticks the fused tick handled."""
    env = gym.make(env_id, scenario="nominal" if scenario == STILL else scenario,
                   backend="mujoco", **env_kw)
    base = env.unwrapped
    base.fuse_ticks = fused
    if scenario == STILL:
        base.plant.wind = None
    ctrl = controller()
    out: list[Any] = [env.reset(seed=seed)]
    ctrl.reset(1)
    assert (base._fused is not None) is fused
    plans = [base._fused]
    for k in range(ticks):
        a = ctrl.act(base.controller_observation).reshape(4)
        if hook is not None:
            override = hook(base, k)
            if override is not None:
                a = override
        r = env.step(a)
        out.append((*r, ctrl.status()))
        if r[2] or r[3]:
            out.append(env.reset(seed=seed + 1))
            ctrl.reset(1)
            plans.append(base._fused)
    n_fused = sum(p.ticks for p in plans if p is not None)
    d = base.plant.get_data(0)
    final = (d.qpos.copy(), d.qvel.copy(), d.time)
    env.close()
    return out, final, n_fused


def _compare(ticks: int, **kw: Any) -> int:
    a, fa, n_fused = _fly(True, ticks, **kw)
    b, fb, n_general = _fly(False, ticks, **kw)
    assert n_general == 0
    assert_identical(a, b, "rollout")
    assert_identical(fa, fb, "final MuJoCo state")
    return n_fused


@pytest.mark.parametrize("scenario", ["nominal", "weight_cm", "weight_offset", "wind",
                                      "wind_weight", STILL])
def test_fused_tick_equals_the_general_path(scenario: Any) -> None:
    """Each scenario's wind field (room turbulence, fan + turbulence, none) and payload (none,
    centred, offset, whose ball swings); 600 ticks: take-off and the climb (ground effect, the
    PWM latch, the ball's string going taut)."""
    n_fused = _compare(600, scenario=scenario)
    assert n_fused == 600


def test_fused_tick_pid_figure_eight_with_reset() -> None:
    """The PID on the figure eight, with a reset after an episode end forced by a crash: the
    reset rebuilds the fused tick and the next episode is identical too."""
    def crash(base: Any, k: int) -> Any:  # left rotors full, right ones low: it rolls over
        return np.array([0.2, 1.0, 1.0, 0.2]) if 300 <= k < 400 else None

    a, _, n = _fly(True, 700, env_id="quadsmc_gym/S500Figure8-v0", controller=PIDController,
                   hook=crash)
    b, _, _ = _fly(False, 700, env_id="quadsmc_gym/S500Figure8-v0", controller=PIDController,
                   hook=crash)
    assert_identical(a, b, "rollout")
    ends = [r[4]["termination"] for r in a if len(r) == 6 and r[2]]
    assert ends and set(ends) == {"tilt"}
    assert n == 700


def test_unusual_actions_take_the_general_path_and_agree() -> None:
    """A command within the clip tolerance (clipped by the general check, then fused), a
    list, a NaN (invalid_action: the episode ends) and a command far outside."""
    def odd(base: Any, k: int) -> Any:
        if k == 100:
            return np.array([1.03, 0.5, 0.5, 0.5])  # clipped to 1.0
        if k == 101:
            return [0.5, 0.5, 0.5, 0.5]
        if k == 250:
            return np.array([np.nan, 0.5, 0.5, 0.5])
        return None

    a, fa, n = _fly(True, 400, hook=odd)
    b, fb, _ = _fly(False, 400, hook=odd)
    assert_identical(a, b, "rollout")
    assert_identical(fa, fb, "final state")
    assert a[251][4]["termination"] == "invalid_action"
    assert n == 399  # every tick but the NaN one went through the kernel


def test_a_general_tick_between_fused_ticks_keeps_the_state_in_step() -> None:
    """A tick on the general path (here the fused tick switched off for it) moves the plant's
    State and the turbulence's clock; the next fused tick picks both up."""
    def general_every_50(base: Any, k: int) -> None:
        if k % 50 == 0:
            base.__dict__["_stash"] = base._fused
            base._fused = None
        elif "_stash" in base.__dict__:
            base._fused = base.__dict__.pop("_stash")
        return None

    a, fa, n = _fly(True, 300, hook=general_every_50)
    b, fb, _ = _fly(False, 300)
    assert_identical(a, b, "rollout")
    assert_identical(fa, fb, "final state")
    assert n == 300 - 6


def test_mid_flight_changes_are_seen_or_drop_the_fused_tick() -> None:
    """An external wrench (written into the kernels' parameter block: seen by the fused tick)
    and a replaced wind field (a new object: the fused tick steps aside for the rest of the
    episode) give the general path's numbers."""
    def meddle(base: Any, k: int) -> None:
        if k == 200:
            base.plant.set_external_wrench(np.array([0.4, -0.2, 0.1]), np.array([0, 0, 0.01]))
        if k == 400:
            w = ChamberTurbulence(sigma=0.3)
            w.reset(1, seed=9)
            base.plant.wind = w
        return None

    a, fa, n = _fly(True, 500, hook=meddle)
    b, fb, _ = _fly(False, 500, hook=meddle)
    assert_identical(a, b, "rollout")
    assert_identical(fa, fb, "final state")
    assert n == 400  # after the swap: the general path


def test_domain_randomisation_rebuilds_per_episode() -> None:
    n = _compare(300, domain_randomization=True, seed=8)
    assert n == 300


@pytest.mark.parametrize("scenario", ["nominal", STILL])
def test_non_finite_state_raises_the_general_paths_error(scenario: Any) -> None:
    """A NaN in the vehicle's state: the turbulence (or, in still air, the ground-effect
    height check) refuses it, and the fused env raises what the general one raises."""
    errors = []
    for fused in (True, False):
        env = gym.make(HOVER, scenario="nominal", backend="mujoco")
        base = env.unwrapped
        base.fuse_ticks = fused
        if scenario == STILL:
            base.plant.wind = None
        env.reset(seed=0)
        for _ in range(3):
            env.step(np.full(4, 0.5))
        plant = base.plant
        plant.get_data(0).qpos[2] = np.nan
        plant._state = plant._make_state()
        with pytest.raises((ValueError, RuntimeError)) as err:
            env.step(np.full(4, 0.5))
        errors.append((type(err.value), str(err.value)))
        env.close()
    assert errors[0] == errors[1]


# ------------------------------------------------------------------ the native entry points
@pytest.mark.parametrize("ufunc, lo, hi", [(np.exp, -745.0, 709.0), (np.log, 1e-300, 1e300),
                                           (np.tanh, -20.0, 20.0)])
def test_numpy_inner_loops_are_the_ufuncs_bit_for_bit(ufunc: np.ufunc, lo: float,
                                                      hi: float) -> None:
    """The loop address read from the ufunc object is the one numpy runs: 200,000 arguments
    (log-spaced for log, so every binade is probed), in place, every length 1-17."""
    fn = unary_loop_address(ufunc)
    assert fn is not None
    rng = np.random.default_rng(7)
    x = (np.exp(rng.uniform(np.log(lo), np.log(hi), 200_000)) if ufunc is np.log
         else rng.uniform(lo, hi, 200_000))
    scratch = np.zeros(5, dtype=np.int64)
    y = x.copy()
    call_unary(fn, y, scratch)
    assert y.tobytes() == ufunc(x).tobytes()
    for size in range(1, 18):
        y = x[:size].copy()
        call_unary(fn, y, scratch)
        assert y.tobytes() == ufunc(x[:size]).tobytes()
    assert native_loops() is not None


def test_unary_loop_address_refuses_what_it_cannot_use() -> None:
    assert unary_loop_address(np.add) is None  # two inputs
    assert unary_loop_address(np.isnan) is None  # no d->d loop
    assert unary_loop_address(len) is None  # type: ignore[arg-type]


def test_mj_step_address_steps_like_the_binding() -> None:
    """The kernels' mj_step is the binding's: the same states, bit for bit."""
    from numba import njit

    from quadsmc_gym.kernels.native import call_mj_step

    @njit
    def steps(fn: int, m: int, d: int, k: int) -> None:
        for _ in range(k):
            call_mj_step(fn, m, d)

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body pos='0 0 1'><freejoint/><geom size='0.1'/></body>"
        "<geom type='plane' size='5 5 0.1'/></worldbody></mujoco>")
    d1, d2 = mujoco.MjData(model), mujoco.MjData(model)
    for _ in range(400):  # falls, hits the floor, bounces: contacts included
        mujoco.mj_step(model, d1)
    fn = mj_step_address()
    assert fn is not None
    steps(fn, model._address, d2._address, 400)
    assert d1.qpos.tobytes() == d2.qpos.tobytes() and d1.time == d2.time
    assert d1.ncon > 0 or d1.qpos[2] < 0.2


def test_address_table_checks_what_it_is_given() -> None:
    t = AddressTable(["a", "b"])
    t.put("a", np.zeros((2, 3)))
    assert t.rows[0, 1:].tolist() == [2, 3, 0] and t.missing() == ["b"]
    with pytest.raises(KeyError, match="unknown slot 'c'"):
        t.put("c", np.zeros(3))
    with pytest.raises(ValueError, match="C-contiguous"):
        t.put("b", np.zeros((3, 3))[:, 1])
    with pytest.raises(ValueError, match="float32"):
        t.put("b", np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="at most 3"):
        t.put("b", np.zeros((1, 1, 1, 1)))
