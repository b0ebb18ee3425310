"""AnalyticPlant: eq. 1 physics, motor path, payload, floor, validation, determinism, batching."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.aero import AIR_DENSITY, ground_effect_factor
from quadsmc_gym.world.wind import Constant, WindField

H = S500.hover_throttle
DT = 1.0 / S500.control_hz


def eq1(state: np.ndarray, v: np.ndarray, p: VehicleParams = S500) -> np.ndarray:
    """Eq. 1 of the paper typed from the text, one vehicle: state (x, y, z, xd, yd, zd, phi,
    theta, psi, p, q, r), motor factors v (4,) -> d(state)/dt. Thrust T_i = Tmax v_i,
    anti-torque Q_i = Qmax v_i (eq. 2), motor order PX4 quad-x."""
    _, _, _, xd, yd, zd, ph, th, ps, pp, qq, rr = state
    T = p.Tmax * np.asarray(v)
    Q = p.Qmax * np.asarray(v)
    tsum = T.sum()
    s, c = math.sin, math.cos
    xdd = -(1 / p.m) * ((s(ph) * s(ps) + c(ph) * s(th) * c(ps)) * tsum + p.K1 * xd * abs(xd))
    ydd = -(1 / p.m) * ((-s(ph) * c(ps) + c(ph) * s(th) * s(ps)) * tsum + p.K1 * yd * abs(yd))
    zdd = -(1 / p.m) * (c(ph) * c(th) * tsum + p.K1 * zd * abs(zd)) + p.g
    k = math.sqrt(2) / 2 * p.l
    pd = (k * (T[1] + T[2] - T[0] - T[3]) - qq * rr * (p.Jz - p.Jy) - p.K2 * pp * abs(pp)) / p.Jx
    qd = (k * (T[0] + T[2] - T[1] - T[3]) - pp * rr * (p.Jx - p.Jz) - p.K2 * qq * abs(qq)) / p.Jy
    rd = ((Q[0] + Q[1] - Q[2] - Q[3]) - pp * qq * (p.Jy - p.Jx) - p.K2 * rr * abs(rr)) / p.Jz
    phd = pp + qq * math.tan(th) * s(ph) + rr * math.tan(th) * c(ph)
    thd = qq * c(ph) - rr * s(ph)
    psd = qq * s(ph) / c(th) + rr * c(ph) / c(th)
    return np.array([xd, yd, zd, xdd, ydd, zdd, phd, thd, psd, pd, qd, rd])


def airborne(n: int = 1, **kw: object) -> AnalyticPlant:
    """A plant with every vehicle at 1 m, level, motors settled at hover."""
    plant = AnalyticPlant(n=n, **kw)
    plant.reset(pos=np.tile([0.0, 0.0, -1.0], (n, 1)), motors=np.full((n, 4), H))
    return plant


# ------------------------------------------------------------------ equilibrium and channels
def test_hover_equilibrium_drift_below_5mm_in_2s() -> None:
    # Hover throttle m g / (4 Tmax) balances gravity exactly (no wind, at rest, no drag), so any
    # drift is integration error; the bound is 5 mm in 2 s.
    plant = airborne(3)
    start = plant.state.pos.copy()
    cmd = np.full((3, 4), H)
    for _ in range(int(2.0 / DT)):
        s = plant.step(cmd)
    assert s.t == pytest.approx(2.0)
    assert np.linalg.norm(s.pos - start, axis=1).max() < 5e-3
    assert np.abs(s.euler).max() < 1e-9  # no torque at all: the attitude must not move
    assert np.allclose(s.motors, H)


@pytest.mark.parametrize("channel", [0, 1, 2, 3])
def test_channel_sign_and_magnitude_match_eq1(channel: int) -> None:
    # A small signal tau on one channel through the mixer (motor lag settled: motors start at the
    # command) must give eq. 1's acceleration: collective dvz/dt = -4 Tmax tau / m, roll/pitch
    # 2 sqrt(2) l Tmax tau / J, yaw 4 Qmax tau / Jz, sign positive for roll/pitch/yaw. Measured
    # from the velocity/rate after one 4 ms tick from rest; drag terms are O(v^2) ~ 1e-4 of it,
    # so 2 % (the bound) is generous.
    tau = np.zeros(4)
    tau[0] = H
    delta = 0.02
    tau[channel] += delta
    u = S500.unmix_matrix @ tau
    plant = AnalyticPlant(n=1)
    plant.reset(pos=[0, 0, -1], motors=u)
    s = plant.step(u)
    arm, tm, qm = S500.l, S500.Tmax, S500.Qmax
    if channel == 0:
        measured = s.vel[0, 2] / DT
        expected = -4 * tm * delta / S500.m
    else:
        measured = s.rates[0, channel - 1] / DT
        expected = {1: 2 * math.sqrt(2) * arm * tm * delta / S500.Jx,
                    2: 2 * math.sqrt(2) * arm * tm * delta / S500.Jy,
                    3: 4 * qm * delta / S500.Jz}[channel]
        assert measured > 0
        others = np.delete(s.rates[0], channel - 1)
        assert np.abs(others).max() < 1e-9 * abs(measured) + 1e-12
    assert measured == pytest.approx(expected, rel=0.02)
    # and the same value from eq. 1 itself with the applied motors
    x = np.zeros(12)
    x[2] = -1
    ref = eq1(x, s.motors[0])
    idx = 5 if channel == 0 else 8 + channel  # z_ddot or p/q/r_dot in eq1's ordering
    assert measured == pytest.approx(ref[idx], rel=0.02)


def test_paper_drag_rhs_equals_eq1_on_a_known_state() -> None:
    # drag="paper" is eq. 1; the only differences are floating-point rounding (1e-12 relative).
    rng = np.random.default_rng(7)
    n = 6
    pos = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-2, -0.5, n)])
    vel = rng.uniform(-2, 2, (n, 3))
    eul = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n),
                           rng.uniform(-3, 3, n)])
    rates = rng.uniform(-3, 3, (n, 3))
    u = rng.uniform(0.1, 0.9, (n, 4))
    plant = AnalyticPlant(n=n, drag="paper")
    plant.reset(pos=pos, euler=eul, vel=vel, rates=rates, motors=u)
    d = plant.derivatives(u)
    for i in range(n):
        x = np.concatenate([pos[i], vel[i], eul[i], rates[i]])
        ref = eq1(x, u[i])
        np.testing.assert_allclose(d["acc"][i], ref[3:6], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d["euler_dot"][i], ref[6:9], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d["rates_dot"][i], ref[9:12], rtol=1e-12, atol=1e-12)


def test_integration_matches_eq1_in_euler_form() -> None:
    # 0.5 s of a tumbling, drifting vehicle with constant motor factors (no latch, lag settled):
    # the plant's rotation-matrix RK4 at 2 ms must match eq. 1 in its Euler-angle form integrated
    # by an adaptive solver at 1e-11 tolerance. RK4's global error at h = 2 ms here is ~1e-9;
    # 1e-7 m / rad leaves margin while catching any wrong term (those give > 1e-3).
    u = np.array([0.40, 0.30, 0.36, 0.33])
    x0 = np.array([0.1, -0.2, -1.0, 0.5, -0.3, 0.2, 0.2, -0.1, 0.4, 1.0, -2.0, 0.5])
    plant = AnalyticPlant(n=1, drag="paper", pwm_rate_hz=0, floor=False)
    plant.reset(pos=x0[:3], vel=x0[3:6], euler=x0[6:9], rates=x0[9:], motors=u)
    steps = 125
    for _ in range(steps):
        s = plant.step(u)
    sol = solve_ivp(lambda t, x: eq1(x, u), (0, steps * DT), x0, rtol=1e-12, atol=1e-12,
                    method="DOP853")
    ref = sol.y[:, -1]
    np.testing.assert_allclose(s.pos[0], ref[0:3], atol=1e-7)
    np.testing.assert_allclose(s.vel[0], ref[3:6], atol=1e-7)
    np.testing.assert_allclose(s.euler[0], ref[6:9], atol=1e-7)
    np.testing.assert_allclose(s.rates[0], ref[9:12], atol=1e-7)


def test_airspeed_drag_uses_wind_once_per_tick() -> None:
    # Vehicle hovering in a 5 m/s wind from the north (air moving +x... here air velocity -x):
    # drag on airspeed v - w = +5 m/s x gives F = -1/2 rho CdA |v_air| v_air.
    wind = Constant((-5.0, 0.0, 0.0))
    plant = airborne(2, wind=wind)
    s = plant.step(np.full((2, 4), H))
    np.testing.assert_allclose(plant.last_wind, [[-5.0, 0, 0]] * 2)
    d = plant.derivatives()
    v_air = s.vel[0] - np.array([-5.0, 0, 0])
    f = -0.5 * AIR_DENSITY * S500.drag_area * np.linalg.norm(v_air) * v_air
    np.testing.assert_allclose(d["acc"][0, 0], f[0] / S500.m, rtol=1e-9)
    assert d["acc"][0, 0] < 0  # pushed downwind (-x)
    # the paper model ignores wind (eq. 1 uses ground velocity)
    p2 = airborne(1, wind=wind, drag="paper")
    assert abs(p2.derivatives()["acc"][0, 0]) < 1e-12


def test_external_wrench_hooks() -> None:
    plant = airborne(2)
    f = np.array([[1.3, -2.6, 0.0], [0.0, 0.0, -1.3]])
    tq = np.array([[0.015, 0.0, 0.0], [0.0, 0.016, 0.029]])
    plant.set_external_wrench(force_ned=f, torque_frd=tq)
    d = plant.derivatives()
    np.testing.assert_allclose(d["acc"], f / S500.m, atol=1e-12)
    np.testing.assert_allclose(d["rates_dot"], tq / S500.inertia, atol=1e-12)
    plant.set_external_wrench()
    d = plant.derivatives()
    assert np.abs(d["acc"]).max() < 1e-12 and np.abs(d["rates_dot"]).max() < 1e-12


def test_gyroscopic_coupling_is_eq1() -> None:
    # Spinning about x and z with no torque: q_dot = -p r (Jx - Jz) / Jy exactly (no K2 for q=0
    # would still damp p and r, so compare the q channel only).
    plant = AnalyticPlant(n=1)
    plant.reset(pos=[0, 0, -1], rates=[2.0, 0.0, 3.0], motors=[H] * 4)
    d = plant.derivatives()
    expect = -2.0 * 3.0 * (S500.Jx - S500.Jz) / S500.Jy
    assert d["rates_dot"][0, 1] == pytest.approx(expect, rel=1e-12)


# ------------------------------------------------------------------ payload
def test_offset_payload_static_torque() -> None:
    # Paper section 4.3.1: the offset ball (131.7 g) under the right-rear leg gives 0.2278 N m on
    # roll and on pitch, both positive. Our geometry gives 1.292 N x l/sqrt(2) = 0.2284 N m:
    # within the 2 % of the paper's figure.
    for model in ("quasistatic", "pendulum"):
        plant = airborne(1, payload="offset", payload_model=model)
        d = plant.derivatives()
        torque = d["rates_dot"][0] * S500.inertia
        assert torque[0] == pytest.approx(0.2278, rel=0.02), model
        assert torque[1] == pytest.approx(0.2278, rel=0.02), model
        assert abs(torque[2]) < 1e-9
        # and the weight: m_p g downward on the vehicle
        assert d["acc"][0, 2] * S500.m == pytest.approx(0.1317 * S500.g, rel=1e-3)


def test_centred_payload_gives_weight_and_no_torque() -> None:
    for model in ("quasistatic", "pendulum"):
        plant = airborne(1, payload="cm", payload_model=model)
        d = plant.derivatives()
        assert np.abs(d["rates_dot"]).max() < 1e-12, model
        assert d["acc"][0, 2] * S500.m == pytest.approx(0.1317 * S500.g, rel=1e-3)


def test_quasistatic_payload_only_when_lifted() -> None:
    # At 0.30 m the offset leg's foot (attach point) is 0.18 m up: less than the 0.35 m string,
    # so the ball rests on the floor and the vehicle carries nothing.
    plant = AnalyticPlant(n=1, payload="offset")
    plant.reset(pos=[0, 0, -0.30], motors=[H] * 4)
    d = plant.derivatives()
    assert np.abs(d["rates_dot"]).max() < 1e-12
    assert abs(d["acc"][0, 2]) < 1e-12
    assert plant.state.payload_pos[0, 2] == pytest.approx(-0.016)  # resting on the floor


def test_pendulum_period_under_a_fixed_pivot() -> None:
    # A vehicle 1e4 times heavier is a fixed pivot: the ball on its 0.35 m string must swing with
    # 2 pi sqrt(L / g) = 1.1868 s (small amplitude 1.5 cm: +0.01 % amplitude correction; the
    # elastic string adds 0.06 mm of length: +0.01 %). 1 % tolerance covers reading the period
    # off zero crossings at the 4 ms tick.
    heavy = S500.replace(m=1.0e4, Jx=1e3, Jy=1e3, Jz=1e3, Tmax=5.0e4, drag_area=0.0, K2=0.0)
    plant = AnalyticPlant(n=1, payload="cm", payload_model="pendulum", vehicle=heavy,
                          floor=False)
    u = (heavy.m + 0.1317) * heavy.g / (4 * heavy.Tmax)
    plant.reset(pos=[0, 0, -1.5], motors=[u] * 4)
    plant._st['ball_pos'][0, 0] += 0.015  # displace the ball north (string taut: see below)
    xs, ts = [], []
    for _ in range(int(5.0 / DT)):
        s = plant.step([u] * 4)
        xs.append(s.payload_pos[0, 0] - s.pos[0, 0])
        ts.append(s.t)
    x, t = np.array(xs), np.array(ts)
    up = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    tc = t[up] + (0 - x[up]) / (x[up + 1] - x[up]) * DT
    period = np.diff(tc).mean()
    assert period == pytest.approx(2 * math.pi * math.sqrt(0.35 / heavy.g), rel=0.01)


# ------------------------------------------------------------------ floor and ground effect
def test_landed_vehicle_with_motors_off_stays_still() -> None:
    plant = AnalyticPlant(n=2)
    s0 = plant.reset(euler=[0.0, 0.0, 0.7])
    for _ in range(250):
        s = plant.step(np.zeros((2, 4)))
    np.testing.assert_array_equal(s.pos, s0.pos)
    np.testing.assert_array_equal(s.euler, s0.euler)
    assert np.abs(s.vel).max() == 0 and np.abs(s.rates).max() == 0
    assert plant.landed.all()
    assert s.pos[0, 2] == -S500.cm_height_landed


def test_take_off_above_weight_and_not_below() -> None:
    # Motors at 1.05 x hover lift the vehicle (net upward force 5 % of weight); an uneven
    # 0.94-0.96 x hover set (below weight, with a torque that would roll and yaw it in the air)
    # does not move it: the floor's friction holds a landed vehicle completely.
    plant = AnalyticPlant(n=2)
    plant.reset(motors=np.array([[1.05 * H] * 4, [0.95 * H] * 4]))
    cmd = np.array([[1.05 * H] * 4, [0.95 * H, 0.96 * H, 0.95 * H, 0.94 * H]])
    for _ in range(125):
        s = plant.step(cmd)
    assert s.pos[0, 2] < -S500.cm_height_landed - 0.01
    assert s.vel[0, 2] < 0
    assert not plant.landed[0]
    assert s.pos[1, 2] == -S500.cm_height_landed and plant.landed[1]
    assert np.abs(s.euler[1]).max() == 0


def test_touchdown_does_not_penetrate_or_bounce() -> None:
    plant = AnalyticPlant(n=1)
    plant.reset(pos=[0, 0, -0.5], motors=[0.2] * 4, vel=[0.3, 0.0, 0.5])
    for _ in range(250):
        s = plant.step([0.2] * 4)
        assert s.pos[0, 2] <= -S500.cm_height_landed + 1e-12
    assert plant.landed[0]
    assert np.abs(s.vel).max() == 0
    assert s.pos[0, 2] == -S500.cm_height_landed


def test_ground_effect_adds_thrust_near_the_floor() -> None:
    z = -0.25
    plant = AnalyticPlant(n=1, ground_effect=True)
    plant.reset(pos=[0, 0, z], motors=[H] * 4)
    d = plant.derivatives()
    ge = ground_effect_factor(np.array([-z - S500.rotor_z]))[0]
    assert ge > 1.0
    expect = S500.g * (1 - ge)  # thrust = weight x ge
    assert d["acc"][0, 2] == pytest.approx(expect, rel=1e-9)
    plain = AnalyticPlant(n=1)
    plain.reset(pos=[0, 0, z], motors=[H] * 4)
    assert abs(plain.derivatives()["acc"][0, 2]) < 1e-12


def test_no_euler_singularity_at_vertical_pitch() -> None:
    # Integrating R, not Euler angles: passing through 90 deg pitch stays finite and on SO(3).
    plant = AnalyticPlant(n=1, floor=False)
    plant.reset(pos=[0, 0, -1], euler=[0.0, math.radians(85), 0.0], rates=[0.0, 3.0, 0.0],
                motors=[H] * 4)
    for _ in range(50):
        s = plant.step([H] * 4)
    assert s.is_finite().all()
    rot = plant._st['rot'][0]
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)


# ------------------------------------------------------------------ validation
def test_bad_arguments_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="unknown payload 'ball'"):
        AnalyticPlant(payload="ball")
    with pytest.raises(ValueError, match="drag model"):
        AnalyticPlant(drag="stokes")
    with pytest.raises(ValueError, match="payload_model"):
        AnalyticPlant(payload="cm", payload_model="rope")
    with pytest.raises(ValueError, match="physics_dt"):
        AnalyticPlant(physics_dt=0.003)
    with pytest.raises(ValueError, match="n = 0"):
        AnalyticPlant(n=0)
    with pytest.raises(ValueError, match="too stiff"):
        AnalyticPlant(payload="cm", payload_model="pendulum", string_hz=500.0)
    plant = AnalyticPlant(n=2)
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        plant.step(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="not finite"):
        plant.step(np.array([[0.3, np.nan, 0.3, 0.3], [0.3] * 4]))
    with pytest.raises(ValueError, match="outside"):
        plant.step(np.array([[0.3, 1.2, 0.3, 0.3], [0.3] * 4]))
    with pytest.raises(ValueError, match="below the floor"):
        plant.reset(pos=[0.0, 0.0, -0.05])
    with pytest.raises(ValueError, match="non-finite"):
        plant.reset(euler=[0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="2 VehicleParams"):
        plant.set_vehicles([S500])
    with pytest.raises(ValueError, match="force_ned"):
        plant.set_external_wrench(force_ned=np.zeros((3, 3)))


def test_commands_slightly_outside_are_clipped() -> None:
    plant = AnalyticPlant(n=1)
    plant.reset(pos=[0, 0, -1], motors=[H] * 4)
    for _ in range(50):
        s = plant.step([1.03, -0.02, 1.0, 0.0])
    assert s.motors.max() <= 1.0 and s.motors.min() >= 0.0


# ------------------------------------------------------------------ determinism and batching
class _NoisyWind(WindField):
    """Seeded white-noise wind (test helper): one draw per call."""

    def reset(self, n: int, seed: int | np.random.Generator | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        return self.rng.normal(0.0, 2.0, np.shape(pos))


def _run(seed: int, n: int = 4) -> np.ndarray:
    plant = AnalyticPlant(n=n, wind=_NoisyWind(), payload="offset", payload_model="pendulum")
    plant.reset(seed=seed, pos=np.tile([0, 0, -1.0], (n, 1)), motors=np.full((n, 4), H))
    rng = np.random.default_rng(0)
    for _ in range(100):
        s = plant.step(H + rng.uniform(-0.02, 0.02, (n, 4)))
    return np.concatenate([s.pos, s.vel, s.euler, s.rates, s.motors, s.payload_pos], axis=1)


def test_same_seed_bit_identical_different_seed_differs() -> None:
    a, b, c = _run(11), _run(11), _run(12)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-6


@pytest.mark.parametrize("payload_model", ["quasistatic", "pendulum"])
def test_batch_equals_each_vehicle_alone(payload_model: str) -> None:
    # Vehicle i of a batch must fly bit-identically to vehicle i alone, per-vehicle parameters
    # included: every operation is elementwise per vehicle in a fixed order (no BLAS or einsum
    # reduction whose summation order depends on N).
    rng = np.random.default_rng(5)
    n = 5
    vehicles = [S500.replace(m=S500.m * (1 + 0.1 * i), Jz=S500.Jz * (1 - 0.05 * i),
                             motor_tau=0.02 + 0.005 * i) for i in range(n)]
    pos = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-1.5, -0.8, n)])
    eul = rng.uniform(-0.3, 0.3, (n, 3))
    cmds = 0.4 + rng.uniform(-0.05, 0.05, (60, n, 4))
    kw = dict(payload="offset", payload_model=payload_model, wind=Constant((1.0, -0.5, 0.2)))
    batch = AnalyticPlant(n=n, **kw)
    batch.set_vehicles(vehicles)
    batch.reset(pos=pos, euler=eul, motors=cmds[0])
    for c in cmds:
        sb = batch.step(c)
    for i in range(n):
        solo = AnalyticPlant(n=1, vehicle=vehicles[i], **kw)
        solo.reset(pos=pos[i], euler=eul[i], motors=cmds[0, i])
        for c in cmds:
            ss = solo.step(c[i:i + 1])
        for name in ("pos", "vel", "euler", "rates", "motors", "payload_pos", "payload_vel"):
            np.testing.assert_array_equal(getattr(ss, name)[0], getattr(sb, name)[i],
                                          err_msg=f"{name} of vehicle {i}")


def test_set_vehicles_takes_effect_at_reset() -> None:
    plant = airborne(2)
    heavy = S500.replace(m=2 * S500.m)
    plant.set_vehicles([S500, heavy])
    # not yet
    assert abs(plant.derivatives()["acc"][1, 2]) < 1e-12
    plant.reset(pos=np.tile([0, 0, -1.0], (2, 1)), motors=np.full((2, 4), H))
    acc = plant.derivatives()["acc"]
    assert abs(acc[0, 2]) < 1e-12
    assert acc[1, 2] == pytest.approx(S500.g / 2, rel=1e-12)  # half the thrust per kg


def test_state_contract() -> None:
    plant = AnalyticPlant(n=3, payload="cm")
    s = plant.reset()
    assert s.t == 0.0 and s.n == 3
    np.testing.assert_allclose(s.pos, [[0, 0, -S500.cm_height_landed]] * 3)
    assert s.motors.shape == (3, 4) and np.all(s.motors == 0)
    assert s.payload_pos is not None and s.payload_pos.shape == (3, 3)
    s1 = plant.step(np.zeros((3, 4)))
    assert s1.t == pytest.approx(plant.dt) and plant.dt == pytest.approx(0.004)
    s1.pos[0, 0] = 99.0  # the State's arrays are copies: editing one must not move the plant
    assert plant.step(np.zeros((3, 4))).pos[0, 0] == 0.0
    assert AnalyticPlant(n=1).reset().payload_pos is None
