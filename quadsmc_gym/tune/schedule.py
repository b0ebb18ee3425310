"""Online gain scheduling (beyond the paper, a prototype): an RL policy that retunes the SMC in
flight, inside the stability-constrained space.

Every ``decision_ticks`` control ticks (default 25: 10 Hz) the policy outputs ``a`` in
``[-1, 1]^M`` for M scheduled free coordinates; the gain set flown until the next decision is

    x = clip(x_base + scale * a * (hi - lo), lo, hi)       (free coordinates, log10 of gains)
    gains = SMCGains.from_free(x)

around the base (PSO-tuned) gains, so *every instant's* gain set satisfies the Lyapunov
conditions of Appendix A exactly (A5, A12, A19, A26, eq. 8, 9). That is a frozen-time
guarantee: switching among stabilising sets is not by itself a proof of stability of the
switched system (a dwell time or a common Lyapunov function would be needed); ``scale`` and the
10 Hz dwell keep the switching slow and small. The observer gains k_f, k_t are not scheduled:
the observer's internal state is tied to them (d_hat = z + k v), so changing them in flight would
make the estimate jump.

:class:`GainSchedulingEnv` (a Gymnasium env; one vehicle) flies a trajectory (default a 10 s
hover, airborne start) in a scenario (default ``wind_weight``: the fan jet and the payload under
the CM; the analytic plant with drag on airspeed, so the jet pushes) with :class:`ScheduledSMC`.
Observation (all scaled to O(1), clipped to [-10, 10]): position error /0.1 m, velocity error
/0.5 m/s, roll/pitch /0.2 rad, yaw error /0.2 rad, body rates /2 rad/s, the observer's force
estimate /5 N and torque estimate /0.5 N m, reference velocity /1 m/s, and the previous action.
Reward per decision: minus the mean position error over its ticks in cm divided by 10, minus
``action_cost`` x |a - a_prev|^2; a crash (tilt past 60 deg, non-finite state, back on the
floor, > 2 m off) terminates with ``-crash_penalty``.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control import SMCController, SMCGains
from quadsmc_gym.frames import wrap_angle
from quadsmc_gym.trajectories import make_trajectory
from quadsmc_gym.tune.batchflight import (
    TUNING_WORLD,
    make_tuning_plant,
    make_tuning_sensors,
    slot_seeds,
)
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.lab import World, get_world
from quadsmc_gym.world.scenarios import get_scenario

__all__ = ["UNSCHEDULED", "GainSchedulingEnv", "ScheduledSMC", "base_gains", "scheduled_mask"]

UNSCHEDULED = ("k_f", "k_t")
"""Gain fields the scheduler never changes (observer gains; see the module docstring)."""


def scheduled_mask(exclude: tuple[str, ...] = UNSCHEDULED) -> np.ndarray:
    """(D,) bool: the free coordinates the policy moves."""
    mask = []
    for f in SMCGains.gain_fields():
        size = int(np.prod(f.metadata["shape"], dtype=int))
        mask.extend([f.name not in exclude] * size)
    return np.array(mask)


def base_gains() -> SMCGains:
    """The gains the schedule moves around: the package's default SMC set (DEFAULT_GAIN_SET)."""
    from quadsmc_gym.control import default_smc_gains

    return default_smc_gains()


class ScheduledSMC(SMCController):
    """An :class:`SMCController` whose gains can change between ticks without losing its state
    (attitude-setpoint filter, observer). ``set_gains`` requires unchanged observer gains."""

    def set_gains(self, gains: SMCGains) -> None:
        """Fly ``gains`` (one set, or a batch of N) from the next tick on."""
        if not isinstance(gains, SMCGains):
            raise ValueError(f"gains must be an SMCGains, got {type(gains).__name__}")
        n = self.n
        new = gains.broadcast(n)
        old = self.gains.broadcast(n)
        for k in UNSCHEDULED:
            if not np.array_equal(new[k], old[k]):
                raise ValueError(f"the observer gain {k} cannot change in flight")
        keep_filter = copy.deepcopy(self._filter)
        keep_observer = self.observer
        keep_status = self._status
        self.gains = gains
        self.reset(n)  # rebuilds the per-vehicle gain arrays
        self._filter = keep_filter
        self.observer = keep_observer
        self._status = keep_status
        self._bind_act()


class GainSchedulingEnv(gym.Env):
    """Fly one vehicle while a policy schedules the SMC gains (module docstring).

    Args:
        scenario: scenario name (payload, wind, sensors).
        backend: ``"analytic"`` or ``"mujoco"``.
        trajectory: ``"hover"``, ``"figure8"`` or ``"rectangle"`` (airborne start, no landing);
            trajectory_kwargs: builder arguments (default hover: ``hold_s=10``).
        gains: the base gain set (default :func:`base_gains`).
        decision_ticks: control ticks per decision (25: 10 Hz).
        scale: offset per unit action, fraction of each coordinate's box range.
        action_cost: weight of |a - a_prev|^2 in the reward. crash_penalty: one-off penalty.
        drag: analytic plant drag, ``"airspeed"`` (default: the wind pushes the vehicle, as in
            MuJoCo) or ``"paper"`` (the paper's model, blind to the wind).
        world: ``"ideal"`` (default, :data:`~quadsmc_gym.tune.batchflight.TUNING_WORLD`),
            ``"lab"`` or a :class:`~quadsmc_gym.world.lab.World`: the plant and the estimate.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(self, scenario: str = "wind_weight", backend: str = "analytic",
                 trajectory: str = "hover", trajectory_kwargs: dict[str, Any] | None = None,
                 gains: SMCGains | None = None, decision_ticks: int = 25, scale: float = 0.1,
                 action_cost: float = 0.01, crash_penalty: float = 50.0,
                 drag: str = "airspeed", vehicle: VehicleParams = S500,
                 world: str | World = TUNING_WORLD) -> None:
        super().__init__()
        if decision_ticks < 1:
            raise ValueError(f"decision_ticks = {decision_ticks!r} must be >= 1")
        if not 0.0 < scale <= 1.0:
            raise ValueError(f"scale = {scale!r} must be in (0, 1]")
        self.scenario = get_scenario(scenario)
        self.world = get_world(world)
        self.backend = backend
        self.vehicle = vehicle
        kw = dict(trajectory_kwargs or ({"hold_s": 10.0} if trajectory == "hover" else {}))
        kw.update(takeoff=False, landing=False)
        self.trajectory = make_trajectory(trajectory, vehicle=vehicle, **kw)
        self.gains = gains if gains is not None else base_gains()
        self.x_base = self.gains.to_free()
        self.lo, self.hi = SMCGains.free_bounds()
        self.mask = scheduled_mask()
        self.m = int(self.mask.sum())
        self.decision_ticks = int(decision_ticks)
        self.scale = float(scale)
        self.action_cost = float(action_cost)
        self.crash_penalty = float(crash_penalty)
        self.ticks = math.ceil(self.trajectory.duration * vehicle.control_hz - 1e-9)
        ts = np.arange(self.ticks + 1) / vehicle.control_hz
        smp = self.trajectory.sample(ts)  # the reference of every tick, once
        self._ref = {k: np.repeat(np.asarray(getattr(smp, k), dtype=float)[:, None], 2, axis=1)
                     for k in ("pos", "vel", "acc", "yaw", "yaw_rate", "yaw_acc")}
        self._t = ts
        self.action_space = spaces.Box(-1.0, 1.0, (self.m,), np.float32)
        n_obs = 3 + 3 + 2 + 1 + 3 + 3 + 3 + 3 + self.m
        self.observation_space = spaces.Box(-10.0, 10.0, (n_obs,), np.float32)
        self.plant = make_tuning_plant(backend, 2, self.scenario, vehicle, drag=drag,
                                       world=self.world)
        self._init_kwargs = dict(scenario=scenario, backend=backend, trajectory=trajectory,
                                 trajectory_kwargs=trajectory_kwargs, gains=gains,
                                 decision_ticks=decision_ticks, scale=scale,
                                 action_cost=action_cost, crash_penalty=crash_penalty,
                                 drag=drag, vehicle=vehicle, world=world)

    # two vehicles fly the same thing (row 1 is a copy): a lone vehicle's (1, 4) @ (4, 4)
    # products round differently from a batch's; the env then equals a batch of them
    def dwell_certificate(self) -> dict[str, Any]:
        """The dwell-time bound (:mod:`quadsmc_gym.tune.dwell`) of this schedule: per axis the
        sufficient time between switches, s, beside this env's decision interval; ``certified``
        is True when every axis' bound is within the interval (local, boundary-layer result)."""
        from quadsmc_gym.tune.dwell import dwell_time_bound

        interval = self.decision_ticks / self.vehicle.control_hz
        b = dwell_time_bound(self.gains, self.scale, self.mask)
        need = {ax: v.tau_d_s for ax, v in b.items()}
        return {"decision_interval_s": interval, "scale": self.scale, "tau_d_s": need,
                "certified": max(need.values()) <= interval}

    def gains_for(self, a: np.ndarray) -> SMCGains:
        """The gain set of action ``a`` (M,) (module docstring)."""
        x = self.x_base.copy()
        x[self.mask] += self.scale * np.clip(a, -1.0, 1.0) * (self.hi - self.lo)[self.mask]
        g = SMCGains.from_free(np.clip(x, self.lo, self.hi), vehicle=self.vehicle)
        # the unscheduled observer gains exactly as the base (10**log10 would round them)
        return g.replace(**{k: getattr(self.gains, k) for k in UNSCHEDULED})

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        s = int(self.np_random.integers(0, 2**62))
        wind, sens = slot_seeds(s, 1, 2)
        self.ctrl = ScheduledSMC(gains=self.gains)
        self.ctrl.reset(2)
        ref0 = self._reference(0)
        euler0 = np.zeros((2, 3))
        euler0[:, 2] = ref0.yaw
        self.state = self.plant.reset(seed=wind, pos=ref0.pos, euler=euler0,
                                      motors=np.full((2, 4), self.vehicle.hover_throttle))
        self.sensors = make_tuning_sensors(self.scenario, self.vehicle, self.world)
        self.sensors.reset(2, sens)
        self.k = 0
        self.a_prev = np.zeros(self.m)
        self.est = self.sensors.measure(self.state)
        self.ref = ref0
        return self._obs(), {}

    def _reference(self, k: int) -> Any:
        from quadsmc_gym.contracts import Reference

        r = self._ref
        return Reference(float(self._t[k]), r["pos"][k], r["vel"][k], r["acc"][k], r["yaw"][k],
                         r["yaw_rate"][k], r["yaw_acc"][k])

    def _obs(self) -> np.ndarray:
        e, r = self.est, self.ref
        st = self.ctrl.status()
        f = st.get("force_est", np.zeros((2, 3)))[0]
        tq = st.get("torque_est", np.zeros((2, 3)))[0]
        parts = [(e.pos[0] - r.pos[0]) / 0.1, (e.vel[0] - r.vel[0]) / 0.5, e.euler[0, :2] / 0.2,
                 [wrap_angle(e.euler[0, 2] - r.yaw[0]) / 0.2], e.rates[0] / 2.0, f / 5.0,
                 tq / 0.5, r.vel[0] / 1.0, self.a_prev]
        o = np.concatenate([np.ravel(p) for p in parts])
        return np.clip(np.nan_to_num(o, nan=0.0), -10.0, 10.0).astype(np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        if a.shape != (self.m,) or not np.isfinite(a).all():
            raise ValueError(f"action must be a finite ({self.m},) array")
        g = self.gains_for(a)
        self.ctrl.set_gains(g)
        err = []
        crashed = False
        for _ in range(self.decision_ticks):
            if self.k >= self.ticks:
                break
            self.ref = self._reference(self.k)
            m = self.ctrl.act(Observation(state=self.est, ref=self.ref, motors=self.est.motors))
            self.state = self.plant.step(m)
            self.k += 1
            self.est = self.sensors.measure(self.state)
            p = self.state.pos[0]
            d = float(np.linalg.norm(p - self._ref["pos"][self.k, 0]))
            bad = (not np.isfinite(p).all() or max(abs(self.state.euler[0, 0]),
                                                   abs(self.state.euler[0, 1])) > math.radians(60)
                   or d > 2.0 or p[2] > -(self.vehicle.cm_height_landed + 0.02))
            if bad:
                crashed = True
                break
            err.append(d)
        mean_cm = 100.0 * float(np.mean(err)) if err else 0.0
        reward = -mean_cm / 10.0 - self.action_cost * float(np.sum((a - self.a_prev) ** 2))
        if crashed:
            reward -= self.crash_penalty
        self.a_prev = a
        truncated = (not crashed) and self.k >= self.ticks
        info = {"pos_err_cm": mean_cm, "crashed": crashed, "x": g.to_free()}
        return self._obs(), float(reward), bool(crashed), bool(truncated), info

    def __getstate__(self) -> dict[str, Any]:
        return {"init_kwargs": self._init_kwargs}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["init_kwargs"])  # type: ignore[misc]


def evaluate_schedule(env: GainSchedulingEnv, policy: Any = None, episodes: int = 3,
                      seed: int = 1000) -> dict[str, float]:
    """Mean position error (cm) and crashes over ``episodes`` (seeds ``seed, seed+1, ...``) of
    ``policy`` (an SB3 model; None: the fixed base gains, action 0)."""
    errs, crashes, steps = [], 0, 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, n = 0.0, 0
        while True:
            a = (np.zeros(env.m, dtype=np.float32) if policy is None
                 else policy.predict(obs, deterministic=True)[0])
            obs, _, term, trunc, info = env.step(a)
            total += info["pos_err_cm"]
            n += 1
            if term or trunc:
                crashes += int(info["crashed"])
                break
        errs.append(total / max(n, 1))
        steps += n
    return {"pos_err_cm_mean": float(np.mean(errs)), "pos_err_cm_per_episode": errs,
            "crashes": crashes, "decisions": steps}
