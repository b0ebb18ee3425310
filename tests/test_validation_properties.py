"""Property-based bad input (issue 17, hypothesis): over the public constructors (PIDGains,
SMCGains, the flight env's keyword arguments, Scenario, SensorConfig) and ``env.step`` with
arbitrary float arrays (NaN, inf, huge), no input gives a crash other than the documented
ValueError / TypeError, a hang, a NaN observation or a silently accepted invalid value.

Each example either is refused with ValueError / TypeError, or is accepted and then every field
holds a value inside its documented range (checked here independently of the constructor).
Analytic backend, moderate example counts: a few seconds in all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

from quadsmc_gym.control import PIDGains, SMCGains  # noqa: E402
from quadsmc_gym.envs import S500FlightEnv  # noqa: E402
from quadsmc_gym.world.scenarios import Scenario  # noqa: E402
from quadsmc_gym.world.sensors import CHANNELS, SensorConfig  # noqa: E402

FAST = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
junk = st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.just([1.0, "a"]),
                 st.just(object()))
scalar = st.one_of(floats, st.integers(-10**6, 10**6), junk)
triple = st.one_of(st.tuples(floats, floats, floats), st.lists(floats, max_size=4), scalar)


def _finite_in(v, low: float, high: float | None, low_open: bool) -> bool:
    arr = np.asarray(v, dtype=float)
    ok = np.isfinite(arr) & ((arr > low) if low_open else (arr >= low))
    if high is not None:
        ok &= arr <= high
    return bool(ok.all())


@FAST
@given(yaw_weight=scalar, rate_int_lim=triple, vel_int_lim=triple, vel_max=triple,
       rate_max=triple, xy_p=scalar)
def test_pid_gains_accept_only_documented_values(yaw_weight, rate_int_lim, vel_int_lim,
                                                 vel_max, rate_max, xy_p):
    try:
        g = PIDGains(yaw_weight=yaw_weight, rate_int_lim=rate_int_lim,
                     vel_int_lim=vel_int_lim, vel_max=vel_max, rate_max=rate_max, xy_p=xy_p)
    except (ValueError, TypeError):
        return
    assert _finite_in(g.yaw_weight, 0.0, 1.0, True)
    assert _finite_in(g.rate_int_lim, 0.0, None, False) and len(g.rate_int_lim) == 3
    assert _finite_in(g.vel_int_lim, 0.0, None, False) and len(g.vel_int_lim) == 3
    assert _finite_in(g.vel_max, 0.0, None, True) and len(g.vel_max) == 3
    assert _finite_in(g.rate_max, 0.0, None, True) and len(g.rate_max) == 3
    assert _finite_in(g.xy_p, 0.0, None, True)
    assert not isinstance(xy_p, (bool, str)) and not isinstance(yaw_weight, (bool, str))


@FAST
@given(a1=st.one_of(st.tuples(floats, floats), scalar), eps=st.one_of(
    hnp.arrays(np.float64, st.sampled_from([(6,), (5,), (2, 6)]), elements=floats), scalar),
    k3=scalar)
def test_smc_gains_accept_only_positive_finite_values(a1, eps, k3):
    try:
        g = SMCGains(a1=a1, eps=eps, k3=k3)
    except (ValueError, TypeError):
        return
    for f in SMCGains.gain_fields():
        v = np.asarray(getattr(g, f.name))
        assert np.isfinite(v).all() and (v > 0).all(), f.name


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(control_hz=scalar, tilt_limit_deg=scalar, ground_effect=st.one_of(st.booleans(), junk),
       physics_dt=st.one_of(floats, junk), action_type=st.one_of(
           st.sampled_from(["motors", "pwm"]), junk),
       render_size=st.one_of(st.tuples(st.integers(-2, 4000), st.integers(-2, 4000)), junk))
def test_env_kwargs_accept_only_documented_values(control_hz, tilt_limit_deg, ground_effect,
                                                  physics_dt, action_type, render_size):
    try:
        env = S500FlightEnv(backend="analytic", control_hz=control_hz,
                            tilt_limit_deg=tilt_limit_deg, ground_effect=ground_effect,
                            physics_dt=physics_dt, action_type=action_type,
                            render_size=render_size)
    except (ValueError, TypeError):
        return
    assert math.isfinite(env.control_hz) and env.control_hz > 0
    assert 0 < env.tilt_limit < math.pi / 2
    assert isinstance(ground_effect, bool) and env.plant.ground_effect is ground_effect
    assert action_type in ("motors", "pwm")
    assert all(isinstance(x, int) and x >= 1 for x in env.render_size)
    assert 0 < env.plant.physics_dt <= 1.0 / env.control_hz


@FAST
@given(pos_std=scalar, sample_hz=scalar, cutoff_hz=st.one_of(st.none(), floats),
       filtered=st.one_of(st.lists(st.sampled_from([*CHANNELS, "bogus"]), max_size=3), junk),
       latency_ticks=st.one_of(st.integers(-3, 5), floats, junk))
def test_sensor_config_and_scenario_accept_only_documented_values(pos_std, sample_hz, cutoff_hz,
                                                                  filtered, latency_ticks):
    try:
        cfg = SensorConfig(pos_std=pos_std, sample_hz=sample_hz, cutoff_hz=cutoff_hz,
                           filtered=filtered, latency_ticks=latency_ticks)
    except (ValueError, TypeError):
        return
    assert _finite_in(cfg.pos_std, 0.0, None, False)
    assert _finite_in(cfg.sample_hz, 0.0, None, True)
    assert cfg.cutoff_hz is None or _finite_in(cfg.cutoff_hz, 0.0, cfg.sample_hz / 2, True)
    assert all(c in CHANNELS for c in cfg.filtered)
    assert isinstance(cfg.latency_ticks, int) and cfg.latency_ticks >= 0
    sc = Scenario(name="prop", sensors=cfg)
    assert sc.sensors is cfg


@FAST
@given(name=st.one_of(st.text(max_size=3), junk), payload=st.one_of(
    st.sampled_from([None, "cm", "offset", "lead"]), junk))
def test_scenario_accepts_only_documented_values(name, payload):
    try:
        sc = Scenario(name=name, payload=payload)
    except (ValueError, TypeError):
        return
    assert isinstance(sc.name, str) and sc.name
    assert sc.payload in (None, "cm", "offset")


_ENV = {}


def _env() -> S500FlightEnv:
    if "env" not in _ENV:
        _ENV["env"] = S500FlightEnv(backend="analytic")
        _ENV["env"].reset(seed=0)
    return _ENV["env"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(action=st.one_of(
    hnp.arrays(np.float64, (4,), elements=floats),
    hnp.arrays(np.float64, (4,), elements=st.floats(-1e300, 1e300)),
    hnp.arrays(np.float64, (4,), elements=st.floats(0.0, 1.0)),
    st.lists(floats, min_size=4, max_size=4)))
def test_env_step_with_arbitrary_floats_never_crashes_or_shows_nan(action):
    env = _env()
    obs, reward, term, trunc, info = env.step(action)
    a = np.asarray(action, dtype=float)
    for v in obs.values():
        assert np.isfinite(v).all()
    assert env.observation_space.contains(obs)
    assert math.isfinite(reward)
    invalid = not np.isfinite(a).all() or ((a < -0.05) | (a > 1.05)).any()
    if invalid:  # never flown silently: the episode ends and says why
        assert term and info["termination"] == "invalid_action" and info["invalid_action"]
    else:
        assert info["termination"] != "invalid_action"
    if term or trunc:
        env.reset()
