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
settling time  time to stay within 5 % (``settle_band``) of the step,  ``hold_s`` (5 s)
               s (never -> 2 x the hold)
=============  =====================================================  ============

The settling band is 5 %, not the textbook 2 %: in the nominal scenario (room turbulence, VIO
drift and noise) the default SMC and PID gains still wander 0.7 to 3.4 % of the step away from
the target in the last 2 s of a 5 s hold (measured over 3 noise seeds), so a 2 % band measures
the noise, not the gains: the sub-score jumped between 0.5 and its never-settled value 2.0 from
one noise seed to the next, and a PSO on one noise seed learned that seed.

The test's score is the equal-weight mean of the four sub-scores, each clipped to
[0, ``SUBSCORE_CAP``], plus the **chatter term** ``clip(chatter / limit - 1, 0, SUBSCORE_CAP)``:
the PWM chatter (:func:`quadsmc_gym.metrics.pwm_chatter`, us, RMS over the motors of the
commanded PWM minus its 0.1 s moving average, over the whole test) against ``chatter_limit_us``
(default :data:`CHATTER_LIMIT_US` = 60 us). Below the limit it costs nothing; a set that chatters
at twice the limit pays 1, a whole "just acceptable" score, per test. The paper reports its
fine-tuned SMC's chatter as "a magnitude of 50 us" (section 3.4) and asks for it to be small;
without the term the PSO sets chattered at ~155 us in hover (a bang-bang yaw law, eps_yaw =
0.016 rad/s). A gain set's cost is the mean over the four tests. A vehicle that crashes
or diverges (non-finite state, tilt past 80 deg, more than 3 m from the target, or on the floor)
gets the finite worst case ``CRASH_COST`` for that test, never NaN.

Every evaluation starts from the same seed and every gain set of a batch meets exactly the same
wind and sensor noise (common random numbers, :mod:`quadsmc_gym.tune.batchflight`), so the cost
of a gain vector is a deterministic function of the vector alone: the same alone, in any slot of
a swarm, in any chunk of a parallel evaluation. ``n_noise > 1`` averages every test over that
many independent noise realisations (n_noise times the vehicles in the same batch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadsmc_gym.control import PIDGains, SMCGains
from quadsmc_gym.flightlog import world_record
from quadsmc_gym.metrics import step_info
from quadsmc_gym.trajectories import step_test
from quadsmc_gym.tune.batchflight import PLANTS, TUNING_WORLD, BatchFlight, fly_batch
from quadsmc_gym.validation import finite_float
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.lab import get_world
from quadsmc_gym.world.scenarios import get_scenario

__all__ = ["CHATTER_LIMIT_US", "CONTROLLERS", "CRASH_COST", "PLANTS", "SUBSCORE_CAP",
           "TEST_AXES", "CompositeObjective", "MixedObjective", "StepObjective", "gains_class",
           "named_limits"]

CONTROLLERS = ("smc", "pid")
SUBSCORE_CAP = 5.0
CRASH_COST = 2.0 * SUBSCORE_CAP
"""Cost of a crashed or diverged test: worse than any flown one (at most SUBSCORE_CAP)."""
TEST_AXES = ("x", "y", "z", "yaw")
CHATTER_LIMIT_US = 60.0
"""The tuning objective's PWM chatter limit, us (module docstring): a little above the paper's
"a magnitude of 50 us" (section 3.4) for its fine-tuned SMC, twice the PID's ~28 us in hover."""


def gains_class(controller: str) -> type[SMCGains] | type[PIDGains]:
    """SMCGains for ``"smc"``, PIDGains for ``"pid"``."""
    if controller == "smc":
        return SMCGains
    if controller == "pid":
        return PIDGains
    raise ValueError(f"unknown controller {controller!r}; allowed: {', '.join(CONTROLLERS)}")


def named_limits(controller: str, limits: Any) -> dict[str, Any] | None:
    """A gain-limits argument as a mapping: None, a mapping (returned as it is) or the name of
    one of :data:`~quadsmc_gym.control.gains.GAIN_LIMITS` for ``controller``."""
    if limits is None or isinstance(limits, dict):
        return limits
    from quadsmc_gym.control.gains import GAIN_LIMITS

    names = [k for k, v in GAIN_LIMITS.items() if controller in v]
    if not isinstance(limits, str) or limits not in names:
        raise ValueError(f"gain limits {limits!r} for {controller!r}; allowed: None, a mapping "
                         f"or one of {names}")
    return GAIN_LIMITS[limits][controller]


class SearchBox:
    """``dimension`` and ``bounds()`` of an objective's :attr:`space` (a
    :class:`~quadsmc_gym.control.gains.GainSpace`): what the optimisers search."""

    space: Any

    @property
    def dimension(self) -> int:
        """Length D of a search vector (the space's free coordinates not held)."""
        return self.space.size

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The search box (lo, hi), each (D,)."""
        return self.space.bounds()


@dataclass
class StepObjective(SearchBox):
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
        settle_band: settling band, fraction of the step (module docstring), in (0, 1).
        n_noise: noise realisations per test (>= 1); the test cost is their mean.
        physics_dt: the plant's physics substep, s (None: the plant's default, 2 ms).
        drag: analytic plant only: ``"paper"`` (the paper's K1 v|v| on the ground velocity, so
            wind does not act on the vehicle: its "purely mathematical model") or
            ``"airspeed"`` (drag on the air-relative velocity, as in the MuJoCo plant: the
            scenario's wind pushes the vehicle).
        controller_kwargs: extra arguments of the controller (e.g. ``mixer="simple"``).
        vehicle: the vehicle (plant and controller model).
        fixed_gains: gain fields held fixed (name -> value, e.g. ``{"k_f": 5.0, "k_t": 5.0}``:
            the paper's observer gains); the search runs over the others
            (:class:`~quadsmc_gym.control.gains.GainSpace`, :attr:`space`).
        gain_limits: a narrower search box for some gain fields (name -> ``(low, high)``, field
            units, e.g. :data:`~quadsmc_gym.control.gains.PX4_PARAM_RANGES`) or the name of one
            of :data:`~quadsmc_gym.control.gains.GAIN_LIMITS` (``"px4"``); None: the class's
            bounds.
        chatter_limit_us: the PWM chatter limit, us (:func:`quadsmc_gym.metrics.pwm_chatter` of
            the commanded PWM over each test; default :data:`CHATTER_LIMIT_US`); a test whose
            chatter exceeds it pays ``chatter / limit - 1`` on top of its score (module
            docstring). None: no chatter term.
        world: the world the step tests fly in: ``"ideal"`` (default,
            :data:`~quadsmc_gym.tune.batchflight.TUNING_WORLD`: the controllers' model, as the
            paper tuned), ``"lab"`` or a :class:`~quadsmc_gym.world.lab.World`.

    Attributes:
        evaluations: gain vectors evaluated through :meth:`__call__` / :meth:`fly` so far.
    """

    controller: str = "smc"
    plant: str = "analytic"
    scenario: Any = "nominal"
    tests: tuple[str, ...] = TEST_AXES
    pre_s: float = 0.5
    hold_s: float = 5.0
    seed: int = 0
    itae_ref: float = 1.0
    settle_band: float = 0.05
    n_noise: int = 1
    physics_dt: float | None = None
    drag: str = "paper"
    controller_kwargs: dict[str, Any] = field(default_factory=dict)
    vehicle: VehicleParams = S500
    world: Any = TUNING_WORLD
    fixed_gains: dict[str, Any] = field(default_factory=dict)
    chatter_limit_us: float | None = CHATTER_LIMIT_US
    gain_limits: Any = None

    def __post_init__(self) -> None:
        self.gains_cls = gains_class(self.controller)
        self.space = self.gains_cls.space(self.fixed_gains, vehicle=self.vehicle,
                                          limits=named_limits(self.controller, self.gain_limits))
        if self.chatter_limit_us is not None:
            self.chatter_limit_us = finite_float("chatter_limit_us", self.chatter_limit_us, 0.0,
                                                 low_open=True)
        self.world_obj = get_world(self.world)
        if self.plant not in PLANTS:
            raise ValueError(f"unknown plant {self.plant!r}; allowed: {', '.join(PLANTS)}")
        self.tests = tuple(self.tests)
        bad = [a for a in self.tests if a not in TEST_AXES]
        if bad or not self.tests or len(set(self.tests)) != len(self.tests):
            raise ValueError(f"tests = {self.tests!r}; allowed: a non-empty subset of {TEST_AXES}")
        for k in ("pre_s", "hold_s", "itae_ref"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{k} = {v!r} must be finite and > 0")
        if not (isinstance(self.settle_band, (int, float)) and 0.0 < self.settle_band < 1.0):
            raise ValueError(f"settle_band = {self.settle_band!r} must be in (0, 1)")
        if not (isinstance(self.n_noise, (int, np.integer)) and self.n_noise >= 1):
            raise ValueError(f"n_noise = {self.n_noise!r} must be an integer >= 1")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed = {self.seed!r} must be an integer >= 0")
        if self.drag not in ("paper", "airspeed"):
            raise ValueError(f"drag = {self.drag!r}; allowed: 'paper', 'airspeed'")
        self.scenario_obj = get_scenario(self.scenario)
        self.trajectories = [step_test(a, hold_s=self.hold_s, pre_s=self.pre_s, takeoff=False,
                                       landing=False, vehicle=self.vehicle) for a in self.tests]
        k = len(self.tests)
        self.slot_test = np.tile(np.arange(k), int(self.n_noise))
        self.slots = [self.trajectories[j] for j in self.slot_test]
        self.duration = max(tr.duration for tr in self.trajectories)
        self.evaluations = 0

    # ------------------------------------------------------------------ description
    def spec(self) -> dict[str, Any]:
        """JSON-ready description of this objective (for result files and provenance)."""
        sc = self.scenario if isinstance(self.scenario, str) else self.scenario_obj.name
        return {"kind": "step", "controller": self.controller, "plant": self.plant,
                "scenario": sc, "tests": list(self.tests), "pre_s": self.pre_s,
                "hold_s": self.hold_s, "seed": int(self.seed), "itae_ref": self.itae_ref,
                "settle_band": self.settle_band,
                "n_noise": int(self.n_noise), "physics_dt": self.physics_dt, "drag": self.drag,
                "controller_kwargs": dict(self.controller_kwargs),
                "world": world_record(self.world_obj), "space": self.space.spec(),
                "chatter_limit_us": self.chatter_limit_us}

    # ------------------------------------------------------------------ flying
    def fly(self, gains: SMCGains | PIDGains) -> dict[str, Any]:
        """Fly every test for a batch of P gain sets; return the raw time series.

        Returns a dict with ``t`` (T,), ``y`` (P, J, T) the stepped axis (m or rad) per slot
        (J = tests x n_noise; slot j is test ``slot_test[j]``), ``y0``, ``y1`` (J,) its start
        and target, ``step_time`` (J,), ``crashed`` (P, J) bool, ``slot_test`` (J,) and the full
        :class:`~quadsmc_gym.tune.batchflight.BatchFlight` under ``flight``.
        """
        p = 1 if gains.batch_size is None else gains.batch_size
        fl = fly_batch(gains, self.slots, controller=self.controller, plant=self.plant,
                       scenario=self.scenario_obj, vehicle=self.vehicle, seed=int(self.seed),
                       duration=self.duration, controller_kwargs=self.controller_kwargs,
                       physics_dt=self.physics_dt, drag=self.drag, world=self.world_obj)
        self.evaluations += p
        return self._series(fl)

    def _series(self, fl: BatchFlight) -> dict[str, Any]:
        col = np.array([{"x": 0, "y": 1, "z": 2}.get(self.tests[j], 3) for j in self.slot_test])
        y = np.stack([fl.euler[:, j, :, 2] if c == 3 else fl.pos[:, j, :, c]
                      for j, c in enumerate(col)], axis=1)                  # (P, J, T)
        start = np.array([_start_value(self.trajectories[j]) for j in self.slot_test])
        target = np.array([_target_value(self.trajectories[j]) for j in self.slot_test])
        return {"t": fl.t, "y": y, "y0": start, "y1": target,
                "step_time": np.array([self.trajectories[j].step_time for j in self.slot_test]),
                "crashed": fl.crashed.copy(), "slot_test": self.slot_test.copy(), "flight": fl}

    # ------------------------------------------------------------------ scoring
    def score(self, flown: dict[str, Any]) -> dict[str, np.ndarray]:
        """Sub-scores and test costs (P, K) and costs (P,) from :meth:`fly`'s output.

        Keys: ``sub_itae``, ``sub_overshoot``, ``sub_undershoot``, ``sub_settling``,
        ``test_cost`` (P, K), ``cost`` (P,), ``crashed`` (P, K) (any realisation crashed),
        ``overshoot_pct``, ``settling_s`` (s, 2 x hold if never settled), ``itae_raw`` (s^2),
        ``chatter_us`` (PWM chatter, us) and ``sub_chatter`` (the chatter term, 0 without a
        limit), each (P, K) (means over the noise realisations).
        """
        t, y = flown["t"], flown["y"]
        y0, y1, ts = flown["y0"], flown["y1"], flown["step_time"]
        crashed = flown["crashed"] | ~np.isfinite(y).all(axis=-1)
        yy = np.where(np.isfinite(y), y, 0.0)
        size = y1 - y0
        err = (yy - y1[None, :, None]) / size[None, :, None]
        n_slots = y.shape[1]
        itae_raw = np.stack([_itae_rows(t, err[:, j], ts[j]) for j in range(n_slots)], axis=1)
        info = [step_info(t, yy[:, j], y0[j], y1[j], t0=ts[j], band=self.settle_band)
                for j in range(n_slots)]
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
        chatter = flown["flight"].chatter_us(self.vehicle)
        sub_chatter = (np.zeros_like(chatter) if self.chatter_limit_us is None else
                       np.clip(chatter / self.chatter_limit_us - 1.0, 0.0, SUBSCORE_CAP))
        slot_cost = np.mean(np.stack(list(sub.values())), axis=0) + sub_chatter
        slot_cost = np.where(crashed, CRASH_COST, slot_cost)
        k = len(self.tests)
        r = n_slots // k

        def per_test(a: np.ndarray) -> np.ndarray:  # (P, J) -> (P, K), mean over realisations
            b = a.reshape(a.shape[0], r, k)
            out = b[:, 0].copy()
            for i in range(1, r):
                out += b[:, i]
            return out / r

        test_cost = per_test(slot_cost)
        cost = test_cost[:, 0].copy()
        for j in range(1, k):  # sequential sum: the same rounding for any batch size
            cost += test_cost[:, j]
        cost /= k
        return {**{f"sub_{k_}": per_test(v) for k_, v in sub.items()}, "test_cost": test_cost,
                "cost": cost,
                "crashed": crashed.reshape(crashed.shape[0], r, k).any(axis=1),
                "overshoot_pct": per_test(over * 100.0), "settling_s": per_test(settle),
                "itae_raw": per_test(itae_raw), "chatter_us": per_test(chatter),
                "sub_chatter": per_test(sub_chatter)}

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Costs (P,) of free vectors x (P, D) (or one (D,) -> a 1-element array)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        return self.score(self.fly(self.space.gains(x)))["cost"]

    def evaluate_gains(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """Full scores of a gain set or batch (not counted as a search evaluation)."""
        n_before = self.evaluations
        out = self.score(self.fly(gains))
        self.evaluations = n_before
        return out


def _itae_rows(t: np.ndarray, err: np.ndarray, t0: float) -> np.ndarray:
    """ITAE (M,) of error rows err (M, T) over times t (T,) from t0: the trapezoid rule of
    :func:`quadsmc_gym.metrics.itae`, summed sequentially in time over a time-major array.

    ``np.sum`` along a contiguous row may group the terms by the row's memory alignment (SIMD
    reductions), so the same row would round differently inside a batch of another size (seen:
    1e-17 differences between a set scored alone and in a swarm). Summing along axis 0 of a
    (T, M) array adds whole rows in time order: every column is summed the same way whatever M.
    """
    sel = t >= t0
    if sel.sum() < 2:
        raise ValueError(f"fewer than 2 samples at t >= t0 = {t0}")
    ts = t[sel]
    f = np.ascontiguousarray((ts - t0)[:, None] * np.abs(err[:, sel].T))  # (T', M)
    dt = np.diff(ts)[:, None]
    terms = 0.5 * dt * (f[1:] + f[:-1])
    out = terms[0].copy()
    for row in terms[1:]:
        out += row
    return out


def _start_value(tr: Any) -> float:
    s = tr(tr.step_time - 1e-6)
    return float(s.yaw[0]) if tr.axis == "yaw" else float(s.pos[0, "xyz".index(tr.axis)])


def _target_value(tr: Any) -> float:
    s = tr(tr.duration)
    return float(s.yaw[0]) if tr.axis == "yaw" else float(s.pos[0, "xyz".index(tr.axis)])


class CompositeObjective(SearchBox):
    """The optimisers' interface for an objective built on others (:class:`MixedObjective`,
    :class:`~quadsmc_gym.tune.finetune.SubspaceObjective`, ...): ``dimension`` and ``bounds``
    from :attr:`space`, and ``__call__(x)`` = ``evaluate_gains(space.gains(x))["cost"]``,
    counted in :attr:`evaluations`. A subclass sets ``space``, ``controller``, ``vehicle``,
    ``gains_cls`` and ``evaluations = 0``, and defines ``evaluate_gains`` and ``spec``."""

    def adopt(self, objective: Any, space: Any) -> None:
        """Take ``objective``'s controller, vehicle and gain class, search ``space``, and start
        counting evaluations at 0."""
        self.controller = objective.controller
        self.vehicle = objective.vehicle
        self.gains_cls = objective.gains_cls
        self.space = space
        self.evaluations = 0

    def evaluate_gains(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Costs (P,) of search vectors x (P, D) (or one (D,) -> a 1-element array)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        self.evaluations += x.shape[0]
        return self.evaluate_gains(self.space.gains(x))["cost"]


class MixedObjective(CompositeObjective):
    """The mean cost of one gain vector over several step objectives (e.g. scenarios).

    ``MixedObjective([StepObjective(scenario="nominal"),
    StepObjective(scenario="wind_weight", drag="airspeed")])`` tunes for the chamber air *and*
    the fan + payload at once (a robust variant of the paper's single-model tuning). The
    components must share the controller and the vehicle. Same interface as
    :class:`StepObjective` for the optimisers (``__call__``, ``bounds``, ``dimension``,
    ``gains_cls``, ``space``, ``controller``, ``vehicle``, ``spec``, ``evaluations``,
    ``evaluate_gains``);
    ``fly`` / ``score`` belong to the components (``components[0]`` draws the step plots).
    """

    def __init__(self, components: list[StepObjective],
                 weights: list[float] | None = None) -> None:
        comps = list(components)
        if not comps or not all(isinstance(c, StepObjective) for c in comps):
            raise ValueError("MixedObjective needs a non-empty list of StepObjective")
        if len({c.controller for c in comps}) != 1 or len({id(c.vehicle) for c in comps}) != 1:
            raise ValueError("the components must share the controller and the vehicle")
        if len({repr(c.space.spec()) for c in comps}) != 1:
            raise ValueError("the components must fix the same gains (fixed_gains) to the same "
                             "values")
        w = np.ones(len(comps)) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (len(comps),) or not (np.isfinite(w).all() and (w > 0).all()):
            raise ValueError(f"weights must be {len(comps)} finite numbers > 0, got {weights!r}")
        self.components = comps
        self.weights = w / w.sum()
        self.adopt(comps[0], comps[0].space)

    def spec(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"kind": "mixed", "weights": self.weights.tolist(),
                "components": [c.spec() for c in self.components]}

    def evaluate_gains(self, gains: SMCGains | PIDGains) -> dict[str, np.ndarray]:
        """``cost`` (P,) and each component's ``cost_<i>`` (P,) (not counted)."""
        parts = [c.evaluate_gains(gains)["cost"] for c in self.components]
        out = {f"cost_{i}": p for i, p in enumerate(parts)}
        out["cost"] = np.sum([w * p for w, p in zip(self.weights, parts, strict=True)], axis=0)
        return out
