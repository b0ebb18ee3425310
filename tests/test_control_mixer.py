"""Mixer properties (Figures 5 and 6), checked with hypothesis."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadsmc_gym.control.mixer import SIMPLE_LIMITS, Mixer, mix_improved, mix_simple, to_pwm
from quadsmc_gym.vehicle import S500

TOL = 1e-12  # float rounding of a 4x4 product of O(1) numbers
MIX = S500.mix_matrix
IDLE = S500.idle_factor

wide = arrays(np.float64, (8, 4), elements=st.floats(-3.0, 3.0, allow_nan=False))
unit = arrays(np.float64, (8, 4), elements=st.floats(0.0, 1.0, allow_nan=False))
lowers = st.sampled_from([0.0, IDLE])


@settings(max_examples=300, deadline=None)
@given(tau=wide, lower=lowers)
def test_outputs_always_in_range(tau: np.ndarray, lower: float) -> None:
    for mixer in (mix_improved, mix_simple):
        r = mixer(tau, S500, lower)
        assert r.motors.shape == (8, 4)
        assert (r.motors >= lower - TOL).all() and (r.motors <= 1 + TOL).all()
        assert np.isfinite(r.motors).all()


@settings(max_examples=300, deadline=None)
@given(v=unit, lower=lowers)
def test_feasible_wrench_is_reproduced_exactly(v: np.ndarray, lower: float) -> None:
    v = lower + (1 - lower) * v            # motors inside the range
    tau = v @ MIX.T                        # the wrench they make (eq. 3)
    r = mix_improved(tau, S500, lower)
    np.testing.assert_allclose(r.motors, v, atol=TOL, rtol=0)
    np.testing.assert_allclose(r.tau, tau, atol=TOL, rtol=0)
    assert not (r.rp_scaled | r.thrust_shifted | r.yaw_reduced).any()


@settings(max_examples=400, deadline=None)
@given(tau=wide, lower=lowers)
def test_infeasible_wrench_keeps_roll_pitch_ahead_of_yaw(tau: np.ndarray, lower: float) -> None:
    r = mix_improved(tau, S500, lower)
    req = np.clip(tau, [0, -1, -1, -1], [1, 1, 1, 1])
    out = r.tau
    u = S500.unmix_matrix
    rp = req[:, 1:2] * u[:, 1] + req[:, 2:3] * u[:, 2]
    fits = (rp.max(1) - rp.min(1)) <= (1 - lower) + 1e-12
    # roll/pitch that fit at some thrust are produced exactly, whatever the yaw
    np.testing.assert_allclose(out[fits, 1:3], req[fits, 1:3], atol=1e-9)
    # roll/pitch that do not fit are scaled together (direction kept, never amplified)
    if (~fits).any():
        a, b = out[~fits, 1:3], req[~fits, 1:3]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        assert np.abs(cross).max() < 1e-9
        assert (np.linalg.norm(a, axis=1) <= np.linalg.norm(b, axis=1) + 1e-12).all()
        assert r.rp_scaled[~fits].all()
    # yaw only ever shrinks toward zero, with its sign kept
    assert (np.abs(out[:, 3]) <= np.abs(req[:, 3]) + 1e-9).all()
    assert (out[:, 3] * req[:, 3] >= -1e-12).all()
    # a reduced yaw uses the whole headroom: some motor sits on a bound
    red = r.yaw_reduced
    on_bound = (np.abs(r.motors.min(1) - lower) < 1e-9) | (np.abs(r.motors.max(1) - 1) < 1e-9)
    assert on_bound[red].all()


@settings(max_examples=200, deadline=None)
@given(tau=wide)
def test_thrust_is_the_nearest_feasible(tau: np.ndarray) -> None:
    """The thrust moves only as far as needed: if the produced attitude torques also fit at the
    requested thrust, the requested thrust is kept."""
    r = mix_improved(tau, S500, 0.0)
    req_t = np.clip(tau[:, 0], 0, 1)
    att = r.motors - r.tau[:, :1]          # the attitude part of the motor pattern
    fits_at_req = ((att + req_t[:, None]) >= -1e-12).all(1) & ((att + req_t[:, None])
                                                               <= 1 + 1e-12).all(1)
    np.testing.assert_allclose(r.tau[fits_at_req, 0], req_t[fits_at_req], atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(tau=wide)
def test_simple_mixer_clamps_as_specified(tau: np.ndarray) -> None:
    r = mix_simple(tau, S500, 0.0)
    clamped = np.clip(tau, SIMPLE_LIMITS[0], SIMPLE_LIMITS[1])
    raw = clamped @ S500.unmix_matrix.T
    np.testing.assert_allclose(r.motors, np.clip(raw, 0, 1), atol=TOL)
    # where no motor had to be clipped, the produced signals are exactly the clamped request
    ok = ~r.motor_clipped
    np.testing.assert_allclose(r.tau[ok], clamped[ok], atol=1e-9)
    assert (np.abs(r.tau[ok, 1:3]) <= 0.05 + 1e-12).all()
    assert (np.abs(r.tau[ok, 3]) <= 0.2 + 1e-12).all()


def test_known_cases() -> None:
    h = S500.hover_throttle
    # pure roll at hover: motors 2, 3 (left) up, 1, 4 (right) down
    r = mix_improved(np.array([[h, 0.1, 0.0, 0.0]]), S500, 0.0)
    np.testing.assert_allclose(r.motors, [[h - 0.1, h + 0.1, h + 0.1, h - 0.1]])
    # low thrust + big negative roll: the thrust is boosted (no motor below zero), roll kept
    r = mix_improved(np.array([[0.05, -0.3, 0.0, 0.0]]), S500, 0.0)
    np.testing.assert_allclose(r.tau[0, :3], [0.3, -0.3, 0.0], atol=1e-12)
    assert r.thrust_shifted[0]
    # high thrust + big positive roll: the thrust is cut (no motor above one)
    r = mix_improved(np.array([[0.95, 0.3, 0.0, 0.0]]), S500, 0.0)
    np.testing.assert_allclose(r.tau[0, :3], [0.7, 0.3, 0.0], atol=1e-12)
    # roll and pitch too large for any thrust: scaled together to the full motor range
    r = mix_improved(np.array([[0.5, 0.8, 0.4, 0.0]]), S500, 0.0)
    assert r.rp_scaled[0]
    np.testing.assert_allclose(r.tau[0, 1:3], np.array([0.8, 0.4]) / 2.4, atol=1e-12)
    # full yaw at hover: yaw reduced to the headroom (motors down to the floor), thrust kept
    r = mix_improved(np.array([[h, 0.0, 0.0, 1.0]]), S500, IDLE)
    np.testing.assert_allclose(r.tau[0, [0, 3]], [h, h - IDLE], atol=1e-12)
    assert r.yaw_reduced[0] and not r.thrust_shifted[0]
    # simple mixer: Figure 5 clamps
    r = mix_simple(np.array([[0.5, 0.3, -0.3, 0.9]]), S500, 0.0)
    np.testing.assert_allclose(r.tau, [[0.5, 0.05, -0.05, 0.2]], atol=1e-12)
    # PWM 1000-2000 us
    np.testing.assert_allclose(to_pwm(np.array([[0.0, 0.5, 1.0, IDLE]])),
                               [[1000.0, 1500.0, 2000.0, S500.pwm_idle_us]])


def test_mixer_class_and_bad_input() -> None:
    m = Mixer("improved")
    assert m.lower == IDLE
    r = m(np.zeros((2, 4)))
    np.testing.assert_allclose(r.motors, IDLE)   # armed: idle floor
    assert Mixer("simple", idle=False)(np.zeros((1, 4))).motors.max() == 0.0
    with pytest.raises(ValueError, match="mixer"):
        Mixer("fancy")
    with pytest.raises(ValueError, match="shape"):
        m(np.zeros(4))
    with pytest.raises(ValueError, match="non-finite"):
        m(np.array([[np.nan, 0, 0, 0]]))


def test_improved_mixer_matches_brute_force_priorities() -> None:
    """Against a grid search of the stated priorities (roll/pitch > thrust > yaw): the thrust is
    the reachable one closest to the request, the yaw the largest that fits there."""
    rng = np.random.default_rng(11)
    tau = rng.uniform([-0.2, -0.6, -0.6, -1.0], [1.2, 0.6, 0.6, 1.0], size=(60, 4))
    r = mix_improved(tau, S500, IDLE)
    u = S500.unmix_matrix
    ys = np.linspace(0.0, 1.0, 401)
    ts = np.linspace(0.0, 1.0, 2001)
    for i in range(len(tau)):
        req = np.clip(tau[i], [0, -1, -1, -1], 1)
        rp = r.tau[i, 1] * u[:, 1] + r.tau[i, 2] * u[:, 2]          # roll/pitch as produced
        yv = ys * abs(req[3])
        s = np.sign(req[3]) * u[:, 3]
        m = ts[:, None, None] + rp + yv[None, :, None] * s           # (T, y, motor)
        # a 2e-3 slack so that the grid sees thin feasible sets (scaled roll/pitch fill the range)
        feas = ((m >= IDLE - 2e-3) & (m <= 1 + 2e-3)).all(axis=2)    # (T, y)
        reach = feas.any(axis=1)
        t_best = ts[reach][np.argmin(np.abs(ts[reach] - req[0]))]
        assert abs(r.tau[i, 0] - t_best) <= 5e-3, i                  # slack + grid step
        k = np.argmin(np.abs(ts - r.tau[i, 0]))
        near = feas[max(k - 2, 0):k + 3].any(axis=0)                # T within +-1e-3
        y_best = yv[near].max()
        assert abs(abs(r.tau[i, 3]) - y_best) <= 1e-2, i             # slack + grid steps
