"""Scenario registry and domain randomisation."""

import dataclasses
import pickle

import numpy as np
import pytest

from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.chamber import HOVER_POINT
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.randomization import NO_RANDOMIZATION, DomainRandomization
from quadsmc_gym.world.scenarios import (
    SCENARIO_NAMES,
    Scenario,
    get_scenario,
    list_scenarios,
    register_scenario,
    unregister_scenario,
)
from quadsmc_gym.world.sensors import VIO_IMU, SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence
from quadsmc_gym.world.wind import Constant, SumField


def test_the_papers_five_scenarios():
    assert SCENARIO_NAMES == ("nominal", "weight_cm", "weight_offset", "wind", "wind_weight")
    payloads = {n: get_scenario(n).payload for n in SCENARIO_NAMES}
    assert payloads == {"nominal": None, "weight_cm": "cm", "weight_offset": "offset",
                        "wind": None, "wind_weight": "cm"}
    for name in SCENARIO_NAMES:
        sc = get_scenario(name)
        assert sc.sensors == VIO_IMU and sc.randomization is None
        w = sc.make_wind()
        fans = [f for f in getattr(w, "fields", (w,)) if isinstance(f, FanJet)]
        assert bool(fans) == name.startswith("wind")
        # nominal still has room turbulence (the paper: "diffused turbulent airflow")
        assert any(isinstance(f, ChamberTurbulence) for f in getattr(w, "fields", (w,)))
        assert isinstance(sc.make_sensors(), SensorModel)
    assert get_scenario("weight_offset").make_payload().attach_frd[0] < 0  # right-rear leg
    assert get_scenario("nominal").make_payload() is None


def test_fresh_field_per_episode():
    sc = get_scenario("wind")
    a, b = sc.make_wind(), sc.make_wind()
    assert a is not b and a.fields[1] is not b.fields[1]
    pos = np.tile(HOVER_POINT, (2, 1))
    a.reset(2, 3)
    b.reset(2, 3)
    np.testing.assert_array_equal(a.velocity(0.0, pos), b.velocity(0.0, pos))


def test_scenarios_are_frozen_and_picklable():
    sc = get_scenario("wind")
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.payload = "cm"
    assert pickle.loads(pickle.dumps(sc)) == sc


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError) as err:
        get_scenario("windy")
    for name in SCENARIO_NAMES:
        assert name in str(err.value)


def _steady_gust() -> Constant:
    return Constant((-2.0, 0.0, 0.0))


def test_register_refuses_duplicates_unless_overwrite():
    sc = Scenario("test_gusty", None, _steady_gust, description="user scenario")
    try:
        register_scenario(sc)
        assert get_scenario("test_gusty") is sc and "test_gusty" in list_scenarios()
        with pytest.raises(ValueError, match="already registered"):
            register_scenario(Scenario("test_gusty", "cm", _steady_gust))
        sc2 = register_scenario(Scenario("test_gusty", "cm", _steady_gust), overwrite=True)
        assert get_scenario("test_gusty") is sc2
        with pytest.raises(ValueError, match="already registered"):
            register_scenario(Scenario("nominal"))
    finally:
        unregister_scenario("test_gusty")
    assert "test_gusty" not in list_scenarios()
    with pytest.raises(ValueError):
        unregister_scenario("nominal")


@pytest.mark.parametrize("kwargs", [dict(name=""), dict(name="x", payload="tail"),
                                    dict(name="x", wind=Constant()),
                                    dict(name="x", sensors="vio")])
def test_bad_scenarios_raise(kwargs):
    with pytest.raises(ValueError):
        Scenario(**kwargs)


def test_wind_factory_must_return_a_field():
    with pytest.raises(ValueError, match="WindField"):
        Scenario("bad", wind=lambda: 3.0).make_wind()
    assert isinstance(get_scenario("wind").make_wind(), SumField)


def test_randomization_draws_within_documented_ranges():
    dr = DomainRandomization()
    draw = dr.sample(500, 7)
    assert len(draw.vehicles) == 500 and all(isinstance(v, VehicleParams) for v in draw.vehicles)
    arr = {k: np.array([getattr(v, k) for v in draw.vehicles])
           for k in ("m", "Jx", "Jz", "Tmax", "Qmax", "motor_tau", "drag_area")}
    assert np.all(np.abs(arr["m"] / S500.m - 1) <= 0.05)
    assert np.all(np.abs(arr["Jx"] / S500.Jx - 1) <= 0.10)
    assert np.all(np.abs(arr["Tmax"] / S500.Tmax - 1) <= 0.05)
    np.testing.assert_allclose(arr["Qmax"] / S500.Qmax, arr["Tmax"] / S500.Tmax)
    assert np.all((arr["motor_tau"] >= 0.02) & (arr["motor_tau"] <= 0.05))
    assert np.all(np.abs(arr["drag_area"] / S500.drag_area - 1) <= 0.30)
    assert np.all((draw.noise_scale >= 0.5) & (draw.noise_scale <= 2.0))
    # 500 uniform draws spread over the range (not stuck at the centre): std of U(-a, a) is
    # a / sqrt(3); 10 % tolerance is > 3 standard errors (~3 % for n = 500)
    assert np.std(arr["drag_area"] / S500.drag_area) == pytest.approx(0.30 / 3**0.5, rel=0.1)
    # other parameters untouched
    assert all(v.l == S500.l and v.K1 == S500.K1 for v in draw.vehicles)


def test_randomization_is_seeded_and_off_means_base():
    a, b, c = (DomainRandomization().sample(4, s) for s in (1, 1, 2))
    assert a.vehicles == b.vehicles and a.vehicles != c.vehicles
    np.testing.assert_array_equal(a.noise_scale, b.noise_scale)
    none = NO_RANDOMIZATION.sample(3, 0)
    assert all(v == S500 for v in none.vehicles)
    np.testing.assert_array_equal(none.noise_scale, 1.0)


@pytest.mark.parametrize("kwargs", [dict(mass_rel=-0.1), dict(drag_area_rel=1.0),
                                    dict(motor_tau_range=(0.05, 0.02)),
                                    dict(noise_scale_range=(0.0, 1.0))])
def test_bad_randomization_ranges_raise(kwargs):
    with pytest.raises(ValueError):
        DomainRandomization(**kwargs)


def test_randomised_inertias_stay_physical():
    # Jx + Jy >= Jz must hold for every draw (the S500 sits near that edge: 0.031 vs 0.029).
    from quadsmc_gym.world.randomization import DomainRandomization

    draw = DomainRandomization().sample(5000, 3)
    j = np.array([[v.Jx, v.Jy, v.Jz] for v in draw.vehicles])
    assert (j[:, 0] + j[:, 1] >= j[:, 2]).all()
    assert (j[:, 2] < 0.029 * 1.1).all() and (j[:, 2] > 0.029 * 0.9).all()


def test_a_custom_scenario_flies_its_payload_and_fan_through_gym_make():
    """custom_scenario (issue 16): a 300 g ball on 0.5 m and a 12 m/s fan, through gym.make on
    both plants. Physics: the ball hangs its string length below the attachment point once the
    vehicle holds a hover; the jet blows 12 m/s at the hover point."""
    import gymnasium as gym

    import quadsmc_gym
    from quadsmc_gym.control import SMCController
    from quadsmc_gym.world.payload import Payload
    from quadsmc_gym.world.scenarios import custom_scenario

    sc = custom_scenario("wind", payload=Payload(mass=0.3, length=0.5), fan_speed=12.0)
    assert sc.name == "wind+payload-cm-300g-50cm+fan12"
    assert pickle.loads(pickle.dumps(sc)) == sc  # worker processes get it whole
    fan = sc.make_wind().fields[0]
    np.testing.assert_allclose(np.linalg.norm(fan.velocity(0.0, np.array([HOVER_POINT]))), 12.0,
                               rtol=1e-9)
    for backend in ("analytic", "mujoco"):
        env = gym.make("quadsmc_gym/S500Hover-v1", scenario=sc, backend=backend,
                       trajectory_kwargs={"takeoff": False})
        assert env.unwrapped.plant.payload == sc.payload
        log = quadsmc_gym.rollout(env, SMCController(), seed=0, max_steps=1500)
        assert not log.crashed
        drop = log.payload_pos[-1] - log.pos[-1]  # NED: the ball below the CM, z positive
        # 0.05 m attach below the CM + 0.5 m string; swing and tilt within 5 cm
        assert abs(drop[2] - 0.55) < 0.05, (backend, drop)


def test_custom_scenario_names_every_change_and_refuses_bad_values():
    from quadsmc_gym.world.scenarios import custom_scenario

    assert custom_scenario("wind_weight", payload_mass=0.3).name == \
        "wind_weight+payload-cm-300g-35cm"
    assert custom_scenario("weight_offset", payload=None).payload is None
    no_fan = custom_scenario("wind", fan_speed=0.0)
    assert no_fan.name == "wind+nofan" and isinstance(no_fan.make_wind(), ChamberTurbulence)
    moved = custom_scenario("nominal", fan_speed=5.0, fan_position=(0.9, -0.3, -1.0))
    assert moved.make_wind().fields[0].position == (0.9, -0.3, -1.0)
    assert custom_scenario("wind").name == "wind"  # nothing changed
    with pytest.raises(ValueError, match="mass"):
        custom_scenario("wind", payload_mass=-1.0)
    with pytest.raises(ValueError, match="fan_speed"):
        custom_scenario("wind", fan_speed=float("nan"))
    with pytest.raises(ValueError, match="unknown scenario"):
        custom_scenario("windy")


@pytest.mark.slow
def test_render_cli_flies_a_custom_scenario_quick_with_progress(tmp_path, capsys):
    """``quadsmc render --quick`` with the scenario options (issue 16): the 300 g ball and the
    12 m/s fan on the analytic backend, 10 s flown, a PNG and an mp4 written, progress shown."""
    pytest.importorskip("imageio")
    from quadsmc_gym.cli import main

    rc = main(["render", "--quick", "--task", "hover", "--backend", "analytic", "--scenario",
               "wind", "--payload-mass", "0.3", "--fan-speed", "12", "--width", "64",
               "--height", "48", "--fps", "5", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    stem = "hover_wind+payload-cm-300g-35cm+fan12_smc_analytic"
    assert (tmp_path / f"{stem}.png").stat().st_size > 0
    assert (tmp_path / f"{stem}.mp4").stat().st_size > 0
    assert "10.0 s flown" in out and "render" in err  # the tqdm bar is on stderr
