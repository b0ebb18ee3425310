"""Every per-tick fact of the lab world (quadsmc_gym/world/lab.py: each field of ``RotorAero``,
``RealVehicle``, ``EstimateErrors`` and ``LabAir``) against an independent expectation: a
hand-solved value, a sign or a conservation law, on the loads (``world.rotors.loads_at``) and on
both plants where a plant applies it (their first tick from rest, or a flight of known
duration).

What tests/test_world_rotors.py, test_world_randomization.py, test_world_sensors.py and
test_world_plumbing.py already check is not repeated here (the inflow law at the default slope
and radius, the H-force and flapping at the hover rotor speed on the loads, the CM offset along
x, the rotor records, the bias adding to the truth, the VIO delay in ticks). Each fact below is
isolated: every other load of :class:`RotorAero` is switched off (``_only``), the real vehicle
is balanced unless its field is the one tested, and the plants fly without ground effect.

Tolerances:

* the loads: the compiled sums against the hand formula, 1e-12 relative (a few roundings),
  1e-9 where the inflow is solved (Newton to ~1e-12, tests/test_world_rotors.py);
* a plant's first tick: the lab loads are held over the tick from its start, so the velocity
  and rate changes over the tick are ``a dt`` and ``alpha dt``; what moves within the tick is
  the attitude (at ``alpha`` ~ 1 rad/s^2 it turns by ``alpha dt^2 / 2`` ~ 1e-5 rad, tilting the
  thrust and the H-force by that: ~1e-4 m/s^2) and the rates (``K2 w|w| / J`` at ``w = alpha
  dt``: ~1e-4 rad/s^2, which the analytic plant's RK4 sees and MuJoCo's held load does not):
  2e-3 relative with an absolute floor of 1e-4 (``RTOL``, ``ATOL``) covers both and stays
  hundreds of times below what a sign flip, a factor 2 or a dropped term changes (the loads
  tested are 0.05-3 m/s^2 and rad/s^2).

Mutation spot-check (the commit that added this paragraph has the table): 45 one-line changes
of these facts in world/lab.py, world/rotors.py and the two plants (sign flips, factors of 2,
dropped terms, a field ignored in favour of its default) each fail at least one test here;
among them the three that tests/test_world_*.py let pass (the airspeed's sign in the body
drag, battery sag that raises the thrust, the attitude bias's sign).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadsmc_gym.contracts import State
from quadsmc_gym.frames import rotmat_from_euler
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.plant.factory import make_plant
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.aero import AIR_DENSITY
from quadsmc_gym.world.chamber import HOVER_POINT
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.lab import (
    LAB,
    EstimateErrors,
    LabAir,
    RealVehicle,
    RotorAero,
    World,
    estimate_config,
    world_air,
    world_attitude_bias,
)
from quadsmc_gym.world.rotors import loads_at
from quadsmc_gym.world.sensors import SensorConfig, SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence
from quadsmc_gym.world.wind import Constant

PLANTS = {"analytic": AnalyticPlant, "mujoco": MujocoPlant}
POS = np.array([0.0, 0.0, -1.2])  # m, NED: free air, well inside the chamber
W = S500.weight  # N
M = S500.m  # kg
G = S500.g
J = S500.inertia  # kg m^2
U_H = S500.hover_throttle  # the model's hover factor: T = Tmax u = W / 4 per rotor
ARMS = S500.motor_positions_frd  # hubs from the geometric centre, body FRD, m
SPIN = np.array([1.0, 1.0, -1.0, -1.0])  # PX4 order: 1, 2 CCW (+z yaw reaction), 3, 4 CW
HALF_RHO = 0.5 * AIR_DENSITY  # kg/m^3
OFF = dict(inflow_slope=0.0, rotor_drag=0.0, flap_moment=0.0, body_drag_area=0.0,
           arm_drag_area=0.0)
BALANCED = RealVehicle(curvature=0.0, dead_band=0.0, battery_sag_v_per_min=0.0,
                       motor_spread=(1.0, 1.0, 1.0, 1.0), cm_offset=(0.0, 0.0, 0.0))
LIFT = np.array([0.0, 0.0, -W])  # N, NED: the hover thrust of a level vehicle
RTOL = 2e-3  # a plant's first tick against a * dt (module docstring)
ATOL = 1e-4  # m/s^2 and rad/s^2, the same


def _only(**on: float) -> RotorAero:
    """A RotorAero with every load off (no inflow effect, no drag, no flapping) but ``on``."""
    return RotorAero(**{**OFF, **on})


def _world(rotors: RotorAero, vehicle: RealVehicle | None = None) -> World:
    """The lab world with these rotors and vehicle (None: the model's thrust Tmax u)."""
    return LAB.replace(rotors=rotors, vehicle=vehicle)


def _v_h(thrust: float, radius: float = 0.127) -> float:
    """Momentum theory's hover induced velocity of one rotor at ``thrust`` N, m/s."""
    return math.sqrt(thrust / (2.0 * AIR_DENSITY * math.pi * radius**2))


def _tau(lc: float, mu: float, s: float) -> float:
    """tau = 1 - s (l - 1), l = lc + tau / sqrt(mu^2 + l^2) (rotors.py), by bisection."""
    def f(x: float) -> float:
        return x - lc - (1 + s - s * x) / math.sqrt(mu * mu + x * x)
    lo, hi = 1e-3, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return 1 + s - s * 0.5 * (lo + hi)


def _curve(u: float, k: float, d: float) -> float:
    """The documented thrust curve (1 - k) x + k x^2, x = (u - d) / (1 - d) in [0, 1]."""
    x = min(max((u - d) / (1.0 - d), 0.0), 1.0)
    return (1.0 - k) * x + k * x * x


def _first_tick(kind: str, world: World, *, wind=(0.0, 0.0, 0.0), u=None, vel=None,
                rates=None, air=None) -> tuple[np.ndarray, np.ndarray]:
    """A plant of ``kind`` at POS, still (or at ``vel``, ``rates``), motors already at ``u``
    (default the model's hover factor), in ``air`` (default a Constant ``wind``), no ground
    effect: (acceleration NED m/s^2, angular acceleration FRD rad/s^2) over the first tick."""
    field = Constant(tuple(wind)) if air is None else air
    plant = PLANTS[kind](1, world=world, wind=field, ground_effect=False)
    cmd = np.full((1, 4), U_H) if u is None else np.asarray(u, dtype=float).reshape(1, 4)
    v0 = np.zeros((1, 3)) if vel is None else np.asarray(vel, dtype=float).reshape(1, 3)
    w0 = np.zeros((1, 3)) if rates is None else np.asarray(rates, dtype=float).reshape(1, 3)
    plant.reset(seed=0, pos=POS[None], motors=cmd, vel=v0, rates=w0)
    st = plant.step(cmd)
    return (st.vel[0] - v0[0]) / plant.dt, (st.rates[0] - w0[0]) / plant.dt


# ====================================================================== RotorAero
def test_body_drag_opposes_the_airspeed_at_the_cm_with_half_rho_cda_v_squared():
    cda = 0.008
    w = _world(_only(body_drag_area=cda))
    cases = [  # (vehicle velocity, wind at the CM), NED m/s
        (np.array([2.0, -1.0, 0.5]), np.zeros(3)),   # flying through still air
        (np.zeros(3), np.array([-3.0, 1.5, 0.0])),   # held still in a wind: pushed downwind
        (np.array([1.0, 1.0, 0.0]), np.array([-2.0, 0.5, -0.5])),
    ]
    for vel, wind in cases:
        r = loads_at(w, S500, None, POS, np.full(4, U_H), vel=vel, wind=wind)
        air = vel - wind  # the airspeed, not the ground speed
        drag = -HALF_RHO * cda * np.linalg.norm(air) * air
        np.testing.assert_allclose(r["force"], drag + LIFT, rtol=1e-12, atol=1e-14)
        assert np.dot(r["force"] - LIFT, air) < 0  # it opposes the airspeed
        np.testing.assert_allclose(r["torque"], 0.0, atol=1e-15)  # it acts at the CM
    # moving with the air: no airspeed, no drag
    r = loads_at(w, S500, None, POS, np.full(4, U_H), vel=np.array([1.0, -2.0, 0.3]),
                 wind=np.array([1.0, -2.0, 0.3]))
    np.testing.assert_allclose(r["force"], LIFT, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kind", PLANTS)
def test_both_plants_are_pushed_downwind_by_the_body_and_arm_drag(kind):
    """Held still in a horizontal wind: F = 1/2 rho (CdA_body + 4 CdA_arm) |w| w, downwind; the
    arms' part acts at the hubs, rotor_z above the CM, so it pitches/rolls by r_z e_z x F_arm."""
    body, arm = 0.008, 0.005
    wind = np.array([-4.0, 3.0, 0.0])
    acc, alpha = _first_tick(kind, _world(_only(body_drag_area=body, arm_drag_area=arm)),
                             wind=wind)
    f_body = HALF_RHO * body * np.linalg.norm(wind) * wind
    f_arm = 4 * HALF_RHO * arm * np.linalg.norm(wind) * wind
    np.testing.assert_allclose(acc, (f_body + f_arm) / M, rtol=RTOL, atol=ATOL)
    assert np.dot(acc, wind) > 0  # downwind
    torque = np.cross([0.0, 0.0, S500.rotor_z], f_arm)  # level: body axes = world axes
    np.testing.assert_allclose(alpha, torque / J, rtol=RTOL, atol=ATOL)
    # a southerly wind (blowing north) on arms above the CM tips the nose down (FRD My < 0)
    _, alpha_n = _first_tick(kind, _world(_only(arm_drag_area=arm)), wind=(5.0, 0.0, 0.0))
    assert alpha_n[1] < 0


def test_arm_drag_on_a_yawing_vehicle_brakes_the_yaw_by_4_half_rho_cda_r2_l3():
    """Yaw rate r, no translation: each hub moves at r l tangentially (l the hub's distance from
    the axis), its drag k (r l)^2 opposes it at lever l: Mz = -4 k |r| r l^3, no net force.
    Only the arm drag is on (the H-force brakes the yaw too, and is tested on its own)."""
    cda = 0.005
    k = HALF_RHO * cda
    w = _world(_only(arm_drag_area=cda))
    ell = math.hypot(ARMS[0, 0], ARMS[0, 1])  # = S500.l
    for r in (6.0, -3.0):
        out = loads_at(w, S500, None, POS, np.full(4, U_H), rates=np.array([0.0, 0.0, r]))
        assert out["torque"][2] == pytest.approx(-4 * k * abs(r) * r * ell**3, rel=1e-12)
        np.testing.assert_allclose(out["torque"][:2], 0.0, atol=1e-15)
        np.testing.assert_allclose(out["force"], LIFT, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kind", PLANTS)
def test_both_plants_feel_the_h_force_as_rotor_drag_times_the_airspeed(kind):
    """A still vehicle at hover thrust in a horizontal wind w: the four H-forces sum to
    rotor_drag m w (mass-normalised: the acceleration is rotor_drag w, 0.2 /s x w), at the hubs
    rotor_z above the CM (moment r_z e_z x F_H)."""
    d = 0.2
    wind = np.array([2.0, -1.0, 0.0])
    acc, alpha = _first_tick(kind, _world(_only(rotor_drag=d)), wind=wind)
    np.testing.assert_allclose(acc, d * wind, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(alpha, np.cross([0.0, 0.0, S500.rotor_z], d * M * wind) / J,
                               rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("u_over_hover", [2.0, 0.5])
def test_h_force_and_flapping_scale_with_the_rotor_speed_sqrt_of_the_thrust(u_over_hover):
    """Omega / Omega_h = sqrt(T_s / T_h): at twice the hover thrust the H-force and the flapping
    moment are sqrt(2) times their hover values; a stopped motor has neither."""
    v = np.array([1.2, -0.7, 0.0])  # in-plane airspeed, level vehicle
    u = np.full(4, U_H * u_over_hover)
    speed = math.sqrt(u_over_hover)  # Omega / Omega_h
    d, kf = 0.3, 0.004
    h = loads_at(_world(_only(rotor_drag=d)), S500, None, POS, u, vel=v)
    np.testing.assert_allclose(h["force"][:2], -d * M * speed * v[:2], rtol=1e-12)
    f = loads_at(_world(_only(flap_moment=kf)), S500, None, POS, u, vel=v)
    # k_flap Omega e_z x v_inplane per rotor: (-v_y, v_x, 0)
    np.testing.assert_allclose(f["torque"], 4 * kf * speed * np.array([-v[1], v[0], 0.0]),
                               rtol=1e-12, atol=1e-15)
    stopped = loads_at(_world(_only(rotor_drag=d, flap_moment=kf)), S500, None, POS,
                       np.zeros(4), vel=v)
    np.testing.assert_allclose(stopped["force"], 0.0, atol=1e-15)
    np.testing.assert_allclose(stopped["torque"], 0.0, atol=1e-15)


@pytest.mark.parametrize("kind", PLANTS)
def test_both_plants_pitch_nose_up_into_a_headwind_by_the_flapping_moment(kind):
    """Held still in a wind from the north (blowing south, w_x < 0): the in-plane airspeed is
    +x (the vehicle 'flies forward' through the air) and the disks flap back: My = 4 k_flap
    |w| > 0, nose up. A wind from the west (blowing east, w_y > 0) is an airspeed to the left:
    the vehicle 'flies left' and the disks flap right, Mx = k_flap e_z x v_air = +4 k_flap w_y
    (the right side down)."""
    kf = 0.004
    w = _world(_only(flap_moment=kf))
    _, alpha = _first_tick(kind, w, wind=(-3.0, 0.0, 0.0))
    np.testing.assert_allclose(alpha, [0.0, 4 * kf * 3.0 / J[1], 0.0], rtol=RTOL, atol=ATOL)
    _, alpha = _first_tick(kind, w, wind=(0.0, 2.0, 0.0))
    np.testing.assert_allclose(alpha, [4 * kf * 2.0 / J[0], 0.0, 0.0], rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("limit", [-1.0, -0.5])
def test_descents_faster_than_the_vortex_ring_limit_are_held_at_it(limit):
    """Axial inflow below ``vortex_ring_limit v_h`` is held there: descending at 1.5 and 3 v_h
    gives the thrust of a descent at exactly limit v_h; a slower descent is not held."""
    s = 0.85
    w = _world(_only(inflow_slope=s, vortex_ring_limit=limit))
    vh = _v_h(W / 4)
    t_h = S500.Tmax * U_H
    for lc in (-1.5, -3.0):  # descent speed over v_h (NED +z is down)
        r = loads_at(w, S500, None, POS, np.full(4, U_H), vel=np.array([0.0, 0.0, -lc * vh]))
        np.testing.assert_allclose(r["thrust"], t_h * _tau(limit, 0.0, s), rtol=1e-9)
    slow = 0.5 * limit  # above the limit: momentum theory at the real inflow
    r = loads_at(w, S500, None, POS, np.full(4, U_H), vel=np.array([0.0, 0.0, -slow * vh]))
    np.testing.assert_allclose(r["thrust"], t_h * _tau(slow, 0.0, s), rtol=1e-9)
    assert _tau(limit, 0.0, s) > _tau(slow, 0.0, s) > 1.0  # descending raises the thrust


@pytest.mark.parametrize("kind", PLANTS)
def test_both_plants_hold_a_fast_descent_through_the_air_at_the_vortex_ring_limit(kind):
    """Air rising through the disks at 2 v_h is a descent of 2 v_h relative to the air: with
    the limit at -1 the thrust is T_h tau(-1), and the vehicle accelerates upwards by
    g (tau(-1) - 1)."""
    s = 0.85
    vh = _v_h(W / 4)
    acc, _ = _first_tick(kind, _world(_only(inflow_slope=s, vortex_ring_limit=-1.0)),
                         wind=(0.0, 0.0, -2.0 * vh))
    assert acc[2] == pytest.approx(G * (1.0 - _tau(-1.0, 0.0, s)), rel=RTOL)
    assert acc[2] < 0  # more thrust: it rises (NED)


@pytest.mark.parametrize("slope, radius", [(0.5, 0.127), (0.85, 0.2), (1.2, 0.1)])
def test_the_inflow_follows_the_configured_slope_and_rotor_radius(slope, radius):
    """v_h = sqrt(T / (2 rho pi R^2)) of the configured radius, and tau of the configured slope:
    climbing at 1 m/s and flying level at 2 m/s through still air."""
    w = _world(_only(inflow_slope=slope, rotor_radius=radius))
    assert w.rotors.disk_area == pytest.approx(math.pi * radius**2, rel=1e-15)
    vh = _v_h(W / 4, radius)
    t_h = S500.Tmax * U_H
    climb = loads_at(w, S500, None, POS, np.full(4, U_H), vel=np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(climb["thrust"], t_h * _tau(1.0 / vh, 0.0, slope), rtol=1e-9)
    level = loads_at(w, S500, None, POS, np.full(4, U_H), vel=np.array([1.2, -1.6, 0.0]))
    np.testing.assert_allclose(level["thrust"], t_h * _tau(0.0, 2.0 / vh, slope), rtol=1e-9)
    assert level["thrust"][0] > t_h > climb["thrust"][0]  # translational lift; climb loses


@pytest.mark.parametrize("kind", PLANTS)
def test_both_plants_feel_a_gust_through_the_rotors_of_another_radius(kind):
    """The vertical gust of tests/test_world_rotors.py on 8-inch rotors (R = 0.1 m, so a larger
    v_h): the sink rate follows g (1 - tau(w / v_h(R)))."""
    s, radius, gust = 0.85, 0.1, 1.5
    acc, _ = _first_tick(kind, _world(_only(inflow_slope=s, rotor_radius=radius)),
                         wind=(0.0, 0.0, gust))
    assert acc[2] == pytest.approx(G * (1.0 - _tau(gust / _v_h(W / 4, radius), 0.0, s)),
                                   rel=RTOL)


@pytest.mark.parametrize("kind", PLANTS)
def test_the_reaction_torque_and_levers_follow_each_rotors_thrust_in_a_climb(kind):
    """Unequal motor factors in a gust down through the disks (a climb relative to the air):
    each rotor's inflow is solved at its own v_h (sqrt of its own static thrust), and the
    wrench is T_j's levers and spin_j (Qmax / Tmax) T_j (Table 1's ratio) -- by hand."""
    s, gust = 0.85, 1.0
    u = np.array([0.37, 0.35, 0.31, 0.30])  # a yaw (CCW pair higher), a pitch and a roll
    t_s = S500.Tmax * u
    t = np.array([ts * _tau(gust / _v_h(ts), 0.0, s) for ts in t_s])
    torque = np.array([np.sum(-ARMS[:, 1] * t), np.sum(ARMS[:, 0] * t),
                       np.sum(SPIN * S500.Qmax / S500.Tmax * t)])
    w = _world(_only(inflow_slope=s))
    r = loads_at(w, S500, None, POS, u, wind=np.array([0.0, 0.0, gust]))
    np.testing.assert_allclose(r["thrust"], t, rtol=1e-9)
    np.testing.assert_allclose(r["torque"], torque, rtol=1e-9)
    acc, alpha = _first_tick(kind, w, wind=(0.0, 0.0, gust), u=u)
    assert acc[2] == pytest.approx(G - t.sum() / M, rel=RTOL)
    np.testing.assert_allclose(alpha, torque / J, rtol=RTOL, atol=ATOL)
    assert abs(alpha[2]) > 0.3  # the reaction torque is a real part of it (rad/s^2)


# ====================================================================== RealVehicle
@pytest.mark.parametrize("k, d", [(0.05, 0.0), (0.3, 0.05), (0.0, 0.08)])
def test_the_real_thrust_curve_and_dead_band_by_hand(k, d):
    """T_j = T_full c(u), c = (1 - k) x + k x^2, x = (u - d) / (1 - d) clipped, with T_full the
    thrust that hovers at the observer's command (W + hover_offset_z) / (4 Tmax); below the
    dead band the motor gives nothing (and, not turning, no H-force)."""
    rv = dataclasses.replace(BALANCED, curvature=k, dead_band=d)
    u_hover = (W + rv.hover_offset_z) / (4 * S500.Tmax)
    t_full = W / (4 * _curve(u_hover, k, d))
    u = np.array([0.5 * d, 0.5, 0.8, 1.0]) if d > 0 else np.array([0.0, 0.5, 0.8, 1.0])
    w = _world(_only(rotor_drag=0.2), rv)
    r = loads_at(w, S500, None, POS, u, vel=np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(r["thrust"], [t_full * _curve(x, k, d) for x in u], rtol=1e-12,
                               atol=1e-15)
    assert r["thrust"][0] == 0.0 and r["thrust"][3] == pytest.approx(t_full, rel=1e-12)
    # the H-force of the three turning rotors only, each at its own rotor speed
    omega = np.sqrt(r["thrust"] / (W / 4))
    assert r["force"][0] == pytest.approx(-0.2 * M / 4 * omega.sum() * 1.0, rel=1e-12)


@pytest.mark.parametrize("kind", PLANTS)
@pytest.mark.parametrize("offset", [-3.0, 2.0])
def test_both_plants_hover_at_the_observers_command_and_climb_at_the_models(kind, offset):
    """hover_offset_z: 4 Tmax u - W = offset at the command that hovers the real vehicle. At
    that command both plants neither climb nor sink; at the model's hover factor W / (4 Tmax)
    the real thrust 4 T_full c(u) differs from W by the hand-computed amount."""
    rv = dataclasses.replace(BALANCED, hover_offset_z=offset, curvature=0.1)
    w = _world(_only(), rv)
    u_real = (W + offset) / (4 * S500.Tmax)
    acc, alpha = _first_tick(kind, w, u=np.full(4, u_real))
    np.testing.assert_allclose(acc, 0.0, atol=1e-9)
    np.testing.assert_allclose(alpha, 0.0, atol=1e-9)
    t_full = W / (4 * _curve(u_real, 0.1, 0.0))
    acc, _ = _first_tick(kind, w, u=np.full(4, U_H))
    assert acc[2] == pytest.approx(G - 4 * t_full * _curve(U_H, 0.1, 0.0) / M, rel=RTOL)
    assert (acc[2] < 0) == (offset < 0)  # the observer reads -3 N: the real rotors lift more


@pytest.mark.parametrize("v0", [16.4, 12.0])
def test_battery_sag_lowers_the_thrust_by_the_square_of_the_voltage(v0):
    """V(t) = V0 - sag t, thrust at a fixed factor ~ (V / V0)^2: after 5 min at the default
    0.12 V/min the thrust is (1 - 0.6 / V0)^2 of the fresh one; it never rises over a flight."""
    sag = 0.12
    rv = dataclasses.replace(BALANCED, battery_start_v=v0, battery_sag_v_per_min=sag)
    w = _world(_only(), rv)
    u = np.full(4, rv.hover_command())
    fresh = loads_at(w, S500, None, POS, u, t=0.0)["thrust"]
    np.testing.assert_allclose(fresh.sum(), W, rtol=1e-12)
    later = loads_at(w, S500, None, POS, u, t=300.0)["thrust"]
    np.testing.assert_allclose(later / fresh, (1.0 - sag * 5.0 / v0) ** 2, rtol=1e-12)
    # over a flight long enough to drain the pack (V0 / sag minutes and beyond)
    ts = np.linspace(0.0, 2.0 * v0 / sag * 60.0, 41)
    thrust = np.array([loads_at(w, S500, None, POS, u, t=t)["thrust"].sum() for t in ts])
    assert (np.diff(thrust) <= 0).all() and (thrust >= 0).all()
    assert thrust[-1] < thrust[0]


@pytest.mark.parametrize("kind", PLANTS)
def test_both_plants_sink_by_the_battery_sag_over_one_second(kind):
    """A fast sag (s = sag / 60 / V0 = 0.1 /s) at the hover command: the thrust falls as
    W (1 - s t)^2, so the vertical speed after T = 1 s is g (T - (1 - (1 - s T)^3) / (3 s))
    = 0.0967 g (0.948 m/s, down). The plants hold the thrust over each 2 ms substep (a left
    Riemann sum of an increasing deficit: 0.2 % low); 1 % tolerance."""
    v0, s, T = 16.4, 0.1, 1.0
    rv = dataclasses.replace(BALANCED, battery_start_v=v0, battery_sag_v_per_min=s * 60 * v0)
    plant = PLANTS[kind](1, world=_world(_only(), rv), ground_effect=False)
    u = np.full((1, 4), rv.hover_command())
    plant.reset(seed=0, pos=np.array([[0.0, 0.0, -1.6]]), motors=u)
    for _ in range(round(T / plant.dt)):
        st = plant.step(u)
    expect = G * (T - (1.0 - (1.0 - s * T) ** 3) / (3.0 * s))
    assert st.vel[0, 2] == pytest.approx(expect, rel=0.01)
    assert st.vel[0, 2] > 0.5  # it sinks (NED +z)


@pytest.mark.parametrize("kind", PLANTS)
def test_the_motor_spread_scales_each_rotor_and_its_wrench(kind):
    """Per-motor factors f_j: T_j = f_j T_full c(u); at one command for all four the wrench is
    (sum T_j, sum -y_j T_j, sum x_j T_j, sum spin_j Qmax / Tmax T_j) -- the roll, pitch and yaw
    a real set of motors gives -- on the loads and as both plants' first-tick accelerations."""
    f = np.array([1.04, 0.98, 1.01, 0.97])
    rv = dataclasses.replace(BALANCED, motor_spread=tuple(f))
    w = _world(_only(), rv)
    u = np.full(4, rv.hover_command())
    t = f * W / 4  # curvature 0: T_full c(u_hover) = W / 4
    torque = np.array([np.sum(-ARMS[:, 1] * t), np.sum(ARMS[:, 0] * t),
                       np.sum(SPIN * S500.Qmax / S500.Tmax * t)])
    r = loads_at(w, S500, None, POS, u)
    np.testing.assert_allclose(r["thrust"], t, rtol=1e-12)
    np.testing.assert_allclose(r["torque"], torque, rtol=1e-12, atol=1e-15)
    acc, alpha = _first_tick(kind, w, u=u)
    assert acc[2] == pytest.approx(G - t.sum() / M, abs=ATOL)
    np.testing.assert_allclose(alpha, torque / J, rtol=RTOL)


@pytest.mark.parametrize("kind", PLANTS)
def test_a_cm_right_of_the_rotors_rolls_right_by_its_lever(kind):
    """The thrusts act at r_geo - cm: a CM cm_y to the right (+y FRD) gives Mx = +cm_y W (the
    right side goes down, FRD roll +), to the left the mirror image."""
    for cm_y in (0.008, -0.006):
        rv = dataclasses.replace(BALANCED, cm_offset=(0.0, cm_y, 0.0))
        w = _world(_only(), rv)
        u = np.full(4, rv.hover_command())
        r = loads_at(w, S500, None, POS, u)
        np.testing.assert_allclose(r["torque"], [cm_y * W, 0.0, 0.0], rtol=1e-12, atol=1e-15)
        _, alpha = _first_tick(kind, w, u=u)
        np.testing.assert_allclose(alpha, [cm_y * W / J[0], 0.0, 0.0], rtol=RTOL, atol=ATOL)


def test_the_cm_offset_moves_every_hub_load_lever_to_the_cm():
    """With a CM offset c, every force at hub j acts at r_geo_j - c: the moment of the thrusts
    and H-forces about the CM is sum (r_geo_j - c) x F_j (a law on the levers, by hand)."""
    cm = np.array([0.004, -0.003, 0.002])
    d = 0.3
    rv = dataclasses.replace(BALANCED, cm_offset=tuple(cm))
    w = _world(_only(rotor_drag=d), rv)
    u = np.full(4, rv.hover_command())
    v = np.array([0.8, 1.1, 0.0])
    r = loads_at(w, S500, None, POS, u, vel=v)
    f_j = np.array([-d * M / 4 * v[0], -d * M / 4 * v[1], -W / 4])  # per hub, equal
    expect = sum(np.cross(ARMS[j] - cm, f_j) for j in range(4))
    expect[2] += np.sum(SPIN * S500.Qmax / S500.Tmax * W / 4)  # zero: the spins cancel
    np.testing.assert_allclose(r["torque"], expect, rtol=1e-12, atol=1e-15)


# ====================================================================== EstimateErrors
@pytest.mark.parametrize("reading", [(0.75, -0.2), (0.75, 0.0), (0.0, -0.2), (-0.4, 0.6),
                                     (0.0, 1.1)])
@pytest.mark.parametrize("offset_z", [-3.0, None])
def test_the_attitude_bias_makes_the_model_read_its_hover_offsets(reading, offset_z):
    """A still, level vehicle whose estimate reads the bias as its attitude: the model believes
    its thrust T_model (W + hover_offset_z; W without a real vehicle) is tilted, -T R(bias) e_z,
    and since the vehicle does not accelerate, the observer attributes the opposite horizontal
    force to a disturbance: that force is the stated reading (X +0.75 N for the paper).

    d_y = -T sin(roll) exactly; d_x = T sin(pitch) exactly without a roll bias, but with one
    R's ZYX product gives d_x = T cos(roll) sin(pitch) (the docstring's per-axis law ignores
    it): the X reading is then low by the factor cos(roll), 1 - 2.1e-4 for the lab's
    0.021 rad (0.16 mN of the 0.75 N; the tolerance below)."""
    est = EstimateErrors(hover_offset_xy=reading)
    vehicle = None if offset_z is None else dataclasses.replace(BALANCED, hover_offset_z=offset_z)
    world = LAB.replace(estimate=est, vehicle=vehicle)
    bias = np.array(world_attitude_bias(world, S500))
    t_model = W + (0.0 if offset_z is None else offset_z)
    assert bias[2] == 0.0
    model_thrust = -t_model * rotmat_from_euler(bias) @ [0.0, 0.0, 1.0]  # NED, N
    np.testing.assert_allclose(-model_thrust[1], reading[1], rtol=1e-12, atol=1e-15)
    coupling = 1.0 - math.cos(bias[0])  # 0 without a roll bias
    np.testing.assert_allclose(-model_thrust[0], reading[0], rtol=coupling + 1e-12, atol=1e-15)
    # a +X reading is a nose-up (FRD pitch +) bias, a +Y reading a left-down (roll -) bias
    assert np.sign(bias[1]) == np.sign(reading[0]) and np.sign(bias[0]) == -np.sign(reading[1])


_QUIET = SensorConfig(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0, rates_std=0)


@pytest.mark.parametrize("reading", [(0.75, -0.2), (-0.4, 0.6), (0.0, 1.1)])
@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, -2.5, 3.0])
def test_the_estimates_bias_reads_the_same_world_force_at_every_heading(reading, yaw):
    """Through the lab world's sensors (estimate_config): a still, level vehicle at heading yaw
    reads an attitude whose model thrust -T R(estimate) e_z has the horizontal part
    -hover_offset_xy in the world at every heading (the bias is fixed in the world's level,
    EstimateErrors' docstring), and the true heading. The reading equals the offsets to second
    order in the bias b (the ZYX product's cos factor, |reading| (1 - cos b), and the rotated
    tilt's sin, T b^3 / 6: 3 mN for the paper's offsets; a bias turning with the airframe would
    be 0.75 N off at 90 deg)."""
    world = LAB.replace(estimate=EstimateErrors(hover_offset_xy=reading))
    t_model = W + LAB.vehicle.hover_offset_z
    s = SensorModel(estimate_config(world, _QUIET, S500))
    s.reset(1, 0)
    z = np.zeros((1, 3))
    truth = np.array([[0.0, 0.0, yaw]])
    for k in range(12):
        e = s.measure(State(t=0.004 * k, pos=z, vel=z, euler=truth, rates=z,
                            motors=np.zeros((1, 4))))
    got = e.euler[0]
    assert got[2] == pytest.approx(yaw, abs=1e-14)  # no yaw bias
    if yaw == 0.0:  # heading 0: exactly the world's attitude bias
        np.testing.assert_allclose(got, world_attitude_bias(world, S500), rtol=0, atol=1e-14)
    d = (t_model * rotmat_from_euler(got) @ [0.0, 0.0, 1.0])[:2]  # -(model thrust), NED
    b = float(np.abs(world_attitude_bias(world, S500)).max())
    tol = t_model * b**3 / 6 + (1.0 - math.cos(b)) * max(abs(reading[0]), abs(reading[1]))
    np.testing.assert_allclose(d, reading, rtol=0, atol=tol + 1e-12)


@pytest.mark.parametrize("latency_s, sample_hz, ticks", [(0.032, 250.0, 8), (0.02, 250.0, 5),
                                                         (0.02, 500.0, 10), (0.0, 250.0, 0)])
def test_the_vio_latency_delays_only_the_position_by_its_seconds(latency_s, sample_hz, ticks):
    """vio_latency_s at the estimate's sample rate: a position ramp reads latency_ticks +
    round(latency_s f_s) ticks late, the velocity latency_ticks late."""
    world = LAB.replace(estimate=EstimateErrors(hover_offset_xy=(0.0, 0.0),
                                                vio_latency_s=latency_s))
    base = SensorConfig(pos_std=0, pos_drift_std=0, vel_std=0, euler_std=0, rates_std=0,
                        cutoff_hz=None, sample_hz=sample_hz, latency_ticks=1)
    s = SensorModel(estimate_config(world, base, S500))
    s.reset(1, 0)
    got_pos, got_vel = [], []
    for k in range(30):
        x = np.full((1, 3), k / 64.0)
        e = s.measure(State(t=k / sample_hz, pos=x, vel=2 * x, euler=np.zeros((1, 3)),
                            rates=np.zeros((1, 3)), motors=np.zeros((1, 4))))
        got_pos.append(e.pos[0, 0])
        got_vel.append(e.vel[0, 0])
    k = np.arange(30)
    np.testing.assert_array_equal(got_pos, np.maximum(k - 1 - ticks, 0) / 64.0)
    np.testing.assert_array_equal(got_vel, 2 * np.maximum(k - 1, 0) / 64.0)


# ====================================================================== LabAir
def _axis_offset(fan: FanJet, point: np.ndarray) -> np.ndarray:
    """The closest point of the fan's axis line minus ``point``, m (NED)."""
    e = np.asarray(fan.axis)
    rel = np.asarray(point) - np.asarray(fan.position)
    return -(rel - np.dot(rel, e) * e)


@pytest.mark.parametrize("miss", [0.33, -0.2, 0.0])
def test_the_jet_axis_passes_beside_the_hover_point_by_jet_miss_on_its_left(miss):
    """The paper's fan aims at the hover point; the lab moves it sideways, keeping its axis, so
    that the axis passes |jet_miss| from the hover point, on the jet's left looking downstream
    (east, for a jet blowing south-south-west) for a positive miss."""
    fan = FanJet()
    assert np.linalg.norm(_axis_offset(fan, HOVER_POINT)) < 1e-12  # aimed at the hover point
    lab = world_air(LAB.replace(air=LabAir(jet_miss=miss)), fan, S500)
    np.testing.assert_allclose(lab.axis, fan.axis, rtol=0, atol=1e-12)
    assert lab.exit_speed == pytest.approx(fan.exit_speed, rel=1e-12)
    off = _axis_offset(lab, HOVER_POINT)
    assert np.linalg.norm(off) == pytest.approx(abs(miss), abs=1e-12)
    heading = math.atan2(fan.axis[1], fan.axis[0])  # NED yaw of the jet, clockwise from north
    left = np.array([math.cos(heading - math.pi / 2), math.sin(heading - math.pi / 2), 0.0])
    np.testing.assert_allclose(off, miss * left, rtol=0, atol=1e-12)
    if miss > 0:
        assert off[1] > 0  # east of the vehicle
    # the air is the paper's jet, moved: at the hover point it blows as the default fan does
    # |jet_miss| to the other side of its axis
    np.testing.assert_allclose(lab.velocity(0.0, np.array([HOVER_POINT])),
                               fan.velocity(0.0, np.array([HOVER_POINT]) - miss * left),
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_both_plants_fly_the_moved_jet_and_the_scaled_room_turbulence(backend):
    """make_plant in the lab world: the wind scenario's fan (and the jet its turbulence follows,
    the same object) passes jet_miss beside the hover point; the room turbulence's rms is
    turbulence_per_induced times momentum theory's induced velocity of the hovering S500,
    sqrt(W / (2 rho 4 pi R^2)) = 5.1 m/s."""
    air = LabAir(jet_miss=0.25, turbulence_per_induced=0.15)
    world = LAB.replace(air=air)
    wind = make_plant(backend, 1, "wind", S500, world=world).wind
    fan, turb = wind.fields
    assert turb.jet is fan
    assert np.linalg.norm(_axis_offset(fan, HOVER_POINT)) == pytest.approx(0.25, abs=1e-12)
    v_ind = math.sqrt(W / (2 * AIR_DENSITY * 4 * math.pi * 0.127**2))
    assert 5.0 < v_ind < 5.2
    assert turb.sigma == pytest.approx(0.15 * v_ind, rel=1e-12)
    nominal = make_plant(backend, 1, "nominal", S500, world=LAB).wind
    assert nominal.sigma == pytest.approx(0.10 * v_ind, rel=1e-12)
    ideal = make_plant(backend, 1, "nominal", S500, world="ideal").wind
    assert ideal.sigma == ChamberTurbulence().sigma  # the ideal world's room air is untouched
    own = ChamberTurbulence(sigma=0.4)  # a turbulence the user set is left as given
    assert world_air(world, own, S500).sigma == 0.4


# ====================================================================== all together
@pytest.mark.parametrize("kind", PLANTS)
def test_both_plants_apply_the_full_lab_loads_of_a_moving_vehicle_in_the_jet(kind):
    """The default lab world (every part on, the real vehicle's CM offset and spread) in the
    lab's fan jet at the hover point, moving at 0.4 m/s: both plants' first tick is the loads'
    force / m + g and torque / J (rates start at zero: no gyroscopic or K2 term), and so the
    two plants agree."""
    air = world_air(LAB, FanJet(), S500)
    vel = np.array([0.3, -0.2, 0.1])
    u = np.full(4, LAB.vehicle.hover_command())
    loads = loads_at(LAB, S500, air, np.asarray(HOVER_POINT), u, vel=vel)
    plant = PLANTS[kind](1, world=LAB, wind=air, ground_effect=False)
    plant.reset(seed=0, pos=np.array([HOVER_POINT]), motors=u[None], vel=vel[None])
    st = plant.step(u[None])
    acc = (st.vel[0] - vel) / plant.dt
    alpha = st.rates[0] / plant.dt
    np.testing.assert_allclose(acc, loads["force"] / M + [0.0, 0.0, G], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(alpha, loads["torque"] / J, rtol=RTOL, atol=ATOL)
    assert np.abs(loads["torque"]).max() > 0.01 and np.abs(loads["force"][:2]).max() > 0.1
