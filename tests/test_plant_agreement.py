"""The two plants agree: the same open-loop motor sequence flies the same path.

Both plants share the motor model (PWM latch + lag), the drag on airspeed and the rotational
drag, and integrate the same rigid body (MuJoCo: semi-implicit Euler at 2 ms; analytic: RK4 at
2 ms). Over 2 s the integrator difference is O(dt) on a trajectory of tens of centimetres, so
millimetres; the issue's bound is 2 cm and 1 deg.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500


def _sequence(ticks: int, seed: int) -> np.ndarray:
    """Hover throttle plus small, smooth perturbations on every channel (ticks, 4)."""
    rng = np.random.default_rng(seed)
    t = np.arange(ticks) * S500.control_hz ** -1
    tau = np.zeros((ticks, 4))
    for ch, amp in ((0, 0.005), (1, 0.0005), (2, 0.0005), (3, 0.005)):
        f, ph = rng.uniform(0.5, 2.0), rng.uniform(0, 2 * np.pi)
        tau[:, ch] = amp * np.sin(2 * np.pi * f * t + ph)
    tau[:, 0] += S500.hover_throttle
    return tau @ np.asarray(S500.unmix_matrix).T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_open_loop_sequence_ends_within_2cm_and_1deg(seed):
    ticks = round(2.0 * S500.control_hz)
    u = np.clip(_sequence(ticks, seed), 0.0, 1.0)
    start = np.array([[0.0, 0.0, -1.0]])
    hover = np.full((1, 4), S500.hover_throttle)
    plants = [MujocoPlant(n=1), AnalyticPlant(n=1)]
    states = [p.reset(pos=start, motors=hover) for p in plants]
    for k in range(ticks):
        states = [p.step(u[k:k + 1]) for p in plants]
    moved = np.linalg.norm(states[1].pos - start)
    assert moved > 0.02  # the sequence really moves the vehicle (the check is not vacuous)
    dpos = np.linalg.norm(states[0].pos - states[1].pos)
    datt = np.degrees(np.abs(states[0].euler - states[1].euler)).max()
    assert dpos < 0.02, (dpos, moved)
    assert datt < 1.0, datt
    np.testing.assert_allclose(states[0].motors, states[1].motors, atol=1e-12)
