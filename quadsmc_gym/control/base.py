"""The controller protocol, the observation it reads, and a wrapper for learned policies.

Every controller (SMC, PID, a policy) satisfies :class:`Controller`:

* ``reset(n=1)`` -- forget all internal state, prepare for n vehicles;
* ``act(obs) -> motors`` -- one 250 Hz tick: an :class:`Observation` in, motor factors (N, 4)
  in [0, 1] out (PX4 quad-x order), never NaN;
* ``status() -> dict[str, np.ndarray]`` -- what the last tick computed (sliding variables,
  observer estimates in N and N m, mixer saturation flags, PWM), arrays with a leading N axis.

Bad input: an observation with a wrong shape raises ValueError; a NaN or infinite entry for a
vehicle is not an error -- that vehicle gets idle motors and ``status()["bad_obs"]`` is True for
it, and its internal state (filters, integrators, observer) is left as it was.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numba
import numpy as np

from quadsmc_gym.contracts import Observation, Reference, State
from quadsmc_gym.jit import bundle, inline, njit
from quadsmc_gym.validation import positive_int
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = [
    "OBS_RECORD",
    "CompiledAct",
    "Controller",
    "LiveInputs",
    "ObsArrays",
    "Observation",
    "PolicyController",
    "as_records",
    "gather_observation",
    "gather_rows",
    "live_inputs",
    "record_dtype",
    "unpack_observation",
]

_F8 = np.float64


def record_dtype(*field_lists: list[tuple]) -> np.dtype:
    """An aligned numpy structured dtype (a record numba reads as ``rec.name``) made of the
    given field lists in order; a field named twice must have the same spec and is kept once
    (e.g. the mixer's ``mix`` matrix in both the mixer's and the observer's constants)."""
    seen: dict[str, tuple] = {}
    out = []
    for fields_ in field_lists:
        for f in fields_:
            if f[0] in seen:
                if seen[f[0]] != f:
                    raise ValueError(f"record field {f[0]!r} defined twice differently")
                continue
            seen[f[0]] = f
            out.append(f)
    return np.dtype(out, align=True)


if numba.config.DISABLE_JIT:
    def as_records(a: np.ndarray) -> np.ndarray:
        """A record array whose elements read fields as attributes (``rec[i].name``): with
        ``NUMBA_DISABLE_JIT=1`` the compiled functions run as Python on np.recarray views."""
        return a.view(np.recarray)
else:
    @inline
    def as_records(a: np.ndarray) -> np.ndarray:
        """The record array itself (numba reads ``rec[i].name`` natively)."""
        return a


OBS_RECORD = record_dtype([
    ("pos", _F8, (3,)), ("vel", _F8, (3,)),       # world NED, m and m/s
    ("euler", _F8, (3,)), ("rates", _F8, (3,)),   # ZYX Euler angles rad, body FRD rad/s
    ("motors", _F8, (4,)),                        # measured motor factors, clipped to [0, 1]
    ("ref_pos", _F8, (3,)), ("ref_vel", _F8, (3,)), ("ref_acc", _F8, (3,)),
    ("ref_yaw", _F8), ("ref_yaw_rate", _F8), ("ref_yaw_acc", _F8),
    ("sin", _F8, (3,)), ("cos", _F8, (3,)),        # of roll, pitch, yaw
    ("ok", np.bool_),                             # False: the vehicle's input was not finite
])
"""One vehicle's observation as a compiled tick reads it (:func:`gather_rows`)."""


@dataclass(frozen=True)
class ObsArrays:
    """An observation validated into plain arrays, non-finite rows replaced by safe values.

    Attributes: t (s); pos, vel, euler, rates (N, 3); motors (N, 4); ref_pos, ref_vel, ref_acc
    (N, 3); ref_yaw, ref_yaw_rate, ref_yaw_acc (N,); ok (N,) bool, False where the vehicle's
    observation held a non-finite value (its arrays were replaced by a hover at the origin).
    """

    t: float
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    motors: np.ndarray
    ref_pos: np.ndarray
    ref_vel: np.ndarray
    ref_acc: np.ndarray
    ref_yaw: np.ndarray
    ref_yaw_rate: np.ndarray
    ref_yaw_acc: np.ndarray
    ok: np.ndarray

    @property
    def n(self) -> int:
        return self.pos.shape[0]


def _arr(name: str, value: Any, shape: tuple[int, ...], n: int, allow_one: bool) -> np.ndarray:
    if value is None:
        raise ValueError(f"observation field {name} is missing (None)")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"observation field {name} is not numeric: {exc}") from exc
    full = (n, *shape)
    if a.shape == full:
        return a
    if allow_one and a.shape == (1, *shape):
        return np.broadcast_to(a, full)
    raise ValueError(f"observation field {name} must have shape {full}, got {a.shape}")


def unpack_observation(obs: Observation, n: int | None = None) -> ObsArrays:
    """Validate an observation (shapes -> ValueError) and sanitise non-finite rows.

    Args:
        obs: the observation.
        n: the number of vehicles the controller was reset for (None: take obs.state.n).
    """
    if not isinstance(obs, Observation):
        raise ValueError(f"act() takes an Observation, got {type(obs).__name__}")
    st, ref = obs.state, obs.ref
    if not isinstance(st, State):
        raise ValueError(f"Observation.state must be a State, got {type(st).__name__}")
    if not isinstance(ref, Reference):
        raise ValueError(f"Observation.ref must be a Reference, got {type(ref).__name__}")
    pos = np.asarray(st.pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"state.pos must have shape (N, 3), got {pos.shape}")
    nn = pos.shape[0]
    if n is not None and nn != n:
        raise ValueError(f"observation has {nn} vehicles, the controller was reset for {n}")
    vel = _arr("state.vel", st.vel, (3,), nn, False)
    eul = _arr("state.euler", st.euler, (3,), nn, False)
    rates = _arr("state.rates", st.rates, (3,), nn, False)
    motors = _arr("motors", st.motors if obs.motors is None else obs.motors, (4,), nn, False)
    r_pos = _arr("ref.pos", ref.pos, (3,), nn, True)
    r_vel = _arr("ref.vel", ref.vel, (3,), nn, True)
    r_acc = _arr("ref.acc", ref.acc, (3,), nn, True)
    r_yaw = _arr("ref.yaw", ref.yaw, (), nn, True)
    r_yr = _arr("ref.yaw_rate", ref.yaw_rate, (), nn, True)
    r_ya = _arr("ref.yaw_acc", ref.yaw_acc, (), nn, True)
    try:
        t = float(st.t)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"state.t = {st.t!r} is not a number") from exc
    x = _new_records(nn)
    c = np.ascontiguousarray
    gather_rows(t, c(pos), *(c(a[:1]) if a.strides[0] == 0 else c(a) for a in (
        vel, eul, rates, motors, r_pos, r_vel, r_acc, r_yaw, r_yr, r_ya)), S500.hover_throttle, x)
    t = t if np.isfinite(t) else 0.0
    return ObsArrays(t, x["pos"], x["vel"], x["euler"], x["rates"], x["motors"], x["ref_pos"],
                     x["ref_vel"], x["ref_acc"], x["ref_yaw"], x["ref_yaw_rate"],
                     x["ref_yaw_acc"], x["ok"])


@njit
def _new_records(n: int) -> np.ndarray:
    """np.empty(n, OBS_RECORD), about 5 us faster than numpy builds it."""
    return as_records(np.empty(n, dtype=OBS_RECORD))


@inline
def _fin3(a: np.ndarray, i: int) -> bool:
    return math.isfinite(a[i, 0]) and math.isfinite(a[i, 1]) and math.isfinite(a[i, 2])


@njit
def gather_rows(t: float, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray, rates: np.ndarray,
                mot: np.ndarray, rpos: np.ndarray, rvel: np.ndarray, racc: np.ndarray,
                ryaw: np.ndarray, ryr: np.ndarray, rya: np.ndarray, clean_motor: float,
                x: np.ndarray) -> None:
    """The observation rule, per vehicle, into the (N,) :data:`OBS_RECORD` array x.

    Inputs as :func:`gather_observation` returns them (state (N, 3) / (N, 4); reference
    (N, ...) or (1, ...), a one-row reference broadcast). A vehicle is bad (``x[i].ok``
    False) where any of its inputs, or t, is not finite; its record is then a clean hover at
    the origin (zeros, motors ``clean_motor``). Otherwise the inputs, motors clipped to [0, 1].
    Also the sines and cosines of the (sanitised) Euler angles.
    """
    n = pos.shape[0]
    sp_ = 0 if rpos.shape[0] == 1 else 1
    sv_ = 0 if rvel.shape[0] == 1 else 1
    sa_ = 0 if racc.shape[0] == 1 else 1
    sy_ = 0 if ryaw.shape[0] == 1 else 1
    sr_ = 0 if ryr.shape[0] == 1 else 1
    sc_ = 0 if rya.shape[0] == 1 else 1
    tfin = math.isfinite(t)
    for i in range(n):
        a, b, e = i * sp_, i * sv_, i * sa_
        o = x[i]
        good = (tfin and _fin3(pos, i) and _fin3(vel, i) and _fin3(eul, i) and _fin3(rates, i)
                and _fin3(mot, i) and math.isfinite(mot[i, 3])
                and _fin3(rpos, a) and _fin3(rvel, b) and _fin3(racc, e)
                and math.isfinite(ryaw[i * sy_]) and math.isfinite(ryr[i * sr_])
                and math.isfinite(rya[i * sc_]))
        o.ok = good
        if good:
            for k in range(3):
                o.pos[k] = pos[i, k]
                o.vel[k] = vel[i, k]
                o.euler[k] = eul[i, k]
                o.rates[k] = rates[i, k]
                o.ref_pos[k] = rpos[a, k]
                o.ref_vel[k] = rvel[b, k]
                o.ref_acc[k] = racc[e, k]
            for k in range(4):
                o.motors[k] = min(max(mot[i, k], 0.0), 1.0)
            o.ref_yaw = ryaw[i * sy_]
            o.ref_yaw_rate = ryr[i * sr_]
            o.ref_yaw_acc = rya[i * sc_]
        else:
            for k in range(3):
                o.pos[k] = 0.0
                o.vel[k] = 0.0
                o.euler[k] = 0.0
                o.rates[k] = 0.0
                o.ref_pos[k] = 0.0
                o.ref_vel[k] = 0.0
                o.ref_acc[k] = 0.0
            h = min(max(clean_motor, 0.0), 1.0)
            for k in range(4):
                o.motors[k] = h
            o.ref_yaw = 0.0
            o.ref_yaw_rate = 0.0
            o.ref_yaw_acc = 0.0
        for k in range(3):
            o.sin[k] = math.sin(o.euler[k])
            o.cos[k] = math.cos(o.euler[k])


_F64 = np.dtype(np.float64)


def _carr(name: str, value: Any, shape: tuple[int, ...], n: int,
          allow_one: bool) -> np.ndarray:
    """_arr for the compiled kernels: a C-contiguous float64 array of shape (n, *shape) or, if
    allow_one, (1, *shape) (not broadcast: the kernels broadcast a one-row reference)."""
    if type(value) is np.ndarray and value.dtype == _F64 and value.flags.c_contiguous:
        s = value.shape
        if len(s) == len(shape) + 1 and s[1:] == shape and (s[0] == n or
                                                            (allow_one and s[0] == 1)):
            return value
    a = _arr(name, value, shape, n, allow_one)
    if allow_one and a.strides[0] == 0:
        a = a[:1]
    return np.ascontiguousarray(a)


def gather_observation(obs: Observation, n: int | None = None) -> tuple[Any, ...]:
    """Validate an observation for a compiled controller tick, without sanitising it.

    The same checks and errors as :func:`unpack_observation` (shapes -> ValueError), but the
    arrays come back as they are (C-contiguous float64, no copy when they already are), the
    reference fields with shape (N, ...) or (1, ...), and no finiteness test: the kernels apply
    unpack_observation's rule per vehicle (a non-finite entry or time -> that vehicle is bad).

    Returns:
        (t, pos, vel, euler, rates, motors, ref_pos, ref_vel, ref_acc, ref_yaw, ref_yaw_rate,
        ref_yaw_acc); t a float (possibly non-finite).

    """
    if not isinstance(obs, Observation):
        raise ValueError(f"act() takes an Observation, got {type(obs).__name__}")
    st, ref = obs.state, obs.ref
    if not isinstance(st, State):
        raise ValueError(f"Observation.state must be a State, got {type(st).__name__}")
    if not isinstance(ref, Reference):
        raise ValueError(f"Observation.ref must be a Reference, got {type(ref).__name__}")
    pos = st.pos
    if not (type(pos) is np.ndarray and pos.dtype == _F64):
        pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"state.pos must have shape (N, 3), got {pos.shape}")
    nn = pos.shape[0]
    if n is not None and nn != n:
        raise ValueError(f"observation has {nn} vehicles, the controller was reset for {n}")
    if not pos.flags.c_contiguous:
        pos = np.ascontiguousarray(pos)
    v3, s0 = (3,), ()
    vel = _carr("state.vel", st.vel, v3, nn, False)
    eul = _carr("state.euler", st.euler, v3, nn, False)
    rates = _carr("state.rates", st.rates, v3, nn, False)
    motors = _carr("motors", st.motors if obs.motors is None else obs.motors, (4,), nn, False)
    r_pos = _carr("ref.pos", ref.pos, v3, nn, True)
    r_vel = _carr("ref.vel", ref.vel, v3, nn, True)
    r_acc = _carr("ref.acc", ref.acc, v3, nn, True)
    r_yaw = _carr("ref.yaw", ref.yaw, s0, nn, True)
    r_yr = _carr("ref.yaw_rate", ref.yaw_rate, s0, nn, True)
    r_ya = _carr("ref.yaw_acc", ref.yaw_acc, s0, nn, True)
    try:
        t = float(st.t)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"state.t = {st.t!r} is not a number") from exc
    return (t, pos, vel, eul, rates, motors, r_pos, r_vel, r_acc, r_yaw, r_yr, r_ya)


class LiveInputs:
    """A producer's controller inputs kept in place (an env's: written at each of its steps):
    ``arrays`` are pos, vel, euler, rates (N, 3), motors (N, 4), and the reference pos, vel,
    acc (1 or N, 3), yaw, yaw_rate, yaw_acc (1 or N,), all C-contiguous float64, as
    :func:`gather_observation` returns them; ``stamp`` counts the producer's writes. An
    observation that carries ``_live = (producer, stamp, t)`` is current while
    ``producer.stamp == stamp`` (:func:`live_inputs`)."""

    __slots__ = ("arrays", "n", "stamp")

    def __init__(self, *arrays: np.ndarray) -> None:
        self.arrays = arrays
        self.n = arrays[0].shape[0]
        self.stamp = 0


def live_inputs(obs: Observation, n: int) -> tuple[float, LiveInputs] | None:
    """``(t, producer)`` of an observation made by a :class:`LiveInputs` producer whose
    arrays still hold it (for ``n`` vehicles), else None (then :func:`gather_observation`)."""
    live = obs.__dict__.get("_live") if type(obs) is Observation else None
    if live is None:
        return None
    producer, stamp, t = live
    if producer.stamp != stamp or producer.n != n:
        return None
    return t, producer


class CompiledAct:
    """``act`` through a controller's compiled tick ``fn(t, <the 12 arrays of
    gather_observation>, *own) -> (motors (N, 4), status (N,) records, bad)``.

    numba unboxes each array argument of a call from Python (about 0.1 us each, a bundle about
    1 us), and boxing two fresh outputs costs more than handing out views. So the motors and
    status of each call are fresh rows of blocks of :attr:`BLOCK` calls, and the tick runs on
    one bundle: the controller's records ``own`` and the blocks, plus, for an observation with
    :func:`live_inputs`, its producer's arrays (a bundle made once per producer and block);
    any other observation is read through :func:`gather_observation`.

    Args:
        fn: the compiled tick; own: its trailing arguments; n: vehicles; status_dtype: one
            vehicle's status record.
    """

    BLOCK = 64

    def __init__(self, fn: Any, own: tuple[Any, ...], n: int, status_dtype: np.dtype) -> None:
        self._fn = fn
        self._live, self._arrays = _act_programs(fn)
        self._own = own
        self._n = n
        self._dtype = status_dtype
        self._used = self.BLOCK  # the first call takes new blocks
        self._motors = np.empty((0, n, 4))
        self._status = np.empty((0, n), status_dtype)
        self._own_bound: Any = None
        self._live_bound: Any = None
        self._live_for: LiveInputs | None = None

    def __call__(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, bool]:
        """One tick: (motors (N, 4), status (N,) records, bad) for ``obs``."""
        i = self._used
        if i == self.BLOCK:
            self._new_blocks()
            i = 0
        self._used = i + 1
        live = live_inputs(obs, self._n)
        if live is not None:
            t, producer = live
            if producer is not self._live_for:
                self._live_bound = bundle(producer.arrays, self._own, self._motors,
                                          self._status)
                self._live_for = producer
            bad = self._live(t, self._live_bound, i)
        else:
            if self._own_bound is None:
                self._own_bound = bundle(self._own, self._motors, self._status)
            bad = self._arrays(*gather_observation(obs, self._n), self._own_bound, i)
        return self._motors[i], self._status[i], bad

    def __getstate__(self) -> dict[str, Any]:
        """Pickle and copy the tick and the controller's records (shared with the controller's
        own attributes, as pickle and deepcopy keep shared references); the bundles and output
        blocks, which numba cannot pickle, are made again at the next call."""
        return {"fn": self._fn, "own": self._own, "n": self._n, "status_dtype": self._dtype}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["fn"], state["own"], state["n"], state["status_dtype"])  # type: ignore[misc]

    def _new_blocks(self) -> None:
        self._motors = np.empty((self.BLOCK, self._n, 4))
        self._status = np.empty((self.BLOCK, self._n), self._dtype)
        self._own_bound = self._live_bound = self._live_for = None


_ACT_PROGRAMS: dict[Any, tuple[Any, Any]] = {}


def _act_programs(fn: Any) -> tuple[Any, Any]:
    """The compiled ``(live, arrays)`` entries of :class:`CompiledAct` for the tick ``fn``."""
    if fn in _ACT_PROGRAMS:
        return _ACT_PROGRAMS[fn]

    @njit
    def run(t, inputs, own, motors_out, status_out, i):  # type: ignore[no-untyped-def]
        motors, status, bad = fn(t, *inputs, *own)
        out_m, out_s = motors_out[i], status_out[i]
        for v in range(motors.shape[0]):
            out_s[v] = status[v]
            for j in range(4):
                out_m[v, j] = motors[v, j]
        return bad

    @njit
    def live(t, bound, i):  # type: ignore[no-untyped-def]
        inputs, own, motors_out, status_out = bound.items
        return run(t, inputs, own, motors_out, status_out, i)

    @njit
    def arrays(t, pos, vel, euler, rates, mot, rpos, rvel, racc, ryaw, ryr, rya, bound,
               i):  # type: ignore[no-untyped-def]
        own, motors_out, status_out = bound.items
        return run(t, (pos, vel, euler, rates, mot, rpos, rvel, racc, ryaw, ryr, rya), own,
                   motors_out, status_out, i)

    _ACT_PROGRAMS[fn] = (live, arrays)
    return live, arrays


@runtime_checkable
class Controller(Protocol):
    """The protocol every controller satisfies (module docstring)."""

    def reset(self, n: int = 1) -> None:
        """Forget all internal state; prepare for n vehicles."""
        ...

    def act(self, obs: Observation) -> np.ndarray:
        """One control tick: motor factors (N, 4) in [0, 1]."""
        ...

    def status(self) -> dict[str, np.ndarray]:
        """Arrays (leading axis N) describing the last tick."""
        ...


class PolicyController:
    """Wrap a learned policy (any callable, or an SB3-like model with ``predict``) as a
    :class:`Controller` whose action is the four motor factors.

    Args:
        policy: ``policy(x) -> motors`` or ``model.predict(x, deterministic=True) -> (motors,
            state)`` with x the flat observation (N, D) of :meth:`features`.
        features: obs -> (N, D) array; default :meth:`default_features` (errors to the
            reference, velocity, Euler angles, rates, motor factors: D = 16).
        action_scale: ``"unit"`` (the policy outputs motors in [0, 1]) or ``"symmetric"`` (in
            [-1, 1], mapped to [0, 1] as SB3 policies with a Box(-1, 1) space do).
        vehicle: for the idle factor of bad rows.
        action_map: policy actions (N, A) -> motor factors (N, 4), applied before
            ``action_scale`` (e.g. an env's action wrappers); None: the identity.

    A policy trained on a wrapped env (e.g. ``FlatObservation``, ``SymmetricAction``) is built
    with :func:`quadsmc_gym.envs.policy_controller`, which derives ``features`` and
    ``action_map`` from the env's wrappers.
    """

    def __init__(self, policy: Any, features: Callable[[ObsArrays], np.ndarray] | None = None,
                 action_scale: str = "unit", vehicle: VehicleParams = S500,
                 action_map: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        if not (callable(policy) or hasattr(policy, "predict")):
            raise ValueError("policy must be callable or have a predict() method")
        if action_scale not in ("unit", "symmetric"):
            raise ValueError(f"action_scale = {action_scale!r}; allowed: 'unit', 'symmetric'")
        self.policy = policy
        self.features = features or self.default_features
        self.action_scale = action_scale
        self.vehicle = vehicle
        self.action_map = action_map
        self.n: int | None = None
        self._status: dict[str, np.ndarray] = {}

    @staticmethod
    def default_features(o: ObsArrays) -> np.ndarray:
        """(N, 16): pos - ref_pos, vel - ref_vel, euler with yaw error, rates, motors."""
        yaw_err = (o.euler[:, 2] - o.ref_yaw + np.pi) % (2 * np.pi) - np.pi
        eul = np.column_stack([o.euler[:, :2], yaw_err])
        return np.concatenate([o.pos - o.ref_pos, o.vel - o.ref_vel, eul, o.rates, o.motors],
                              axis=1)

    def reset(self, n: int = 1) -> None:
        self.n = positive_int("n", n)
        self._status = {}

    def act(self, obs: Observation) -> np.ndarray:
        if self.n is None:
            self.reset(obs.n)
        o = unpack_observation(obs, self.n)
        x = np.asarray(self.features(o), dtype=float)
        if hasattr(self.policy, "predict"):
            out = self.policy.predict(x, deterministic=True)
            act = out[0] if isinstance(out, tuple) else out
        else:
            act = self.policy(x)
        if self.action_map is not None:
            act = self.action_map(np.asarray(act, dtype=float).reshape(o.n, -1))
        a = np.asarray(act, dtype=float).reshape(o.n, -1) if np.size(act) == 4 * o.n \
            else np.asarray(act, dtype=float)
        if a.shape != (o.n, 4):
            raise ValueError(f"policy returned shape {a.shape}, expected ({o.n}, 4)")
        if self.action_scale == "symmetric":
            a = 0.5 * (a + 1.0)
        finite = np.isfinite(a).all(axis=1)
        ok = o.ok & finite
        idle = self.vehicle.idle_factor
        motors = np.where(ok[:, None], np.clip(np.nan_to_num(a, nan=idle), 0.0, 1.0), idle)
        self._status = {"motors": motors, "bad_obs": ~o.ok, "bad_action": ~finite}
        return motors

    def status(self) -> dict[str, np.ndarray]:
        return dict(self._status)
