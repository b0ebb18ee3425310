"""The tuning objective: the paper's four step tests, flown for a whole swarm in one plant.

A batch of P gain sets (free vectors of :meth:`SMCGains.from_free` / :meth:`PIDGains.from_free`)
flies the step tests X 0.5 m, Y 0.5 m, Z 0.3 m (up) and yaw 90 deg (section 3.3) from hover at
1 m: P x 4 vehicles in one batched plant, one controller with P x 4 gain rows. Each response on
its stepped axis gives four sub-scores, each normalised so that 1 is "just acceptable":

=============  =====================================================  ============
sub-score      raw figure                                             divided by
=============  =====================================================  ============
ITAE           int (t - t_step) |e(t)| / step dt over the hold, s^2   ``itae_ref`` (1.0 s^2:
                                                                      a first-order lag of
                                                                      1 s has ITAE 1 s^2)
overshoot      peak past the target, fraction of the step             0.20 (20 %)
undershoot     initial move the wrong way, fraction of the step       0.20
settling time  time to stay within 2 % of the step, s (inf -> 2 x     ``hold_s`` (5 s)
               the hold)
=============  =====================================================  ============

The test's score is the equal-weight mean of the four sub-scores, each clipped to
[0, ``SUBSCORE_CAP``]; a gain set's cost is the mean over the four tests. A vehicle that crashes
or diverges (non-finite state, tilt past 80 deg, more than 3 m from the target, or on the floor)
gets the finite worst case ``CRASH_COST`` for that test, never NaN.

Every evaluation starts from the same seed, so the cost of a gain vector is deterministic
(common random numbers: wind and sensor noise are the same for every call).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadsmc_gym.control import PIDController, PIDGains, SMCController, SMCGains
from quadsmc_gym.control.base import Observation
from quadsmc_gym.metrics import itae, step_info
from quadsmc_gym.trajectories import TrajectoryBatch, step_test
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.scenarios import get_scenario

__all__ = ["CONTROLLERS", "CRASH_COST", "PLANTS", "SUBSCORE_CAP", "StepObjective",
           "gains_class"]

CONTROLLERS = ("smc", "pid")
PLANTS = ("analytic", "mujoco")
SUBSCORE_CAP = 5.0
CRASH_COST = 2.0 * SUBSCORE_CAP
"""Cost of a crashed or diverged test: worse than any flown one (at most SUBSCORE_CAP)."""
TEST_AXES = ("x", "y", "z", "yaw")


def gains_class(controller: str) -> type[SMCGains] | type[PIDGains]:
    """SMCGains for ``"smc"``, PIDGains for ``"pid"``."""
    if controller == "smc":
        return SMCGains
    if controller == "pid":
        return PIDGains
    raise ValueError(f"unknown controller {controller!r}; allowed: {', '.join(CONTROLLERS)}")


@dataclass
class StepObjective:
    """Cost of gain vectors on the step tests (module docstring).

    Args:
        controller: ``"smc"`` or ``"pid"``.
        plant: ``"analytic"`` (eq. 1 with the paper's K1 drag: its "purely mathematical model")
            or ``"mujoco"`` (the MJCF scene: payload physics, drag on airspeed).
        scenario: a registered scenario name or Scenario (payload, wind, sensors).
        tests: which step axes, a subset of ``("x", "y", "z", "yaw")``.
        pre_s: hover before the step, s. hold_s: flight after the step, s.
        seed: seed of the wind and sensor noise (the same for every evaluation).
        itae_ref: ITAE normalisation, s^2.
        controller_kwargs: extra arguments of the controller (e.g. ``mixer="simple"``).
    """

    controller: str = "smc"
    plant: str = "analytic"
    scenario: Any = "nominal"
    tests: tuple[str, ...] = TEST_AXES
    pre_s: float = 0.5
    hold_s: float = 5.0
    seed: int = 0
    itae_ref: float = 1.0
    controller_kwargs: dict[str, Any] = field(default_factory=dict)
    vehicle: VehicleParams = S500

    def __post_init__(self) -> None:
        self.gains_cls = gains_class(self.controller)
        if self.plant not in PLANTS:
            raise ValueError(f"unknown plant {self.plant!r}; allowed: {', '.join(PLANTS)}")
        bad = [a for a in self.tests if a not in TEST_AXES]
        if bad or not self.tests:
            raise ValueError(f"tests = {self.tests!r}; allowed: a non-empty subset of {TEST_AXES}")
        for k in ("pre_s", "hold_s", "itae_ref"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k} = {v!r} must be finite and > 0")
        self.scenario_obj = get_scenario(self.scenario)
        self.trajectories = [step_test(a, hold_s=self.hold_s, pre_s=self.pre_s, takeoff=False,
                                       landing=False, vehicle=self.vehicle) for a in self.tests]
        self.duration = max(tr.duration for tr in self.trajectories)
        self.evaluations = 0

    @property
    def dimension(self) -> int:
        """Length D of a free vector."""
        return self.gains_cls.free_size()

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The search box (lo, hi), each (D,)."""
        return self.gains_cls.free_bounds()

    # ------------------------------------------------------------------ flying
    def _make_plant(self, n: int) -> Any:
        sc = self.scenario_obj
        kw = dict(n=n, payload=sc.make_payload(self.vehicle), vehicle=self.vehicle,
                  wind=sc.make_wind())
        if self.plant == "analytic":
            from quadsmc_gym.plant.analytic import AnalyticPlant

            return AnalyticPlant(**kw, drag="paper")
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant

        return MujocoPlant(**kw)

    def _make_controller(self, gains: Any) -> Any:
        if self.controller == "smc":
            return SMCController(gains=gains, **self.controller_kwargs)
        return PIDController(gains=gains, **self.controller_kwargs)

    def fly(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """Fly every test for a batch of P gain sets; return the raw time series.

        Returns a dict with ``t`` (T,), ``y`` (P, K, T) the stepped axis (m or rad), ``y0``,
        ``y1`` (K,) its start and target, ``step_time`` (K,), ``crashed`` (P, K) bool.
        """
        p = 1 if gains.batch_size is None else gains.batch_size
        k = len(self.tests)
        n = p * k
        batch_gains = gains.take(np.repeat(np.arange(p), k))
        ctrl = self._make_controller(batch_gains)
        ctrl.reset(n)
        trajs = TrajectoryBatch([self.trajectories[j] for _ in range(p) for j in range(k)])
        plant = self._make_plant(n)
        sensors = self.scenario_obj.make_sensors()
        ref0 = trajs(0.0)
        hover = np.full((n, 4), self.vehicle.hover_throttle)
        state = plant.reset(seed=self.seed, pos=ref0.pos, motors=hover)
        sensors.reset(n, self.seed + 1)
        ticks = math.ceil(self.duration * self.vehicle.control_hz - 1e-9)
        axis_index = [{"x": 0, "y": 1, "z": 2}.get(a, 3) for a in self.tests]
        col = np.tile(axis_index, p)
        y = np.empty((n, ticks + 1))
        crashed = np.zeros(n, dtype=bool)
        target = np.array([_target_value(tr) for tr in self.trajectories])
        target_n = np.tile(target, p)

        def record(i: int, st: Any) -> None:
            vals = np.where(col == 3, st.euler[:, 2], st.pos[np.arange(n), np.minimum(col, 2)])
            y[:, i] = vals
            tilt = np.maximum(np.abs(st.euler[:, 0]), np.abs(st.euler[:, 1]))
            far = np.linalg.norm(st.pos - trajs_end_pos, axis=1) > 3.0
            floor = st.pos[:, 2] > -(self.vehicle.cm_height_landed + 0.02)
            bad = ~st.is_finite() | (tilt > math.radians(80)) | far | floor
            crashed[:] |= bad

        trajs_end_pos = np.tile(np.array([tr(self.duration).pos[0] for tr in self.trajectories]),
                                (p, 1))
        record(0, state)
        for i in range(1, ticks + 1):
            t_prev = (i - 1) / self.vehicle.control_hz
            ref = trajs(t_prev)
            est = sensors.measure(state)
            motors = ctrl.act(Observation(state=est, ref=ref, motors=est.motors))
            motors = np.where(crashed[:, None], 0.0, motors)
            state = plant.step(motors)
            record(i, state)
        self.evaluations += p
        t = np.arange(ticks + 1) / self.vehicle.control_hz
        start = np.array([_start_value(tr) for tr in self.trajectories])
        return {"t": t, "y": y.reshape(p, k, ticks + 1), "y0": start, "y1": target,
                "step_time": np.array([tr.step_time for tr in self.trajectories]),
                "crashed": crashed.reshape(p, k), "target_n": target_n}

    # ------------------------------------------------------------------ scoring
    def score(self, flown: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Sub-scores (P, K) and costs (P,) from :meth:`fly`'s output."""
        t, y = flown["t"], flown["y"]
        y0, y1, ts = flown["y0"], flown["y1"], flown["step_time"]
        crashed = flown["crashed"] | ~np.isfinite(y).all(axis=-1)
        yy = np.where(np.isfinite(y), y, 0.0)
        size = y1 - y0
        err = (yy - y1[None, :, None]) / size[None, :, None]
        itae_raw = np.stack([itae(t, err[:, j], t0=ts[j]) for j in range(len(ts))], axis=1)
        info = [step_info(t, yy[:, j], y0[j], y1[j], t0=ts[j]) for j in range(len(ts))]
        over = np.stack([i.overshoot_pct for i in info], axis=1) / 100.0
        under = np.stack([i.undershoot_pct for i in info], axis=1) / 100.0
        settle = np.stack([i.settling_time_s for i in info], axis=1)
        settle = np.where(np.isfinite(settle), settle, 2.0 * self.hold_s)
        sub = {
            "itae": itae_raw / self.itae_ref,
            "overshoot": over / 0.2,
            "undershoot": under / 0.2,
            "settling": settle / self.hold_s,
        }
        sub = {k: np.clip(v, 0.0, SUBSCORE_CAP) for k, v in sub.items()}
        test_cost = np.mean(np.stack(list(sub.values())), axis=0)
        test_cost = np.where(crashed, CRASH_COST, test_cost)
        return {**{f"sub_{k}": v for k, v in sub.items()}, "test_cost": test_cost,
                "cost": test_cost.mean(axis=1), "crashed": crashed,
                "overshoot_pct": over * 100.0, "settling_s": settle, "itae_raw": itae_raw}

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Costs (P,) of free vectors x (P, D) (or one (D,) -> a 1-element array)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        gains = self.gains_cls.from_free(x, vehicle=self.vehicle)
        return self.score(self.fly(gains))["cost"]

    def evaluate_gains(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """Full scores of a gain set or batch (not counted as a search evaluation)."""
        n_before = self.evaluations
        out = self.score(self.fly(gains))
        self.evaluations = n_before
        return out


def _start_value(tr: Any) -> float:
    s = tr(tr.step_time - 1e-6)
    return float(s.yaw[0]) if tr.axis == "yaw" else float(s.pos[0, "xyz".index(tr.axis)])


def _target_value(tr: Any) -> float:
    s = tr(tr.duration)
    return float(s.yaw[0]) if tr.axis == "yaw" else float(s.pos[0, "xyz".index(tr.axis)])
