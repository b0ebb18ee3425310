"""MujocoPlant: equilibria, the sign and size of every control channel, payload torques, the
string's slack, drag/wind/external hooks, ground effect, argument checks, determinism and
Batch == single-vehicle trajectories."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from quadsmc_gym import mjcf_names as names
from quadsmc_gym.frames import FLIP, mj_to_ned
from quadsmc_gym.plant.base import Plant
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.aero import AIR_DENSITY, ground_effect_factor
from quadsmc_gym.world.payload import payload_from_name
from quadsmc_gym.world.wind import Constant, WindField

HOVER = S500.hover_throttle
UP = np.array([0.0, 0.0, -1.0])  # 1 m altitude, NED


def hover_cmd(n: int = 1) -> np.ndarray:
    return np.full((n, 4), HOVER)


def test_satisfies_the_plant_protocol():
    p = MujocoPlant()
    assert isinstance(p, Plant)
    assert p.dt == pytest.approx(0.004) and p.n_substeps == 2 and p.physics_dt == 0.002
    assert p.model.opt.timestep == 0.002


def test_hover_equilibrium():
    """Every motor at m g / (4 Tmax), motors initialised there, 1 m up: drift < 5 mm in 2 s
    (the issue's bound). Thrust balances weight exactly, so the drift is rounding only."""
    p = MujocoPlant()
    s = p.reset(pos=UP, motors=hover_cmd())
    for _ in range(500):
        s = p.step(hover_cmd())
    assert s.t == pytest.approx(2.0)
    drift = np.linalg.norm(s.pos[0] - UP)
    assert drift < 5e-3
    assert drift < 1e-9  # in fact: exact balance, no torque, no drag at rest
    assert np.abs(s.euler).max() < 1e-9


@pytest.mark.parametrize(("payload", "string"), [(None, "tendon"), ("cm", "tendon"),
                                                 ("offset", "tendon"), ("cm", "rod")])
def test_landed_reset_is_still(payload, string):
    """Default reset: landed at (0, 0, -cm_height_landed). The feet are pre-sunk by the contact's
    equilibrium penetration, so 1 s with motors off moves nothing (1 um bound: far below the
    49 um penetration a wrong gear height would show; the tendon ball rests the same way). The
    rod's ball lies at the rod's end, where its contact shares the ball's weight with the joint:
    the ball settles by tens of um and the vehicle by ~1.5 um (rod bound: 5 um, 100 um)."""
    p = MujocoPlant(payload=payload, string=string)
    s0 = p.reset()
    np.testing.assert_allclose(s0.pos, [[0, 0, -S500.cm_height_landed]], atol=0)
    for _ in range(250):
        s = p.step(np.zeros((1, 4)))
    assert np.abs(s.pos - s0.pos).max() < (1e-6 if string == "tendon" else 5e-6)
    assert np.abs(s.vel).max() < 1e-6 and np.abs(s.rates).max() < 1e-6
    if payload is not None:
        ball_tol = 1e-6 if string == "tendon" else 1e-4
        assert np.abs(s.payload_pos - s0.payload_pos).max() < ball_tol
        pl = payload_from_name(payload)
        assert -s.payload_pos[0, 2] == pytest.approx(pl.radius, abs=3e-4)  # on the floor


def _signal_cmd(channel: int, delta: float) -> np.ndarray:
    """Motor factors for hover plus ``delta`` on one normalised signal (eq. 3 order
    tau_T, tau_R, tau_P, tau_Y), through the one allocation matrix."""
    tau = S500.mix_matrix @ np.full(4, HOVER)
    tau[channel] += delta
    return (S500.unmix_matrix @ tau)[None, :]


@pytest.mark.parametrize("channel", [0, 1, 2, 3])
@pytest.mark.parametrize("delta", [0.02, -0.02])
def test_channel_sign_and_magnitude(channel, delta):
    """A small collective/roll/pitch/yaw signal through the motors gives eq. 1's acceleration.

    The motors are initialised at the command (reset(motors=...)), so the lag and the PWM latch
    hold it exactly over the first tick; from rest the torque is constant over that tick, drag
    and gyroscopic terms are zero at the tick start (held per tick), so the finite difference of
    the first tick is the acceleration. 2 % is the issue's bound; the result is exact to
    rounding, so a tighter 1e-6 relative check guards the gear and site geometry too.
    """
    u = _signal_cmd(channel, delta)
    p = MujocoPlant()
    s0 = p.reset(pos=UP, motors=u)
    s1 = p.step(u)
    eff = S500.channel_effectiveness[channel] * delta
    if channel == 0:
        measured = (s1.vel - s0.vel)[0] / p.dt
        expected = np.array([0.0, 0.0, -eff / S500.m])  # NED: more thrust accelerates up (-z)
    else:
        measured = (s1.rates - s0.rates)[0] / p.dt
        expected = np.zeros(3)
        expected[channel - 1] = eff / S500.inertia[channel - 1]
    k = channel - 1 if channel else 2
    assert np.sign(measured[k]) == np.sign(expected[k])
    assert measured[k] == pytest.approx(expected[k], rel=0.02)
    assert measured[k] == pytest.approx(expected[k], rel=1e-6)
    others = np.delete(measured, k)
    assert np.abs(others).max() < 1e-6 * abs(expected[k])  # no cross-coupling


def test_thrust_follows_the_shared_motor_model_every_substep():
    """A step command from 0.2 to 0.6: the climb over each tick equals the sum over substeps of
    (4 Tmax u_k / m - g) h, with u_k the latched first-order lag (ctrl = Tmax u is written every
    substep, the latch delay included). The expected u_k comes from an integer clock in units
    of 0.5 ms: ticks of 8, substeps of 4, PWM edges every 5."""
    p = MujocoPlant()
    s = p.reset(pos=UP, motors=np.full((1, 4), 0.2))
    cmd = np.full((1, 4), 0.6)
    h = p.physics_dt
    alpha = 1.0 - math.exp(-h / S500.motor_tau)
    u, held = 0.2, 0.2
    for k in range(10):
        vz = s.vel[0, 2]  # NED: the climb is negative
        dv = -0.5 * AIR_DENSITY * S500.drag_area * abs(vz) * vz / S500.m * p.dt  # held drag
        for j in range(p.n_substeps):
            t0, ts = 8 * k, 8 * k + 4 * j
            u = u + ((0.6 if (ts // 5) * 5 >= t0 else held) - u) * alpha
            dv += (S500.g - 4 * S500.Tmax * u / S500.m) * h
        held = 0.6
        s_new = p.step(cmd)
        np.testing.assert_allclose(s_new.motors, u, rtol=1e-12)
        # explicit Euler with the thrust of each substep: exact to rounding
        assert s_new.vel[0, 2] - vz == pytest.approx(dv, rel=1e-9, abs=1e-12)
        s = s_new
    assert 0.2 < s.motors[0, 0] < 0.6  # still lagging after 40 ms (tau = 30 ms)


def _pinned_string_wrench(p: MujocoPlant, seconds: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Hold the vehicle fixed (state restored after every substep) while the ball settles, then
    return the force (world NED, N) and torque about the CM (body FRD, N m) that the string
    exerts on the vehicle: qfrc_constraint on the vehicle's free-joint dofs (the only constraint
    on the airborne vehicle is the string's limit) for the tendon; for the rod, minus the
    generalized force that holds the vehicle still (mj_inverse with qacc = 0), less the vehicle's
    own weight."""
    d = p.get_data(0)
    m = p.model
    info = p._info
    sq = slice(info.vehicle_qpos, info.vehicle_qpos + 7)
    sv = slice(info.vehicle_dof, info.vehicle_dof + 6)
    q_fix = d.qpos[sq].copy()
    for _ in range(round(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
        d.qpos[sq] = q_fix
        d.qvel[sv] = 0.0
    mujoco.mj_forward(m, d)
    assert d.ncon == 0  # nothing touches: the string is the only load path
    assert np.abs(d.qvel).max() < 1e-3  # the ball has settled
    if p.string == "tendon":
        gen = d.qfrc_constraint[sv].copy()
    else:
        d.qacc[:] = 0.0
        mujoco.mj_inverse(m, d)
        gen = -d.qfrc_inverse[sv].copy()
        gen[2] += S500.m * S500.g  # remove the vehicle's own weight (MuJoCo z up)
    return mj_to_ned(gen[0:3]), mj_to_ned(gen[3:6])


@pytest.mark.parametrize("string", ["tendon", "rod"])
def test_offset_payload_torque_matches_the_paper(string):
    """Offset ball hanging still: 0.2278 N m on roll and on pitch (paper section 4.3.1), both
    positive in FRD, within 2 % (the issue's bound; 131.7 g x 9.81 x l/sqrt2 = 0.2284 N m, 0.3 %
    above the paper's rounding). The string pulls the ball's weight straight down."""
    p = MujocoPlant(payload="offset", string=string)
    p.reset(pos=UP)
    force, torque = _pinned_string_wrench(p)
    pl = payload_from_name("offset")
    w = pl.mass * S500.g
    np.testing.assert_allclose(force, [0, 0, w], atol=1e-3 * w)
    assert torque[0] > 0 and torque[1] > 0
    assert torque[0] == pytest.approx(0.2278, rel=0.02)
    assert torque[1] == pytest.approx(0.2278, rel=0.02)
    assert abs(torque[2]) < 1e-6
    np.testing.assert_allclose(torque, pl.static_torque(), atol=1e-4)  # = weight x lever


@pytest.mark.parametrize("string", ["tendon", "rod"])
def test_centred_payload_gives_no_torque(string):
    p = MujocoPlant(payload="cm", string=string)
    p.reset(pos=UP)
    force, torque = _pinned_string_wrench(p)
    assert np.abs(torque).max() < 1e-3  # the bound; it is ~0 (vertical string on axis)
    assert force[2] == pytest.approx(0.1317 * S500.g, rel=1e-3)


def test_ball_hangs_still_at_reset_when_there_is_room():
    """Reset at 1 m with the centred payload and the throttle that carries vehicle + ball: the
    ball starts hanging under the anchor at the string's static stretch, so the whole system is
    in equilibrium: in 1 s nothing moves by more than 10 um (a ball placed at the bare string
    length would bounce by about the 0.22 mm stretch)."""
    p = MujocoPlant(payload="cm")
    pl = payload_from_name("cm")
    u = np.full((1, 4), (S500.m + pl.mass) * S500.g / (4 * S500.Tmax))
    s0 = p.reset(pos=UP, motors=u)
    gap = s0.payload_pos[0] - (UP + pl.attach)
    assert np.abs(gap[:2]).max() < 1e-12 and pl.length < gap[2] < pl.length + 5e-4
    for _ in range(250):
        s = p.step(u)
    assert np.abs(s.pos - s0.pos).max() < 1e-5
    assert np.abs(s.payload_pos - s0.payload_pos).max() < 1e-5


@pytest.mark.parametrize("amp_deg", [10.0, 30.0])
def test_tendon_string_swings_like_a_pendulum(amp_deg):
    """Vehicle held still (weight compensated, state restored every substep), ball released at
    10 and 30 deg: the swing period equals the pendulum's T0 (1 + th^2/16 + 11 th^4/3072),
    T0 = 2 pi sqrt(L / g) = 1.1868 s, within 0.5 % (2 ms sampling of a 6 s record and the
    0.2 mm static stretch are ~0.1 %). The paper's figure-eight swings are 30-45 deg."""
    p = MujocoPlant(payload="cm")
    p.reset(pos=[0.0, 0.0, -1.5])
    d, m, info = p.get_data(0), p.model, p._info
    th = math.radians(amp_deg)
    length = 0.35 + p._string_stretch()[0]
    anchor = d.site_xpos[info.anchor_site].copy()
    d.qpos[info.payload_qpos:info.payload_qpos + 3] = anchor + length * np.array(
        [math.sin(th), 0.0, -math.cos(th)])
    sq, sv = slice(0, 7), slice(0, 6)
    q_fix = d.qpos[sq].copy()
    x = []
    for _ in range(round(6.0 / m.opt.timestep)):
        d.qfrc_applied[2] = S500.m * S500.g  # the vehicle's weight (MuJoCo z up)
        mujoco.mj_step(m, d)
        d.qpos[sq] = q_fix
        d.qvel[sv] = 0.0
        x.append(d.qpos[info.payload_qpos] - anchor[0])
    x = np.array(x)
    t = np.arange(1, len(x) + 1) * m.opt.timestep
    down = t[1:][(x[:-1] > 0) & (x[1:] <= 0)]
    t0 = 2 * math.pi * math.sqrt(0.35 / S500.g)
    expected = t0 * (1 + th**2 / 16 + 11 * th**4 / 3072)
    assert np.diff(down).mean() == pytest.approx(expected, rel=0.005)


def test_string_goes_slack_and_lifts_the_ball_only_when_taut():
    """Tendon string: landed, the ball lies on the floor; climbing, the ball stays put until the
    anchor is a string length above it, then it is lifted (never farther than the string's length
    plus its snap stretch, ~8 mm)."""
    p = MujocoPlant(payload="cm")
    s = p.reset()
    rest = s.payload_pos[0].copy()
    pl = payload_from_name("cm")
    u = np.full((1, 4), 0.42)  # about 2.8 m/s^2 up with the ball
    lifted_at = None
    for k in range(300):
        s = p.step(u)
        anchor = s.pos[0] + pl.attach  # level flight, yaw 0
        dist = np.linalg.norm(s.payload_pos[0] - anchor)
        assert dist < pl.length + 0.01
        if dist < pl.length - 0.01:
            assert np.abs(s.payload_pos[0] - rest).max() < 1e-5  # slack: the ball is untouched
        elif lifted_at is None and -s.payload_pos[0, 2] > pl.radius + 0.005:
            lifted_at = k
    assert lifted_at is not None
    assert -s.payload_pos[0, 2] > 0.2  # hanging well above the floor at the end


def test_drag_on_airspeed_and_last_wind():
    """A vehicle at rest in a 5 m/s north wind feels 1/2 rho CdA |w| w downwind (exact on the
    first tick: loads are held over a tick); .last_wind reports the wind at the CM."""
    p = MujocoPlant(wind=Constant((5.0, 0.0, 0.0)))
    s0 = p.reset(pos=UP, motors=hover_cmd())
    s1 = p.step(hover_cmd())
    np.testing.assert_array_equal(p.last_wind, [[5.0, 0.0, 0.0]])
    f = 0.5 * AIR_DENSITY * S500.drag_area * 25.0
    acc = (s1.vel - s0.vel)[0] / p.dt
    np.testing.assert_allclose(acc, [f / S500.m, 0, 0], rtol=1e-9, atol=1e-12)


def test_payload_ball_feels_its_own_drag():
    """Ball hanging still in a 5 m/s north wind: over the first tick its horizontal acceleration
    is its own drag over its mass (the string is vertical then: its horizontal pull after 4 ms is
    ~1e-6 of the drag, so 1 % is generous)."""
    p = MujocoPlant(payload="cm", wind=Constant((5.0, 0.0, 0.0)))
    s0 = p.reset(pos=UP, motors=hover_cmd())
    s1 = p.step(hover_cmd())
    pl = payload_from_name("cm")
    drag = 0.5 * AIR_DENSITY * pl.drag_area * 25.0
    acc = (s1.payload_vel - s0.payload_vel)[0] / p.dt
    assert acc[0] == pytest.approx(drag / pl.mass, rel=0.01)
    assert abs(acc[1]) < 1e-9


def test_rotational_drag():
    """-K2 w|w| on body rates: from p = 2 rad/s the first tick decelerates at K2 4 / Jx."""
    p = MujocoPlant()
    s0 = p.reset(pos=UP, motors=hover_cmd(), rates=[2.0, 0.0, 0.0])
    s1 = p.step(hover_cmd())
    alpha = (s1.rates - s0.rates)[0] / p.dt
    assert alpha[0] == pytest.approx(-S500.K2 * 4.0 / S500.Jx, rel=1e-9)


def test_external_wrench_frames():
    """force_ned acts in the world, torque_frd in the body: yawed 90 deg, a body-x torque still
    rolls the vehicle (p_dot = tau / Jx) and a north force still accelerates it north."""
    p = MujocoPlant()
    s0 = p.reset(pos=UP, euler=[0.0, 0.0, math.pi / 2], motors=hover_cmd())
    p.set_external_wrench(force_ned=[1.3, 0.0, 0.0], torque_frd=[0.015, 0.0, 0.0])
    s1 = p.step(hover_cmd())
    # 1e-4: the roll of 4 urad after the first substep tilts the thrust by g * 4e-6 over the
    # second (yawed 90 deg, along north)
    np.testing.assert_allclose((s1.vel - s0.vel)[0] / p.dt, [1.0, 0, 0], atol=1e-4)
    np.testing.assert_allclose((s1.rates - s0.rates)[0] / p.dt, [1.0, 0, 0], atol=1e-9)
    p.set_external_wrench()  # cleared
    s2 = p.step(hover_cmd())
    # only rotational drag is left: K2 p^2 / Jx at p = 4 mrad/s is 3e-5 rad/s^2
    np.testing.assert_allclose((s2.rates - s1.rates)[0] / p.dt, [0, 0, 0], atol=1e-4)


def test_ground_effect_scales_thrust_not_yaw_torque():
    """0.2 m up at hover throttle with ground_effect=True: the extra lift is (k - 1) g with k the
    Cheeseman-Bennett factor of the rotor-hub height; a yaw command yaws exactly as without."""
    z = -0.2
    u = _signal_cmd(3, 0.02)
    accs = {}
    for ge in (False, True):
        p = MujocoPlant(ground_effect=ge)
        s0 = p.reset(pos=[0, 0, z], motors=u)
        s1 = p.step(u)
        accs[ge] = ((s1.vel - s0.vel)[0, 2] / p.dt, (s1.rates - s0.rates)[0, 2] / p.dt)
    k = float(ground_effect_factor(np.array([-(z + S500.rotor_z)]))[0])
    assert k > 1.01
    assert accs[True][0] == pytest.approx(-(k - 1.0) * S500.g, rel=1e-6)
    assert accs[False][0] == pytest.approx(0.0, abs=1e-9)
    assert accs[True][1] == pytest.approx(accs[False][1], rel=1e-9)


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown payload 'rock'"):
        MujocoPlant(payload="rock")
    with pytest.raises(ValueError, match="unknown string model"):
        MujocoPlant(payload="cm", string="chain")
    with pytest.raises(ValueError, match="must divide the control tick"):
        MujocoPlant(physics_dt=0.003)
    with pytest.raises(ValueError, match="n = 0"):
        MujocoPlant(n=0)
    p = MujocoPlant()
    with pytest.raises(ValueError, match=r"shape \(1, 4\)"):
        p.step(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="not finite"):
        p.step(np.array([[0.3, np.nan, 0.3, 0.3]]))
    with pytest.raises(ValueError, match="outside"):
        p.step(np.array([[0.3, 1.2, 0.3, 0.3]]))
    with pytest.raises(ValueError, match="non-finite"):
        p.reset(pos=[0.0, np.nan, -1.0])
    with pytest.raises(ValueError, match="non-finite"):
        p.reset(euler=[np.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match="below the landed height"):
        p.reset(pos=[0.0, 0.0, -0.05])
    with pytest.raises(ValueError, match="outside the chamber"):
        p.reset(pos=[1.2, 0.0, -1.0])
    with pytest.raises(ValueError, match="shape"):
        p.reset(motors=np.zeros(3))
    with pytest.raises(ValueError, match="vehicle index"):
        p.get_data(1)
    with pytest.raises(ValueError, match="needs 1 VehicleParams"):
        p.set_vehicles([S500, S500])


def test_slightly_out_of_range_commands_are_clipped():
    """Within 0.05 of [0, 1] a command is clipped, never wrapped: 1.02 flies exactly as 1.0."""
    a, b = MujocoPlant(), MujocoPlant()
    a.reset(pos=UP)
    b.reset(pos=UP)
    for _ in range(5):
        sa = a.step(np.array([[1.02, -0.01, 1.0, 0.5]]))
        sb = b.step(np.array([[1.0, 0.0, 1.0, 0.5]]))
    np.testing.assert_array_equal(sa.pos, sb.pos)
    np.testing.assert_array_equal(sa.motors, sb.motors)
    assert sa.motors.max() <= 1.0 and sa.motors.min() >= 0.0


class _SeededGusts(WindField):
    """A random constant wind per vehicle drawn at reset: tests that the seed reaches the wind."""

    def reset(self, n, seed=None):
        self._v = np.random.default_rng(seed).normal(0.0, 2.0, (n, 3))

    def velocity(self, t, pos):
        return self._v.copy()


def _fly(p: MujocoPlant, seed: int, ticks: int = 150) -> list:
    rng = np.random.default_rng(1)
    out = [p.reset(seed=seed, pos=np.tile(UP, (p.n, 1)), motors=hover_cmd(p.n))]
    for _ in range(ticks):
        out.append(p.step(HOVER + 0.03 * rng.standard_normal((p.n, 4))))
    return out


def _same(a, b) -> bool:
    fields = ("pos", "vel", "euler", "rates", "motors", "payload_pos", "payload_vel")
    return all((getattr(x, f) is None and getattr(y, f) is None)
               or np.array_equal(getattr(x, f), getattr(y, f))
               for x, y in zip(a, b, strict=True) for f in fields)


def test_determinism_same_seed_bit_identical():
    p = MujocoPlant(payload="offset", wind=_SeededGusts())
    first = _fly(p, seed=7)
    again = _fly(p, seed=7)  # same plant, reset: warm-starts and contacts are cleared
    other = _fly(MujocoPlant(payload="offset", wind=_SeededGusts()), seed=7)
    assert _same(first, again) and _same(first, other)
    assert not _same(first, _fly(p, seed=8))  # the seed does matter


@pytest.mark.parametrize(("payload", "string"), [(None, "tendon"), ("offset", "tendon"),
                                                 ("cm", "rod")])
def test_batch_equals_each_vehicle_alone(payload, string):
    """N = 3 in a mujoco.batch.Batch fly bit-identically (1e-12 allowed) to three N = 1 plants
    (plain MjData + mj_step), with different starts (one landed) and different commands."""
    n = 3
    pos = np.array([[0.0, 0.0, -1.0], [0.3, -0.2, -0.8], [0.0, 0.0, -S500.cm_height_landed]])
    eul = np.array([[0.05, 0.0, 0.3], [0.0, -0.1, 0.0], [0.0, 0.0, 0.0]])
    rng = np.random.default_rng(3)
    cmds = HOVER + 0.04 * rng.standard_normal((100, n, 4))
    cmds[:, 2] += 0.05  # the landed one takes off
    wind = Constant((1.0, -0.5, 0.0))
    batch = MujocoPlant(n=n, payload=payload, string=string, wind=wind)
    assert batch._batch is not None
    bs = [batch.reset(pos=pos, euler=eul, motors=np.clip(cmds[0], 0, 1))]
    bs += [batch.step(np.clip(c, 0, 1)) for c in cmds]
    for i in range(n):
        one = MujocoPlant(payload=payload, string=string, wind=wind)
        ss = [one.reset(pos=pos[i], euler=eul[i], motors=np.clip(cmds[0, i], 0, 1))]
        ss += [one.step(np.clip(c[i:i + 1], 0, 1)) for c in cmds]
        for a, b in zip(ss, bs, strict=True):
            for f in ("pos", "vel", "euler", "rates", "motors", "payload_pos", "payload_vel"):
                x, y = getattr(a, f), getattr(b, f)
                if x is None:
                    assert y is None
                else:
                    np.testing.assert_allclose(x[0], y[i], rtol=0, atol=1e-12)


def test_model_mass_and_inertia_are_s500():
    p = MujocoPlant(payload="offset")
    b = mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_BODY, names.VEHICLE_BODY)
    assert p.model.body_mass[b] == S500.m
    np.testing.assert_array_equal(p.model.body_inertia[b], S500.inertia)


def test_set_vehicles_per_vehicle_mass_inertia_and_thrust():
    """Domain randomisation through Batch.expand: after set_vehicles + reset each simulation has
    its own mass, inertia, arm length, g and Tmax (so Qmax / Tmax in the gear), and flies
    accordingly (first-tick accelerations exact)."""
    vs = [S500, S500.replace(m=1.5, Jx=0.02, l=0.27), S500.replace(Tmax=10.0, Jz=0.035, g=9.8)]
    p = MujocoPlant(n=3)
    p.set_vehicles(vs)
    u = np.tile(_signal_cmd(1, 0.02) + _signal_cmd(3, 0.02) - hover_cmd(), (3, 1))
    s0 = p.reset(pos=np.tile(UP, (3, 1)), motors=u)
    s1 = p.step(u)
    for i, v in enumerate(vs):
        mi = p.get_model(i)
        b = mujoco.mj_name2id(mi, mujoco.mjtObj.mjOBJ_BODY, names.VEHICLE_BODY)
        assert mi.body_mass[b] == v.m
        np.testing.assert_array_equal(mi.body_inertia[b], v.inertia)
        thrust = 4 * v.Tmax * u[i].mean()
        acc = (s1.vel - s0.vel)[i] / p.dt
        # abs 1e-7: the roll commanded here tilts the thrust by ~1e-5 rad within the tick
        assert acc[2] == pytest.approx(v.g - thrust / v.m, rel=1e-9, abs=1e-7)
        alpha = (s1.rates - s0.rates)[i] / p.dt
        # roll and yaw together: the gyroscopic p r (Jx - Jz) / Jy term appears in pitch only
        wrench = v.wrench_matrix @ u[i]  # rotor sites (l), gear (Qmax / Tmax) per vehicle
        assert alpha[0] == pytest.approx(wrench[1] / v.Jx, rel=1e-9)
        assert alpha[2] == pytest.approx(wrench[3] / v.Jz, rel=1e-9)
    with pytest.raises(ValueError, match="cm_height_landed"):
        p.set_vehicles([S500, S500.replace(cm_height_landed=0.2), S500])


def test_get_data_matches_the_state_for_a_renderer():
    p = MujocoPlant(n=2, payload="offset")
    p.reset(pos=[[0.0, 0.0, -1.0], [0.2, 0.1, -0.7]])
    for _ in range(20):
        s = p.step(hover_cmd(2))
    for i in range(2):
        d = p.get_data(i)
        b = mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_BODY, names.VEHICLE_BODY)
        np.testing.assert_allclose(mj_to_ned(d.xpos[b]), s.pos[i], atol=1e-12)
        bb = mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_BODY, names.PAYLOAD_BODY)
        np.testing.assert_allclose(mj_to_ned(d.xpos[bb]), s.payload_pos[i], atol=1e-12)
    assert p.describe()["stepper"] == "mujoco.batch.Batch"


def test_rod_payload_kinematics_match_mujoco():
    """The rod variant's ball position/velocity (computed in numpy from qpos/qvel) equal
    MuJoCo's own (mj_forward + mj_objectVelocity) while swinging and tumbling."""
    p = MujocoPlant(payload="offset", string="rod")
    u = hover_cmd() + np.array([[0.04, 0.0, 0.0, 0.0]])
    p.reset(pos=UP, euler=[0.1, 0.2, 0.5], rates=[0.5, -0.3, 1.0], motors=u)
    for _ in range(100):
        s = p.step(u)
    d = p.get_data(0)
    g = mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_GEOM, names.PAYLOAD_GEOM)
    v6 = np.zeros(6)
    mujoco.mj_objectVelocity(p.model, d, mujoco.mjtObj.mjOBJ_GEOM, g, v6, 0)
    np.testing.assert_allclose(s.payload_pos[0], mj_to_ned(d.geom_xpos[g]), atol=1e-12)
    np.testing.assert_allclose(s.payload_vel[0], v6[3:] * FLIP, atol=1e-12)
    assert np.linalg.norm(s.payload_vel[0]) > 0.1  # it is moving
