"""The lab world's per-rotor aerodynamics (world/rotors.py): each law against a hand calculation.

Tolerances: the compiled Newton solve converges to ~1e-12 (six steps from the axial start), so
closed-form checks use 1e-9; finite-difference slopes use a 1e-4 step and 1e-6 (the curvature
term is O(step))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.aero import AIR_DENSITY
from quadsmc_gym.world.lab import IDEAL, LAB, RealVehicle, RotorAero, get_world
from quadsmc_gym.world.rotors import loads_at, thrust_ratios

HOVER = np.array([0.0, 0.0, -1.0])
# the lab's aerodynamics on the controllers' own thrust curve (no real-vehicle mismatch)
AERO = LAB.replace(vehicle=None)
U_HOVER = np.full(4, S500.hover_throttle)
V_H = math.sqrt(S500.weight / 4 / (2 * AIR_DENSITY * math.pi * 0.127**2))  # m/s, per rotor
D_H = RotorAero().rotor_drag  # 1/s, mass-normalised rotor drag at the hover rotor speed
K_FLAP = RotorAero().flap_moment  # N m per m/s per rotor


def _bisect(f, lo, hi):  # an independent root finder for the inflow equation
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def _tau_by_hand(lc: float, mu: float, s: float) -> float:
    """tau = 1 - s (l - 1) with l = lc + tau / sqrt(mu^2 + l^2), solved by bisection."""
    ell = _bisect(lambda x: x - lc - (1 + s - s * x) / math.sqrt(mu * mu + x * x), 1e-3, 10.0)
    return 1 + s - s * ell


def test_still_air_at_the_hover_inflow_gives_the_ideal_thrust():
    r = loads_at(AERO, S500, None, HOVER, U_HOVER)
    np.testing.assert_allclose(r["thrust"], S500.Tmax * U_HOVER, rtol=1e-12)
    np.testing.assert_allclose(r["force"], [0.0, 0.0, -S500.weight], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r["torque"], 0.0, atol=1e-12)


@pytest.mark.parametrize("lc, mu", [(0.2, 0.0), (1.0, 0.0), (-0.5, 0.0), (0.0, 1.8), (0.3, 0.7)])
def test_the_inflow_solution_is_momentum_theory(lc, mu):
    assert thrust_ratios(lc, mu)[()] == pytest.approx(_tau_by_hand(lc, mu, 0.85), abs=1e-9)


def test_climb_lowers_and_descent_raises_the_thrust_with_momentum_theorys_slope():
    s = RotorAero().inflow_slope
    slope = (thrust_ratios(1e-4, 0.0) - thrust_ratios(-1e-4, 0.0))[()] / 2e-4
    assert slope == pytest.approx(-s / (2 + s), rel=1e-6)  # d tau / d l_c at hover
    for climb in (0.5, 1.0):  # m/s up (NED -z): thrust falls; the same speed down: it rises
        up = loads_at(AERO, S500, None, HOVER, U_HOVER, vel=np.array([0.0, 0.0, -climb]))
        down = loads_at(AERO, S500, None, HOVER, U_HOVER, vel=np.array([0.0, 0.0, climb]))
        ideal = S500.Tmax * U_HOVER[0]
        assert up["thrust"][0] == pytest.approx(ideal * _tau_by_hand(climb / V_H, 0, s), 1e-9)
        assert down["thrust"][0] == pytest.approx(ideal * _tau_by_hand(-climb / V_H, 0, s), 1e-9)
        assert up["thrust"][0] < ideal < down["thrust"][0]


def test_rotor_drag_opposes_the_in_plane_airspeed_with_its_documented_size():
    # only the H-force: no airframe drag, no flapping; thrust unchanged by the inflow (s = 0)
    w = AERO.replace(rotors=RotorAero(body_drag_area=0.0, arm_drag_area=0.0, flap_moment=0.0,
                                      inflow_slope=0.0))
    for v in (np.array([1.0, 0.0, 0.0]), np.array([0.3, -2.0, 0.0])):
        r = loads_at(w, S500, None, HOVER, U_HOVER, vel=v)
        # F_H = -rotor_drag m v over the four rotors at the hover rotor speed
        np.testing.assert_allclose(r["force"][:2], -D_H * S500.m * v[:2], rtol=1e-12)
        # acting at the hubs, rotor_z above the CM: pitch/roll moment r_z x F_H
        expect = np.cross([0.0, 0.0, S500.rotor_z], [*(-D_H * S500.m * v[:2]), 0.0])
        np.testing.assert_allclose(r["torque"], expect, atol=1e-12)


def test_a_linear_wind_gradient_across_the_frame_gives_the_hand_computed_yaw_torque():
    # air moving north with a speed growing eastwards, c y (c = 2 /s): each rotor's H-force
    # k_h c y_j points north at its hub, so the yaw moment is sum(x_j F_y - y_j F_x) =
    # -k_h c sum(y_j^2) = -4 k_h c a^2 with a the arm offset; pitch: rotor_z sum(F_x) = 0
    w = AERO.replace(rotors=RotorAero(body_drag_area=0.0, arm_drag_area=0.0, flap_moment=0.0,
                                      inflow_slope=0.0))
    c = 2.0
    arms = S500.motor_positions_frd
    hub = np.column_stack([c * arms[:, 1], np.zeros(4), np.zeros(4)])
    r = loads_at(w, S500, None, HOVER, U_HOVER, wind=np.zeros(3), hub_wind=hub)
    k_h = D_H * S500.m / 4
    assert r["torque"][2] == pytest.approx(-4 * k_h * c * S500.arm_offset**2, rel=1e-12)
    assert r["torque"][:2] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert r["force"][0] == pytest.approx(0.0, abs=1e-12)  # sum(y_j) = 0


def test_flapping_pitches_a_forward_flying_vehicle_nose_up():
    w = AERO.replace(rotors=RotorAero(body_drag_area=0.0, arm_drag_area=0.0, rotor_drag=0.0,
                                      inflow_slope=0.0))
    r = loads_at(w, S500, None, HOVER, U_HOVER, vel=np.array([1.5, 0.0, 0.0]))
    assert r["torque"][1] == pytest.approx(4 * K_FLAP * 1.5, rel=1e-12)  # +My: nose up (FRD)
    r = loads_at(w, S500, None, HOVER, U_HOVER, vel=np.array([0.0, 1.5, 0.0]))
    assert r["torque"][0] == pytest.approx(-4 * K_FLAP * 1.5, rel=1e-12)  # flies right: rolls left


def test_a_cm_ahead_of_the_rotors_pitches_the_nose_down_by_its_lever():
    rv = RealVehicle(cm_offset=(0.01, 0.0, 0.0), motor_spread=(1.0, 1.0, 1.0, 1.0),
                     battery_sag_v_per_min=0.0)
    w = LAB.replace(vehicle=rv)
    u = np.full(4, rv.hover_command())
    r = loads_at(w, S500, None, HOVER, u)
    assert r["thrust"].sum() == pytest.approx(S500.weight, rel=1e-12)  # calibrated hover
    assert r["torque"][1] == pytest.approx(-0.01 * S500.weight, rel=1e-9)


def test_the_real_thrust_curve_hovers_where_the_observer_reads_minus_3_n():
    rv = RealVehicle()
    u = rv.hover_command()
    assert 4 * S500.Tmax * u - S500.weight == pytest.approx(-3.0, abs=1e-12)
    assert 4 * rv.full_thrust() * rv.curve(u) == pytest.approx(S500.weight, rel=1e-12)
    # the centred payload (1.29 N) is read through the model's slope 4 Tmax over the real one
    read = 0.1317 * 9.81 * 4 * S500.Tmax / rv.thrust_slope()
    assert 0.85 < read < 1.0  # paper: "about 1 N"


def test_worlds_by_name_and_bad_names():
    assert get_world("ideal") is IDEAL and IDEAL.is_ideal and not LAB.is_ideal
    assert get_world(LAB) is LAB
    with pytest.raises(ValueError, match="world"):
        get_world("moon")
    with pytest.raises(ValueError, match="inflow_slope"):
        RotorAero(inflow_slope=float("nan"))
    with pytest.raises(ValueError, match="motor_spread"):
        RealVehicle(motor_spread=(1.0, 1.0, 1.0))


@pytest.mark.parametrize("kind", ["analytic", "mujoco"])
@pytest.mark.parametrize("w_down", [-1.0, 1.0])
def test_both_plants_feel_a_vertical_gust_through_the_rotors_by_momentum_theory(kind, w_down):
    """A still vehicle at the hover command in a uniform vertical wind: air moving down through
    the disks (w_down > 0) is a climb relative to the air and lowers the thrust; up raises it.
    The vertical acceleration over the first tick is g (1 - tau(w_down / v_h)) (airframe drag
    off; motors already at the command, so the lag does not act)."""
    from quadsmc_gym.plant.analytic import AnalyticPlant
    from quadsmc_gym.plant.mujoco_plant import MujocoPlant
    from quadsmc_gym.world.wind import Constant

    w = AERO.replace(rotors=RotorAero(body_drag_area=0.0, arm_drag_area=0.0))
    cls = AnalyticPlant if kind == "analytic" else MujocoPlant
    plant = cls(1, world=w, wind=Constant((0.0, 0.0, w_down)))
    u = np.full((1, 4), S500.hover_throttle)
    plant.reset(seed=0, pos=HOVER[None], motors=u)
    st = plant.step(u)
    acc = st.vel[0, 2] / plant.dt  # NED, from rest
    tau = _tau_by_hand(w_down / V_H, 0.0, RotorAero().inflow_slope)
    assert acc == pytest.approx(S500.g * (1.0 - tau), abs=2e-3)
    assert (acc > 0) == (w_down > 0)  # less thrust: it sinks
