"""The single env's per-tick fast paths (issue 8, target 1) give the general path's numbers, bit
for bit: the fused env tick (``envs/fused.py``: the whole tick in one kernel call; its own tests
are in ``tests/test_fused_tick.py``), the fused fan + turbulence wind, the trusted controller
observation (no field checks), the compiled tick record (outcome, observation and info in one
kernel call), the plain-object Reference and the direct action accept.

The main test flies 2000-tick closed loops (SMC + observer and PID, ``wind_weight`` scenario,
MuJoCo, a reset mid-flight included) twice in one process: with the fast paths, and with them
switched off (the code that ran before they existed, still the fallback). Observations,
rewards, flags, infos (every key, type, dtype, shape and byte) and controller status must be
identical. A pinned digest of the same rollouts, recorded before the fast paths were written,
is checked too where the numeric stack is the one it was recorded on.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.metadata as md
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from helpers import assert_identical  # tests/helpers.py

import quadsmc_gym  # noqa: F401  (registers the ids)
import quadsmc_gym.envs.flight as flight
import quadsmc_gym.world.wind as wind_mod
from quadsmc_gym.control import PIDController, SMCController
from quadsmc_gym.control.base import gather_observation
from quadsmc_gym.contracts import Observation
from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.kernels import mujoco as km
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.turbulence import ChamberTurbulence

pytestmark = pytest.mark.skipif(not kernels_enabled(), reason="the fast paths are the kernels'")

ENV_ID = "quadsmc_gym/S500Hover-v0"
CONTROLLERS = {"smc": SMCController, "pid": PIDController}

# sha256 of _flat() of the rollouts of _rollout(name, 2000) (seed 3; no episode end), recorded
# on the code before the fast paths (commit e00150f) with this stack:
PINNED_STACK = {"numpy": "2.4.6", "mujoco": "4.0.1", "numba": "0.68.1"}
PINNED = {"smc": "06adb8789c704bae51231f35e570ad25a99927c384364de06f7d7280f3b8b760",
          "pid": "8e8347faf836edd23dd62e6464d1d82bd6585fb8317cd74f2f3e3f30dc188af9"}


def _flat(x: Any, out: list[np.ndarray]) -> None:
    """Everything of a tick's output as float arrays (dict keys and strings as their bytes)."""
    if isinstance(x, dict):
        for k in sorted(x):
            out.append(np.frombuffer(k.encode(), dtype=np.uint8).astype(float))
            _flat(x[k], out)
    elif x is None:
        out.append(np.array([-12345.0]))
    elif isinstance(x, str):
        out.append(np.frombuffer(x.encode(), dtype=np.uint8).astype(float))
    else:
        out.append(np.asarray(x, dtype=float).ravel())


def _rollout(name: str, ticks: int, fast: bool, monkeypatch: pytest.MonkeyPatch | None = None,
             keep: bool = False, reset_at: int | None = None) -> tuple[np.ndarray, list[Any]]:
    """Fly ``ticks`` closed-loop ticks (reset seed 3, then 4 after an episode end or at tick
    ``reset_at``); returns the flattened outputs and (keep) every tick's (obs, reward,
    terminated, truncated, info, status)."""
    if not fast:
        assert monkeypatch is not None
        monkeypatch.setattr(wind_mod, "_fusable", lambda fan, turb: False)
        monkeypatch.setattr(flight, "_REF_PLAIN", False)
    env = gym.make(ENV_ID, scenario="wind_weight", backend="mujoco")
    base = env.unwrapped
    base.fuse_ticks = fast  # the fused tick (one kernel call per step) is the fastest path
    ctrl = CONTROLLERS[name]()

    def reset(seed: int) -> tuple[Any, Any]:
        r = env.reset(seed=seed)
        assert (base._fused is not None) is fast
        if not fast:  # the general path: checked observations, no tick record, numpy accept
            base._trust_obs = False
            base._fast_actions = False
        ctrl.reset(1)
        return r

    parts: list[np.ndarray] = []
    kept: list[Any] = []
    obs, info = reset(3)
    _flat(obs, parts)
    _flat(info, parts)
    kept.append((obs, info))
    ends = 0
    for k in range(ticks):
        if k == reset_at:
            ends += 1
            obs, info = reset(4)
            _flat(obs, parts)
            _flat(info, parts)
            kept.append((obs, info))
        ob = base.controller_observation
        assert ("_gathered" in ob.__dict__) is fast  # the path under test is the one taken
        a = ctrl.act(ob)
        obs, r, te, tr, info = env.step(a.reshape(4))
        assert (obs["state"].base is not None
                and obs["state"].base.shape == (1, km.TICK_COLS)) is fast
        st = ctrl.status()
        for x in (obs, info, r, float(te), float(tr), st):
            _flat(x, parts)
        if keep:
            kept.append((obs, r, te, tr, info, st))
        if te or tr:
            ends += 1
            obs, info = reset(4)
    env.close()
    assert reset_at is None or ends >= 1
    return np.concatenate(parts), kept


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_rollout_fast_equals_general_path(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    fast, kf = _rollout(name, 2000, True, keep=True, reset_at=1500)
    with monkeypatch.context() as mp:
        slow, ks = _rollout(name, 2000, False, mp, keep=True, reset_at=1500)
    assert fast.tobytes() == slow.tobytes()
    assert len(kf) == len(ks)
    for k, (a, b) in enumerate(zip(kf, ks, strict=True)):
        assert_identical(a, b, f"tick {k}")
    # the outputs are fresh: nothing handed out aliases the env's state or a later tick's
    obs, _, _, _, info, _ = kf[-1]
    assert not np.shares_memory(obs["state"], kf[-2][0]["state"])
    assert not np.shares_memory(info["truth"]["pos"], kf[-2][4]["truth"]["pos"])


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_rollout_matches_the_pinned_digest(name: str) -> None:
    """The 2000-tick rollout as before the fast paths existed (this stack only: numbers from
    other numpy / MuJoCo builds may differ in the last bit)."""
    from numpy._core._multiarray_umath import __cpu_features__

    stack = {k: md.version(k) for k in PINNED_STACK}
    # numpy's SVML transcendentals (AVX-512 SKX builds) round differently from its fallback
    stack_cpu = bool(__cpu_features__.get("AVX512_SKX"))
    if stack != PINNED_STACK or not stack_cpu:
        pytest.skip(f"digest recorded with {PINNED_STACK} on an AVX512_SKX CPU; this is "
                    f"{stack}, AVX512_SKX={stack_cpu}")
    v, _ = _rollout(name, 2000, True)
    assert hashlib.sha256(v.tobytes()).hexdigest() == PINNED[name]


def test_fused_wind_equals_the_sum() -> None:
    """fan + ChamberTurbulence(jet=fan): one compiled pass, the numbers of the field-by-field
    sum (random positions, float and per-vehicle times, the fan's spin-up, off and on again;
    N = 1 and 7; the turbulence's state carries on identically)."""
    rng = np.random.default_rng(5)
    fan = FanJet(t_on=0.2, t_off=0.9, ramp_time=0.1)
    for n in (1, 7):
        fused = fan + ChamberTurbulence(jet=fan)
        plain = copy.deepcopy(fused)
        fused.reset(n, seed=11)
        plain.reset(n, seed=11)
        assert wind_mod._fusable(*fused.fields)
        for k in range(300):
            pos = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n),
                                   rng.uniform(-2.2, 0, n)])
            t: Any = 0.004 * k
            if k % 3 == 1:
                t = 0.004 * k + np.zeros(n)
            v = fused.velocity(t, pos)
            w = np.zeros_like(pos)
            for f in plain.fields:
                w += f.velocity(t, pos)
            assert v.tobytes() == w.tobytes(), (n, k)
        a, b = fused.fields[1], plain.fields[1]
        assert a._room.xi.tobytes() == b._room.xi.tobytes()
        assert a._jet.xi.tobytes() == b._jet.xi.tobytes()


def test_fused_wind_keeps_the_errors() -> None:
    fan = FanJet()
    w = fan + ChamberTurbulence(jet=fan)
    w.reset(1, seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        w.velocity(0.0, np.array([[np.nan, 0.0, -1.0]]))
    with pytest.raises(ValueError):
        w.velocity(0.0, np.zeros((1, 2)))
    w.velocity(1.0, np.array([[0.0, 0.0, -1.0]]))
    with pytest.raises(ValueError, match="backwards"):
        w.velocity(0.5, np.array([[0.0, 0.0, -1.0]]))
    # a turbulence around another fan is summed field by field (the fusion needs `jet is fan`)
    other = FanJet(speed_at_target=2.0)
    mixed = other + ChamberTurbulence(jet=fan)
    plain = copy.deepcopy(mixed)
    mixed.reset(1, seed=3)
    plain.reset(1, seed=3)
    p = np.array([[0.1, 0.2, -1.0]])
    want = plain.fields[0].velocity(0.5, p) + plain.fields[1].velocity(0.5, p)
    assert mixed.velocity(0.5, p).tobytes() == (np.zeros((1, 3)) + want).tobytes()


def test_trusted_observation_is_what_the_checks_give() -> None:
    env = gym.make(ENV_ID, scenario="wind_weight", backend="mujoco")
    base = env.unwrapped
    env.reset(seed=1)
    env.step(np.full(4, 0.3))
    ob = base.controller_observation
    assert "_gathered" in ob.__dict__  # the env's own estimate: trusted
    fast = gather_observation(ob, 1)
    plain = Observation(state=ob.state, ref=ob.ref, motors=ob.motors)  # an equal, untrusted
    assert plain == ob and "_gathered" not in plain.__dict__
    checked = gather_observation(plain, 1)
    assert len(fast) == len(checked)
    for a, b in zip(fast, checked, strict=True):
        assert type(a) is type(b)
        if isinstance(a, np.ndarray):
            assert a is b  # no copy either way: the very arrays
            assert a.flags.c_contiguous and a.dtype == np.float64
        else:
            assert a == b
    # a wrong vehicle count is still refused
    with pytest.raises(ValueError, match="reset for 2"):
        gather_observation(ob, 2)
    # user-built observations keep every check
    bad = Observation(state=ob.state, ref=ob.ref, motors=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="motors"):
        gather_observation(bad, 1)
    # deepcopy / pickle keep a consistent observation
    cp = copy.deepcopy(ob)
    for a, b in zip(gather_observation(cp, 1), checked, strict=True):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    env.close()


def test_tick_record_is_outcome_observation_and_copies() -> None:
    rng = np.random.default_rng(2)
    book = flight.FlightBook(flight.flight_setup())
    for n in (1, 3):
        truth = rng.normal(size=(6, n, 3))
        truth[0, :, 2] = -1.0
        tm = rng.uniform(0, 1, (n, 4))
        est = rng.normal(size=(4, n, 3)) * 50
        est[0, 0, 1] = np.nan
        em = rng.uniform(-0.5, 1.5, (n, 4))
        rows = rng.normal(size=(n, 12)) * 30
        cmd = rng.uniform(0, 1, (n, 4))
        wind = rng.normal(size=(n, 3))
        out = np.empty((n, km.TICK_COLS))
        km.flight_tick_record(truth, tm, est, em, rows, cmd, wind, book._cfg, book._high, out)
        o5 = np.empty((5, n))
        km.flight_outcome(truth[0], truth[1], truth[2], truth[3], tm, rows, cmd, book._cfg, o5)
        s, r, m = np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 4))
        km.flight_observation(est[0], est[1], est[2], est[3], em, rows, book._high, s, r, m)
        want = np.concatenate([o5.T, s, r, m, truth[:4].transpose(1, 0, 2).reshape(n, 12), rows,
                               cmd, tm, wind, truth[4], truth[5]], axis=1)
        assert out.tobytes() == want.tobytes()
