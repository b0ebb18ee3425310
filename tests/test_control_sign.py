"""End-to-end sign and scale per channel: +tau through the mixer and the plant produces the
acceleration the SMC's model (eq. 1 + eq. 3, A31/A32) predicts -- and the laws push the right way.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.contracts import Observation, Reference, State
from quadsmc_gym.control import Mixer, PIDController, SMCController
from quadsmc_gym.control.observer import model_accelerations
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.vehicle import S500

H = S500.hover_throttle
# one vehicle per channel and sign: (tau_T, tau_R, tau_P, tau_Y)
DELTAS = np.array([[+0.05, 0, 0, 0], [-0.05, 0, 0, 0],
                   [0, +0.05, 0, 0], [0, -0.05, 0, 0],
                   [0, 0, +0.05, 0], [0, 0, -0.05, 0],
                   [0, 0, 0, +0.1], [0, 0, 0, -0.1]])
# the acceleration component each row excites: (translational z) or (body p, q, r)
CHANNEL = ["z", "z", "p", "p", "q", "q", "r", "r"]


def _plant(kind: str, n: int):
    if kind == "analytic":
        return AnalyticPlant(n)
    mj = pytest.importorskip("quadsmc_gym.plant.mujoco_plant")
    return mj.MujocoPlant(n)


@pytest.mark.parametrize("kind", ["analytic", "mujoco"])
def test_each_channel_gives_the_modelled_acceleration(kind: str) -> None:
    n = len(DELTAS)
    tau = DELTAS + np.array([H, 0, 0, 0])
    motors = Mixer("improved")(tau).motors
    np.testing.assert_allclose(motors @ S500.mix_matrix.T, tau, atol=1e-12)  # nothing clipped
    plant = _plant(kind, n)
    # start in the air at rest with the motors already at the command (no lag transient)
    st0 = plant.reset(pos=np.array([0.0, 0.0, -1.0]), motors=motors)
    st1 = plant.step(motors)
    dt = plant.dt
    acc = (st1.vel - st0.vel) / dt            # world NED, m/s^2
    alpha = (st1.rates - st0.rates) / dt      # body FRD, rad/s^2
    pred_acc, pred_alpha = model_accelerations(st0.vel, st0.euler, st0.rates, st0.motors)
    # the SMC's own effectiveness per unit signal (what its laws divide by)
    eff = SMCController().model()["rates_dot_per_tau"]
    for i, ch in enumerate(CHANNEL):
        if ch == "z":
            meas, pred = acc[i, 2], pred_acc[i, 2]
            # linear model check: g - 4 Tmax tau_T / m
            assert pred == pytest.approx(S500.g - 4 * S500.Tmax * tau[i, 0] / S500.m, rel=1e-12)
        else:
            j = "pqr".index(ch)
            meas, pred = alpha[i, j], pred_alpha[i, j]
            assert pred == pytest.approx(eff[j] * tau[i, 1 + j], rel=1e-12)
            # the other two axes stay (nearly) still: no cross-talk in the allocation
            others = [k for k in range(3) if k != j]
            assert np.abs(alpha[i, others]).max() < 0.01 * abs(pred)
        print(f"\n{kind} {DELTAS[i]} -> {ch}: measured {meas:+.4f}, model {pred:+.4f}")
        assert np.sign(meas) == np.sign(pred)
        # 5 %: one 4 ms tick at rest; the only unmodelled effects are the change of attitude and
        # rate over the tick (rotational drag K2 w|w| at 0.1 rad/s is 3e-4 of the torque)
        assert meas == pytest.approx(pred, rel=0.05)


def _hover_obs(pos=(0.0, 0.0, -1.0), euler=(0.0, 0.0, 0.0), ref_yaw=0.0) -> Observation:
    st = State(0.0, np.array([pos]), np.zeros((1, 3)), np.array([euler]), np.zeros((1, 3)),
               np.full((1, 4), H))
    ref = Reference(0.0, np.array([[0.0, 0.0, -1.0]]), np.zeros((1, 3)), np.zeros((1, 3)),
                    np.array([ref_yaw]), np.zeros(1), np.zeros(1))
    return Observation(st, ref)


@pytest.mark.parametrize("cls", [SMCController, PIDController])
def test_laws_push_the_right_way(cls: type) -> None:
    def tau(obs: Observation) -> np.ndarray:
        c = cls()
        c.reset(1)
        c.act(obs)
        return c.status()["tau_cmd"][0]

    # rolled left (phi < 0), level setpoint: positive roll torque
    assert tau(_hover_obs(euler=(-0.1, 0.0, 0.0)))[1] > 0
    # pitched down (theta < 0): positive pitch torque
    assert tau(_hover_obs(euler=(0.0, -0.1, 0.0)))[2] > 0
    # yawed left of a 0 setpoint (psi < 0): positive yaw torque; and across the +-pi seam the
    # short way round (psi = 179 deg, setpoint -179 deg: turn positive)
    assert tau(_hover_obs(euler=(0.0, 0.0, -0.2)))[3] > 0
    assert tau(_hover_obs(euler=(0.0, 0.0, np.radians(179.0)), ref_yaw=np.radians(-179.0)))[3] > 0
    # 10 cm too low (NED z larger than the setpoint): more thrust than hover
    assert tau(_hover_obs(pos=(0.0, 0.0, -0.9)))[0] > H
    # 10 cm south of the setpoint (x < x_ref): nose down (negative pitch setpoint) -> the
    # pitch torque goes negative on this first tick
    assert tau(_hover_obs(pos=(-0.1, 0.0, -1.0)))[2] < 0
    # 10 cm west (y < y_ref): roll right (positive)
    assert tau(_hover_obs(pos=(0.0, -0.1, -1.0)))[1] > 0
