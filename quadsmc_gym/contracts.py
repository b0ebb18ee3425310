"""The contracts every layer shares: :class:`State`, :class:`Reference`, :class:`Observation`.

This module sits on the ground floor: the plants produce a :class:`State`, the sensors turn one
into an estimate, the trajectories produce a :class:`Reference`, and a controller reads an
:class:`Observation` of both. It imports nothing from the package, so that world, plant,
control and envs can all import it without an arrow running back up.

Frames and units: world NED [m, m/s], body FRD [rad/s], ZYX Euler angles [rad], motor factors
in [0, 1] in PX4 quad-x order; every array carries a leading vehicle axis N.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Observation", "Reference", "State", "deferred_observation", "reference_from_arrays",
           "state_from_arrays"]


@dataclass(frozen=True)
class State:
    """Truth state of N vehicles at time ``t``.

    Attributes:
        t: simulation time, s.
        pos: CM position, world NED, m, (N, 3).
        vel: CM velocity, world NED, m/s, (N, 3).
        euler: ZYX Euler angles (roll, pitch, yaw), rad, (N, 3).
        rates: body angular rates (p, q, r), FRD, rad/s, (N, 3).
        motors: motor factors actually applied (after PWM latch and motor lag), [0, 1], (N, 4).
            This is what the paper's A30 calls the measured factors u_r.
        payload_pos: payload ball position, world NED, m, (N, 3), or None without payload.
        payload_vel: payload ball velocity, world NED, m/s, (N, 3), or None without payload.
    """

    t: float
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    motors: np.ndarray
    payload_pos: np.ndarray | None = None
    payload_vel: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return self.pos.shape[0]

    def is_finite(self) -> np.ndarray:
        """Per-vehicle flag: every truth component finite, (N,) bool."""
        parts = [self.pos, self.vel, self.euler, self.rates, self.motors]
        return np.logical_and.reduce([np.isfinite(p).all(axis=1) for p in parts])

    def select(self, idx: np.ndarray | slice | int) -> State:
        """The state of a subset of vehicles (keeps the leading axis)."""
        idx = np.atleast_1d(np.arange(self.n)[idx])

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[idx].copy()

        return State(self.t, pick(self.pos), pick(self.vel), pick(self.euler), pick(self.rates),
                     pick(self.motors), pick(self.payload_pos), pick(self.payload_vel))


_new_object = object.__new__


def state_from_arrays(t: float, pos: np.ndarray, vel: np.ndarray, euler: np.ndarray,
                      rates: np.ndarray, motors: np.ndarray, payload_pos: np.ndarray | None = None,
                      payload_vel: np.ndarray | None = None) -> State:
    """``State(t, pos, ...)`` for per-tick paths: the same frozen object, built without the
    dataclass ``__init__`` (one ``object.__setattr__`` per field, about 2 us per State). The
    arrays are taken as they are: pass fresh float arrays of the documented shapes."""
    s = _new_object(State)
    s.__dict__.update(t=t, pos=pos, vel=vel, euler=euler, rates=rates, motors=motors,
                      payload_pos=payload_pos, payload_vel=payload_vel)
    return s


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


def reference_from_arrays(t: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray,
                          yaw: np.ndarray, yaw_rate: np.ndarray, yaw_acc: np.ndarray) -> Reference:
    """``Reference(t, pos, ...)`` for per-tick paths, built as :func:`state_from_arrays` builds
    a State (the arrays taken as they are)."""
    r = _new_object(Reference)
    r.__dict__.update(t=t, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=yaw_rate,
                      yaw_acc=yaw_acc)
    return r


@dataclass(frozen=True)
class Observation:
    """What a controller sees at one tick.

    Attributes:
        state: the state *estimate* (a :class:`State`, NED/FRD).
        ref: the reference to track (:class:`Reference`); a reference
            with n = 1 is broadcast to every vehicle.
        motors: measured motor factors (N, 4) in [0, 1] (the observer's u_r, A30); None takes
            ``state.motors``.
    """

    state: State
    ref: Reference
    motors: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.state.n

    def __getattr__(self, name: str) -> Any:
        """``state`` and ``ref`` of an observation whose producer builds them when first read
        (:func:`deferred_observation`); reached only for an attribute not found otherwise."""
        d = self.__dict__
        source = d.get("_deferred")
        if source is None or name not in ("state", "ref"):
            raise AttributeError(f"'Observation' object has no attribute {name!r}")
        build, *args = source
        d["state"], d["ref"] = build(*args)
        del d["_deferred"]
        return d[name]

    def __getstate__(self) -> dict[str, Any]:
        """Pickle and copy the three fields (a deferred observation built first)."""
        return {"state": self.state, "ref": self.ref, "motors": self.motors}


def deferred_observation(build: Any, *args: Any, **extra: Any) -> Observation:
    """An :class:`Observation` whose ``state`` and ``ref`` are ``build(*args)`` (a State and a
    Reference), made when first read (an env's observation: most controllers never read them);
    ``motors`` is None (take ``state.motors``). ``extra`` goes into the instance's ``__dict__``
    (private fast-path data a compiled controller may read, :func:`~quadsmc_gym.control.base.
    live_inputs`)."""
    obs = _new_object(Observation)
    obs.__dict__.update(extra, _deferred=(build, *args))
    return obs
