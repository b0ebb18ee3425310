"""Motor-command kernels shared by both plants' compiled paths."""

from __future__ import annotations

import numpy as np

from quadsmc_gym.kernels import njit

__all__ = ["motor_command_ok"]


@njit
def motor_command_ok(cmd: np.ndarray) -> bool:
    """True when every entry of ``cmd`` (N, 4) lies in [0, 1] (so clipping is the identity);
    False on any NaN or entry outside (the caller then runs the full check, which raises or
    clips)."""
    n = cmd.shape[0]
    for i in range(n):
        for j in range(4):
            c = cmd[i, j]
            if not (c >= 0.0 and c <= 1.0):
                return False
    return True
