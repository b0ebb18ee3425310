"""Aerodynamic calibration: the default fan pushes a still vehicle at the hover point with the
paper's observer reading (sec. 4.3.1, Fig. 22); drag and ground-effect models; drift downwind."""

import math

import numpy as np
import pytest

from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.aero import AIR_DENSITY, drag_force, ground_effect_factor
from quadsmc_gym.world.chamber import HOVER_POINT
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.scenarios import get_scenario

HOVER = np.array([HOVER_POINT])
PAPER_FORCE_XY = np.array([-0.5, -0.2])  # N, sec. 4.3.1: "wind force in X ~ -0.5 N ... Y ~ -0.2 N"


def test_fan_force_on_a_still_vehicle_at_the_hover_point():
    wind = FanJet().velocity(0.0, HOVER)
    force = drag_force(np.zeros((1, 3)) - wind, S500.drag_area)[0]
    angle = math.degrees(math.atan2(force[1], force[0]))
    print(f"calibration: fan force at hover = {force} N, |F| = {np.linalg.norm(force):.4f} N, "
          f"direction {angle:.1f} deg (drag_area {S500.drag_area} m^2)")
    # the acceptance: within 10 % of 0.5 N in -X and 0.2 N in -Y
    np.testing.assert_allclose(force[:2], PAPER_FORCE_XY, rtol=0.10)
    assert force[2] == 0.0
    # and the magnitude equals 1/2 rho CdA U^2 with U = 9 m/s
    assert np.linalg.norm(force) == pytest.approx(0.5 * AIR_DENSITY * S500.drag_area * 81.0)


def test_wind_scenario_mean_force_with_turbulence():
    # the full wind scenario (fan + jet and room turbulence + recirculation): the quadratic drag
    # of the fluctuations adds ~ 2 sigma^2 / U^2 = 3 % to the mean; still within 10 %.
    # 512 vehicles x 4 s: the mean's standard error is under 2 mN (see the printed spread).
    n, steps, dt = 512, 1000, 0.004
    wind = get_scenario("wind").make_wind()
    wind.reset(n, 2023)
    pos = np.tile(HOVER_POINT, (n, 1))
    f = np.empty((steps, n, 3))
    for k in range(steps):
        f[k] = drag_force(-wind.velocity(k * dt, pos), S500.drag_area)
    mean = f.mean(axis=(0, 1))
    spread = f.mean(axis=0).std(axis=0) / math.sqrt(n)
    print(f"wind scenario: mean force at hover {mean} N (+- {spread} N), rms fluctuation "
          f"{f.reshape(-1, 3).std(axis=0)} N")
    np.testing.assert_allclose(mean[:2], PAPER_FORCE_XY, rtol=0.10)
    assert abs(mean[2]) < 0.02


def test_nominal_scenario_force_is_small():
    # no fan: the room air (0.25 m/s turbulence) pushes with a few mN at most on this drag area
    n = 256
    wind = get_scenario("nominal").make_wind()
    wind.reset(n, 1)
    pos = np.tile(HOVER_POINT, (n, 1))
    f = np.array([drag_force(-wind.velocity(k * 0.004, pos), S500.drag_area)
                  for k in range(250)])
    assert np.abs(f.mean(axis=(0, 1))).max() < 0.005


def test_drag_points_downwind_and_opposes_motion():
    rng = np.random.default_rng(0)
    wind = rng.normal(size=(100, 3)) * 5
    f = drag_force(-wind, 0.01)  # still vehicle
    cos = np.sum(f * wind, axis=1) / np.linalg.norm(f, axis=1) / np.linalg.norm(wind, axis=1)
    np.testing.assert_allclose(cos, 1.0)
    vel = rng.normal(size=(100, 3))
    f = drag_force(vel, np.full(100, 0.02))  # still air, per-vehicle area
    assert np.all(np.sum(f * vel, axis=1) < 0)


@pytest.mark.parametrize("bad", [-0.01, float("nan"), np.array([0.01, -1.0])])
def test_negative_drag_area_raises(bad):
    with pytest.raises(ValueError, match="drag_area"):
        drag_force(np.ones((2, 3)), bad)
    if np.ndim(bad) == 0 and not math.isnan(bad):
        with pytest.raises(ValueError):
            S500.replace(drag_area=bad)


def test_ground_effect_cheeseman_bennett():
    r = 0.127
    h = np.array([[1.0, 0.5, 0.25, 0.1]])  # per-rotor shape works too
    expected = 1.0 / (1.0 - (r / (4 * h)) ** 2)
    np.testing.assert_allclose(ground_effect_factor(h), expected)
    assert ground_effect_factor(np.array([10.0]))[0] == pytest.approx(1.0, abs=1e-4)
    # capped near and below the floor, never infinite
    np.testing.assert_allclose(ground_effect_factor(np.array([0.0, -0.1, 1e-9])), 1.5)
    assert np.all(np.diff(ground_effect_factor(np.linspace(0.01, 2, 50))) <= 0)  # monotone
    with pytest.raises(ValueError):
        ground_effect_factor(np.array([np.nan]))


def _plant_class(name):
    if name == "analytic":
        from quadsmc_gym.plant.analytic import AnalyticPlant
        return AnalyticPlant
    from quadsmc_gym.plant.mujoco_plant import MujocoPlant
    return MujocoPlant


@pytest.mark.parametrize("plant_name", ["analytic", "mujoco"])
def test_passive_vehicle_drifts_downwind_in_the_fan(plant_name):
    # motors off at the hover point, weight cancelled by an external vertical force (held on a
    # frictionless vertical guide), released: it drifts along the jet axis, away from the fan.
    fan = FanJet()
    plant = _plant_class(plant_name)(n=1, wind=fan)
    plant.reset(seed=0, pos=HOVER[0])
    plant.set_external_wrench(force_ned=np.array([0.0, 0.0, -S500.m * S500.g]))
    for _ in range(125):  # 0.5 s
        state = plant.step(np.zeros((1, 4)))
    # the plant feels the fan's wind at its CM (evaluated once per tick, at most a tick old)
    np.testing.assert_allclose(plant.last_wind, fan.velocity(state.t, state.pos), rtol=1e-3)
    d = state.pos[0] - HOVER[0]
    cos = d @ fan.axis / np.linalg.norm(d)
    a = 0.5 * AIR_DENSITY * S500.drag_area * 81.0 / S500.m
    print(f"{plant_name}: passive drift after 0.5 s: {d} m (0.5 a t^2 = {0.5 * a * 0.25:.4f} m)")
    assert cos > 0.999                       # downwind, along the jet axis
    # the airspeed falls as it picks up speed: slightly less than 1/2 a t^2 (within 5 %)
    assert np.linalg.norm(d) == pytest.approx(0.5 * a * 0.25, rel=0.05)
    assert np.linalg.norm(d) < 0.5 * a * 0.25
