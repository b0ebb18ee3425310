"""Validation of tuned gains on the figure eight (held out from the step-test objective).

:class:`TrackingValidation` flies a batch of gain sets along a trajectory (default the paper's
figure eight, started airborne at the hover point, without take-off and landing) in one batched
plant with common random numbers (:mod:`quadsmc_gym.tune.batchflight`), and reports the paper's
tracking figures over the manoeuvre phase: RMS error per axis and eq. 16's totals
(``pos_total_cm``, ``att_total_deg``; roll and pitch against level, as
:meth:`FlightLog.metrics` does). A crashed flight gets ``CRASH_POS_CM`` as its position figure so
that tables and medians stay finite.

For the full-flight check with take-off and landing through the Gymnasium env use
``experiments/tune_defaults.py transfer`` (``S500FlightEnv`` + ``rollout``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadsmc_gym.control import PIDGains, SMCGains
from quadsmc_gym.metrics import time_mask, tracking_rms
from quadsmc_gym.trajectories import make_trajectory
from quadsmc_gym.tune.batchflight import TUNING_WORLD, fly_batch
from quadsmc_gym.tune.objective import gains_class
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.lab import get_world

__all__ = ["CRASH_POS_CM", "TrackingValidation"]

CRASH_POS_CM = 100.0
"""Position figure (cm) reported for a crashed validation flight (the chamber is ~2 m wide)."""


@dataclass
class TrackingValidation:
    """Tracking errors of gain sets along a trajectory (module docstring).

    Args:
        controller: ``"smc"`` or ``"pid"``; plant: ``"analytic"`` or ``"mujoco"``.
        scenario: scenario name (payload, wind, sensors).
        trajectory: ``"figure8"``, ``"rectangle"`` or ``"hover"`` (flown without take-off and
            landing); trajectory_kwargs: extra builder arguments (e.g. ``loops=1``).
        phase: the phase the figures are computed over (default: the manoeuvre's own).
        seed: noise seed.
        world: ``"ideal"`` (default, :data:`~quadsmc_gym.tune.batchflight.TUNING_WORLD`),
            ``"lab"`` or a :class:`~quadsmc_gym.world.lab.World`.
    """

    controller: str = "smc"
    plant: str = "analytic"
    scenario: Any = "nominal"
    trajectory: str = "figure8"
    trajectory_kwargs: dict[str, Any] = field(default_factory=dict)
    phase: str | None = None
    seed: int = 0
    vehicle: VehicleParams = S500
    controller_kwargs: dict[str, Any] = field(default_factory=dict)
    world: Any = TUNING_WORLD

    def __post_init__(self) -> None:
        self.gains_cls = gains_class(self.controller)
        self.space = self.gains_cls.space(vehicle=self.vehicle)
        self.world_obj = get_world(self.world)
        kw = {"takeoff": False, "landing": False, **self.trajectory_kwargs}
        self.traj = make_trajectory(self.trajectory, vehicle=self.vehicle, **kw)
        name = self.phase or self.trajectory
        ph = self.traj.phase(name)
        self.window = (ph.t_start, ph.t_end)

    def evaluate_gains(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """Figures (P,) for a batch of P gain sets (or one set, P = 1).

        Keys: ``x_cm``, ``y_cm``, ``z_cm``, ``roll_deg``, ``pitch_deg``, ``yaw_deg``,
        ``pos_total_cm``, ``att_total_deg``, ``pwm_chatter_us`` (the commanded PWM's chatter
        over the window, us) (crashed: ``pos_total_cm = CRASH_POS_CM``, others NaN),
        ``crashed`` (bool).
        """
        fl = fly_batch(gains, [self.traj], controller=self.controller, plant=self.plant,
                       scenario=self.scenario, vehicle=self.vehicle, seed=int(self.seed),
                       controller_kwargs=self.controller_kwargs, world=self.world_obj)
        mask = time_mask(fl.t, *self.window)
        pos = np.where(np.isfinite(fl.pos[:, 0]), fl.pos[:, 0], 0.0)
        eul = np.where(np.isfinite(fl.euler[:, 0]), fl.euler[:, 0], 0.0)
        ref_att = np.zeros((fl.t.shape[0], 3))
        ref_att[:, 2] = fl.ref_yaw[0]
        rms = tracking_rms(pos, fl.ref_pos[0], eul, ref_att, mask=mask).as_dict()
        crashed = fl.crashed[:, 0]
        out = {k: np.where(crashed, np.nan, v) for k, v in rms.items()}
        out["pos_total_cm"] = np.where(crashed, CRASH_POS_CM, rms["pos_total_cm"])
        out["pwm_chatter_us"] = np.where(crashed, np.nan,
                                         fl.chatter_us(self.vehicle, self.window)[:, 0])
        out["crashed"] = crashed
        return out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``pos_total_cm`` (P,) of free vectors x (P, D)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        return self.evaluate_gains(self.space.gains(x))["pos_total_cm"]
