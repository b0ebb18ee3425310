"""Metrics on signals with known analytic answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from quadsmc_gym.metrics import (
    itae,
    pwm_chatter,
    pwm_diff_rms,
    rms,
    rms_error,
    step_info,
    time_mask,
    total_error,
    tracking_rms,
)

DT = 1e-3
T = np.arange(0.0, 20.0 + DT / 2, DT)


def first_order(tau: float, t: np.ndarray = T) -> np.ndarray:
    return 1.0 - np.exp(-t / tau)


def second_order(zeta: float, wn: float, t: np.ndarray = T) -> np.ndarray:
    wd = wn * math.sqrt(1 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2)
                                           * np.sin(wd * t))


def test_rms_of_sinusoid_and_wrapped_angles() -> None:
    # Over whole periods, RMS of A sin = A / sqrt(2) exactly (discrete sum of sin^2 over a full
    # period of N > 2 samples is N / 2).
    t = np.arange(0, 2.0, 0.001)
    x = 3.0 * np.sin(2 * np.pi * 5 * t)
    assert rms(x) == pytest.approx(3.0 / math.sqrt(2), rel=1e-12)
    # angle errors wrap: 179 deg vs -179 deg is a 2 deg error
    a = np.radians(np.full(10, 179.0))
    b = np.radians(np.full(10, -179.0))
    assert np.degrees(rms_error(a, b, angle=True)) == pytest.approx(2.0)
    assert np.degrees(rms_error(a, b)) == pytest.approx(358.0)


def test_tracking_rms_units_batch_and_eq16() -> None:
    n, nt = 3, 2000
    t = np.arange(nt) * 0.004
    ref = np.zeros((n, nt, 3))
    pos = np.zeros((n, nt, 3))
    amp = np.array([0.01, 0.02, 0.03])  # m
    for k in range(3):
        pos[:, :, k] = amp[k] * np.sin(2 * np.pi * 2.5 * t)[None] * (1 + np.arange(n))[:, None]
    eul = np.zeros((n, nt, 3))
    eul[:, :, 2] = np.radians(179.0)
    ref_eul = np.zeros((n, nt, 3))
    ref_eul[:, :, 2] = np.radians(-179.0)
    eul[:, :, 0] = np.radians(1.0)  # constant 1 deg roll error
    r = tracking_rms(pos, ref, eul, ref_eul)
    scale = 1 + np.arange(n)
    np.testing.assert_allclose(r.x_cm, 1.0 / math.sqrt(2) * scale, rtol=1e-9)
    np.testing.assert_allclose(r.y_cm, 2.0 / math.sqrt(2) * scale, rtol=1e-9)
    np.testing.assert_allclose(r.z_cm, 3.0 / math.sqrt(2) * scale, rtol=1e-9)
    np.testing.assert_allclose(r.roll_deg, 1.0, rtol=1e-9)
    np.testing.assert_allclose(r.pitch_deg, 0.0, atol=1e-12)
    np.testing.assert_allclose(r.yaw_deg, 2.0, rtol=1e-9)
    np.testing.assert_allclose(r.pos_total_cm, np.sqrt(1 + 4 + 9) / math.sqrt(2) * scale)
    np.testing.assert_allclose(r.att_total_deg, math.sqrt(5.0), rtol=1e-9)
    assert total_error(3.0, 4.0) == 5.0
    # a mask selects a phase
    m = time_mask(t, 0.0, 0.4 - 1e-9)  # exactly one period of 2.5 Hz
    rm = tracking_rms(pos, ref, mask=m)
    np.testing.assert_allclose(rm.x_cm, 1.0 / math.sqrt(2) * scale, rtol=1e-9)
    assert np.isnan(rm.yaw_deg).all()


def test_first_order_step() -> None:
    # y = 1 - exp(-t/tau): rise 10-90 % = tau ln 9, 2 % settling = tau ln 50, no overshoot.
    # Linear interpolation at 1 ms on a curve with tau = 0.5 s: error < (DT)^2 / tau ~ 2e-6 s.
    tau = 0.5
    si = step_info(T, first_order(tau), 0.0, 1.0)
    assert si.rise_time_s == pytest.approx(tau * math.log(9), abs=1e-5)
    assert si.settling_time_s == pytest.approx(tau * math.log(50), abs=1e-5)
    assert si.overshoot_pct == 0 and si.undershoot_pct == 0
    # 5 % band
    si5 = step_info(T, first_order(tau), 0.0, 1.0, band=0.05)
    assert si5.settling_time_s == pytest.approx(tau * math.log(20), abs=1e-5)


def test_second_order_step_overshoot_and_settling() -> None:
    zeta, wn = 0.3, 4.0
    y = second_order(zeta, wn)
    si = step_info(T, y, 0.0, 1.0)
    # overshoot exp(-zeta pi / sqrt(1 - zeta^2)), peak at pi / wd (sampled at 1 ms: the peak
    # is flat, so the sampled max is within 1e-5 of the true one).
    wd = wn * math.sqrt(1 - zeta**2)
    assert si.overshoot_pct == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(
        1 - zeta**2)), abs=1e-3)
    assert si.peak_time_s == pytest.approx(math.pi / wd, abs=DT)
    # exact settling time: the last instant |y - 1| = 0.02, found with brentq on the analytic
    # response near the last sample that is outside the band.
    out = np.nonzero(np.abs(y - 1) > 0.02)[0][-1]
    t_exact = brentq(lambda t: abs(second_order(zeta, wn, np.array([t]))[0] - 1) - 0.02,
                     T[out], T[out + 1])
    assert si.settling_time_s == pytest.approx(t_exact, abs=1e-5)
    assert 2.5 < si.settling_time_s < 4.0 / (zeta * wn)  # and below the 4 / (zeta wn) envelope
    # rise time from exact crossings
    t10 = brentq(lambda t: second_order(zeta, wn, np.array([t]))[0] - 0.1, 0.0, 0.5)
    t90 = brentq(lambda t: second_order(zeta, wn, np.array([t]))[0] - 0.9, 0.0, 0.8)
    assert si.rise_time_s == pytest.approx(t90 - t10, abs=1e-5)


def test_undershoot_negative_steps_batch_and_t0() -> None:
    # y = 1 - e^{-t} - 3 t e^{-2t} starts by moving the wrong way (y'(0) = 1 - 3 < 0); its
    # minimum is found exactly with brentq on y'(t) = e^{-t} - 3 e^{-2t} + 6 t e^{-2t} = 0.
    nmp = 1.0 - np.exp(-T) - 3.0 * T * np.exp(-2.0 * T)
    tmin = brentq(lambda s: math.exp(-s) - 3 * math.exp(-2 * s) + 6 * s * math.exp(-2 * s),
                  0.0, 0.5)
    vmin = 1.0 - math.exp(-tmin) - 3 * tmin * math.exp(-2 * tmin)
    assert vmin < 0
    si = step_info(T, nmp, 0.0, 1.0)
    assert si.undershoot_pct == pytest.approx(-100 * vmin, abs=1e-3)  # flat minimum at 1 ms
    # A step down from 2 to -1 (size -3) at t0 = 1 s, first-order tau = 0.5 s, in a batch with
    # a twice-slower copy: same normalised figures as a unit step up.
    t0 = 1.0
    shifted = np.where(T >= t0, first_order(0.5, np.maximum(T - t0, 0.0)), 0.0)
    slower = np.where(T >= t0, first_order(1.0, np.maximum(T - t0, 0.0)), 0.0)
    batch = np.stack([2.0 - 3.0 * shifted, 2.0 - 3.0 * slower])
    si2 = step_info(T, batch, 2.0, -1.0, t0=t0)
    np.testing.assert_allclose(si2.rise_time_s, np.array([0.5, 1.0]) * math.log(9), atol=1e-5)
    np.testing.assert_allclose(si2.settling_time_s, np.array([0.5, 1.0]) * math.log(50),
                               atol=1e-5)
    np.testing.assert_allclose(si2.overshoot_pct, 0.0)
    np.testing.assert_allclose(si2.undershoot_pct, 0.0)


def test_step_info_edge_cases() -> None:
    flat_in = np.ones_like(T)  # already at target: settles at once, rise time at t0
    si = step_info(T, flat_in, 0.0, 1.0)
    assert si.settling_time_s == 0.0 and si.overshoot_pct == 0
    never = 0.5 * np.ones_like(T)
    si = step_info(T, never, 0.0, 1.0)
    assert math.isinf(si.settling_time_s) and math.isinf(si.rise_time_s)
    with pytest.raises(ValueError, match="non-zero"):
        step_info(T, never, 1.0, 1.0)
    with pytest.raises(ValueError, match="band"):
        step_info(T, never, 0.0, 1.0, band=1.5)
    with pytest.raises(ValueError, match="increasing"):
        step_info(T[::-1], never, 0.0, 1.0)


def test_itae_known_integrals() -> None:
    # int_0^inf t e^{-t/tau} dt = tau^2; trapezoid at 1 ms over 20 s (40 tau): error ~1e-7.
    tau = 0.5
    assert itae(T, np.exp(-T / tau)) == pytest.approx(tau**2, rel=1e-5)
    # constant error c over [t0, t1]: c (t1 - t0)^2 / 2, and sign does not matter
    assert itae(T, -2.0 * np.ones_like(T), t0=10.0) == pytest.approx(2.0 * 10.0**2 / 2, rel=1e-9)
    batch = np.stack([np.exp(-T / tau), 2 * np.exp(-T / tau)])
    np.testing.assert_allclose(itae(T, batch), [tau**2, 2 * tau**2], rtol=1e-5)


def test_pwm_chatter() -> None:
    # A 50 us sinusoid at 20 Hz on a 1500 us level with a slow 0.5 Hz manoeuvre: the 0.1 s
    # moving average removes the level and (almost) the manoeuvre, and averages the 20 Hz part to
    # zero (2 periods per window), so chatter = 50 / sqrt(2) us. The slow part leaks through as
    # A (1 - sinc(pi f W)) = 100 * 0.0041 = 0.41 us amplitude (0.29 us RMS), adding 0.003 % in
    # quadrature; 0.5 % tolerance covers the record not holding whole 0.5 Hz periods.
    dt = 0.004
    t = np.arange(0.0, 20.0, dt)
    slow = 100.0 * np.sin(2 * np.pi * 0.5 * t)
    fast = 50.0 * np.sin(2 * np.pi * 20.0 * t + 0.3)
    pwm = np.stack([1500 + slow + fast] * 4, axis=-1)
    assert pwm_chatter(pwm, dt) == pytest.approx(50 / math.sqrt(2), rel=5e-3)
    x = math.pi * 0.5 * 0.1
    leak = 100.0 * (1 - math.sin(x) / x) / math.sqrt(2)
    assert pwm_chatter(1500 + slow[:, None] * np.ones(4), dt) == pytest.approx(leak, rel=0.02)
    # per motor, batched
    pm = np.stack([pwm, pwm * 0 + 1500.0])
    out = pwm_chatter(pm, dt, per_motor=True)
    assert out.shape == (2, 4)
    np.testing.assert_allclose(out[0], 50 / math.sqrt(2), rtol=5e-3)
    np.testing.assert_allclose(out[1], 0.0, atol=1e-9)
    # a ramp is not chatter (the centred mean of a line is the line)
    assert pwm_chatter(np.linspace(1000, 2000, 3000), dt) < 1e-9
    # the even-window (trapezoid) branch: 0.1 s at 1 ms is 100 intervals
    t1 = np.arange(0.0, 5.0, 1e-3)
    assert pwm_chatter(1500 + 50 * np.sin(2 * np.pi * 20 * t1), 1e-3) == pytest.approx(
        50 / math.sqrt(2), rel=1e-9)
    # first-difference figure: d(A sin wt) per sample has RMS A * 2 sin(w dt / 2) / sqrt(2)
    d = pwm_diff_rms(np.stack([1500 + fast] * 4, axis=-1))
    assert d == pytest.approx(50 * 2 * math.sin(2 * np.pi * 20 * dt / 2) / math.sqrt(2),
                              rel=5e-3)
    with pytest.raises(ValueError, match="samples"):
        pwm_chatter(np.ones((10, 4)), dt)


def test_pwm_chatter_peak_is_the_largest_deviation_and_its_share_of_the_range() -> None:
    # A 50 us sinusoid at 20 Hz on 1500 us, 1 ms samples: the 0.1 s trapezoid mean holds two
    # whole periods, so it is 1500 exactly and the residual is the sinusoid itself: its peak
    # is the largest |50 sin| among the interior samples (49.9 us: no sample sits on the crest),
    # its RMS 50 / sqrt(2). The paper's "over 20 % of the entire PWM range" is 200 us.
    from quadsmc_gym.metrics import PWM_RANGE_US, pwm_chatter_peak

    t = np.arange(0.0, 5.0, 1e-3)
    fast = 50 * np.sin(2 * np.pi * 20 * t)
    x = np.stack([1500 + fast, 1500 + 0.5 * fast], axis=-1)
    h = 50  # half the 100-interval window: the samples with a full window
    want = np.abs(fast[h:-h]).max()
    assert pwm_chatter_peak(x, 1e-3) == pytest.approx(want, rel=1e-9)
    np.testing.assert_allclose(pwm_chatter_peak(x, 1e-3, per_motor=True), [want, want / 2],
                               rtol=1e-9)
    assert pwm_chatter(x[:, 0], 1e-3) == pytest.approx(50 / math.sqrt(2), rel=1e-9)
    # one 250 us spike on a quiet signal: the RMS barely sees it, the peak is most of it
    q = np.full(2500, 1500.0)
    q[1200] += 250.0
    spike = pwm_chatter_peak(q, 0.004)
    assert 0.9 * 250 < spike < 250 and 100 * spike / PWM_RANGE_US > 20.0
    assert pwm_chatter(q, 0.004) < 0.1 * spike
    with pytest.raises(ValueError, match="samples"):
        pwm_chatter_peak(np.ones((10, 4)), 0.004)


def test_signed_offsets_keep_their_sign() -> None:
    from quadsmc_gym.metrics import (
        altitude_offset_cm,
        edge_offset_cm,
        mean_offset,
        settled_mask,
    )

    t = np.arange(0.0, 10.0, 0.01)
    ref_z = np.full_like(t, -1.0)  # NED: 1 m up
    z = ref_z + 0.12 * (t >= 5.0)  # sinks 12 cm after 5 s: below the setpoint
    steady = settled_mask(t, 0.0, 10.0)  # the second half
    assert steady.sum() == np.sum(t >= 5.0)
    assert altitude_offset_cm(z, ref_z, steady) == pytest.approx(-12.0)
    assert altitude_offset_cm(z, ref_z) == pytest.approx(-6.0, abs=0.1)
    assert altitude_offset_cm(ref_z - 0.05, ref_z) == pytest.approx(5.0)  # above: +
    assert math.isnan(mean_offset(z, ref_z, np.zeros(t.size, dtype=bool)))
    # the rectangle's +X edge: the reference sits at x = 0.3 for a while, the vehicle 2 cm
    # beyond it there and 1 cm short elsewhere; a hover (no edge) gives NaN
    ref_x = np.where((t > 3.0) & (t < 6.0), 0.3, 0.1)
    x = np.where(ref_x == 0.3, 0.32, ref_x - 0.01)
    assert edge_offset_cm(x, ref_x) == pytest.approx(2.0)
    assert edge_offset_cm(x, ref_x, t < 3.0) != edge_offset_cm(x, ref_x)  # mask respected
    assert math.isnan(edge_offset_cm(x, np.zeros_like(t)))
    with pytest.raises(ValueError, match="settled_fraction"):
        settled_mask(t, 0.0, 10.0, 0.0)


def _log(pos: np.ndarray, est_pos: np.ndarray, ref_pos: np.ndarray, dt: float = 0.004):
    """A FlightLog of a level flight at yaw 0 with the given positions (T, 3), m."""
    from quadsmc_gym.flightlog import FlightLog

    n = pos.shape[0]
    z3, z4, z6 = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros((n, 6))
    return FlightLog(t=np.arange(n) * dt, pos=pos, vel=z3, euler=z3, rates=z3, est_pos=est_pos,
                     est_vel=z3, est_euler=z3, est_rates=z3, ref_pos=ref_pos, ref_vel=z3,
                     ref_yaw=np.zeros(n), motors=z4, motors_applied=z4,
                     pwm=np.full((n, 4), 1500.0), dob_force=z3, dob_torque=z3, sliding=z6,
                     err=z6, err_rate=z6, wind=z3, payload_pos=z3, payload_vel=z3,
                     reward=np.zeros(n), meta={"terminated": False})


def test_estimate_score_equals_the_truth_score_for_a_perfect_estimate_and_adds_the_floor():
    """The tables' two bases (paper.tables.flight_metrics): a perfect estimate scores as the
    truth and has no floor; an estimate 5 mm off in X (the truth's error a 1 cm sinusoid of
    whole periods, zero mean) scores sqrt(0.707^2 + 0.5^2) cm on the estimate, 0.707 cm on the
    truth, and its floor (estimate against truth) is the 0.5 cm it is off."""
    from quadsmc_gym.paper.tables import flight_metrics

    t = np.arange(2500) * 0.004  # 10 s: 10 whole periods of 1 Hz
    ref = np.zeros((t.size, 3))
    ref[:, 2] = -1.0
    pos = ref.copy()
    pos[:, 0] += 0.01 * np.sin(2 * np.pi * t)
    perfect = flight_metrics(_log(pos, pos.copy(), ref), basis="estimate")
    truth = flight_metrics(_log(pos, pos.copy(), ref), basis="truth")
    assert perfect["pos_total_cm"] == truth["pos_total_cm"] == pytest.approx(1 / math.sqrt(2))
    assert perfect["floor_pos_cm"] == 0.0 and perfect["score_basis"] == "estimate"
    off = pos.copy()
    off[:, 0] += 0.005
    est = flight_metrics(_log(pos, off, ref), basis="estimate")
    tru = flight_metrics(_log(pos, off, ref), basis="truth")
    assert est["floor_pos_cm"] == pytest.approx(0.5, rel=1e-12)
    assert tru["pos_total_cm"] == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    assert est["pos_total_cm"] == pytest.approx(math.hypot(1 / math.sqrt(2), 0.5), rel=1e-9)
    assert est["truth_pos_total_cm"] == tru["pos_total_cm"]  # each basis beside the other
    assert tru["est_pos_total_cm"] == est["pos_total_cm"]
    # the truth basis is FlightLog.metrics' own numbers
    m = _log(pos, off, ref).metrics()
    for k in ("rms_x_cm", "rms_z_cm", "pos_total_cm", "att_total_deg", "pwm_chatter_us"):
        assert tru[k] == m[k], k
    with pytest.raises(ValueError, match="basis = 'camera'"):
        flight_metrics(_log(pos, off, ref), basis="camera")
