"""Chamber turbulence: intensity and spectrum match the parameters, exact for any step,
spatial shape (walls, floor), recirculation, determinism, bad input."""

import math

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.signal import welch

from quadsmc_gym.world.chamber import CHAMBER, HOVER_POINT
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.turbulence import ChamberTurbulence, induced_velocity


def _sample(field, n, dt, steps, pos, seed=0):
    field.reset(n, seed)
    p = np.broadcast_to(np.asarray(pos, dtype=float), (n, 3)).copy()
    out = np.empty((steps, n, 3))
    for k in range(steps):
        out[k] = field.velocity(k * dt, p)
    return out


def _ar1_psd(f, var, tau, dt):
    """One-sided PSD of an OU process sampled every dt (exact AR(1) spectrum)."""
    a = np.exp(-dt / tau)
    return 2.0 * var * (1 - a * a) * dt / (1 + a * a - 2 * a * np.cos(2 * np.pi * f * dt))


def _fit_corner(x, dt, tau0):
    """Welch PSD of every column of x (steps, m), averaged; fit (var, tau); return fc, var."""
    f, p = welch(x, fs=1 / dt, nperseg=min(4096, x.shape[0] // 2), axis=0)
    p = p.mean(axis=1)
    fc0 = 1 / (2 * np.pi * tau0)
    keep = (f > 0) & (f < 15 * fc0)

    def model(ff, lv, ltau):
        return np.log(_ar1_psd(ff, np.exp(lv), np.exp(ltau), dt))

    popt, _ = curve_fit(model, f[keep], np.log(p[keep]), p0=(0.0, math.log(tau0)))
    return 1 / (2 * np.pi * math.exp(popt[1])), math.exp(popt[0])


def test_room_turbulence_std_and_corner_match_parameters():
    turb = ChamberTurbulence(recirculation=False)
    hover = np.array([HOVER_POINT])
    sigma = float(turb.room_intensity(hover)[0])
    tau = float(turb.room_time_constant(hover)[0])
    assert tau == pytest.approx(turb.length_scale / turb.min_convection_speed)
    # 256 vehicles x 3 axes x 200 s at tau = 1 s: about 768 * 200 / (2 tau) = 77 000 independent
    # samples, so the std estimate has a relative standard error of 1 / sqrt(2 * 77 000) = 0.3 %
    # and the Welch-averaged spectrum (768 streams x ~3 segments) about 2 % per bin; the 10 %
    # tolerance of the issue is > 5 standard errors for both.
    dt = 0.02
    w = _sample(turb, 256, dt, 10_000, HOVER_POINT)
    std = w.reshape(-1, 3).std(axis=0)
    fc, var = _fit_corner(w.reshape(w.shape[0], -1), dt, tau)
    fc_expected = 1 / (2 * np.pi * tau)
    print(f"room turbulence at hover: std {std} m/s (expected {sigma:.4f}); corner {fc:.4f} Hz "
          f"(expected {fc_expected:.4f}); fitted variance {var:.4f} (expected {sigma**2:.4f})")
    np.testing.assert_allclose(std, sigma, rtol=0.10)
    assert fc == pytest.approx(fc_expected, rel=0.10)
    assert var == pytest.approx(sigma**2, rel=0.10)


def test_jet_turbulence_std_and_corner_at_the_hover_point():
    fan = FanJet()
    turb = ChamberTurbulence(sigma=0.0, recirculation=False, jet=fan)
    hover = np.array([HOVER_POINT])
    sigma = float(turb.jet_intensity_at(0.0, hover)[0])
    tau = float(turb.jet_time_constant(0.0, hover)[0])
    assert sigma == pytest.approx(turb.jet_intensity * 9.0)
    assert tau == pytest.approx(turb.jet_length_scale / 9.0)
    # tau = 11 ms: 64 x 3 streams x 40 s = 1.0e6 independent samples; std error < 0.1 %
    dt = 0.002
    w = _sample(turb, 64, dt, 20_000, HOVER_POINT)
    std = w.reshape(-1, 3).std(axis=0)
    fc, _ = _fit_corner(w.reshape(w.shape[0], -1), dt, tau)
    print(f"jet turbulence at hover: std {std} m/s (expected {sigma:.3f}); corner {fc:.2f} Hz "
          f"(expected {1 / (2 * np.pi * tau):.2f})")
    np.testing.assert_allclose(std, sigma, rtol=0.10)
    assert fc == pytest.approx(1 / (2 * np.pi * tau), rel=0.10)


def test_statistics_do_not_depend_on_the_callers_step():
    # exact OU update: the correlation at a 0.5 s lag is exp(-0.5 / tau) whatever the step,
    # even with irregular steps. 4000 vehicles x 3 axes = 12 000 pairs: the sample correlation
    # has a std error of (1 - rho^2) / sqrt(12 000) = 0.006, so the tolerance 0.03 is 5 of them.
    turb = ChamberTurbulence(recirculation=False, wall_gain=0.0, low_gain=0.0)
    tau = turb.length_scale / turb.min_convection_speed
    n = 4000
    pos = np.tile(HOVER_POINT, (n, 1))
    expected = math.exp(-0.5 / tau)
    for times in (np.arange(0, 0.5001, 0.004), np.array([0.0, 0.5]),
                  np.concatenate([[0.0], np.sort(np.random.default_rng(3).uniform(0, 0.5, 37)),
                                  [0.5]])):
        turb.reset(n, 7)
        first = turb.velocity(times[0], pos)
        for t in times[1:]:
            last = turb.velocity(t, pos)
        rho = np.corrcoef(first.ravel(), last.ravel())[0, 1]
        assert rho == pytest.approx(expected, abs=0.03), (len(times), rho)


def test_same_time_same_sample_and_time_must_not_go_back():
    turb = ChamberTurbulence()
    turb.reset(3, 1)
    p = np.tile(HOVER_POINT, (3, 1))
    a = turb.velocity(0.1, p)
    np.testing.assert_array_equal(a, turb.velocity(0.1, p))
    with pytest.raises(ValueError, match="backwards"):
        turb.velocity(0.05, p)
    with pytest.raises(ValueError, match="rows"):
        turb.velocity(0.2, p[:2])


def test_intensity_grows_near_walls_and_below_one_metre():
    turb = ChamberTurbulence()
    hx = CHAMBER.half_extents[0]
    centre = turb.room_intensity(np.array([[0, 0, -1.5]]))[0]
    near_wall = turb.room_intensity(np.array([[hx - 0.05, 0, -1.5]]))[0]
    on_wall = turb.room_intensity(np.array([[hx, 0, -1.5]]))[0]
    low = turb.room_intensity(np.array([[0, 0, -0.3]]))[0]
    floor = turb.room_intensity(np.array([[0, 0, 0.0]]))[0]
    # the documented law sigma (1 + wall_gain exp(-d / wall_scale)): at 1.5 m the ceiling is
    # the nearest surface, 0.8 m away
    assert centre == pytest.approx(turb.sigma * (1 + math.exp(-0.8 / turb.wall_scale)))
    assert on_wall == pytest.approx(2.0 * turb.sigma)      # wall_gain = 1 doubles it
    assert centre < near_wall < on_wall
    assert centre < low < floor
    # low_gain = 1 doubles it at the floor (the walls are > 1 m away: + exp(-1.075 / 0.3))
    assert floor == pytest.approx(turb.sigma * (2.0 + math.exp(-1.075 / turb.wall_scale)))
    # above 1 m the altitude term is off
    assert turb.room_intensity(np.array([[0, 0, -1.1]]))[0] == pytest.approx(
        turb.sigma * (1 + math.exp(-1.075 / turb.wall_scale)))


def test_recirculation_is_upward_at_the_walls_and_scales_with_thrust():
    turb = ChamberTurbulence()
    vh = induced_velocity(turb.hover_thrust)
    assert vh == pytest.approx(5.1, abs=0.1)  # momentum theory, S500 at hover, 4 x 10-inch
    u = turb.recirculation_speed
    # continuity: the rotors' volume flux leaves upward through the wall layer
    perimeter = 2 * (CHAMBER.length_x + CHAMBER.width_y)
    assert u * perimeter * turb.recirculation_layer == pytest.approx(
        4 * math.pi * turb.rotor_radius**2 * vh)
    m = turb.mean_flow(np.array([[CHAMBER.length_x / 2, 0, -1.0], [0, 0, -1.0]]))
    assert m[0, 2] == pytest.approx(-u)          # upward (NED -z) at the wall
    assert abs(m[1, 2]) < 0.03 * u               # small at the hover point
    np.testing.assert_array_equal(m[:, :2], 0.0)
    heavy = ChamberTurbulence(hover_thrust=4 * turb.hover_thrust)
    assert heavy.recirculation_speed == pytest.approx(2 * u)  # v_h ~ sqrt(T)
    assert ChamberTurbulence(recirculation=False).mean_flow(np.zeros((1, 3)))[0, 2] == 0.0


def test_determinism_and_seed_dependence():
    fan = FanJet()
    a = _sample(ChamberTurbulence(jet=fan), 4, 0.004, 50, HOVER_POINT, seed=11)
    b = _sample(ChamberTurbulence(jet=fan), 4, 0.004, 50, HOVER_POINT, seed=11)
    c = _sample(ChamberTurbulence(jet=fan), 4, 0.004, 50, HOVER_POINT, seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # vehicles of one batch are independent
    assert not np.allclose(a[:, 0], a[:, 1])


def test_finite_everywhere_including_walls_and_outside():
    turb = ChamberTurbulence(jet=FanJet())
    rng = np.random.default_rng(0)
    pos = rng.uniform(CHAMBER.lower - 0.3, CHAMBER.upper + 0.3, (5000, 3))
    pos[:6] = [CHAMBER.upper, CHAMBER.lower, [0, 0, 0], [1.075, 1.1, -2.3], [0.9, 0.345, -1.0],
               [0, 0, 5.0]]
    turb.reset(len(pos), 0)
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        for t in (0.0, 0.004, 1.0):
            assert np.isfinite(turb.velocity(t, pos)).all()


@pytest.mark.parametrize("kwargs", [dict(sigma=-0.1), dict(jet_intensity=-0.1),
                                    dict(length_scale=0.0), dict(wall_gain=float("nan")),
                                    dict(min_convection_speed=-1.0), dict(hover_thrust=-1.0)])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        ChamberTurbulence(**kwargs)


def test_bad_input_raises():
    turb = ChamberTurbulence()
    with pytest.raises(RuntimeError, match="reset"):
        turb.velocity(0.0, np.zeros((1, 3)))
    turb.reset(1, 0)
    with pytest.raises(ValueError, match="non-finite"):
        turb.velocity(0.0, np.array([[np.nan, 0, -1]]))
    with pytest.raises(ValueError):
        turb.reset(0, 0)
