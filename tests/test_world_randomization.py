"""Domain randomisation of the lab world's real vehicle and estimate errors
(quadsmc_gym/world/randomization.py): per-vehicle motor spread, CM offset, battery sag, thrust
curvature and attitude bias, seeded, within their documented ranges, drawn after the existing
draws (which stay what they were), and flown by both plants, the sensors and the envs."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import quadsmc_gym  # noqa: F401  (registers the ids)
from quadsmc_gym.contracts import State
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.lab import IDEAL, LAB, RealVehicle, world_attitude_bias
from quadsmc_gym.world.randomization import NO_RANDOMIZATION, DomainRandomization
from quadsmc_gym.world.sensors import SensorConfig, SensorModel

HOVER_ID = "quadsmc_gym/S500Hover-v1"
DEG = math.pi / 180.0
FIELDS = ("m", "Jx", "Jy", "Jz", "Tmax", "Qmax", "motor_tau", "drag_area")

# DomainRandomization().sample(3, 0) computed before the lab draws existed (commit cb8460d):
# per vehicle m, Jx, Jy, Jz, Tmax, Qmax, motor_tau, drag_area, and the noise scales.
PINNED_SEED0 = [
    [1.3178050193517892, 0.013549582906585585, 0.017002464765440872, 0.030552047641474414,
     9.943108105524066, 0.15536106414881354, 0.025269668618076772, 0.00967809847754674],
    [1.2700722727893032, 0.015319907327301539, 0.016734388995148796, 0.029253024950499456,
     9.152242152293246, 0.14300378362958197, 0.045895367670496595, 0.010489735659904544],
    [1.2403265581117053, 0.016305217271363304, 0.017010731373188905, 0.02611588330098686,
     9.820469228572746, 0.15344483169644915, 0.036243836607472754, 0.007886909829560055],
]
PINNED_NOISE_SEED0 = [0.5940130589082695, 1.2668527357987103, 1.226357004808037]


def _values(draw):
    return [[float(getattr(v, k)) for k in FIELDS] for v in draw.vehicles]


# ------------------------------------------------------------------ the draws
@pytest.mark.parametrize("world", [None, "ideal", "lab"])
def test_existing_draws_for_seed_0_are_pinned(world):
    # The products of uniform draws are IEEE-exact: equal bit for bit. The noise scale passes
    # exp / log (another libm may change the last bit): 1e-15 relative.
    draw = DomainRandomization().sample(3, 0, world=world)
    assert _values(draw) == PINNED_SEED0
    np.testing.assert_allclose(draw.noise_scale, PINNED_NOISE_SEED0, rtol=1e-15, atol=0)
    if world == "lab":
        assert len(draw.real) == 3 and draw.euler_bias.shape == (3, 3)
    else:  # a world without a real vehicle or estimate errors draws nothing more
        assert draw.real is None and draw.euler_bias is None


def test_lab_draws_lie_within_their_documented_ranges():
    dr = DomainRandomization()
    r = dr.motor_spread_rel
    world_bias = np.array(world_attitude_bias(LAB, S500))
    # 200 episodes as the envs draw them (one vehicle per seed) and one draw of 200 vehicles
    draws = [dr.sample(1, s, world=LAB) for s in range(200)]
    reals = [d.real[0] for d in draws] + dr.sample(200, 7, world=LAB).real
    bias = np.concatenate([d.euler_bias for d in draws])
    spread = np.array([rv.motor_spread for rv in reals])
    cm = np.array([rv.cm_offset for rv in reals])
    sag = np.array([rv.battery_sag_v_per_min for rv in reals])
    curv = np.array([rv.curvature for rv in reals])
    np.testing.assert_allclose(spread.mean(axis=1), 1.0, rtol=0, atol=1e-15)
    assert (spread >= (1 - r) / (1 + r / 2)).all() and (spread <= (1 + r) / (1 - r / 2)).all()
    assert (np.abs(cm[:, :2]) <= 0.008).all() and (cm[:, 2] == 0.0).all()
    assert ((sag >= 0.05) & (sag <= 0.25)).all()
    assert ((curv >= 0.0) & (curv <= 0.15)).all()
    assert (np.abs(bias[:, :2] - world_bias[:2]) <= 1.0 * DEG).all()
    assert (bias[:, 2] == world_bias[2]).all()
    # spread over the ranges, not stuck at a point: std of U(-a, a) is a / sqrt(3); 400 samples
    # give a standard error of ~3.5 % on it, 15 % is > 4 of them
    assert np.std(cm[:, :2]) == pytest.approx(0.008 / 3**0.5, rel=0.15)
    assert np.std(bias[:, :2] - world_bias[:2]) == pytest.approx(DEG / 3**0.5, rel=0.15)
    assert np.std(sag) == pytest.approx(0.2 / 12**0.5, rel=0.15)
    assert np.std(curv) == pytest.approx(0.15 / 12**0.5, rel=0.15)
    assert 0.5 * r / 3**0.5 < np.std(spread) < r / 3**0.5
    # the fixed parts: one flight stack's dead band and pack, the hover offset that defines
    # the full thrust (and, in the sensor configuration, the VIO latency)
    base = LAB.vehicle
    assert all((rv.dead_band, rv.battery_start_v, rv.hover_offset_z)
               == (base.dead_band, base.battery_start_v, base.hover_offset_z) for rv in reals)


def test_lab_draws_are_seeded():
    dr = DomainRandomization()
    a, b, c = (dr.sample(2, s, world=LAB) for s in (4, 4, 5))
    assert a.real == b.real and a.real != c.real and a.real[0] != a.real[1]
    np.testing.assert_array_equal(a.euler_bias, b.euler_bias)
    assert (a.euler_bias != c.euler_bias)[:, :2].all()


def test_a_none_range_keeps_the_worlds_value():
    keep = DomainRandomization(motor_spread_rel=None, cm_offset_max=None,
                               battery_sag_range=None, curvature_range=None,
                               attitude_bias_max=None)
    d = keep.sample(2, 0, world=LAB)
    assert d.real == [LAB.vehicle, LAB.vehicle]
    np.testing.assert_array_equal(d.euler_bias, [world_attitude_bias(LAB, S500)] * 2)
    assert _values(d) == _values(DomainRandomization().sample(2, 0))
    none = NO_RANDOMIZATION.sample(2, 3, world=LAB)
    assert none.real == [LAB.vehicle] * 2 and all(v == S500 for v in none.vehicles)
    only_cm = DomainRandomization(motor_spread_rel=None, battery_sag_range=None,
                                  curvature_range=None).sample(1, 0, world=LAB).real[0]
    assert only_cm.motor_spread == LAB.vehicle.motor_spread
    assert only_cm.cm_offset != LAB.vehicle.cm_offset


@pytest.mark.parametrize("kwargs", [dict(motor_spread_rel=-0.01), dict(motor_spread_rel=0.5),
                                    dict(cm_offset_max=0.1), dict(attitude_bias_max=0.1),
                                    dict(battery_sag_range=(0.3, 0.1)),
                                    dict(curvature_range=(0.0, 1.5)),
                                    dict(cm_offset_max=float("nan"))])
def test_bad_lab_ranges_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        DomainRandomization(**kwargs)


# ------------------------------------------------------------------ the plants
def _real(cm_x: float, **kw) -> RealVehicle:
    return dataclasses.replace(LAB.vehicle, cm_offset=(cm_x, 0.0, 0.0),
                               motor_spread=(1.0, 1.0, 1.0, 1.0), **kw)


@pytest.mark.parametrize("plant_cls", [AnalyticPlant, MujocoPlant])
def test_plants_build_the_rotor_records_from_the_real_vehicles_at_reset(plant_cls):
    plant = plant_cls(2, world="lab")
    rp = plant._rp  # the array the compiled kernels hold: updated in place
    world_rec = plant.rotor_records
    rv = [dataclasses.replace(LAB.vehicle, motor_spread=(1.03, 0.97, 1.01, 0.99),
                              cm_offset=(0.006, -0.002, 0.0), battery_sag_v_per_min=0.2,
                              curvature=0.1), None]
    plant.set_vehicles([S500, S500], rv)
    np.testing.assert_array_equal(plant.rotor_records, world_rec)  # not before the reset
    plant.reset(ids=[1])  # row 0's stays pending
    np.testing.assert_array_equal(plant.rotor_records, world_rec)
    plant.reset(ids=[0])
    rec = plant.rotor_records
    assert plant._rp is rp
    np.testing.assert_allclose(rec["t_full"][0],
                               rv[0].full_thrust(S500) * np.array(rv[0].motor_spread),
                               rtol=1e-15)
    np.testing.assert_array_equal(rec["cm"][0], [0.006, -0.002, 0.0])
    np.testing.assert_allclose(rec["arm"][0], S500.motor_positions_frd - rec["cm"][0],
                               rtol=0, atol=1e-17)
    assert rec["curvature"][0] == 0.1
    assert rec["sag_per_s"][0] == pytest.approx(0.2 / 60 / LAB.vehicle.battery_start_v)
    np.testing.assert_array_equal(rec[1], world_rec[1])  # None: the world's vehicle
    assert plant.real_vehicles == rv
    plant.set_vehicles([S500, S500])  # real None: back to the world's at the next reset
    plant.reset()
    np.testing.assert_array_equal(plant.rotor_records, world_rec)
    with pytest.raises(ValueError, match="real"):
        plant.set_vehicles([S500, S500], [LAB.vehicle])
    with pytest.raises(ValueError, match="real"):
        plant.set_vehicles([S500, S500], LAB.vehicle)


@pytest.mark.parametrize("plant_cls", [AnalyticPlant, MujocoPlant])
def test_a_cm_ahead_of_the_rotors_pitches_the_nose_down(plant_cls):
    # Equal motors at the hover factor, no spread: with the CM 8 mm ahead of the geometric
    # centre the thrusts act behind it, M_y = -cm_x T: the nose goes down (FRD pitch rate < 0),
    # with it 8 mm behind, up; the same magnitude both ways (mirror images).
    plant = plant_cls(2, world="lab")
    plant.set_vehicles([S500, S500], [_real(0.008), _real(-0.008)])
    u = np.full((2, 4), S500.hover_throttle)
    plant.reset(pos=np.array([[0.0, 0.0, -1.2], [0.0, 0.0, -1.2]]), motors=u)
    for _ in range(25):  # 0.1 s
        st = plant.step(u)
    q = st.rates[:, 1]
    assert q[0] < -0.05 and q[1] > 0.05, q
    assert q[0] == pytest.approx(-q[1], rel=0.02)


# ------------------------------------------------------------------ the sensors
QUIET = dict(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0, rates_std=0, cutoff_hz=None,
             latency_ticks=0)


def test_per_vehicle_bias_adds_to_the_truth_exactly_and_holds_until_the_next_reset():
    # dyadic truth and biases: truth + bias is exact, so the estimate equals it bitwise
    cfg_bias = (1 / 64, -1 / 128, 0.0)
    s = SensorModel(SensorConfig(**QUIET, euler_bias=cfg_bias))
    own = np.array([[3 / 64, -13 / 1024, 0.0], [0.0, 0.0, 0.0], [-1 / 32, 1 / 16, 1 / 256]])
    s.reset(3, 0, euler_bias=own)
    np.testing.assert_array_equal(s.euler_bias, own)
    rng = np.random.default_rng(1)

    def check(expected):
        euler = rng.integers(-3000, 3000, (3, 3)) / 4096.0
        z = np.zeros((3, 3))
        est = s.measure(State(t=0.0, pos=z, vel=z, euler=euler, rates=z,
                              motors=np.zeros((3, 4))))
        np.testing.assert_array_equal(est.euler, euler + expected)

    for _ in range(5):
        check(own)
    s.reset(3, 1, ids=[2])  # row 2 back to the configuration's bias, rows 0, 1 keep theirs
    expected = own.copy()
    expected[2] = cfg_bias
    check(expected)
    s.reset(3, 2, ids=[1], euler_bias=[[1 / 8, 0.0, 0.0]])
    expected[1] = (1 / 8, 0.0, 0.0)
    check(expected)
    np.testing.assert_array_equal(s.euler_bias, expected)
    with pytest.raises(ValueError, match="euler_bias"):
        s.reset(3, 0, euler_bias=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="euler_bias"):
        s.reset(3, 0, euler_bias=np.full((3, 3), 0.3))  # beyond MAX_EULER_BIAS (degrees?)


def test_the_configurations_bias_given_per_row_reads_the_same_numbers():
    # the default path (no euler_bias) and the configuration's bias passed per row: bit for bit
    from quadsmc_gym.world.lab import estimate_config
    from quadsmc_gym.world.sensors import VIO_IMU

    cfg = estimate_config(LAB, VIO_IMU)
    a, b = SensorModel(cfg), SensorModel(cfg)
    a.reset(2, 9, noise_scale=np.array([1.0, 1.5]))
    b.reset(2, 9, noise_scale=np.array([1.0, 1.5]), euler_bias=[cfg.euler_bias] * 2)
    for k in range(60):
        t = k * 0.004
        e = np.array([[0.1 * math.sin(t), 0.2, 3.1], [0.0, -0.1, -3.1 + t]])
        truth = State(t=t, pos=np.ones((2, 3)), vel=np.zeros((2, 3)), euler=e,
                      rates=np.zeros((2, 3)), motors=np.zeros((2, 4)))
        ea, eb = a.measure(truth), b.measure(truth)
        for ch in ("pos", "vel", "euler", "rates"):
            np.testing.assert_array_equal(getattr(ea, ch), getattr(eb, ch))


# ------------------------------------------------------------------ the envs
def _episode(seed, backend="analytic", **kw):
    env = gym.make(HOVER_ID, backend=backend, domain_randomization=True, **kw)
    env.reset(seed=seed)
    u = env.unwrapped
    return u.plant.rotor_records, u.sensors.euler_bias, u


def test_lab_env_draws_per_episode_from_its_seed():
    rec_a, bias_a, env = _episode(11)
    rec_b, bias_b, _ = _episode(12)
    rec_c, bias_c, _ = _episode(11)
    world_bias = np.array(env.sensor_config.euler_bias)  # the lab world's, in the config
    assert env.world is LAB and not (bias_a == world_bias).all()
    for rec, bias in ((rec_a, bias_a), (rec_b, bias_b)):
        spread = rec["t_full"][0] / rec["t_full"][0].mean()  # the drawn factors (mean 1)
        assert (np.abs(spread - 1.0) <= 0.047).all()
        assert (np.abs(rec["cm"][0, :2]) <= 0.008).all() and rec["cm"][0, 2] == 0.0
        assert (np.abs(bias[0, :2] - world_bias[:2]) <= DEG).all()
    spread = [r["t_full"][0] / r["t_full"][0].mean() for r in (rec_a, rec_b, rec_c)]
    assert not np.allclose(spread[0], spread[1]) and not np.allclose(rec_a["cm"], rec_b["cm"])
    assert not np.allclose(bias_a, bias_b)
    np.testing.assert_array_equal(rec_a, rec_c)
    np.testing.assert_array_equal(bias_a, bias_c)
    # the next episode of the same env draws anew
    env.reset()
    assert not np.array_equal(env.plant.rotor_records, rec_a)


def test_lab_env_draws_are_the_same_in_a_fresh_process():
    rec, bias, _ = _episode(11)
    code = ("import json, gymnasium as gym, quadsmc_gym\n"
            f"e = gym.make({HOVER_ID!r}, backend='analytic', domain_randomization=True)\n"
            "e.reset(seed=11)\n"
            "u = e.unwrapped\n"
            "r = u.plant.rotor_records\n"
            "print(json.dumps([r['t_full'].tolist(), r['cm'].tolist(), r['curvature'].tolist(),"
            " r['sag_per_s'].tolist(), u.sensors.euler_bias.tolist()]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == [rec["t_full"].tolist(), rec["cm"].tolist(), rec["curvature"].tolist(),
                   rec["sag_per_s"].tolist(), bias.tolist()]


def test_a_sensor_given_whole_keeps_its_own_bias_and_the_ideal_world_draws_no_lab_parts():
    _, bias, env = _episode(3, sensor="ideal")
    np.testing.assert_array_equal(bias, 0.0)  # the "ideal" estimate stays the truth
    assert not env.setup.world_bias
    _, bias, env = _episode(3, sensor={"latency_ticks": 2})  # a dict keeps the world's bias
    assert env.setup.world_bias and (bias[0, :2] != env.sensor_config.euler_bias[:2]).all()
    rec, bias, env = _episode(3, world="ideal")
    assert not rec["t_full"].any() and env.plant.real_vehicles == [None]  # zeros: unread
    np.testing.assert_array_equal(bias, 0.0)
    assert env.world is IDEAL
