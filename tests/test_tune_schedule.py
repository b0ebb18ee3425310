"""Online gain scheduling: every scheduled set is stabilising, state survives a gain change."""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control import SMCController, SMCGains, default_smc_gains
from quadsmc_gym.trajectories import hover
from quadsmc_gym.tune.batchflight import make_tuning_plant
from quadsmc_gym.tune.schedule import (
    UNSCHEDULED,
    GainSchedulingEnv,
    ScheduledSMC,
    evaluate_schedule,
    scheduled_mask,
)
from quadsmc_gym.world.scenarios import get_scenario

SHORT = {"trajectory_kwargs": {"hold_s": 1.0}}  # 1 s hover episodes: 10 decisions


def test_env_passes_the_gymnasium_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    check_env(GainSchedulingEnv(**SHORT), skip_render_check=True)


def test_every_scheduled_gain_set_is_stabilising() -> None:
    env = GainSchedulingEnv(scale=1.0, **SHORT)
    rng = np.random.default_rng(0)
    v = env.vehicle
    for a in [-np.ones(env.m), np.ones(env.m), *rng.uniform(-1, 1, (20, env.m))]:
        g = env.gains_for(a)
        g.check()
        assert np.allclose(g.k4, g.a2 * v.m / (4 * v.Tmax), rtol=1e-12)
        assert np.allclose(g.k8, g.a4 * v.Jz / (4 * v.Qmax), rtol=1e-12)
        assert np.all(np.asarray(g.a3) > 0) and np.all(np.asarray(g.eps) > 0)
        for k in UNSCHEDULED:  # observer gains never move
            assert np.array_equal(getattr(g, k), getattr(env.gains, k))
    assert env.m == scheduled_mask().sum() == SMCGains.free_size() - 6
    # zero action: the base gains
    assert np.allclose(env.gains_for(np.zeros(env.m)).to_free(), env.gains.to_free())


def _fly(ctrl: SMCController, ticks: int, change: dict[int, SMCGains]) -> np.ndarray:
    sc = get_scenario("nominal")
    pl = make_tuning_plant("analytic", 2, sc, default_smc_gains().vehicle)
    tr = hover(hold_s=2.0, takeoff=False, landing=False)
    ref = tr(0.0, n=2)
    st = pl.reset(seed=[1, 1], pos=ref.pos, motors=np.full((2, 4), 0.45))
    ctrl.reset(2)
    out = []
    for k in range(ticks):
        if k in change:
            ctrl.set_gains(change[k])  # type: ignore[attr-defined]
        st = pl.step(ctrl.act(Observation(state=st, ref=tr(k / 250.0, n=2))))
        out.append(st.pos[0].copy())
    return np.array(out)


def test_set_gains_keeps_the_controller_state() -> None:
    g = default_smc_gains()
    plain = _fly(SMCController(gains=g), 200, {})
    # re-setting the same gains mid-flight changes nothing: filter and observer state survive
    same = _fly(ScheduledSMC(gains=g), 200, {50: g, 120: g})
    assert np.array_equal(plain, same)
    # a real change takes effect from the next tick on
    other = g.replace(a2=np.asarray(g.a2) * 2.0)
    changed = _fly(ScheduledSMC(gains=g), 200, {100: other})
    assert np.array_equal(changed[:100], plain[:100])
    assert not np.array_equal(changed[100:], plain[100:])


def test_observer_gains_cannot_change_in_flight() -> None:
    g = default_smc_gains()
    c = ScheduledSMC(gains=g)
    c.reset(1)
    with pytest.raises(ValueError, match="observer gain k_f"):
        c.set_gains(g.replace(k_f=np.asarray(g.k_f) * 2.0))


def test_fixed_schedule_episode_and_a_short_ppo_run() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = GainSchedulingEnv(**SHORT)
    fixed = evaluate_schedule(env, None, episodes=1, seed=3)
    again = evaluate_schedule(env, None, episodes=1, seed=3)
    assert fixed == again  # seeded episodes are reproducible
    assert fixed["decisions"] == 10 and fixed["crashes"] == 0
    # hovering in the chamber air with the default SMC: well under 5 cm mean error
    assert 0.0 < fixed["pos_err_cm_mean"] < 5.0
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=32)
    res = evaluate_schedule(env, model, episodes=1, seed=3)
    assert np.isfinite(res["pos_err_cm_mean"]) and res["decisions"] >= 1
