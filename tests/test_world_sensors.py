"""Sensor model: ideal preset, noise levels, 30 Hz filter, latency, angle wrap, determinism, the
Euler bias and the VIO latency."""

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


# ---------------------------------------------------------------- estimate errors beyond noise
QUIET = dict(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0, rates_std=0)

PINNED_DEFAULT = [0.7424142861660935, 0.9765219474206737, 0.3012461534634017,  # pos x
                  0.9505300097800109, 0.7099407051526349, 0.262048036941205,  # vel y
                  -1.7670713245857215, -1.6641207024286093, -1.5629125764468021,  # yaw
                  -0.1555385779065076, -0.49355956334810025, -0.3491563142067533]  # roll rate


def _truth(k, n=3):
    """A deterministic truth: smooth motion of every channel, the yaw wrapping through +pi."""
    t = k * 0.004
    i = np.arange(n)[:, None]
    j = np.arange(3)[None, :]
    euler = 0.3 * np.sin(2.0 * t + i + j)
    euler[:, 2] = (math.pi - 0.4 + 1.5 * t + 0.1 * i[:, 0] + math.pi) % (2 * math.pi) - math.pi
    return State(t=t, pos=np.sin(0.7 * t + i + 0.3 * j), vel=np.cos(1.1 * t + 0.5 * i - j),
                 euler=euler, rates=0.5 * np.sin(5.0 * t - i + 2 * j),
                 motors=np.full((n, 4), 0.3))


def test_default_estimate_is_pinned():
    # The default estimate (VIO_IMU, no bias, no VIO latency) recorded before euler_bias and
    # vio_latency_ticks existed (the full 300 ticks x 5 configurations hashed the same bit for
    # bit after they were added). Tolerance: another libm may change the last bits of the
    # Box-Muller log / cos; the filter is stable, so they stay ~1e-16 relative.
    s = SensorModel(VIO_IMU)
    s.reset(3, 11, noise_scale=np.array([1.0, 0.5, 2.0]))
    for k in range(300):
        if k == 150:
            s.reset(3, 5, ids=np.array([1]))
        est = s.measure(_truth(k), ids=np.array([0, 2]) if k % 50 == 25 else None)
    got = [*est.pos[:, 0], *est.vel[:, 1], *est.euler[:, 2], *est.rates[:, 0]]
    np.testing.assert_allclose(got, PINNED_DEFAULT, rtol=1e-12, atol=1e-15)


def test_euler_bias_adds_to_the_truth_exactly():
    # Dyadic truth and bias (multiples of 2^-12 and 2^-10, |x| < 1): truth + bias and the angle
    # unwrapping's running sum of differences are exact in floating point, so "exactly" is bitwise.
    bias = (3 / 64, -13 / 1024, 13 / 128)
    cfg = SensorConfig(**QUIET, cutoff_hz=None, latency_ticks=0, euler_bias=bias)
    assert not cfg.is_ideal and cfg.scaled(2.0).euler_bias == bias
    s = SensorModel(cfg)
    s.reset(2, 0)
    rng = np.random.default_rng(3)
    for k in range(50):
        truth = _state(k * 0.004, euler=rng.integers(-3000, 3000, (2, 3)) / 4096.0,
                       pos=rng.uniform(-1, 1, (2, 3)), rates=rng.uniform(-1, 1, (2, 3)))
        est = s.measure(truth)
        np.testing.assert_array_equal(est.euler, truth.euler + np.array(bias))
        np.testing.assert_array_equal(est.pos, truth.pos)  # the bias is on the attitude only
        np.testing.assert_array_equal(est.rates, truth.rates)


def test_euler_bias_passes_the_30_hz_filter_whole():
    # The Butterworth's DC gain is 1: after the step's transient (poles of radius 0.59 at
    # 30 / 250 Hz: 0.59^100 ~ 1e-23 left after 100 ticks) a constant truth reads truth + bias.
    # What is left is the biquad's rounding, a few ulp of |x| ~ 1 damped by the same poles:
    # ~1e-15; 1e-12 leaves margin.
    bias = (0.02, 0.077, -0.1)
    s = SensorModel(SensorConfig(**QUIET, latency_ticks=1, euler_bias=bias))
    s.reset(1, 0)
    truth = np.array([[0.3, -0.2, 1.0]])
    for k in range(300):
        est = s.measure(_state(k * 0.004, 1, euler=np.zeros((1, 3)) if k < 10 else truth))
        if k < 10:
            np.testing.assert_allclose(est.euler, [bias], rtol=0, atol=1e-12)
        elif k >= 110:
            np.testing.assert_allclose(est.euler, truth + np.array(bias), rtol=0, atol=1e-12)


def test_biased_yaw_near_pi_wraps():
    # yaw pi - 0.05 with +0.1 of bias reads -pi + 0.05, filtered or not, with no 2 pi excursion
    for cutoff in (None, 30.0):
        s = SensorModel(SensorConfig(**QUIET, cutoff_hz=cutoff, euler_bias=(0.0, 0.0, 0.1)))
        s.reset(1, 0)
        for k in range(100):
            est = s.measure(_state(k * 0.004, 1, euler=np.array([[0.0, 0.0, math.pi - 0.05]])))
            assert est.euler[0, 2] == pytest.approx(-math.pi + 0.05, abs=1e-12), (cutoff, k)


def test_vio_latency_delays_only_the_position():
    # A ramp on every channel (dyadic steps, exact through the unwrapping): pos lags latency +
    # VIO latency = 5 ticks, vel / euler / rates latency = 2; before a delay has filled, the
    # first estimate is repeated.
    lat, vio = 2, 3
    cfg = SensorConfig(**QUIET, cutoff_hz=None, latency_ticks=lat, vio_latency_ticks=vio)
    assert cfg.channel_delays == (5, 2, 2, 2) and not cfg.is_ideal
    assert cfg.scaled(0.5).vio_latency_ticks == vio
    s = SensorModel(cfg)
    s.reset(1, 0)
    ramp = np.arange(30) / 1024.0
    seen = {c: [] for c in ("pos", "vel", "euler", "rates")}
    for k, v in enumerate(ramp):
        x = np.full((1, 3), v)
        est = s.measure(_state(k * 0.004, 1, pos=x, vel=2 * x, euler=-x, rates=3 * x))
        for c in seen:
            seen[c].append(getattr(est, c)[0].copy())
    idx = np.arange(30)
    for c, gain, lag in (("pos", 1, lat + vio), ("vel", 2, lat), ("euler", -1, lat),
                         ("rates", 3, lat)):
        expected = gain * ramp[np.maximum(idx - lag, 0)]
        np.testing.assert_array_equal(np.asarray(seen[c]), np.repeat(expected[:, None], 3, 1),
                                      err_msg=c)


def test_partial_reset_restarts_only_those_rows_vio_buffer():
    lat, vio, k_reset = 1, 3, 12
    s = SensorModel(SensorConfig(**QUIET, cutoff_hz=None, latency_ticks=lat,
                                 vio_latency_ticks=vio))
    s.reset(3, 0)
    for k in range(25):
        if k == k_reset:
            s.reset(3, 1, ids=np.array([1]))
        x = np.full((3, 3), k / 64.0)
        est = s.measure(_state(k * 0.004, 3, pos=x, euler=x))
        for row in range(3):
            start = k_reset if row == 1 and k >= k_reset else 0  # row 1 starts afresh
            assert est.pos[row, 0] == max(k - lat - vio, start) / 64.0, (k, row)
            assert est.euler[row, 0] == max(k - lat, start) / 64.0, (k, row)


@pytest.mark.parametrize("kwargs,field", [
    (dict(euler_bias=(float("nan"), 0.0, 0.0)), "euler_bias"),
    (dict(euler_bias=(0.0, 1.0, 0.0)), "euler_bias"),
    (dict(euler_bias=(0.0, 0.0)), "euler_bias"),
    (dict(euler_bias="0.1"), "euler_bias"),
    (dict(vio_latency_ticks=-1), "vio_latency_ticks"),
    (dict(vio_latency_ticks="8"), "vio_latency_ticks"),
    (dict(vio_latency_ticks=2.5), "vio_latency_ticks"),
])
def test_bad_estimate_errors_are_refused(kwargs, field):
    with pytest.raises(ValueError, match=f"SensorConfig.{field}"):
        SensorConfig(**kwargs)


def test_estimate_errors_are_stored_as_plain_values():
    cfg = SensorConfig(euler_bias=np.array([0.01, -0.2, 0.0]), vio_latency_ticks=np.int64(8))
    assert cfg.euler_bias == (0.01, -0.2, 0.0) and type(cfg.euler_bias[0]) is float
    assert cfg.vio_latency_ticks == 8 and type(cfg.vio_latency_ticks) is int
    assert VIO_IMU.euler_bias == (0.0, 0.0, 0.0) and VIO_IMU.vio_latency_ticks == 0
    assert IDEAL.is_ideal and not SensorConfig(**QUIET, cutoff_hz=None, latency_ticks=0,
                                               vio_latency_ticks=1).is_ideal


# ------------------------------------------------------------------ where the bias is fixed
def test_a_level_bias_turns_with_the_heading_and_a_body_bias_does_not():
    # bias (roll, pitch) = (b0, b1) at heading 0. Fixed in the body it is added as it is; fixed
    # in the world's level it is the heading-0 tilt error seen from the vehicle's heading frame:
    # at +90 deg (facing east) the north tilt b0 is a pitch error -b0 and the east tilt b1 a
    # roll error +b1 (small angles; exact here since the bias is applied to roll and pitch)
    b = (1 / 64, -1 / 32, 1 / 128)
    quiet = dict(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0, rates_std=0, cutoff_hz=None,
                 latency_ticks=0)
    z = np.zeros((3, 3))
    yaw = np.array([0.0, math.pi / 2, math.pi])
    euler = np.stack([np.zeros(3), np.zeros(3), yaw], axis=1)
    truth = State(t=0.0, pos=z, vel=z, euler=euler, rates=z, motors=np.zeros((3, 4)))
    body = SensorModel(SensorConfig(**quiet, euler_bias=b))
    level = SensorModel(SensorConfig(**quiet, euler_bias=b, bias_frame="level"))
    body.reset(3, 0)
    level.reset(3, 0)
    got_body = body.measure(truth).euler
    got_level = level.measure(truth).euler
    np.testing.assert_allclose(got_body[:, :2], np.tile(b[:2], (3, 1)), atol=1e-15)
    expected = np.array([[b[0], b[1]], [b[1], -b[0]], [-b[0], -b[1]]])
    np.testing.assert_allclose(got_level[:, :2], expected, atol=1e-15)
    # the yaw bias is a heading offset in both frames (the yaw itself wraps to [-pi, pi])
    np.testing.assert_allclose(np.angle(np.exp(1j * (got_level[:, 2] - yaw))), b[2], atol=1e-12)
    with pytest.raises(ValueError, match="bias_frame"):
        SensorConfig(bias_frame="world")


def test_the_lab_worlds_attitude_bias_force_keeps_its_world_direction_through_a_turn():
    # the lab world's X +0.75 N, Y -0.2 N nominal-hover reading (section 4.3.1) comes from an
    # attitude bias fixed in the world's level: after the yaw step's 90 deg turn the observer
    # still reads it along world X (a bias fixed in the body would have turned it to world Y).
    # The ideal plant with only the estimate errors of the lab world: the reading is the bias's
    # alone; 30 % bands cover the observer's noise and the yaw step's transient.
    import gymnasium as gym

    import quadsmc_gym
    from quadsmc_gym.control import SMCController
    from quadsmc_gym.world.lab import LAB

    world = LAB.replace(rotors=None, vehicle=None, air=None)
    env = gym.make("quadsmc_gym/S500Step-v1", axis="yaw", backend="analytic", world=world)
    log = quadsmc_gym.rollout(env, SMCController(), seed=0)
    assert not log.crashed
    end = log.t > log.t[-1] - 3.0
    assert np.degrees(np.mean(log.euler[end, 2])) == pytest.approx(90.0, abs=2.0)
    fx, fy = np.mean(log.dob_force[end, 0]), np.mean(log.dob_force[end, 1])
    assert fx == pytest.approx(0.75, rel=0.3), (fx, fy)
    assert fy == pytest.approx(-0.2, abs=0.1), (fx, fy)
