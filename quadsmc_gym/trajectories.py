"""Reference trajectories (hover, rectangle, figure eight, step tests), with take-off and landing.

(Stub: the :class:`Reference` contract. The trajectories themselves are being written.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Reference"]


@dataclass(frozen=True)
class Reference:
    """The reference a controller tracks at time ``t`` for N vehicles.

    Attributes:
        t: time, s.
        pos: position, world NED, m, (N, 3).
        vel: velocity, world NED, m/s, (N, 3).
        acc: acceleration, world NED, m/s^2, (N, 3).
        yaw: heading, rad, (N,).
        yaw_rate: d(yaw)/dt, rad/s, (N,).
        yaw_acc: d^2(yaw)/dt^2, rad/s^2, (N,).
    """

    t: float
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acc: np.ndarray

    @property
    def n(self) -> int:
        return self.pos.shape[0]
