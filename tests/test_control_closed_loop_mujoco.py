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
