"""The S500 flight task as a native Gymnasium vector env: N sub-envs in one batched step.

``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)`` builds a
:class:`S500FlightVectorEnv`. Each step advances every sub-env in one call per plant (a
``mujoco.batch.Batch`` or the vectorised analytic plant), one call of the sensor model and one
evaluation of the reference, crash test and reward for all N: there is no per-sub-env Python
loop in the step path (only the few sub-envs being reset loop, to draw their seeds).

Equivalence. Sub-env i equals ``gym.make(id, **kwargs)`` reset with the same seed: the same
observations, rewards, terminations, truncations and infos, bit for bit. This holds because
every piece of a vehicle's simulation depends on that vehicle alone: fixed-order arithmetic in
both plants, per-vehicle counter-based random streams in the turbulence and the sensors
(:mod:`quadsmc_gym.random_streams`), per-vehicle episode clocks for the wind fields and the PWM
latch, and partial plant resets that leave the other rows untouched.

Per tick the reference comes from a table of the trajectory at every control tick
(:class:`~quadsmc_gym.trajectories.ReferenceTable`), and the crash test, reward terms and
observation from the :class:`~quadsmc_gym.task.FlightTask` the single env uses too.

Scenarios. ``scenario`` is one name / :class:`~quadsmc_gym.world.scenarios.Scenario` for all
sub-envs, or a list of N. Sub-envs of the same scenario share one plant and one sensor model
(different payloads are different MJCF models); every group steps batched and the results are
reassembled in sub-env order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from quadsmc_gym.contracts import Observation, Reference, State
from quadsmc_gym.envs.flight import (
    FlightSetup,
    commands_from_actions,
    flight_setup,
    start_pose,
)
from quadsmc_gym.plant.base import MOTOR_CLIP_TOLERANCE
from quadsmc_gym.task import REASONS, TERMS, TILT_LIMIT_DEG, RewardWeights
from quadsmc_gym.trajectories import REF_COLUMNS, ReferenceTable, reference_from_rows
from quadsmc_gym.vehicle import VehicleParams
from quadsmc_gym.world.randomization import DomainRandomization
from quadsmc_gym.world.scenarios import Scenario, get_scenario
from quadsmc_gym.world.sensors import SensorConfig, SensorModel

__all__ = ["S500FlightVectorEnv"]

_INVALID = REASONS.index("invalid_action")
_REASON_OBJ = np.array(REASONS, dtype=object)
STATE_KEYS = ("pos", "vel", "euler", "rates")


@dataclass
class _Group:
    """The sub-envs of one scenario: one plant and one sensor model for all of them.

    Attributes:
        setup: the scenario's :class:`~quadsmc_gym.envs.flight.FlightSetup`.
        rows: the sub-env indices of the group, ascending, (M,).
        plant: the plant of M vehicles; sensors: the sensor model of M vehicles.
        vehicles: the per-vehicle parameters in force (list of M; domain randomisation).
        noise_scale: the per-vehicle sensor noise scale of the episode, (M,).
    """

    setup: FlightSetup
    rows: np.ndarray
    plant: Any
    sensors: SensorModel
    vehicles: list[VehicleParams]
    noise_scale: np.ndarray
    span: slice | None = None  # rows as a slice when they are contiguous (one scenario: all)


class S500FlightVectorEnv(VectorEnv):
    r"""N S500 flight envs (:class:`~quadsmc_gym.envs.flight.S500FlightEnv`) stepped together.

    Spaces, rewards, starting state and episode end are those of the single env (see its
    docstring); ``single_observation_space`` / ``single_action_space`` are the single env's and
    ``observation_space`` / ``action_space`` their batches (``gymnasium.vector.utils.
    batch_space``): a Dict of (N, 12), (N, 12), (N, 4) Boxes and an (N, 4) Box.

    ## Autoreset

    ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP`` (Gymnasium's default): after a
    sub-env terminates or truncates, the *next* ``step`` resets it (its action is ignored) and
    returns its reset observation with reward 0, ``terminated = truncated = False`` and its reset
    info. ``reset(options={"reset_mask": mask})`` resets only the masked sub-envs.

    ## Seeding

    ``reset(seed=s)`` seeds sub-env i with ``s + i`` (as ``SyncVectorEnv``); a list gives one seed
    per sub-env; None keeps each sub-env's generator (fresh entropy the first time). Sub-env i
    then equals a single env reset with its seed, episode after episode (its autoresets draw from
    its own generator, as ``env.reset()`` would).

    ## Infos

    Gymnasium's vector format: every key holds an array over the N sub-envs and ``"_key"`` a bool
    mask of the sub-envs that have it; nested dicts (``truth``, ``reference``, ``reward_terms``)
    follow the same format. Keys as the single env: ``t`` (s), ``truth`` (pos, vel, euler,
    rates), ``reference`` (pos, vel, acc, yaw, yaw_rate, yaw_acc), ``motors_commanded``,
    ``motors_applied``, ``wind`` (N, 3), ``payload_pos`` / ``payload_vel`` (N, 3; masked to the
    sub-envs with a payload, NaN elsewhere), ``reward_terms`` (masked off for sub-envs that were
    reset in this step), ``termination`` (reason strings, '' if none) and ``invalid_action``
    (the message, masked to the sub-envs whose action was invalid).

    ## Arguments

    Those of the single env, plus ``num_envs`` and ``max_episode_steps`` (the registered limit,
    applied as Gymnasium's ``TimeLimit`` would: counting every step call), and ``scenario`` may be
    a list of N scenarios. ``render_mode="rgb_array"`` renders sub-env 0 (chase camera).

    ## Version history

    * v0: initial release.
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.NEXT_STEP,
                                          "render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, num_envs: int = 1, task: str = "hover",
                 scenario: str | Scenario | list[str | Scenario] = "nominal",
                 backend: str = "mujoco", render_mode: str | None = None,
                 domain_randomization: bool | DomainRandomization = False,
                 control_hz: float = 250.0, sensor: str | SensorConfig | dict | None = None,
                 action_type: str = "motors", axis: str | None = None,
                 trajectory_kwargs: dict | None = None,
                 reward_weights: RewardWeights | None = None,
                 tilt_limit_deg: float = TILT_LIMIT_DEG,
                 physics_dt: float = 0.002, ground_effect: bool = True,
                 render_size: tuple[int, int] = (480, 640),
                 max_episode_steps: int | None = None, **unknown: Any) -> None:
        if unknown:
            import inspect

            allowed = [p for p in inspect.signature(S500FlightVectorEnv.__init__).parameters
                       if p not in ("self", "unknown")]
            raise ValueError(f"unknown argument(s) {sorted(unknown)}; allowed: "
                             f"{', '.join(allowed)}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} must be an integer >= 1")
        n = int(num_envs)
        if max_episode_steps is not None and (
                isinstance(max_episode_steps, bool)
                or not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps = {max_episode_steps!r} must be None or an "
                             "integer >= 1")
        if isinstance(scenario, (list, tuple)):
            if len(scenario) != n:
                raise ValueError(f"scenario is a list of {len(scenario)}; need one per sub-env "
                                 f"(num_envs = {n}) or a single scenario")
            scenarios = [get_scenario(s) for s in scenario]
        else:
            scenarios = [get_scenario(scenario)] * n
        self._init_kwargs = dict(num_envs=n, task=task, scenario=scenario, backend=backend,
                                 render_mode=render_mode,
                                 domain_randomization=domain_randomization,
                                 control_hz=control_hz, sensor=sensor, action_type=action_type,
                                 axis=axis, trajectory_kwargs=trajectory_kwargs,
                                 reward_weights=reward_weights, tilt_limit_deg=tilt_limit_deg,
                                 physics_dt=physics_dt, ground_effect=ground_effect,
                                 render_size=render_size, max_episode_steps=max_episode_steps)
        distinct: dict[Scenario, list[int]] = {}
        for i, sc in enumerate(scenarios):
            distinct.setdefault(sc, []).append(i)
        self._groups: list[_Group] = []
        self._group_of = np.empty(n, dtype=np.intp)  # sub-env -> group
        self._local = np.empty(n, dtype=np.intp)  # sub-env -> row in its group
        for sc, rows in distinct.items():
            setup = flight_setup(task=task, scenario=sc, backend=backend,
                                 render_mode=render_mode,
                                 domain_randomization=domain_randomization,
                                 control_hz=control_hz, sensor=sensor, action_type=action_type,
                                 axis=axis, trajectory_kwargs=trajectory_kwargs,
                                 reward_weights=reward_weights, tilt_limit_deg=tilt_limit_deg,
                                 physics_dt=physics_dt, ground_effect=ground_effect,
                                 render_size=render_size,
                                 render_modes=tuple(self.metadata["render_modes"]))
            r = np.array(rows, dtype=np.intp)
            plant = setup.make_plant(r.size)
            self._group_of[r] = len(self._groups)
            self._local[r] = np.arange(r.size)
            contiguous = bool((np.diff(r) == 1).all())
            self._groups.append(_Group(setup, r, plant, SensorModel(setup.sensor_config),
                                       [setup.vehicle] * r.size, np.ones(r.size),
                                       slice(int(r[0]), int(r[-1]) + 1) if contiguous
                                       else None))
        base = self._groups[0].setup
        self.setup = base
        self.num_envs = n
        self.task = base.task
        self.backend = base.backend
        self.render_mode = base.render_mode
        self.action_type = base.action_type
        self.control_hz = base.control_hz
        self.vehicle = base.vehicle
        self.trajectory = base.trajectory
        self.reward_weights = base.reward_weights
        self.tilt_limit = base.tilt_limit
        self.wall_margin = base.wall_margin
        self.max_steps = base.max_steps
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.scenarios = scenarios
        self.single_action_space = base.action_space()
        self.single_observation_space = base.observation_space()
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._ref0, self._pos0, self._euler0, self._motors0 = start_pose(self.trajectory,
                                                                          self.vehicle)
        self._has_payload = np.array([sc.payload is not None for sc in scenarios])
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._steps = np.zeros(n, dtype=np.int64)
        self._elapsed = np.zeros(n, dtype=np.int64)  # TimeLimit's count (every step call)
        self._autoreset = np.zeros(n, dtype=bool)
        # the current per-sub-env values (what the single env holds as _truth/_estimate/_ref)
        self._truth = {k: np.zeros((n, 3)) for k in (*STATE_KEYS, "payload_pos", "payload_vel")}
        self._truth["motors"] = np.zeros((n, 4))
        self._est = np.zeros((4, n, 3))  # estimate pos, vel, euler, rates
        self._est_motors = np.zeros((n, 4))
        self._wind = np.zeros((n, 3))
        self._ref: Reference | None = None
        self._task = base.make_task()
        self._refs = ReferenceTable(self.trajectory, self.control_hz, self.max_steps)
        self._ref_rows = self._refs.rows(self._steps)
        self._renderer: Any = None
        self._ready = False

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Reset every sub-env (or those of ``options["reset_mask"]``); returns the batched
        observation and the vector info of the reset sub-envs."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"If seeds are passed as a list the length must match "
                                 f"num_envs={n} but got length={len(seeds)}.")
        mask = np.ones(n, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape "
                                 f"({n},), got {mask!r}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
            if not self._ready and not mask.all():
                raise ValueError("the first reset must reset every sub-env (no reset_mask)")
        rows = np.flatnonzero(mask)
        for i in rows.tolist():
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        self._reset_rows(rows, full=bool(mask.all()))
        upd = np.zeros(n, dtype=bool)
        upd[rows] = True
        self._gather(upd, only=True)  # measure just the reset sub-envs
        self._autoreset[rows] = False
        self._ready = True
        self._update_reference()
        info = self._info(np.zeros((n, 4)), None, np.full(n, "", dtype=object), rows,
                          np.zeros(n, dtype=bool))
        return self._obs(), info

    def step(self, actions: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray,
                                                 dict]:
        """Step every sub-env (autoresetting those that ended at the previous step)."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        reset_rows = np.flatnonzero(self._autoreset)
        resetting = self._autoreset.copy()
        motors, invalid, messages = self._motors_from_actions(actions, resetting)
        live = ~resetting & ~invalid  # sub-envs that really step
        # one batched step per scenario group (resetting / invalid rows fly a zero command;
        # their plant rows are reset before they are used again)
        for g in self._groups:
            g.plant.step(motors[g.rows])
        if reset_rows.size:
            self._reset_rows(reset_rows, full=False)
        self._gather(live | resetting, only=False)  # one measurement of every row
        self._steps[live] += 1
        self._elapsed[~resetting] += 1
        self._update_reference()
        codes, vals = self._task.outcome(self._truth_state(), self._ref_rows, motors)
        codes = codes.astype(np.intp)
        codes[invalid] = _INVALID
        codes[resetting] = 0
        reasons = _REASON_OBJ[codes]
        crashed = codes != 0
        terms = {k: vals[:, j].copy() for j, k in enumerate(TERMS)}
        # the crash term of the final reasons (an invalid action crashes, a reset does not)
        terms["crash"] = -self.reward_weights.crash * crashed.astype(float)
        for k in ("position", "attitude", "effort"):
            terms[k][invalid | resetting] = 0.0
        terms["crash"][resetting] = 0.0
        reward = 0.0 + terms["position"] + terms["attitude"] + terms["effort"] + terms["crash"]
        terminated = crashed & ~resetting
        truncated = ~terminated & live & (self._steps >= self.max_steps)
        if self.max_episode_steps is not None:
            truncated |= ~resetting & (self._elapsed >= self.max_episode_steps)
        self._autoreset = terminated | truncated
        info = self._info(motors, terms, reasons, reset_rows, invalid, messages)
        return self._obs(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB frame (H, W, 3) of sub-env 0 (chase camera) with ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to "
                            "make_vec()")
            return None
        from quadsmc_gym.envs.render import SceneRenderer

        g = self._groups[0]
        if self._renderer is None:
            self._renderer = SceneRenderer(g.plant, g.setup.render_size,
                                           payload=g.setup.scenario.payload)
        return self._renderer.render(g.plant.state, camera="chase")

    def close_extras(self, **kwargs: Any) -> None:
        """Close the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        """Pickle (and ``copy.deepcopy``) by constructor arguments: the copy is a fresh env with
        every kwarg of this one; call ``reset(seed=...)`` on it."""
        return {"init_kwargs": self._init_kwargs}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["init_kwargs"])  # type: ignore[misc]

    # ------------------------------------------------------------------ helpers
    @property
    def dt_control(self) -> float:
        """Control tick, s."""
        return 1.0 / self.control_hz

    @property
    def t(self) -> np.ndarray:
        """Each sub-env's time since its reset, s, (N,)."""
        return self._steps / self.control_hz

    @property
    def plants(self) -> list[Any]:
        """The plants, one per scenario group (see :attr:`groups`)."""
        return [g.plant for g in self._groups]

    @property
    def groups(self) -> list[tuple[Scenario, np.ndarray]]:
        """(scenario, sub-env indices) of every plant, in plant order."""
        return [(g.setup.scenario, g.rows.copy()) for g in self._groups]

    @property
    def controller_observation(self) -> Observation:
        """The current observation of all N sub-envs as a controller's :class:`Observation`
        (full precision, unclipped estimate)."""
        assert self._ready
        if self._ref is None:
            self._ref = reference_from_rows(float(self._steps.min()) / self.control_hz,
                                            self._ref_rows)
        e = self._est
        state = State(t=0.0, pos=e[0].copy(), vel=e[1].copy(), euler=e[2].copy(),
                      rates=e[3].copy(), motors=self._est_motors.copy())
        return Observation(state=state, ref=self._ref, motors=state.motors)

    def _draw_seeds(self, rows: np.ndarray) -> np.ndarray:
        """Per reset sub-env, the three episode seeds its generator draws (plant / wind,
        sensors, randomisation), as the single env does, (M, 3) int64."""
        out = np.empty((rows.size, 3), dtype=np.int64)
        for k, i in enumerate(rows.tolist()):
            rng = self._rngs[i]
            if rng is None:
                rng, _ = seeding.np_random(None)
                self._rngs[i] = rng
            out[k] = rng.integers(0, 2**63 - 1, size=3)
        return out

    def _reset_rows(self, rows: np.ndarray, full: bool) -> None:
        """Start a new episode in sub-envs ``rows`` (a full reset of every plant if ``full``)."""
        seeds = self._draw_seeds(rows)
        seed_of = np.empty((self.num_envs, 3), dtype=np.int64)
        seed_of[rows] = seeds
        for g in self._groups:
            sel = np.isin(g.rows, rows)
            if not sel.any():
                continue
            local = np.flatnonzero(sel)
            gs = seed_of[g.rows[local]]
            m = local.size
            whole = full or m == g.rows.size
            rnd = g.setup.randomization
            noise = None
            if rnd is not None:
                for k, li in enumerate(local.tolist()):
                    draw = rnd.sample(1, int(gs[k, 2]), base=g.setup.vehicle)
                    g.vehicles[li] = draw.vehicles[0]
                    g.noise_scale[li] = draw.noise_scale[0]
                g.plant.set_vehicles(g.vehicles)
                noise = g.noise_scale[local].copy()
            ids = None if whole else local
            g.plant.reset(seed=[int(s) for s in gs[:, 0]], pos=np.repeat(self._pos0, m, 0),
                          euler=np.repeat(self._euler0, m, 0),
                          motors=None if self._motors0 is None
                          else np.repeat(self._motors0, m, 0), ids=ids)
            g.sensors.reset(g.rows.size, [int(s) for s in gs[:, 1]], noise_scale=noise,
                            ids=ids)
        self._steps[rows] = 0
        self._elapsed[rows] = 0

    def _gather(self, upd: np.ndarray, only: bool) -> None:
        """Measure the plants' truth (one sensor call per group) and copy truth, wind and
        estimate of the sub-envs of mask ``upd`` into the per-sub-env arrays. ``only``: measure
        just those sub-envs (the others' sensors do not move); else every row is measured once
        (a step) and only ``upd`` kept (invalid-action sub-envs keep their pre-step values)."""
        tr = self._truth
        for g in self._groups:
            keep = upd[g.rows]
            if not keep.any():
                if not only:
                    g.sensors.measure(g.plant.state)
                continue
            st = g.plant.state
            if only and not keep.all():
                local = np.flatnonzero(keep)
                est = g.sensors.measure(st, ids=local)
                est_rows = slice(None)
            else:
                est = g.sensors.measure(st)
                est_rows = keep
            if keep.all():  # the common case: no fancy indexing on the plant's side
                r: Any = g.span if g.span is not None else g.rows
                keep = est_rows = slice(None)
            else:
                r = g.rows[keep]
            for k in STATE_KEYS:
                tr[k][r] = getattr(st, k)[keep]
            tr["motors"][r] = st.motors[keep]
            if st.payload_pos is not None and st.payload_vel is not None:
                tr["payload_pos"][r] = st.payload_pos[keep]
                tr["payload_vel"][r] = st.payload_vel[keep]
            else:
                tr["payload_pos"][r] = np.nan
                tr["payload_vel"][r] = np.nan
            self._wind[r] = g.plant.last_wind[keep]
            e = self._est
            e[0, r] = est.pos[est_rows]
            e[1, r] = est.vel[est_rows]
            e[2, r] = est.euler[est_rows]
            e[3, r] = est.rates[est_rows]
            self._est_motors[r] = est.motors[est_rows]

    def _truth_state(self) -> State:
        tr = self._truth
        has = self._has_payload
        return State(t=0.0, pos=tr["pos"], vel=tr["vel"], euler=tr["euler"], rates=tr["rates"],
                     motors=tr["motors"], payload_pos=tr["payload_pos"] if has.any() else None,
                     payload_vel=tr["payload_vel"] if has.any() else None)

    def _update_reference(self) -> None:
        """The reference of every sub-env at its own tick (rows of the trajectory's table)."""
        if self._refs.trajectory is not self.trajectory:  # the attribute was replaced
            self._refs = ReferenceTable(self.trajectory, self.control_hz, self.max_steps)
        self._ref_rows = self._refs.rows(self._steps)
        self._ref = None  # the Reference object is built when asked for (controller_observation)

    def _motors_from_actions(self, actions: Any, skip: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motor commands (N, 4) in [0, 1], the invalid-action mask (N,) and its messages (N,)
        object; rows in ``skip`` (being reset) are ignored (command 0, never invalid)."""
        n = self.num_envs
        messages = np.full(n, "", dtype=object)
        try:
            a = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            invalid = ~skip
            for i in np.flatnonzero(invalid).tolist():
                messages[i] = f"action {actions!r} is not numeric"
            return np.zeros((n, 4)), invalid, messages
        if a.shape != (n, 4):
            raise ValueError(f"actions must have shape ({n}, 4), got {np.shape(actions)}")
        cmd, finite, outside = commands_from_actions(a, self.action_type, self.vehicle)
        invalid = (~finite | outside) & ~skip
        tol = MOTOR_CLIP_TOLERANCE
        for i in np.flatnonzero(invalid).tolist():
            if not finite[i]:
                messages[i] = f"non-finite action {a[i].tolist()}"
            else:
                messages[i] = (f"action {a[i].tolist()} outside the action space (beyond the "
                               f"clipping tolerance {tol})")
        bad = invalid | skip
        motors = np.where(bad[:, None], 0.0, cmd) if bad.any() else cmd.copy()
        return motors, invalid, messages

    def _obs(self) -> dict[str, np.ndarray]:
        e = self._est
        est = State(t=0.0, pos=e[0], vel=e[1], euler=e[2], rates=e[3], motors=self._est_motors)
        state, ref, motors = self._task.observation(est, self._ref_rows)
        return {"state": state, "reference": ref, "motors": motors}

    def _info(self, motors: np.ndarray, terms: dict[str, np.ndarray] | None,
              reasons: np.ndarray, reset_rows: np.ndarray, invalid: np.ndarray,
              messages: np.ndarray | None = None) -> dict[str, Any]:
        """The vector info (see the class docstring). ``reset_rows`` carry reset infos
        (commanded motors 0, no reward terms); with ``terms`` None only they are present."""
        n = self.num_envs
        present = np.ones(n, dtype=bool)
        if terms is None:
            present = np.zeros(n, dtype=bool)
            present[reset_rows] = True
        cmd = np.array(motors, dtype=float, copy=True)
        cmd[reset_rows] = 0.0
        cmd[invalid] = 0.0
        tr = self._truth
        rows = self._ref_rows

        def masked(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, Any]:
            out: dict[str, Any] = {}
            for k, v in values.items():
                out[k] = v
                out[f"_{k}"] = mask.copy()
            return out

        pay = present & self._has_payload
        info: dict[str, Any] = masked({
            "t": self._steps / self.control_hz,
            "motors_commanded": cmd,
            "motors_applied": tr["motors"].copy(),
            "wind": self._wind.copy(),
            "termination": reasons.astype(object),
        }, present)
        info["truth"] = masked({k: tr[k].copy() for k in STATE_KEYS}, present)
        info["_truth"] = present.copy()
        info["reference"] = masked({k: rows[:, sl].copy() for k, sl in REF_COLUMNS.items()},
                                   present)
        info["_reference"] = present.copy()
        info.update(masked({"payload_pos": tr["payload_pos"].copy(),
                            "payload_vel": tr["payload_vel"].copy()}, pay))
        term_mask = present.copy()
        term_mask[reset_rows] = False
        if terms is None:
            terms = {k: np.zeros(n) for k in TERMS}
        info["reward_terms"] = masked({k: terms[k] for k in TERMS}, term_mask)
        info["_reward_terms"] = present.copy()
        if invalid.any():
            assert messages is not None
            info.update(masked({"invalid_action": messages}, invalid))
        return info

    def __repr__(self) -> str:
        return (f"S500FlightVectorEnv(num_envs={self.num_envs}, task={self.task!r}, "
                f"backend={self.backend!r}, groups={len(self._groups)})")
