"""The fan jet: speed at the hover point, axial decay, radial profile, walls, switch, bad input."""

import math

import numpy as np
import pytest

from quadsmc_gym.world.chamber import CHAMBER, HOVER_POINT
from quadsmc_gym.world.fan import CORE_LENGTH_RATIO, SPREAD_RATE, FanJet

HOVER = np.array([HOVER_POINT])


def test_default_fan_gives_9_m_s_from_the_north_east_at_the_hover_point():
    fan = FanJet()
    v = fan.velocity(0.0, HOVER)[0]
    print(f"fan at hover point: {v} m/s, |v| = {np.linalg.norm(v):.3f} m/s")
    # paper sec. 4.1: "maximum wind speed at the position of the UAV was 9 m/s"
    assert np.linalg.norm(v) == pytest.approx(9.0, rel=1e-9)
    # blowing towards -X and -Y (from the north-east), horizontal, about 21 deg off -X (Fig. 22)
    assert v[0] < 0 and v[1] < 0 and v[2] == 0.0
    angle = math.degrees(math.atan2(-v[1], -v[0]))
    assert 20.0 < angle < 22.5, angle
    # the hover point lies inside the chamber and 0.96 m downstream of the nozzle
    assert fan.target_distance == pytest.approx(0.964, abs=1e-3)


def _axis_points(fan: FanJet, x: np.ndarray, r: float = 0.0) -> np.ndarray:
    """Points at axial distances x and radial offset r (horizontal, perpendicular)."""
    e = fan.axis
    perp = np.cross(e, [0.0, 0.0, 1.0])
    perp /= np.linalg.norm(perp)
    return np.asarray(fan.position) + x[:, None] * e + r * perp


def test_centreline_core_then_one_over_x_decay():
    fan = FanJet(chamber=None)  # free jet: walls would damp the far end
    u0, xc = fan.exit_speed, fan.core_length
    assert xc == pytest.approx(CORE_LENGTH_RATIO * fan.diameter)
    x_core = np.linspace(0.0, 0.99 * xc, 20)
    u = np.linalg.norm(fan.velocity(0.0, _axis_points(fan, x_core)), axis=1)
    np.testing.assert_allclose(u, u0, rtol=1e-12)  # potential core keeps the exit speed
    x_far = np.linspace(xc, 12 * xc, 30)
    u = np.linalg.norm(fan.velocity(0.0, _axis_points(fan, x_far)), axis=1)
    # the 1/x law: U_c x is constant = U0 K D
    np.testing.assert_allclose(u * x_far, u0 * xc, rtol=1e-12)
    # measured decay constant B = U0 D / (U_c x) lies in the round-jet range of Pope (2000,
    # Table 5.1: 5.7 - 6.1) widened to Albertson's 6.2
    b = u0 / u * fan.diameter / x_far
    assert np.all((1 / b > 5.6) & (1 / b < 6.3))


def test_radial_profile_is_gaussian_with_linear_spreading():
    fan = FanJet(chamber=None)
    for x in (2.0 * fan.core_length, 4.0 * fan.core_length):
        r = np.linspace(0.0, 3.0 * SPREAD_RATE * x, 25)
        pts = np.vstack([_axis_points(fan, np.array([x]), ri) for ri in r])
        u = np.linalg.norm(fan.velocity(0.0, pts), axis=1)
        uc = u[0]
        np.testing.assert_allclose(u / uc, np.exp(-0.5 * (r / (SPREAD_RATE * x)) ** 2),
                                   rtol=1e-10)
        # half-velocity radius from the samples (linear interpolation): spreading rate S within
        # the measured round-jet range 0.086 - 0.102 (Pope 2000, Table 5.1)
        r_half = np.interp(0.5, (u / uc)[::-1], r[::-1])
        assert 0.086 < r_half / x < 0.102, r_half / x


def test_core_profile_flat_inside_core_radius():
    fan = FanJet(chamber=None)
    x = 0.5 * fan.core_length
    rc = float(fan.core_radius(x))
    # the momentum-conserving core radius stays within 0.02 D of Albertson's linear one
    assert rc == pytest.approx(0.25 * fan.diameter, abs=0.02 * fan.diameter)
    assert float(fan.core_radius(0.0)) == pytest.approx(0.5 * fan.diameter, rel=0.05)
    pts = np.vstack([_axis_points(fan, np.array([x]), r) for r in np.linspace(0, 0.99 * rc, 5)])
    np.testing.assert_allclose(np.linalg.norm(fan.velocity(0, pts), axis=1), fan.exit_speed)


def test_momentum_flux_is_conserved_downstream():
    # integral of U^2 over a cross-section equals the nozzle's U0^2 pi D^2 / 4: a physical check
    # of the constants K and C together (Albertson's (K C)^2 = 0.252 vs 1/4), within 2 %
    fan = FanJet(chamber=None)
    for x in (0.05 * fan.core_length, 0.3 * fan.core_length, 0.7 * fan.core_length,
              fan.core_length, 3.0 * fan.core_length):
        r = np.linspace(0.0, 0.5 * fan.diameter + 8 * float(fan.gaussian_width(x)), 4000)
        u = fan.exit_speed * fan.profile(np.full_like(r, x), r)
        flux = np.trapezoid(u**2 * 2 * np.pi * r, r)
        assert flux == pytest.approx(fan.exit_speed**2 * np.pi * fan.diameter**2 / 4, rel=0.02)


def test_no_division_by_zero_at_the_nozzle_or_on_the_walls():
    fan = FanJet()
    hx, hy = CHAMBER.half_extents
    special = np.array([
        fan.position,                                     # the nozzle centre
        np.add(fan.position, (0, 0.5 * fan.diameter, 0)),  # the nozzle lip
        [-hx, -0.41, -1.0],                               # where the axis meets the south wall
        [hx, hy, 0.0], [-hx, -hy, -CHAMBER.height],       # corners
        [5.0, 5.0, -1.0],                                 # outside the chamber
    ])
    rng = np.random.default_rng(0)
    grid = rng.uniform(CHAMBER.lower - 0.2, CHAMBER.upper + 0.2, (20000, 3))
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        v = fan.velocity(0.0, np.vstack([special, grid]))
    assert np.isfinite(v).all()
    # the exit speed at the nozzle (the north wall's normal-velocity layer, 0.175 m away, takes
    # 0.2 %)
    assert np.linalg.norm(v[0]) == pytest.approx(fan.exit_speed, rel=0.005)
    np.testing.assert_array_equal(v[5], 0.0)              # no fan air outside the chamber
    # no flow through the south wall: the wall-normal (x) component vanishes on it
    assert v[2, 0] == pytest.approx(0.0, abs=1e-12)
    assert abs(v[2, 1]) > 0.1                             # the tangential part remains


def test_switch_on_ramp_and_off():
    fan = FanJet(t_on=1.0, ramp_time=2.0, t_off=10.0)
    s = [fan.switch(t) for t in (0.0, 1.0, 2.0, 3.0, 9.9, 11.0, 12.0, 13.0)]
    np.testing.assert_allclose(s, [0, 0, 0.5, 1, 1, 0.5, 0, 0])
    v = fan.velocity(2.0, HOVER)
    np.testing.assert_allclose(v, 0.5 * FanJet().velocity(0.0, HOVER))
    assert FanJet().switch(-1e9) == 1.0  # the default fan runs before take-off


@pytest.mark.parametrize("kwargs", [
    dict(speed_at_target=-1.0), dict(diameter=0.0), dict(target=(0.9, 0.345, -1.0)),
    dict(position=(3.0, 0.0, -1.0)), dict(position=(np.nan, 0, -1)), dict(ramp_time=-1.0),
    dict(t_on=5.0, t_off=1.0), dict(wall_layer=0.0),
])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        FanJet(**kwargs)


def test_bad_positions_and_times_raise():
    fan = FanJet()
    with pytest.raises(ValueError, match="non-finite"):
        fan.velocity(0.0, np.array([[0.0, np.nan, -1.0]]))
    with pytest.raises(ValueError, match="shape"):
        fan.velocity(0.0, np.zeros(3))
    with pytest.raises(ValueError, match="time"):
        fan.velocity(float("nan"), HOVER)


def test_plot_script_writes_a_png(tmp_path):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "experiments" / "plot_fan_field.py"
    spec = importlib.util.spec_from_file_location("plot_fan_field", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main(["--out", str(tmp_path / "f.png"), "--resolution", "0.05"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
