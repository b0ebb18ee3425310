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

from quadsmc_gym.contracts import Observation, Reference, State, state_from_arrays
from quadsmc_gym.envs.flight import (
    RESET_OPTIONS,
    FlightSetup,
    action_array,
    check_start_positions,
    commands_from_actions,
    flight_setup,
    start_pose,
)
from quadsmc_gym.plant.base import MOTOR_CLIP_TOLERANCE
from quadsmc_gym.task import (
    REASONS,
    TERMS,
    TILT_LIMIT_DEG,
    UNSTABLE_WARNING,
    RewardWeights,
)
from quadsmc_gym.trajectories import REF_COLUMNS, ReferenceTable, reference_from_rows
from quadsmc_gym.validation import check_options, positive_int
from quadsmc_gym.vehicle import VehicleParams
from quadsmc_gym.world.lab import DEFAULT_WORLD, RealVehicle, World
from quadsmc_gym.world.randomization import DomainRandomization
from quadsmc_gym.world.scenarios import Scenario, get_scenario
from quadsmc_gym.world.sensors import SensorConfig, SensorModel

__all__ = ["MAX_NUM_ENVS", "S500FlightVectorEnv"]

MAX_NUM_ENVS = 1 << 20
"""The most sub-envs of one vector env (1M: about 2 GB of per-vehicle state; more is a typo)."""

_INVALID = REASONS.index("invalid_action")
_UNSTABLE = REASONS.index("unstable")
_REASON_OBJ = np.array(REASONS, dtype=object)
STATE_KEYS = ("pos", "vel", "euler", "rates")
_NO_ROWS = np.zeros(0, dtype=np.intp)
_CRASH = TERMS.index("crash")
_ZEROED = tuple(TERMS.index(k) for k in ("position", "attitude", "effort"))  # 0 when not flown
_SUM = tuple(TERMS.index(k) for k in ("position", "attitude", "effort", "crash"))  # reward order
# the info's reference in two copies (pos/vel/acc, then the three yaw columns) needs this layout
_REF_FAST = REF_COLUMNS == {"pos": slice(0, 3), "vel": slice(3, 6), "acc": slice(6, 9),
                            "yaw": 9, "yaw_rate": 10, "yaw_acc": 11}
_COLS = np.arange(9).reshape(3, 3)  # pos, vel, acc columns (take: faster than a slice copy)
_TOP_KEYS = ("t", "motors_commanded", "motors_applied", "wind", "termination")
_N_PRESENT = len(_TOP_KEYS) + len(STATE_KEYS) + 1 + len(REF_COLUMNS) + 1 + 1  # masks of `present`


@dataclass
class _Group:
    """The sub-envs of one scenario: one plant and one sensor model for all of them.

    Attributes:
        setup: the scenario's :class:`~quadsmc_gym.envs.flight.FlightSetup`.
        rows: the sub-env indices of the group, ascending, (M,).
        plant: the plant of M vehicles; sensors: the sensor model of M vehicles.
        vehicles: the per-vehicle parameters in force (list of M; domain randomisation).
        noise_scale: the per-vehicle sensor noise scale of the episode, (M,).
        real: the per-vehicle real vehicles in force (list of M; None: the world's).
    """

    setup: FlightSetup
    rows: np.ndarray
    plant: Any
    sensors: SensorModel
    vehicles: list[VehicleParams]
    noise_scale: np.ndarray
    real: list[RealVehicle | None]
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
    info. ``reset(options={"reset_mask": mask})`` resets only the masked sub-envs;
    ``options={"pos": p}`` starts the reset sub-envs at p, (3,) for all or (N, 3) one row per
    sub-env (as the single env's option); any other key is refused.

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
    a list of N scenarios. ``world`` (default ``DEFAULT_WORLD``, ``"lab"``) is one world for all
    sub-envs (``self.world``, a :class:`~quadsmc_gym.world.lab.World`).
    ``render_mode="rgb_array"`` renders sub-env 0 (chase camera). ``num_envs`` is at most
    :data:`MAX_NUM_ENVS`.

    ## Actions

    ``step(actions)`` takes real numbers of shape (N, 4) through the single env's check
    (:func:`~quadsmc_gym.envs.flight.action_array`: float32 widened to float64 exactly; another
    shape, strings, complex, bools refused with ValueError / TypeError); a row that is not
    finite or lies outside the space ends that sub-env with ``"invalid_action"``.
    ``copy.copy`` is refused as for the single env (``copy.deepcopy``: a fresh env).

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
                 reward_weights: RewardWeights | dict | None = None,
                 tilt_limit_deg: float = TILT_LIMIT_DEG,
                 physics_dt: float | None = None, ground_effect: bool = True,
                 render_size: tuple[int, int] = (480, 640),
                 max_episode_steps: int | None = None, world: str | World = DEFAULT_WORLD,
                 **unknown: Any) -> None:
        if unknown:
            import inspect

            allowed = [p for p in inspect.signature(S500FlightVectorEnv.__init__).parameters
                       if p not in ("self", "unknown")]
            raise ValueError(f"unknown argument(s) {sorted(unknown)}; allowed: "
                             f"{', '.join(allowed)}")
        n = positive_int("num_envs", num_envs, 1, MAX_NUM_ENVS)
        if max_episode_steps is not None:
            max_episode_steps = positive_int("max_episode_steps", max_episode_steps)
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
                                 render_size=render_size, max_episode_steps=max_episode_steps,
                                 world=world)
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
                                 render_modes=tuple(self.metadata["render_modes"]),
                                 world=world)
            r = np.array(rows, dtype=np.intp)
            plant = setup.make_plant(r.size)
            self._group_of[r] = len(self._groups)
            self._local[r] = np.arange(r.size)
            contiguous = bool((np.diff(r) == 1).all())
            self._groups.append(_Group(setup, r, plant, SensorModel(setup.sensor_config),
                                       [setup.vehicle] * r.size, np.ones(r.size),
                                       [None] * r.size,
                                       slice(int(r[0]), int(r[-1]) + 1) if contiguous
                                       else None))
        base = self._groups[0].setup
        self.setup = base
        self.world: World = base.world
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
        self._lost = np.zeros(n, dtype=bool)  # ended "unstable" at the last step
        # the current per-sub-env values (what the single env holds as _truth/_estimate/_ref)
        # With one group of all N sub-envs (`_single`) a step that measures every sub-env takes
        # the plant's fresh State arrays and the sensor model's fresh estimate as these values
        # without copying them (`_aliased`); they are never handed out (the info copies) and are
        # copied (`_own`) before anything writes into them in place or a partial update could
        # keep rows of them (invalid actions, partial resets, several groups).
        self._truth = {k: np.zeros((n, 3)) for k in STATE_KEYS}
        self._truth["payload_pos"] = np.full((n, 3), np.nan)  # NaN where there is no payload
        self._truth["payload_vel"] = np.full((n, 3), np.nan)
        self._truth["motors"] = np.zeros((n, 4))
        self._est = [np.zeros((n, 3)) for _ in range(4)]  # estimate pos, vel, euler, rates
        self._est_motors = np.zeros((n, 4))
        self._wind = np.zeros((n, 3))
        self._aliased = False
        g0 = self._groups[0]
        self._single = len(self._groups) == 1 and g0.span == slice(0, n)
        self._any_payload = bool(self._has_payload.any())
        self._no_invalid = np.zeros(n, dtype=bool)
        self._no_invalid.flags.writeable = False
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
        opts = check_options("reset option(s)", options, (*RESET_OPTIONS, "reset_mask"))
        mask = np.ones(n, dtype=bool)
        start = None if "pos" not in opts else check_start_positions(
            "options['pos']", opts["pos"], n, self.vehicle)
        if "reset_mask" in opts:
            mask = opts["reset_mask"]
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
        full = rows.size == n
        if not full:
            self._own()  # the other sub-envs keep their values
        self._reset_rows(rows, full=full, start=None if start is None else start[rows])
        if full:
            self._gather(None, only=True)
        else:
            upd = np.zeros(n, dtype=bool)
            upd[rows] = True
            self._gather(upd, only=True)  # measure just the reset sub-envs
        self._autoreset[rows] = False
        self._ready = True
        self._update_reference()
        info = self._info(np.zeros((n, 4)), None, np.full(n, "", dtype=object), rows,
                          self._no_invalid)
        return self._obs(), info

    def step(self, actions: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray,
                                                 dict]:
        """Step every sub-env (autoresetting those that ended at the previous step)."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        resetting = self._autoreset  # replaced (not written) below: no copy needed
        any_reset = bool(resetting.any())
        reset_rows = np.flatnonzero(resetting) if any_reset else _NO_ROWS
        motors, invalid, messages = self._motors_from_actions(actions, resetting, any_reset)
        any_invalid = messages is not None
        plain = not (any_reset or any_invalid)  # every sub-env flies: no masks to apply
        if any_invalid:
            self._own()  # the invalid sub-envs keep their pre-step values
        # one batched step per scenario group (resetting / invalid rows fly a zero command;
        # their plant rows are reset before they are used again)
        if any_reset:
            self._restore_lost(reset_rows)
        if self._single:
            self._groups[0].plant.step(motors)
        else:
            for g in self._groups:
                g.plant.step(motors[g.rows])
        if any_reset:
            self._reset_rows(reset_rows, full=False)
        # one measurement of every row (the rows of invalid actions not kept)
        self._gather(~invalid if any_invalid else None, only=False)
        if plain:
            self._steps += 1
            self._elapsed += 1
        else:
            live = ~resetting & ~invalid  # sub-envs that really step
            self._steps[live] += 1
            self._elapsed[~resetting] += 1
        self._update_reference()
        codes, vals = self._task.outcome(self._truth_state(), self._ref_rows, motors)
        codes = codes.astype(np.intp, copy=False)  # a fresh array: written in place
        unstable = codes == _UNSTABLE
        if not plain:
            unstable &= ~resetting & ~invalid
        self._lost = unstable
        if not plain:
            codes[invalid] = _INVALID
            codes[resetting] = 0
        crashed = codes != 0
        if crashed.any():
            reasons = _REASON_OBJ[codes]
        else:
            reasons = np.empty(n, dtype=object)
            reasons[...] = REASONS[0]
        tv = vals.T.copy()  # the terms as rows of one fresh (4, N) block
        # the crash term of the final reasons (an invalid action crashes, a reset does not)
        np.multiply(crashed, -self.reward_weights.crash, out=tv[_CRASH])
        if not plain:
            not_flown = invalid | resetting
            for j in _ZEROED:
                tv[j][not_flown] = 0.0
            tv[_CRASH][resetting] = 0.0
        terms = {k: tv[j] for j, k in enumerate(TERMS)}
        reward = tv[_SUM[0]] + 0.0
        for j in _SUM[1:]:
            reward += tv[j]
        terminated = crashed if plain else crashed & ~resetting
        truncated = self._steps >= self.max_steps
        if truncated.any():
            truncated &= ~terminated
            if not plain:
                truncated &= live
        if self.max_episode_steps is not None:
            if plain:
                truncated |= self._elapsed >= self.max_episode_steps
            else:
                truncated |= ~resetting & (self._elapsed >= self.max_episode_steps)
        self._autoreset = terminated | truncated
        info = self._info(motors, terms, reasons, reset_rows, invalid, messages)
        if unstable.any():
            info["warning"] = np.where(unstable, UNSTABLE_WARNING, "").astype(object)
            info["_warning"] = unstable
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

    def __copy__(self) -> S500FlightVectorEnv:
        """Refused, as the single env's: a shallow copy would share the simulation."""
        raise TypeError(f"copy.copy({type(self).__name__}) is refused: a shallow copy would "
                        "share this env's simulation; use copy.deepcopy(env) for an independent "
                        "env with the same arguments (then reset it)")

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

    def _restore_lost(self, rows: np.ndarray) -> None:
        """Give the plant rows among ``rows`` whose simulation was lost (the crash rule's
        ``"unstable"``: a non-finite state or a CM far outside the chamber; about to be reset)
        a finite start pose, so that the batched step before their reset does not feed NaN or
        a diverged state to the wind field and the plant; seed 0, no draw from the env's
        generator (their real reset follows in the same step)."""
        for g in self._groups:
            local = np.flatnonzero(np.isin(g.rows, rows))
            if not local.size:
                continue
            pos = g.plant.state.pos[local]
            lost = local[~np.isfinite(pos).all(axis=1) | self._lost[g.rows[local]]]
            if lost.size:
                m = lost.size
                g.plant.reset(seed=[0] * m, pos=np.repeat(self._pos0, m, 0),
                              euler=np.repeat(self._euler0, m, 0),
                              motors=None if self._motors0 is None
                              else np.repeat(self._motors0, m, 0), ids=lost)

    def _reset_rows(self, rows: np.ndarray, full: bool, start: np.ndarray | None = None
                    ) -> None:
        """Start a new episode in sub-envs ``rows`` (a full reset of every plant if ``full``),
        at the trajectory's start or at ``start`` (len(rows), 3) NED m (``options["pos"]``)."""
        seeds = self._draw_seeds(rows)
        pos = np.repeat(self._pos0, rows.size, 0)
        euler = np.repeat(self._euler0, rows.size, 0)
        motors = None if self._motors0 is None else np.repeat(self._motors0, rows.size, 0)
        if start is not None:
            _, pos, euler, motors = start_pose(self.trajectory, self.vehicle, start)
        at = np.empty(self.num_envs, dtype=np.intp)
        at[rows] = np.arange(rows.size)  # sub-env -> its row in pos, euler, motors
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
            noise = bias = None
            if rnd is not None:
                biases = []
                for k, li in enumerate(local.tolist()):
                    draw, b = g.setup.episode_draw(int(gs[k, 2]))
                    g.vehicles[li] = draw.vehicles[0]
                    g.noise_scale[li] = draw.noise_scale[0]
                    g.real[li] = None if draw.real is None else draw.real[0]
                    if b is not None:
                        biases.append(b[0])
                g.plant.set_vehicles(g.vehicles, g.real)
                noise = g.noise_scale[local].copy()
                if biases:
                    bias = np.array(biases)
            ids = None if whole else local
            at_g = at[g.rows[local]]
            g.plant.reset(seed=[int(s) for s in gs[:, 0]], pos=pos[at_g], euler=euler[at_g],
                          motors=None if motors is None else motors[at_g], ids=ids)
            g.sensors.reset(g.rows.size, [int(s) for s in gs[:, 1]], noise_scale=noise,
                            ids=ids, euler_bias=bias)
        self._steps[rows] = 0
        self._elapsed[rows] = 0

    def _own(self) -> None:
        """Make the per-sub-env truth and estimate arrays the env's own (copies of the plant's
        and the sensor model's arrays they are after a step of one group, see ``_aliased``)."""
        if not self._aliased:
            return
        tr = self._truth
        for k in (*STATE_KEYS, "motors", "payload_pos", "payload_vel"):
            tr[k] = tr[k].copy()
        self._est = [e.copy() for e in self._est]
        self._est_motors = self._est_motors.copy()
        self._wind = self._wind.copy()
        self._aliased = False

    def _gather(self, upd: np.ndarray | None, only: bool) -> None:
        """Measure the plants' truth (one sensor call per group) and copy truth, wind and
        estimate of the sub-envs of mask ``upd`` (None: all) into the per-sub-env arrays.
        ``only``: measure just those sub-envs (the others' sensors do not move); else every row
        is measured once (a step) and only ``upd`` kept (invalid-action sub-envs keep their
        pre-step values). With one group and ``upd`` None the plant's State and the estimate are
        taken as they are (fresh arrays of this tick: no copy; see ``_aliased``)."""
        tr = self._truth
        if upd is None and self._single:
            g = self._groups[0]
            st = g.plant.state
            est = g.sensors.measure(st)
            tr["pos"], tr["vel"], tr["euler"], tr["rates"] = st.pos, st.vel, st.euler, st.rates
            tr["motors"] = st.motors
            if st.payload_pos is not None and st.payload_vel is not None:
                tr["payload_pos"], tr["payload_vel"] = st.payload_pos, st.payload_vel
            elif self._any_payload:  # (no payload state from a payload plant: NaN)
                tr["payload_pos"] = np.full((self.num_envs, 3), np.nan)
                tr["payload_vel"] = np.full((self.num_envs, 3), np.nan)
            self._wind = g.plant.last_wind  # a fresh copy
            self._est = [est.pos, est.vel, est.euler, est.rates]
            self._est_motors = est.motors
            self._aliased = True
            return
        self._own()  # written in place below
        if upd is None:
            upd = np.ones(self.num_envs, dtype=bool)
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
            e[0][r] = est.pos[est_rows]
            e[1][r] = est.vel[est_rows]
            e[2][r] = est.euler[est_rows]
            e[3][r] = est.rates[est_rows]
            self._est_motors[r] = est.motors[est_rows]

    def _truth_state(self) -> State:
        tr = self._truth
        pay = self._any_payload
        return state_from_arrays(0.0, tr["pos"], tr["vel"], tr["euler"], tr["rates"],
                                 tr["motors"], tr["payload_pos"] if pay else None,
                                 tr["payload_vel"] if pay else None)

    def _update_reference(self) -> None:
        """The reference of every sub-env at its own tick (rows of the trajectory's table)."""
        if self._refs.trajectory is not self.trajectory:  # the attribute was replaced
            self._refs = ReferenceTable(self.trajectory, self.control_hz, self.max_steps)
        self._ref_rows = self._refs.rows(self._steps)
        self._ref = None  # the Reference object is built when asked for (controller_observation)

    def _motors_from_actions(self, actions: Any, skip: np.ndarray, any_skip: bool = True
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Motor commands (N, 4) in [0, 1] (a fresh array), the invalid-action mask (N,) and its
        messages (N,) object, None where no action is invalid; rows in ``skip`` (being reset)
        are ignored (command 0, never invalid). ``any_skip``: whether ``skip`` has a row."""
        n = self.num_envs
        tol = MOTOR_CLIP_TOLERANCE
        a = action_array("actions", actions, ((n, 4),))  # the single env's check
        if not any_skip and self.action_type == "motors":
            # the common case, every action finite and within the tolerance (a NaN makes the
            # min / max NaN and fails the test): the motors of commands_from_actions
            lo, hi = a.min(), a.max()
            if lo >= -tol and hi <= 1 + tol:
                return np.clip(a, 0.0, 1.0), self._no_invalid, None
        cmd, finite, outside = commands_from_actions(a, self.action_type, self.vehicle)
        invalid = (~finite | outside) & ~skip
        if not invalid.any():
            return (np.where(skip[:, None], 0.0, cmd) if any_skip else cmd.copy()), invalid, None
        messages = np.full(n, "", dtype=object)
        for i in np.flatnonzero(invalid).tolist():
            if not finite[i]:
                messages[i] = f"non-finite action {a[i].tolist()}"
            else:
                messages[i] = (f"action {a[i].tolist()} outside the action space (beyond the "
                               f"clipping tolerance {tol})")
        motors = np.where((invalid | skip)[:, None], 0.0, cmd)
        return motors, invalid, messages

    def _obs(self) -> dict[str, np.ndarray]:
        e = self._est
        est = state_from_arrays(0.0, e[0], e[1], e[2], e[3], self._est_motors)
        state, ref, motors = self._task.observation(est, self._ref_rows)
        return {"state": state, "reference": ref, "motors": motors}

    def _info(self, motors: np.ndarray, terms: dict[str, np.ndarray] | None,
              reasons: np.ndarray, reset_rows: np.ndarray, invalid: np.ndarray,
              messages: np.ndarray | None = None) -> dict[str, Any]:
        """The vector info (see the class docstring). ``reset_rows`` carry reset infos
        (commanded motors 0, no reward terms); with ``terms`` None only they are present.
        ``terms`` and ``reasons`` are fresh arrays (handed out as they are); ``messages`` None:
        no invalid action. Every array handed out is fresh; the masks are rows of one block."""
        n = self.num_envs
        has_reset = reset_rows.size > 0
        masks = np.empty((_N_PRESENT + 2 + len(TERMS), n), dtype=bool)
        present, pay, term_mask = masks[:_N_PRESENT], masks[_N_PRESENT:_N_PRESENT + 2], \
            masks[_N_PRESENT + 2:]
        if terms is None:
            present[...] = False
            present[:, reset_rows] = True
            term_mask[...] = False  # a reset sub-env has no reward terms
            zeros = np.zeros((len(TERMS), n))
            terms = dict(zip(TERMS, zeros, strict=True))
        else:
            present[...] = True
            term_mask[...] = True
            if has_reset:
                term_mask[:, reset_rows] = False
        p = iter(present)
        if self._any_payload:
            pay[...] = present[0] & self._has_payload
        else:
            pay[...] = False
        cmd = motors.copy()
        if has_reset:
            cmd[reset_rows] = 0.0
        if messages is not None:
            cmd[invalid] = 0.0
        tr = self._truth
        rows = self._ref_rows
        if _REF_FAST:
            yaws = rows[:, 9:12].T.copy()  # (3, N): rows yaw, yaw_rate, yaw_acc
            ref = {"pos": rows.take(_COLS[0], axis=1), "vel": rows.take(_COLS[1], axis=1),
                   "acc": rows.take(_COLS[2], axis=1), "yaw": yaws[0], "yaw_rate": yaws[1],
                   "yaw_acc": yaws[2]}
        else:
            ref = {k: rows[:, sl].copy() for k, sl in REF_COLUMNS.items()}

        def masked(values: dict[str, np.ndarray], mask: Any) -> dict[str, Any]:
            out: dict[str, Any] = {}
            for (k, v), m in zip(values.items(), mask, strict=False):  # mask: rows, or an iterator
                out[k] = v
                out[f"_{k}"] = m
            return out

        info: dict[str, Any] = masked({
            "t": self._steps / self.control_hz,
            "motors_commanded": cmd,
            "motors_applied": tr["motors"].copy(),
            "wind": self._wind.copy(),
            "termination": reasons,
        }, p)
        info["truth"] = masked({k: tr[k].copy() for k in STATE_KEYS}, p)
        info["_truth"] = next(p)
        info["reference"] = masked(ref, p)
        info["_reference"] = next(p)
        if self._any_payload:
            pp, pv = tr["payload_pos"].copy(), tr["payload_vel"].copy()
        else:  # NaN everywhere: fill rather than copy
            pp, pv = np.empty((n, 3)), np.empty((n, 3))
            pp.fill(np.nan)
            pv.fill(np.nan)
        info.update(masked({"payload_pos": pp, "payload_vel": pv}, pay))
        info["reward_terms"] = masked({k: terms[k] for k in TERMS}, term_mask)
        info["_reward_terms"] = next(p)
        if messages is not None:
            info.update(masked({"invalid_action": messages}, [invalid.copy()]))
        return info

    def __repr__(self) -> str:
        return (f"S500FlightVectorEnv(num_envs={self.num_envs}, task={self.task!r}, "
                f"backend={self.backend!r}, world={self.world.name!r}, "
                f"groups={len(self._groups)})")
