"""The closed-loop checks of test_control_closed_loop.py on the MuJoCo plant.

To keep the file fast the flights start hovering at 1 m (no take-off/landing; the analytic file
flies those, and test_control_observer.py checks take-off); the manoeuvres are the paper's in full.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("quadsmc_gym.plant.mujoco_plant")

from test_control_closed_loop import (
    fly_both,
    paper_trajectories,
    test_hover_30_s,
    test_step_responses,
    test_trajectories_complete_without_crash,
)

__all__ = ["test_hover_30_s", "test_step_responses", "test_trajectories_complete_without_crash"]


@pytest.fixture(scope="module")
def flights():
    trajs = paper_trajectories(takeoff=False, landing=False)
    return "mujoco", trajs, fly_both("mujoco", trajs, start=np.array([0.0, 0.0, -1.0]))


def test_batch_equals_each_alone_mujoco() -> None:
    """SMC and PID flown as a batch of 2 on the MuJoCo plant (mujoco.batch) equal each flown
    alone (a plain MjData): the controllers are row-independent."""
    from quadsmc_gym.contracts import Observation
    from quadsmc_gym.control import PIDController, SMCController
    from quadsmc_gym.plant.mujoco_plant import MujocoPlant
    from quadsmc_gym.trajectories import make_trajectory

    traj = make_trajectory("step", axis="y", takeoff=False, landing=False, pre_s=0.2, hold_s=1.0)
    starts = np.array([[0.0, 0.0, -1.0], [0.1, 0.2, -0.9]])
    for cls in (SMCController, PIDController):
        def run(rows, cls=cls):
            n = len(rows)
            plant = MujocoPlant(n)
            st = plant.reset(pos=starts[rows], motors=np.full((n, 4), 0.332))
            c = cls()
            c.reset(n)
            out = []
            for _ in range(250):
                st = plant.step(c.act(Observation(st, traj(st.t, n))))
                out.append(np.concatenate([st.pos, st.euler], axis=1))
            return np.array(out)

        both = run([0, 1])
        for i in range(2):
            np.testing.assert_allclose(both[:, i], run([i])[:, 0], rtol=0, atol=1e-9)
