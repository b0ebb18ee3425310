"""Wind fields: ``velocity(t, pos) -> (N, 3)`` air velocity in world NED, m/s.

Every field is a :class:`WindField`; fields add with ``+`` (the field of a sum is the sum of the
fields). Stochastic fields draw from a ``numpy.random.Generator`` seeded through :meth:`reset`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Constant", "NoWind", "SumField", "WindField"]


class WindField:
    """Base class of wind fields.

    Subclasses implement :meth:`velocity`. :meth:`reset` restarts any internal state (for a
    stochastic field: its random stream) for ``n`` vehicles from ``seed``.
    """

    def reset(self, n: int, seed: int | np.random.Generator | None = None) -> None:  # noqa: B027
        """Restart internal state for ``n`` vehicles (deterministic fields ignore it)."""

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        """Air velocity (N, 3), world NED, m/s, at time ``t`` [s] and positions ``pos`` (N, 3)."""
        raise NotImplementedError

    def __add__(self, other: WindField) -> SumField:
        if not isinstance(other, WindField):
            return NotImplemented
        return SumField((self, other))


def _check_pos(pos: np.ndarray) -> np.ndarray:
    p = np.asarray(pos, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"positions contain a non-finite value: {p[~np.isfinite(p)][0]!r}")
    return p


@dataclass(frozen=True)
class NoWind(WindField):
    """Still air."""

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        return np.zeros_like(_check_pos(pos))


@dataclass(frozen=True)
class Constant(WindField):
    """Uniform, steady wind ``v`` (3,), world NED, m/s."""

    v: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.v) != 3 or not np.isfinite(self.v).all():
            raise ValueError(f"Constant wind must be 3 finite components, got {self.v!r}")

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        return np.broadcast_to(np.asarray(self.v, dtype=float), p.shape).copy()


@dataclass(frozen=True)
class SumField(WindField):
    """The sum of several fields."""

    fields: tuple[WindField, ...] = field(default_factory=tuple)

    def reset(self, n: int, seed: int | np.random.Generator | None = None) -> None:
        # One child stream per field, spawned from the seed, so adding a field never changes the
        # draws of the others.
        children = np.random.default_rng(seed).spawn(len(self.fields))
        for f, rng in zip(self.fields, children, strict=True):
            f.reset(n, rng)

    def velocity(self, t: float, pos: np.ndarray) -> np.ndarray:
        p = _check_pos(pos)
        out = np.zeros_like(p)
        for f in self.fields:
            out += f.velocity(t, p)
        return out

    def __add__(self, other: WindField) -> SumField:
        if not isinstance(other, WindField):
            return NotImplemented
        return SumField((*self.fields, other))
