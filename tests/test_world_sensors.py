"""Sensor model: ideal preset, noise levels, 30 Hz filter, latency, angle wrap, determinism."""

import math

import numpy as np
import pytest

from quadsmc_gym.contracts import State
from quadsmc_gym.world.sensors import IDEAL, VIO_IMU, SensorConfig, SensorModel, butterworth2


def _state(t, n=2, pos=None, vel=None, euler=None, rates=None):
    z = np.zeros((n, 3))
    return State(t=t, pos=z if pos is None else pos, vel=z if vel is None else vel,
                 euler=z if euler is None else euler, rates=z if rates is None else rates,
                 motors=np.full((n, 4), 0.33), payload_pos=z, payload_vel=z)


def test_ideal_returns_the_truth():
    rng = np.random.default_rng(0)
    s = SensorModel.ideal()
    s.reset(3, 0)
    for k in range(5):
        truth = _state(k * 0.004, 3, *(rng.uniform(-1, 1, (4, 3, 3))))
        est = s.measure(truth)
        for name in ("pos", "vel", "euler", "rates", "motors"):
            np.testing.assert_array_equal(getattr(est, name), getattr(truth, name))
        assert est.t == truth.t and est.payload_pos is None  # no sensor sees the payload
    assert IDEAL.is_ideal and not VIO_IMU.is_ideal


def test_noise_levels_match_the_configuration():
    # 2000 vehicles x 500 ticks = 1e6 samples per channel/axis (strongly correlated only for the
    # filtered channels, ~8 samples): relative std error < 0.5 %; tolerance 3 %.
    cfg = VIO_IMU
    s = SensorModel(cfg)
    n, steps = 2000, 500
    s.reset(n, 1)
    errs = {k: [] for k in ("pos", "vel", "euler", "rates")}
    truth = _state(0.0, n)
    for _ in range(steps):
        est = s.measure(truth)
        for k in errs:
            errs[k].append(getattr(est, k))
    expected = {"pos": math.hypot(cfg.pos_std, cfg.pos_drift_std),
                "vel": cfg.vel_std * s.noise_gain("vel"),
                "euler": cfg.euler_std * s.noise_gain("euler"),
                "rates": cfg.rates_std * s.noise_gain("rates")}
    for k, v in errs.items():
        std = np.asarray(v[50:]).reshape(-1, 3).std(axis=0)
        print(f"{k}: std {std} (expected {expected[k]:.5g})")
        np.testing.assert_allclose(std, expected[k], rtol=0.03)
    # the 30 Hz two-pole filter at 250 Hz keeps about half of white noise: its equivalent noise
    # bandwidth is ~1.1 x 30 Hz of the 125 Hz Nyquist band, sqrt(33 / 125) = 0.51
    assert 0.45 < s.noise_gain("rates") < 0.55
    assert s.noise_gain("pos") == 1.0


def test_filter_is_a_30_hz_butterworth():
    b, a = butterworth2(30.0, 250.0)
    assert b.sum() / a.sum() == pytest.approx(1.0)  # unit DC gain
    cfg = SensorConfig(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0, rates_std=0,
                       latency_ticks=0)
    for f_hz, gain in ((30.0, 1 / math.sqrt(2)), (5.0, 1.0), (60.0, None)):
        s = SensorModel(cfg)
        s.reset(1, 0)
        t = np.arange(1000) / 250.0
        out = np.array([s.measure(_state(tt, 1, rates=np.array([[math.sin(2 * math.pi * f_hz * tt),
                                                                  0, 0]]))).rates[0, 0]
                        for tt in t])
        amp = np.abs(out[500:]).max()
        if gain is None:  # second order: well below first-order roll-off above the cutoff
            assert amp < 0.3
        else:
            assert amp == pytest.approx(gain, rel=0.01), f_hz


def test_constant_truth_passes_through_without_transient():
    cfg = SensorConfig(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0, rates_std=0,
                       latency_ticks=0)
    s = SensorModel(cfg)
    s.reset(2, 0)
    v = np.array([[1.0, -2.0, 0.5], [0.0, 3.0, 0.0]])
    for k in range(3):
        np.testing.assert_allclose(s.measure(_state(k * 0.004, vel=v)).vel, v, rtol=1e-12)


def test_latency_delays_by_whole_ticks():
    s = SensorModel(SensorConfig(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0,
                                 rates_std=0, cutoff_hz=None, latency_ticks=3))
    s.reset(1, 0)
    seen = []
    for k in range(8):
        est = s.measure(_state(k * 0.004, 1, pos=np.array([[float(k), 0, 0]])))
        seen.append(est.pos[0, 0])
        assert est.t == pytest.approx(k * 0.004)  # the time the estimate is available
    np.testing.assert_array_equal(seen, [0, 0, 0, 0, 1, 2, 3, 4])


def test_yaw_wrap_does_not_upset_the_filter():
    s = SensorModel(VIO_IMU)
    s.reset(1, 0)
    worst = 0.0
    for k in range(500):
        yaw = math.pi - 0.5 + 2.0 * k * 0.004  # crosses +pi at k = 62
        wrapped = (yaw + math.pi) % (2 * math.pi) - math.pi
        est = s.measure(_state(k * 0.004, 1, euler=np.array([[0, 0, wrapped]])))
        err = (est.euler[0, 2] - wrapped + math.pi) % (2 * math.pi) - math.pi
        worst = max(worst, abs(err))
        assert -math.pi <= est.euler[0, 2] <= math.pi
    # lag of a 2 rad/s ramp through filter + 1 tick (~15 ms) plus noise: well under 0.1 rad
    assert worst < 0.1


def test_determinism_and_noise_scale():
    def run(seed, scale=None):
        s = SensorModel(VIO_IMU)
        s.reset(4, seed, noise_scale=scale)
        return np.array([s.measure(_state(k * 0.004, 4)).pos for k in range(20)])

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.allclose(run(5), run(6))
    quiet = run(5, np.array([0.0, 1.0, 1.0, 2.0]))
    np.testing.assert_array_equal(quiet[:, 0], 0.0)
    assert np.std(quiet[:, 3]) > np.std(quiet[:, 1])


@pytest.mark.parametrize("kwargs", [dict(pos_std=-1.0), dict(rates_std=float("nan")),
                                    dict(cutoff_hz=125.0), dict(filtered=("gps",)),
                                    dict(latency_ticks=-1), dict(sample_hz=0.0)])
def test_bad_configuration_raises(kwargs):
    with pytest.raises(ValueError):
        SensorConfig(**kwargs)


def test_bad_use_raises():
    s = SensorModel()
    with pytest.raises(RuntimeError, match="reset"):
        s.measure(_state(0.0))
    s.reset(3, 0)
    with pytest.raises(ValueError, match="vehicles"):
        s.measure(_state(0.0, 2))
    with pytest.raises(ValueError):
        s.reset(2, 0, noise_scale=np.array([1.0, -1.0]))
    with pytest.raises(ValueError):
        VIO_IMU.scaled(-1.0)
    assert VIO_IMU.scaled(2.0).vel_std == 2 * VIO_IMU.vel_std
