"""The 6-D disturbance observer (A30-A39) in closed loop: injected wrenches, ground, payloads."""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control import SMCController, load_gains
from quadsmc_gym.control.observer import DisturbanceObserver
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.trajectories import make_trajectory
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.payload import payload_from_name

H = S500.hover_throttle
HOVER = np.array([0.0, 0.0, -1.0])


def _plant(kind: str, n: int, **kw):
    if kind == "analytic":
        return AnalyticPlant(n, **kw)
    mj = pytest.importorskip("quadsmc_gym.plant.mujoco_plant")
    return mj.MujocoPlant(n, **kw)


def _hover(plant, ctrl, seconds: float, on_tick=None) -> list[dict]:
    """Fly a hover at 1 m from rest in the air; return the controller status every tick."""
    n = plant.n
    st = plant.reset(pos=HOVER, motors=np.full((n, 4), H))
    ctrl.reset(n)
    traj = make_trajectory("hover", takeoff=False, landing=False, hold_s=seconds)
    out = []
    for k in range(round(seconds / plant.dt)):
        if on_tick is not None:
            on_tick(k)
        st = plant.step(ctrl.act(Observation(st, traj(st.t, n))))
        s = ctrl.status()
        out.append({"t": st.t, "force": s["force_est"].copy(), "torque": s["torque_est"].copy(),
                    "pos": st.pos.copy(), "euler": st.euler.copy()})
    return out


@pytest.mark.parametrize("kind", ["analytic", "mujoco"])
def test_injected_force_and_torque_estimated_within_2_s(kind: str) -> None:
    # one vehicle per axis, both signs represented: forces N (world NED), torques N m (body FRD)
    force = np.zeros((6, 3))
    torque = np.zeros((6, 3))
    force[0, 0], force[1, 1], force[2, 2] = 0.5, -0.5, 0.5
    torque[3, 0], torque[4, 1], torque[5, 2] = 0.2, -0.2, 0.2
    plant = _plant(kind, 6)
    t_on = 1.0
    k_on = round(t_on / plant.dt)

    def inject(k: int) -> None:
        if k == k_on:
            plant.set_external_wrench(force_ned=force, torque_frd=torque)

    # the baseline gains: k_f = k_t = 5 /s on every axis, which the 5 % bound below assumes
    # (the PSO-tuned default has k_f,x = 0.64 /s: a slower X force estimate, by choice)
    log = _hover(plant, SMCController(load_gains("smc", "baseline")), t_on + 3.0, inject)
    before = log[k_on - 1]
    np.testing.assert_allclose(before["force"], 0.0, atol=1e-6)    # still air: nothing seen
    np.testing.assert_allclose(before["torque"], 0.0, atol=1e-6)
    at = log[k_on + round(2.0 / plant.dt) - 1]                   # 2 s after the injection
    est = np.concatenate([at["force"], at["torque"]], axis=1)       # (6, 6): N and N m
    true = np.concatenate([force, torque], axis=1)
    print(f"\n{kind} estimates 2 s after injection (N, N m):\n{est.round(4)}")
    for i in range(6):
        j = np.argmax(np.abs(true[i]))
        assert np.sign(est[i, j]) == np.sign(true[i, j])
        # within 5 %: the observer is a first-order filter with k = 5 /s (e^-10 after 2 s), so
        # what is left is model error (none in still air at hover: eq. 1 is the plants' model)
        assert est[i, j] == pytest.approx(true[i, j], rel=0.05)
        others = np.delete(est[i], j)
        assert np.abs(others).max() < 0.05 * abs(true[i, j])
    # and the compensation rejects them: the forced vehicles hold position within 1 cm and the
    # roll/pitch-torqued ones stay level within 1 deg
    last = log[-1]
    assert np.abs(last["pos"][:3] - HOVER).max() < 0.01
    assert np.degrees(np.abs(last["euler"][3:5, :2]).max()) < 1.0
    # 0.2 N m of yaw torque exceeds the S500's yaw authority at hover: 4 Qmax (hover - idle)
    # = 0.154 N m with the idle floor. The improved mixer gives up heading, not position: the
    # vehicle turns but holds its place within 1 cm.
    assert 4 * S500.Qmax * (H - S500.idle_factor) < 0.2
    assert np.abs(last["pos"][5] - HOVER).max() < 0.01


def test_dob_removes_the_offset_a_constant_force_leaves() -> None:
    force = np.array([[0.5, 0.0, 0.0]])
    res = {}
    for obs in (True, False):
        plant = AnalyticPlant(1)
        # baseline gains (k_f = 5 /s): 4 s is 20 observer time constants
        log = _hover(plant, SMCController(load_gains("smc", "baseline"), observer=obs), 4.0,
                     lambda k, p=plant: p.set_external_wrench(force) if k == 0 else None)
        res[obs] = abs(log[-1]["pos"][0, 0])
    print(f"\nX offset under 0.5 N: with DOB {100 * res[True]:.3f} cm, "
          f"without {100 * res[False]:.3f} cm")
    # the boundary layer makes the bare SMC a finite-gain loop: a constant force leaves an
    # offset; the observer removes it (at least 10x smaller)
    assert res[False] > 0.003
    assert res[True] < 0.1 * res[False]


def test_on_the_ground_the_observer_sees_the_floor_and_the_gate_is_closed() -> None:
    from quadsmc_gym.contracts import Reference

    plant = AnalyticPlant(1)
    st = plant.reset()                    # landed, motors off
    c = SMCController()
    c.reset(1)
    # a setpoint 5 cm into the floor keeps the vehicle pressed down with a steady thrust
    ref = Reference(0.0, np.array([[0.0, 0.0, -S500.cm_height_landed + 0.05]]), np.zeros((1, 3)),
                    np.zeros((1, 3)), np.zeros(1), np.zeros(1), np.zeros(1))
    for _ in range(int(2.0 / plant.dt)):
        st = plant.step(c.act(Observation(st, ref)))
    s = c.status()
    assert plant.landed[0]
    # resting on the floor the observer reads the floor's reaction, -(m g - thrust) (the
    # paper's -12.75 N is the disarmed case, thrust 0) ...
    thrust = 4 * S500.Tmax * float(np.mean(st.motors))
    assert 0.0 < thrust < S500.weight
    assert s["force_est"][0, 2] == pytest.approx(-(S500.weight - thrust), rel=0.05)
    # ... but does not act on it: the compensation gate is shut on the ground
    assert s["dob_gate"][0] == 0.0


def test_take_off_is_clean() -> None:
    plant = AnalyticPlant(1)
    st = plant.reset()                    # landed
    c = SMCController()
    c.reset(1)
    traj = make_trajectory("hover")
    z_err, gates = [], []
    for _ in range(int(12.0 / plant.dt)):
        st = plant.step(c.act(Observation(st, traj(st.t, 1))))
        gates.append(c.status()["dob_gate"][0])
        z_err.append(st.pos[0, 2] - traj(st.t, 1).pos[0, 2])
    print(f"\ntake-off: max |z error| {100 * np.abs(z_err).max():.2f} cm")
    # the 0.1 m/s climb is tracked within 2 cm from lift-off to 1 m, and the gate opens fully
    assert np.abs(z_err).max() < 0.02
    assert gates[0] == 0.0 and gates[-1] == 1.0


@pytest.mark.parametrize("kind", ["analytic", "mujoco"])
def test_payload_weight_and_offset_torque_read_off_the_estimates(kind: str) -> None:
    est = {}
    for name in ("cm", "offset"):
        plant = _plant(kind, 1, payload=name)
        log = _hover(plant, SMCController(), 8.0)
        win = [r for r in log if r["t"] > 4.0]   # after the initial swing has been rejected
        est[name] = (np.mean([r["force"][0] for r in win], axis=0),
                     np.mean([r["torque"][0] for r in win], axis=0))
    weight = payload_from_name("cm").mass * S500.g                 # 1.292 N (paper: 1.29 N)
    print(f"\n{kind} cm payload force {est['cm'][0].round(4)} N (weight {weight:.4f});"
          f" offset payload torque {est['offset'][1].round(4)} N m (paper 0.2278)")
    # the centred ball pulls straight down with its weight: within 10 % (issue spec)
    assert est["cm"][0][2] == pytest.approx(weight, rel=0.10)
    assert np.abs(est["cm"][1]).max() < 0.01
    # the offset ball under the right-rear leg: roll and pitch torques both positive, within
    # 15 % of the paper's 0.2278 N m
    for j in (0, 1):
        assert est["offset"][1][j] == pytest.approx(0.2278, rel=0.15)
    assert est["offset"][0][2] == pytest.approx(weight, rel=0.10)


def test_observer_unit_behaviour() -> None:
    """A33/A36 as a filter: a constant residual is learned as 1 - (1 - k dt)^k_ticks."""
    dt = 1 / 250
    obs = DisturbanceObserver(k_f=[5.0, 5.0, 5.0], k_t=[5.0, 5.0, 5.0], dt=dt)
    obs.reset(1)
    # held still (v = w = 0) while the motors make 10 % extra thrust and tau_Y = 0.1: the
    # "disturbance" is minus the model acceleration, +0.1 g down and -4 Qmax 0.1 / Jz about z
    mot = np.array([[1.1 * H, 0.0, 0.0, 0.1]]) @ S500.unmix_matrix.T
    zero = np.zeros((1, 3))
    for _ in range(250):
        obs.update(zero, zero, zero, mot)
    learned = 1 - (1 - 5.0 * dt) ** 249   # the first update initialises at d_hat = 0
    np.testing.assert_allclose(obs.d_f[0], [0.0, 0.0, 0.1 * S500.g * learned], atol=1e-12)
    np.testing.assert_allclose(obs.d_t[0], [0.0, 0.0, -4 * S500.Qmax * 0.1 / S500.Jz * learned],
                               atol=1e-12)
    np.testing.assert_allclose(obs.force[0], S500.m * obs.d_f[0])
    np.testing.assert_allclose(obs.torque[0], S500.inertia * obs.d_t[0])
    with pytest.raises(ValueError, match="k_f"):
        DisturbanceObserver(k_f=[-1.0, 5, 5], k_t=[5, 5, 5], dt=dt)
    with pytest.raises(ValueError, match="k_t"):
        DisturbanceObserver(k_f=[5, 5, 5], k_t=[1000.0, 5, 5], dt=dt)
