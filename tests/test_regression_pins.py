"""Regression pins: four closed-loop flights whose figures are pinned, on every supported install.

SMC + DOB and PID fly one airborne figure-eight loop (6 s) in the ``wind_weight`` scenario (fan,
turbulence, centred payload; seed 7) on both plants. The pinned figures are eq. 16's position and
attitude totals, the final position and (SMC) the mean observer Z force, with the shipped ``pso``
gains (the package default when they were recorded). They were recorded on this
commit's code (numpy 2.4, numba 0.68, MuJoCo 4.2), in the ``"ideal"`` world (the controllers'
model, quadsmc_gym/world/lab.py): the pins keep that plant's numbers. Each mutation of the issue-13
spot-check fails them (checked: one allocation sign flipped in the mixer, the drag's airspeed
flipped, the PWM latch off, the payload's attach point moved 5 cm fail all four; k_f and k_t
swapped fails both SMC pins; the PID has no observer). The tolerances admit what another build of
the stack may change: the last bits of libm / numpy functions, amplified by a stable closed loop
over 1500 ticks (1e-6 relative on the analytic plant), and MuJoCo's own numerics across its 4.x
releases (payload tendon constraint, integrator; 2e-3 relative). So the pins run everywhere, with
no version gate.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import quadsmc_gym
from quadsmc_gym.control import PIDController, SMCController, load_gains

PINNED_GAINS = "pso"
"""The shipped gain set the pins fly (named, so that a new package default does not move them)."""

PINS = {
    "analytic-smc": [1.4752654235238993, 2.8492726166347753, 0.44937470329661794,
                     0.30382188706119406, -1.0012462192736802, 1.247081488036012],
    "analytic-pid": [1.7905168315930486, 2.7563758251298958, 0.4421753315290924,
                     0.32013245341969354, -1.0013090297619731, 0.0],
    "mujoco-smc": [1.4810310064617256, 2.861480275629333, 0.44894876314625687,
                   0.3050795322425645, -1.0012542313360473, 1.2468802377588966],
    "mujoco-pid": [1.7872960534061602, 2.7542409993217376, 0.44219692968129143,
                   0.3199955802919911, -1.0013037445566582, 0.0],
}
RTOL = {"analytic": 1e-6, "mujoco": 2e-3}


def _figures(backend: str, controller: str) -> list[float]:
    env = gym.make("quadsmc_gym/S500Figure8-v1", scenario="wind_weight", backend=backend,
                   trajectory_kwargs={"takeoff": False, "landing": False, "loops": 1},
                   world="ideal")
    gains = load_gains(controller, PINNED_GAINS)
    ctrl = SMCController(gains=gains) if controller == "smc" else PIDController(gains=gains)
    log = quadsmc_gym.rollout(env, ctrl, seed=7, max_steps=1500)
    m = log.metrics()
    dob_z = float(np.nanmean(log.dob_force[:, 2])) if controller == "smc" else 0.0
    return [m["pos_total_cm"], m["att_total_deg"], *log.pos[-1].tolist(), dob_z]


@pytest.mark.parametrize("case", sorted(PINS))
def test_pinned_flight(case: str) -> None:
    backend, controller = case.split("-")
    got = _figures(backend, controller)
    np.testing.assert_allclose(got, PINS[case], rtol=RTOL[backend], atol=1e-9,
                               err_msg=f"{case}: pos_total_cm, att_total_deg, final pos (3), "
                                       "mean DOB z force")
