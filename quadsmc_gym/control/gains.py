"""Gain sets of the controllers: every tunable declared once, with default, bounds and unit.

A gain set is a frozen dataclass. Each *gain* field is declared with :func:`gain`, whose
``metadata`` carries the default, the search bounds, the unit, the shape (``()`` scalar or
``(k,)`` per axis), the search scale (``log`` for strictly positive gains, ``lin`` otherwise) and
the stability condition it belongs to. Everything that the tuner needs is generated from that
metadata and never written twice:

* :meth:`GainSet.free_bounds` -> ``(lo, hi)``: the search box in *free coordinates* (log10 of the
  value for a ``log`` field, the value itself for a ``lin`` one), shape (D,);
* :meth:`GainSet.from_free` maps a vector (D,) -- or a swarm (B, D) -- in that box to a gain set;
* :meth:`GainSet.to_free` inverts it;
* :class:`GainSpace` (``GainSet.space(fixed={...})``) is that box with some gain fields held at
  fixed values (e.g. the paper's observer gains k_f = k_t = 5 /s): the search coordinates of a
  tuning, and the one map between its vectors (B, D') and gain sets.

**Stability by construction.** For :class:`SMCGains` the Lyapunov conditions of the paper's
Appendix A are (our scaling, :mod:`quadsmc_gym.control.smc`):

* A5   (X, Y):  k2 = a1, k1' > 0, c > 0;
* A12  (Z):     k4 = a2 m / (4 Tmax), k3' > 0;
* A19  (roll, pitch): k6 = a3 J / (2 sqrt2 l Tmax) with Jx for roll and Jy for pitch, k5 > 0;
* A26  (yaw):   k8 = a4 Jz / (4 Qmax), k7 > 0;
* eq. 8 / 9:    every sliding slope a_i > 0, every boundary layer eps_i > 0;
* A35 / A38:    observer gains k_f, k_t > 0.

The dependent gains k2, k4, k6, k8 are *properties* computed from the free ones by the equalities,
so they hold exactly for every set; every free gain is searched in log space, so every gain is
> 0 for every point of the box. A hand-written set that breaks a positivity condition is refused
by the constructor (ValueError naming the condition); a file or dict that lists a dependent gain
inconsistent with its equality is refused by :meth:`GainSet.from_dict` / :meth:`GainSet.load`.

**Batches.** Every gain field holds either its declared shape (one set) or a leading batch axis
``(B, *shape)`` (B sets, e.g. a PSO swarm); :meth:`GainSet.stack`, :meth:`GainSet.take` and
:meth:`GainSet.broadcast` build and consume batches, so a whole swarm flies in one controller.
"""

# ruff: noqa: RUF009  (gain() returns a dataclasses.field with metadata)
from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from quadsmc_gym._io import atomic_write
from quadsmc_gym.validation import ArgumentTypeError, finite_float, finite_vector
from quadsmc_gym.vehicle import S500, VehicleParams

__all__ = ["FORMAT_VERSION", "GAIN_LIMITS", "PX4_PARAM_RANGES", "GainSet", "GainSpace",
           "PIDGains", "SMCGains", "gain"]

FORMAT_VERSION = 1
"""Version of the JSON gain-file format written by :meth:`GainSet.save`."""

_REL_TOL_EQUALITY = 1e-9  # relative tolerance when a file states a dependent gain
G = TypeVar("G", bound="GainSet")


def gain(default: float | Sequence[float], lo: float, hi: float, unit: str, doc: str,
         condition: str, scale: str = "log", lower: float = 0.0) -> Any:
    """Declare a gain field.

    Args:
        default: default value, scalar or per-axis sequence (sets the field's shape).
        lo, hi: search bounds in *value* units (the free box is log10 of them for ``log``).
        unit: physical unit of the value.
        doc: one line of documentation.
        condition: the stability condition that constrains it, e.g. ``"A5: c > 0"``.
        scale: ``"log"`` (strictly positive gain, searched in log10 space) or ``"lin"``.
        lower: for ``lin`` gains, the smallest admissible value (conditions ``>= lower``).
    """
    arr = np.asarray(default, dtype=float)
    shape = arr.shape
    if scale not in ("log", "lin"):
        raise ValueError(f"scale must be 'log' or 'lin', got {scale!r}")
    if not lo < hi or (scale == "log" and lo <= 0):
        raise ValueError(f"bad bounds ({lo}, {hi}) for a {scale} gain")
    meta = {"gain": True, "default": arr, "bounds": (float(lo), float(hi)), "unit": unit,
            "doc": doc, "condition": condition, "scale": scale, "shape": shape,
            "lower": float(lower)}
    return field(default_factory=lambda: arr.copy(), metadata=meta)


def _vehicle_from_dict(block: Any) -> VehicleParams:
    """The ``vehicle`` block of a gain file as VehicleParams (ValueError naming what is wrong:
    not an object, unknown or missing fields, a bad value)."""
    known = [f.name for f in dataclasses.fields(VehicleParams)]
    if not isinstance(block, Mapping):
        raise ValueError(f"vehicle block {block!r} is not an object of VehicleParams fields")
    unknown = sorted(set(block) - set(known))
    if unknown:
        raise ValueError(f"vehicle block has unknown field(s) {unknown}; allowed: "
                         f"{', '.join(known)}")
    try:
        return VehicleParams(**block)
    except ValueError as exc:  # ArgumentTypeError (a wrong type) included
        raise ValueError(f"vehicle block refused: {exc}") from exc


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class GainSet:
    """Base class of gain sets (see the module docstring). Subclasses declare gain fields with
    :func:`gain` and may add a ``vehicle: VehicleParams`` field (not a gain)."""

    KIND: ClassVar[str] = "gains"

    # ------------------------------------------------------------------ construction
    def __post_init__(self) -> None:
        batch: int | None = None
        for f in self.gain_fields():
            shape = f.metadata["shape"]
            raw = getattr(self, f.name)
            try:
                kind = np.asarray(raw).dtype.kind
                arr = np.array(raw, dtype=float)
            except (TypeError, ValueError):
                kind = "O"
            if kind not in "iuf":  # strings, bools, None, objects: refused, not converted
                raise ArgumentTypeError(
                    f"{type(self).__name__}.{f.name} = {raw!r} is not numeric; allowed: finite "
                    f"numbers of shape {shape} or (B, *{shape})")
            if arr.shape == shape:
                pass
            elif arr.ndim == len(shape) + 1 and arr.shape[1:] == shape:
                if batch is not None and arr.shape[0] != batch:
                    raise ValueError(
                        f"{type(self).__name__}.{f.name} has batch size {arr.shape[0]}, other "
                        f"fields have {batch}")
                batch = arr.shape[0]
            else:
                raise ValueError(
                    f"{type(self).__name__}.{f.name} must have shape {shape} or (B, *{shape}), "
                    f"got {arr.shape}")
            object.__setattr__(self, f.name, arr)
        if batch is not None:
            for f in self.gain_fields():
                arr = getattr(self, f.name)
                if arr.shape == f.metadata["shape"]:
                    arr = np.broadcast_to(arr, (batch, *arr.shape))
                object.__setattr__(self, f.name, _readonly(arr))
        else:
            for f in self.gain_fields():
                object.__setattr__(self, f.name, _readonly(getattr(self, f.name)))
        object.__setattr__(self, "_batch", batch)
        self.check()

    # ------------------------------------------------------------------ metadata
    @classmethod
    def gain_fields(cls) -> list[dataclasses.Field]:
        """The gain fields in declaration order (the order of the free vector)."""
        return [f for f in dataclasses.fields(cls) if f.metadata.get("gain")]

    @classmethod
    def free_names(cls) -> list[str]:
        """Names of the free coordinates, e.g. ``["a1[0]", "a1[1]", "k1[0]", ...]``, (D,)."""
        names: list[str] = []
        for f in cls.gain_fields():
            size = int(np.prod(f.metadata["shape"], dtype=int))
            if f.metadata["shape"] == ():
                names.append(f.name)
            else:
                names.extend(f"{f.name}[{i}]" for i in range(size))
        return names

    @classmethod
    def free_size(cls) -> int:
        """D, the length of a free vector."""
        return len(cls.free_names())

    @classmethod
    def free_bounds(cls) -> tuple[np.ndarray, np.ndarray]:
        """The search box ``(lo, hi)`` in free coordinates, each (D,)."""
        lo, hi = [], []
        for f in cls.gain_fields():
            size = int(np.prod(f.metadata["shape"], dtype=int))
            b0, b1 = f.metadata["bounds"]
            if f.metadata["scale"] == "log":
                b0, b1 = math.log10(b0), math.log10(b1)
            lo.extend([b0] * size)
            hi.extend([b1] * size)
        return np.array(lo), np.array(hi)

    @classmethod
    def describe(cls) -> str:
        """A plain-text table of the gain fields: default, bounds, unit, condition."""
        rows = [f"{'name':<10}{'default':<26}{'bounds':<20}{'unit':<14}condition"]
        for f in cls.gain_fields():
            m = f.metadata
            rows.append(f"{f.name:<10}{np.array2string(m['default'], precision=4):<26}"
                        f"{m['bounds']!s:<20}{m['unit']:<14}{m['condition']}")
        return "\n".join(rows)

    @classmethod
    def space(cls, fixed: Mapping[str, Any] | None = None,
              vehicle: VehicleParams | None = None, *, base: GainSet | None = None,
              search: Sequence[str] | None = None,
              limits: Mapping[str, tuple[Any, Any]] | None = None) -> GainSpace:
        """The search space of this class (:class:`GainSpace`): ``fixed`` gain fields held at
        values, or only the ``search`` coordinates free around ``base``, in a box narrowed by
        ``limits``."""
        return GainSpace(cls, fixed, vehicle, base=base, search=search, limits=limits)

    @property
    def batch_size(self) -> int | None:
        """B for a batch of gain sets, None for a single set."""
        return self._batch  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ free vectors
    @classmethod
    def from_free(cls: type[G], x: np.ndarray, **fixed: Any) -> G:
        """Map a free vector (D,) -- or a batch (B, D) -- inside :meth:`free_bounds` to a gain set.

        Values are clipped to the box (a PSO may step a hair outside); anything non-finite or
        farther than 1e-6 of the box width outside raises ValueError. ``fixed`` holds the
        non-gain fields (e.g. ``vehicle=``).
        """
        x = np.asarray(x, dtype=float)
        d = cls.free_size()
        if x.ndim not in (1, 2) or x.shape[-1] != d:
            raise ValueError(f"free vector must have shape ({d},) or (B, {d}), got {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError("free vector contains a non-finite value")
        lo, hi = cls.free_bounds()
        slack = 1e-6 * (hi - lo)
        bad = (x < lo - slack) | (x > hi + slack)
        if bad.any():
            j = int(np.argwhere(bad)[0][-1])
            raise ValueError(f"free coordinate {cls.free_names()[j]} = {x[..., j].ravel()[0]!r} "
                             f"is outside its bounds [{lo[j]}, {hi[j]}]")
        x = np.clip(x, lo, hi)
        kwargs: dict[str, Any] = {}
        i = 0
        for f in cls.gain_fields():
            shape = f.metadata["shape"]
            size = int(np.prod(shape, dtype=int))
            chunk = x[..., i:i + size]
            i += size
            if f.metadata["scale"] == "log":
                chunk = 10.0 ** chunk
            kwargs[f.name] = chunk.reshape(x.shape[:-1] + shape)
        return cls(**kwargs, **fixed)

    def to_free(self) -> np.ndarray:
        """The free vector (D,) of this set, or (B, D) for a batch (inverse of from_free)."""
        parts = []
        lead = () if self.batch_size is None else (self.batch_size,)
        for f in self.gain_fields():
            v = np.asarray(getattr(self, f.name))
            if f.metadata["scale"] == "log":
                v = np.log10(v)
            parts.append(v.reshape((*lead, -1)))
        return np.concatenate(parts, axis=-1)

    # ------------------------------------------------------------------ batches
    @classmethod
    def stack(cls: type[G], sets: Sequence[G]) -> G:
        """One batched set (B = len(sets)) from single sets (sharing their non-gain fields)."""
        if not sets:
            raise ValueError("stack needs at least one gain set")
        if any(s.batch_size is not None for s in sets):
            raise ValueError("stack takes single (unbatched) gain sets")
        kwargs = {f.name: np.stack([getattr(s, f.name) for s in sets])
                  for f in cls.gain_fields()}
        return dataclasses.replace(sets[0], **kwargs)

    def take(self: G, idx: np.ndarray | Sequence[int]) -> G:
        """The batch of sets ``idx`` (B',) -- e.g. ``np.repeat(np.arange(P), 4)`` repeats each
        particle for 4 step tests. A single set is treated as a batch of one."""
        idx = np.asarray(idx, dtype=int)
        if idx.ndim != 1:
            raise ValueError(f"idx must be 1-D, got shape {idx.shape}")
        kwargs = {}
        for f in self.gain_fields():
            v = np.asarray(getattr(self, f.name))
            if self.batch_size is None:
                v = v[None]
            kwargs[f.name] = v[idx]
        return dataclasses.replace(self, **kwargs)

    def broadcast(self, n: int) -> dict[str, np.ndarray]:
        """Gain arrays for n vehicles: name -> (n, *shape). A single set is repeated; a batch
        must have B == n (or B == 1)."""
        out = {}
        b = self.batch_size
        if b is not None and b not in (1, n):
            raise ValueError(f"gain batch of size {b} cannot drive {n} vehicles "
                             "(use .take(idx) to map sets to vehicles)")
        for f in self.gain_fields():
            v = np.asarray(getattr(self, f.name))
            shape = f.metadata["shape"]
            if b is None:
                v = v[None]
            out[f.name] = np.broadcast_to(v, (n, *shape))
        return out

    # ------------------------------------------------------------------ conditions
    def check(self) -> None:
        """Raise ValueError naming the first violated condition; return None if all hold."""
        for f in self.gain_fields():
            v = np.asarray(getattr(self, f.name))
            m = f.metadata
            if not np.isfinite(v).all():
                raise ValueError(f"{type(self).__name__}.{f.name} must be finite (got {v}); "
                                 f"condition {m['condition']}")
            ok = v > 0 if m["scale"] == "log" else v >= m["lower"]
            if not ok.all():
                bad = v[~ok].ravel()[0]
                rel = "> 0" if m["scale"] == "log" else f">= {m['lower']}"
                raise ValueError(f"{type(self).__name__}.{f.name} = {bad!r} violates condition "
                                 f"{m['condition']} (need {f.name} {rel})")
        self._check_extra()

    def _check_extra(self) -> None:
        """Subclass hook for conditions that involve several fields."""

    @classmethod
    def dependent_equalities(cls) -> dict[str, str]:
        """Dependent gain name -> the equality that defines it (empty for PID)."""
        return {}

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self, include_vehicle: bool = True) -> dict[str, Any]:
        """JSON-ready dict: format version, kind, gains (lists), units and -- with
        ``include_vehicle`` -- the vehicle and the dependent gains it implies (checked on load).
        Without it the set is vehicle-neutral and loads onto the current S500."""
        d: dict[str, Any] = {"format_version": FORMAT_VERSION, "kind": self.KIND,
                             "gains": {f.name: np.asarray(getattr(self, f.name)).tolist()
                                       for f in self.gain_fields()}}
        dep = self.dependent_equalities()
        if dep and include_vehicle:
            d["dependent"] = {k: np.asarray(getattr(self, k)).tolist() for k in dep}
            d["equalities"] = dep
        d["units"] = {f.name: f.metadata["unit"] for f in self.gain_fields()}
        veh = getattr(self, "vehicle", None)
        if isinstance(veh, VehicleParams) and include_vehicle:
            d["vehicle"] = dataclasses.asdict(veh)
        return d

    @classmethod
    def from_dict(cls: type[G], d: Mapping[str, Any]) -> G:
        """Inverse of :meth:`to_dict`. Refuses an unknown format version, a wrong kind, unknown
        gain names, and a dependent gain that violates its equality (ValueError naming it)."""
        ver = d.get("format_version")
        if ver != FORMAT_VERSION:
            raise ValueError(f"gain file format_version {ver!r} is not supported "
                             f"(this code reads {FORMAT_VERSION})")
        if d.get("kind") != cls.KIND:
            raise ValueError(f"gain file kind {d.get('kind')!r} is not {cls.KIND!r}")
        gains = dict(d.get("gains", {}))
        known = {f.name for f in cls.gain_fields()}
        unknown = set(gains) - known
        if unknown:
            raise ValueError(f"unknown gain(s) {sorted(unknown)}; allowed: {sorted(known)}")
        kwargs: dict[str, Any] = {k: np.asarray(v, dtype=float) for k, v in gains.items()}
        names = {f.name for f in dataclasses.fields(cls)}
        if "vehicle" in d and "vehicle" in names:
            kwargs["vehicle"] = _vehicle_from_dict(d["vehicle"])
        out = cls(**kwargs)
        dep = cls.dependent_equalities()
        for k, v in dict(d.get("dependent", {})).items():
            if k not in dep:
                raise ValueError(f"unknown dependent gain {k!r}; allowed: {sorted(dep)}")
            want = np.asarray(getattr(out, k))
            got = np.asarray(v, dtype=float)
            if got.shape != want.shape or not np.allclose(got, want, rtol=_REL_TOL_EQUALITY,
                                                          atol=0.0):
                raise ValueError(f"dependent gain {k} = {got.tolist()} violates condition "
                                 f"{dep[k]} (it must be {want.tolist()})")
        return out

    def save(self, path: str | os.PathLike, include_vehicle: bool = True) -> Path:
        """Write the set as JSON (:meth:`to_dict`), atomically (temporary file + rename)."""
        path = Path(path)
        text = json.dumps(self.to_dict(include_vehicle), indent=2)
        with atomic_write(path) as fh:
            fh.write(text + "\n")
        return path

    @classmethod
    def load(cls: type[G], path: str | os.PathLike) -> G:
        """Read a set written by :meth:`save` (every condition re-checked)."""
        with open(path) as fh:
            try:
                d = json.load(fh)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}: not a JSON gain file ({exc})") from exc
        if not isinstance(d, dict):
            raise ValueError(f"{path}: not a JSON gain file (top level is not an object)")
        return cls.from_dict(d)

    def replace(self: G, **changes: Any) -> G:
        """A copy with some fields changed (re-checked)."""
        return dataclasses.replace(self, **changes)


class GainSpace:
    """The free box of a gain class with some coordinates held: a tuning's search coordinates.

    A vector of the space, (D',) or a batch (B, D'), holds the free coordinates
    (:meth:`GainSet.free_names`) that are searched, in declaration order; :meth:`gains` fills in
    the held ones and returns a gain set (every stability condition holds, as for
    :meth:`GainSet.from_free`), :meth:`free` is its inverse. Two ways to hold coordinates:

    * ``fixed``: whole gain fields at given values (e.g. the paper's observer gains
      ``{"k_f": 5.0, "k_t": 5.0}``), everything else searched;
    * ``search`` with ``base``: only the listed coordinates or fields are searched (e.g. one
      axis's gains in a fine-tuning, ``["a3", "k5", "eps[3]", "eps[4]"]``), every other one is
      held at ``base``'s value (``fixed`` still overrides ``base``).

    With neither, the space is the class's whole box (D' = D). ``limits`` narrows the box of
    some fields (e.g. :data:`PX4_PARAM_RANGES`: the ranges PX4 accepts for its parameters), each
    ``(low, high)`` in the field's units and inside the field's own bounds.

    Args:
        gains_cls: the gain class (:class:`SMCGains` or :class:`PIDGains`).
        fixed: gain field name -> value (a scalar or the field's shape), in the field's units;
            each value must lie inside the field's search bounds.
        vehicle: the vehicle of the gain sets (None: ``base``'s, else the class's default).
        base: the set the held coordinates come from (default ``gains_cls()``).
        search: the searched coordinates (``"eps[5]"``) or fields (``"a1"``: all of its
            coordinates); None: every coordinate not in ``fixed``.
        limits: gain field name -> ``(low, high)``, a narrower box for that field (None: the
            class's bounds).
    """

    def __init__(self, gains_cls: type[GainSet], fixed: Mapping[str, Any] | None = None,
                 vehicle: VehicleParams | None = None, *, base: GainSet | None = None,
                 search: Sequence[str] | None = None,
                 limits: Mapping[str, tuple[Any, Any]] | None = None) -> None:
        fixed = dict(fixed or {})
        fields = {f.name: f for f in gains_cls.gain_fields()}
        self.limits = _check_limits(gains_cls, fields, limits)
        """Field name -> (low, high) arrays of the field's shape: the narrowed boxes (field
        units)."""
        unknown = sorted(set(fixed) - set(fields))
        if unknown:
            raise ValueError(f"fixed gain(s) {unknown} of {gains_cls.__name__}; allowed: "
                             f"{', '.join(fields)}")
        if base is not None and (not isinstance(base, gains_cls) or base.batch_size is not None):
            raise ValueError(f"base must be one {gains_cls.__name__} set, got "
                             f"{type(base).__name__}")
        if vehicle is None and base is not None:
            vehicle = getattr(base, "vehicle", None)
        self.gains_cls = gains_cls
        self.vehicle = vehicle
        self.fixed: dict[str, np.ndarray] = {}
        for name in fields:  # declaration order
            if name in fixed:
                self.fixed[name] = _fixed_value(gains_cls, fields[name], fixed[name])
        names = gains_cls.free_names()
        field_of = [n.split("[")[0] for n in names]
        if search is None:
            keep = np.array([f not in self.fixed for f in field_of])
        else:
            wanted = {str(n) for n in search}
            bad = sorted(wanted - set(names) - set(fields))
            if bad:
                raise ValueError(f"searched coordinate(s) {bad} of {gains_cls.__name__}; "
                                 f"allowed: field names or {', '.join(names)}")
            keep = np.array([(n in wanted or f in wanted) and f not in self.fixed
                             for n, f in zip(names, field_of, strict=True)])
        held = (base if base is not None else gains_cls()).replace(**self.fixed)
        self._held_free = held.to_free()
        self._keep = keep
        searched_fields = {f for f, k in zip(field_of, keep, strict=True) if k}
        # fields with no searched coordinate take the held set's values exactly (no log trip)
        self._exact = {f: getattr(held, f) for f in fields if f not in searched_fields}
        self.names: list[str] = [n for n, k in zip(names, keep, strict=True) if k]
        """Names of the space's coordinates, (D',)."""
        if not self.names:
            raise ValueError(f"the gain space of {gains_cls.__name__} searches nothing "
                             f"(search={search!r}, fixed={sorted(self.fixed)})")

    @property
    def size(self) -> int:
        """D', the length of a vector of the space."""
        return len(self.names)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box ``(lo, hi)`` of the space, each (D',): the class's, narrowed by
        :attr:`limits`."""
        lo, hi = self.gains_cls.free_bounds()
        lo, hi = lo.copy(), hi.copy()
        i = 0
        for f in self.gains_cls.gain_fields():
            size = int(np.prod(f.metadata["shape"], dtype=int))
            if f.name in self.limits:
                b0, b1 = (v.ravel() for v in self.limits[f.name])
                if f.metadata["scale"] == "log":
                    b0, b1 = np.log10(b0), np.log10(b1)
                lo[i:i + size], hi[i:i + size] = b0, b1
            i += size
        return lo[self._keep], hi[self._keep]

    def gains(self, x: np.ndarray) -> GainSet:
        """The gain set of a vector (D',), or the batch of a (B, D') array (checked and clipped
        to the box as :meth:`GainSet.from_free` does)."""
        x = np.asarray(x, dtype=float)
        if x.ndim not in (1, 2) or x.shape[-1] != self.size:
            raise ValueError(f"a vector of this gain space must have shape ({self.size},) or "
                             f"(B, {self.size}), got {x.shape}")
        full = np.broadcast_to(self._held_free, (*x.shape[:-1], self._keep.size)).copy()
        full[..., self._keep] = x
        extra = {} if self.vehicle is None else {"vehicle": self.vehicle}
        g = self.gains_cls.from_free(full, **extra)
        # the held values themselves (10 ** log10(v) may differ from v in the last bit)
        return g.replace(**self._exact) if self._exact else g

    def free(self, gains: GainSet) -> np.ndarray:
        """The space's vector (D',) of a gain set (B, D' for a batch); its fixed fields are
        dropped, whatever their values."""
        if not isinstance(gains, self.gains_cls):
            raise ValueError(f"need a {self.gains_cls.__name__}, got {type(gains).__name__}")
        return gains.to_free()[..., self._keep]

    def spec(self) -> dict[str, Any]:
        """JSON-ready description: the searched coordinates, the fixed fields and every held
        coordinate's value (free coordinates: log10 of a ``log`` gain)."""
        names = self.gains_cls.free_names()
        out = {"gains": self.gains_cls.KIND, "names": list(self.names),
               "fixed": {k: v.tolist() for k, v in self.fixed.items()},
               "held": {n: float(v) for n, v, k in zip(names, self._held_free, self._keep,
                                                       strict=True) if not k}}
        if self.limits:  # only when given: the specs of earlier results stay as they were
            out["limits"] = {k: [v[0].tolist(), v[1].tolist()] for k, v in self.limits.items()}
        return out


def _check_limits(gains_cls: type[GainSet], fields: Mapping[str, dataclasses.Field],
                  limits: Mapping[str, tuple[Any, Any]] | None
                  ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``limits`` checked: known fields, finite ``low < high`` inside each field's bounds,
    broadcast to the field's shape."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, pair in dict(limits or {}).items():
        if name not in fields:
            raise ValueError(f"gain limit for {name!r} of {gains_cls.__name__}; allowed: "
                             f"{', '.join(fields)}")
        m = fields[name].metadata
        b0, b1 = m["bounds"]
        label = f"limits[{name!r}]"
        try:
            low, high = (np.broadcast_to(np.asarray(v, dtype=float), m["shape"]).copy()
                         for v in pair)
        except (TypeError, ValueError):
            raise ValueError(f"{label} = {pair!r}: need a pair (low, high) of numbers or "
                             f"shape {m['shape']} in {m['unit']}") from None
        ok = np.isfinite(low) & np.isfinite(high) & (b0 <= low) & (low < high) & (high <= b1)
        if not ok.all():
            raise ValueError(f"{label} = ({low.tolist()}, {high.tolist()}): need {b0} <= low "
                             f"< high <= {b1} {m['unit']} (the field's bounds)")
        out[name] = (_readonly(low), _readonly(high))
    return out


def _fixed_value(gains_cls: type[GainSet], f: dataclasses.Field, value: Any) -> np.ndarray:
    """A fixed gain value broadcast to its field's shape and checked against its bounds."""
    m = f.metadata
    label = f"fixed {gains_cls.__name__}.{f.name}"
    try:
        v = np.broadcast_to(np.asarray(value, dtype=float), m["shape"]).copy()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{label} = {value!r}: need a number or shape {m['shape']} "
                         f"({exc})") from None
    b0, b1 = m["bounds"]
    if not (np.isfinite(v).all() and (v >= b0).all() and (v <= b1).all()):
        raise ValueError(f"{label} = {v.tolist()} is outside its bounds [{b0}, {b1}] "
                         f"{m['unit']}")
    return _readonly(v)


# ====================================================================== SMC
@dataclass(frozen=True, eq=False)
class SMCGains(GainSet):
    """Gains of the sliding-mode controller (paper Appendix A, our sign convention).

    Per-axis arrays: ``(x, y)`` for the horizontal laws, ``(roll, pitch)`` for A17/A20, ``eps``
    per sliding surface ``(x, y, z, roll, pitch, yaw)``, observer gains per axis. Units: the
    sliding variables s = a e + e_dot are in m/s (position) and rad/s (attitude), so eps has
    those units. k1 is an acceleration (m/s^2, A6); k3, k5, k7 are in normalised-signal units
    (tau_T, tau_R/tau_P, tau_Y of eq. 3), as in A13, A17 and A23.

    Dependent gains (properties, exact by construction): k2 = a1 (A5), k4 = a2 m / (4 Tmax)
    (A12), k6 = a3 (Jx, Jy) / (2 sqrt2 l Tmax) (A19), k8 = a4 Jz / (4 Qmax) (A26).
    """

    KIND: ClassVar[str] = "smc"

    a1: np.ndarray = gain((1.6, 1.6), 0.2, 10.0, "1/s",
                          "X/Y sliding-surface slope, s = a1 e + e_dot (A3)", "eq. 8: a1 > 0")
    k1: np.ndarray = gain((0.5, 0.5), 0.01, 20.0, "m/s^2",
                          "X/Y minimum reaching gain k1 of k1' = max(k1, b1|e| + b2|e_dot|)",
                          "A5: k1' > 0")
    b1: np.ndarray = gain(0.2, 1e-3, 20.0, "1/s^2", "X/Y reaching gain on |e| (k1')",
                          "A5: k1' > 0")
    b2: np.ndarray = gain(0.2, 1e-3, 20.0, "1/s", "X/Y reaching gain on |e_dot| (k1')",
                          "A5: k1' > 0")
    c: np.ndarray = gain((2.0, 2.0), 0.01, 20.0, "1/s", "X/Y exponential reaching term c s (A6)",
                         "A5: c > 0")
    a2: np.ndarray = gain(2.0, 0.2, 10.0, "1/s", "Z sliding-surface slope (A10)", "eq. 8: a2 > 0")
    k3: np.ndarray = gain(0.05, 1e-3, 1.0, "1 (tau_T)",
                          "Z minimum reaching gain k3 of k3' = max(k3, b3|e| + b4|e_dot|) (A13)",
                          "A12: k3' > 0")
    b3: np.ndarray = gain(0.02, 1e-4, 2.0, "1/m (tau_T)", "Z reaching gain on |e| (k3')",
                          "A12: k3' > 0")
    b4: np.ndarray = gain(0.02, 1e-4, 2.0, "s/m (tau_T)", "Z reaching gain on |e_dot| (k3')",
                          "A12: k3' > 0")
    a3: np.ndarray = gain((8.0, 8.0), 0.5, 40.0, "1/s",
                          "roll/pitch sliding-surface slope (A16)", "eq. 8: a3 > 0")
    k5: np.ndarray = gain((0.04, 0.04), 1e-4, 1.0, "1 (tau_R, tau_P)",
                          "roll/pitch reaching gain (A17, A20)", "A19: k5 > 0")
    a4: np.ndarray = gain(3.0, 0.2, 20.0, "1/s", "yaw sliding-surface slope (A22)",
                          "eq. 8: a4 > 0")
    k7: np.ndarray = gain(0.15, 1e-4, 1.0, "1 (tau_Y)", "yaw reaching gain (A23)",
                          "A26: k7 > 0")
    eps: np.ndarray = gain((0.5, 0.5, 0.5, 1.0, 1.0, 1.0), 1e-3, 10.0, "m/s or rad/s",
                           "boundary-layer width of sat(s/eps) per surface (x,y,z,roll,pitch,yaw)",
                           "eq. 9: eps > 0")
    k_f: np.ndarray = gain((5.0, 5.0, 5.0), 0.2, 50.0, "1/s",
                           "force observer gain per axis (A33)", "A35: k_f > 0")
    k_t: np.ndarray = gain((5.0, 5.0, 5.0), 0.2, 50.0, "1/s",
                           "torque observer gain per axis (A36)", "A38: k_t > 0")
    vehicle: VehicleParams = field(default=S500, metadata={"gain": False})

    @classmethod
    def dependent_equalities(cls) -> dict[str, str]:
        return {"k2": "A5: k2 = a1",
                "k4": "A12: k4 = a2 m / (4 Tmax)",
                "k6": "A19: k6 = a3 (Jx, Jy) / (2 sqrt2 l Tmax)",
                "k8": "A26: k8 = a4 Jz / (4 Qmax)"}

    @property
    def k2(self) -> np.ndarray:
        """X/Y e_dot gain, 1/s (A5: k2 = a1), shape like a1."""
        return self.a1

    @property
    def k4(self) -> np.ndarray:
        """Z e_dot gain, tau_T per m/s (A12: a2 = 4 Tmax k4 / m)."""
        v = self.vehicle
        return self.a2 * v.m / (4.0 * v.Tmax)

    @property
    def k6(self) -> np.ndarray:
        """Roll/pitch e_dot gain, tau per rad/s (A19: a3 = 2 sqrt2 l Tmax k6 / J)."""
        v = self.vehicle
        return self.a3 * np.array([v.Jx, v.Jy]) / v.channel_effectiveness[1:3]

    @property
    def k8(self) -> np.ndarray:
        """Yaw e_dot gain, tau_Y per rad/s (A26: a4 = 4 Qmax k8 / Jz)."""
        v = self.vehicle
        return self.a4 * v.Jz / v.channel_effectiveness[3]

    def _check_extra(self) -> None:
        if not isinstance(self.vehicle, VehicleParams):
            raise ArgumentTypeError(f"SMCGains.vehicle must be a VehicleParams, got "
                                    f"{self.vehicle!r}")


# ====================================================================== PID
# PX4 defaults and their scaling to the S500 (see PIDGains).
PX4_DEFAULTS: dict[str, float] = {
    "MPC_XY_P": 0.95, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4,
    "MPC_XY_VEL_D_ACC": 0.2, "MPC_Z_P": 1.0, "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0,
    "MPC_Z_VEL_D_ACC": 0.0, "MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8,
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0,
    "MC_YAW_WEIGHT": 0.4, "MC_RR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3,
}
"""PX4 v1.14 multicopter defaults (parameter reference)."""

PX4_PARAM_RANGES: dict[str, tuple[Any, Any]] = {
    "xy_p": (0.05, 2.0),        # MPC_XY_P: PX4 [0, 2] (0 stops the loop: this class's 0.05)
    "xy_vel_p": (1.2, 5.0),     # MPC_XY_VEL_P_ACC
    "xy_vel_i": (0.0, 5.0),     # MPC_XY_VEL_I_ACC: PX4 [0, 60], this class's 5
    "xy_vel_d": (0.1, 2.0),     # MPC_XY_VEL_D_ACC
    "z_p": (0.1, 1.5),          # MPC_Z_P
    "z_vel_p": (2.0, 15.0),     # MPC_Z_VEL_P_ACC
    "z_vel_i": (0.2, 3.0),      # MPC_Z_VEL_I_ACC
    "z_vel_d": (0.0, 2.0),      # MPC_Z_VEL_D_ACC
    "att_p": (0.2, (12.0, 12.0, 5.0)),   # MC_ROLL_P, MC_PITCH_P [0, 12], MC_YAW_P [0, 5]
}
"""The ranges PX4 accepts for the PID's position, velocity and attitude gains (the ``@min`` /
``@max`` of PX4's multicopter position- and attitude-control parameter files), intersected
with :class:`PIDGains`' own bounds: the box of a PID tuned to be loaded into PX4 (the paper's
"PSO-optimized PID controller", its "commercial PID controller"; ``quadsmc tune --limits
px4``). The rate gains keep the class's bounds (they are scaled to the S500, see
:data:`RATE_SCALE`)."""
GAIN_LIMITS: dict[str, dict[str, dict[str, tuple[Any, Any]]]] = {
    "px4": {"pid": PX4_PARAM_RANGES},
}
"""Named search boxes (``--limits NAME``) per controller kind."""

# The PX4 defaults are tuned on PX4's reference airframe, the Holybro X500 of the Gazebo SITL
# (m 2.0 kg, Ixx = Iyy = 0.02167, Izz = 0.0400 kg m^2, rotors at (+-0.174, +-0.174) m, 8.549 N
# and 0.137 N m per rotor at full speed), driven through PX4's quad-x mixer, whose unit roll/
# pitch command moves every motor by 1/sqrt2 (the +-0.707 entries that the paper's eq. 14 copies)
# and whose unit yaw command moves every motor by 1. A rate gain maps rad/s of error to a
# normalised torque, so the loop gain in angular acceleration is K * alpha, with alpha the
# angular acceleration per unit normalised command. Keeping K * alpha of the reference gives the
# S500 gain K_S500 = K_PX4 * alpha_X500 / alpha_S500 (alpha_S500 per unit of eq. 3's tau).
_X500 = {"arm_xy": 0.174, "Tmax": 8.54858, "Qmax": 0.016 * 8.54858, "Jxy": 0.021667,
         "Jz": 0.040}
ALPHA_X500 = np.array([
    4.0 / math.sqrt(2.0) * _X500["arm_xy"] * _X500["Tmax"] / _X500["Jxy"],
    4.0 / math.sqrt(2.0) * _X500["arm_xy"] * _X500["Tmax"] / _X500["Jxy"],
    4.0 * _X500["Qmax"] / _X500["Jz"],
])
"""Angular acceleration per unit PX4 normalised torque on the X500 (roll, pitch, yaw), rad/s^2."""
ALPHA_S500 = S500.channel_effectiveness[1:] / S500.inertia
"""Angular acceleration per unit eq.-3 signal on the S500 (roll, pitch, yaw), rad/s^2."""
RATE_SCALE = ALPHA_X500 / ALPHA_S500
"""PX4 rate gain -> S500 rate gain factor per axis (about 0.43, 0.46, 0.66)."""


XY_VEL_P_S500 = 2.5
"""MPC_XY_VEL_P_ACC used by default (PX4: 1.8); see :class:`PIDGains`."""


def _px4_rate(prefix: str) -> np.ndarray:
    vals = [PX4_DEFAULTS[f"MC_{ax}RATE_{prefix}"] for ax in ("ROLL", "PITCH", "YAW")]
    return np.array(vals) * RATE_SCALE


def _param(default: float, unit: str, doc: str) -> Any:
    """A fixed (not searched) PID setting."""
    return field(default=default, metadata={"gain": False, "unit": unit, "doc": doc})


@dataclass(frozen=True, eq=False)
class PIDGains(GainSet):
    """Gains of the PX4-style cascade (:class:`quadsmc_gym.control.pid.PIDController`).

    Defaults: PX4's multicopter defaults (:data:`PX4_DEFAULTS`). The position and velocity gains
    are in physical units and carry over unchanged (the hover thrust is the S500's own,
    :attr:`VehicleParams.hover_throttle`, PX4's MPC_THR_HOVER); the rate gains, which map to a
    normalised torque, are scaled by :data:`RATE_SCALE` so that the rate loops of the S500 have
    the loop gain they have on PX4's reference X500. One departure, tuned in this project's
    closed loop: MPC_XY_VEL_P_ACC 1.8 -> 2.5 (:data:`XY_VEL_P_S500`). PX4 feeds its position
    loop through a jerk-limited trajectory generator; the paper's step tests (and the PSO cost)
    apply raw steps, under which the default leaves a 13 % overshoot and an integrator tail that
    is still 3.5 % off after 5 s (a 0.5 m X step on the analytic plant); 2.5 gives 4.5 % and
    settles (2 %) in 2.5 s, with the other PX4 gains unchanged.
    """

    KIND: ClassVar[str] = "pid"

    xy_p: np.ndarray = gain(PX4_DEFAULTS["MPC_XY_P"], 0.05, 5.0, "1/s",
                            "MPC_XY_P: horizontal position P", "PID: xy_p > 0")
    xy_vel_p: np.ndarray = gain(XY_VEL_P_S500, 0.1, 10.0, "1/s",
                                "MPC_XY_VEL_P_ACC: horizontal velocity P (PX4 1.8, see above)",
                                "PID: xy_vel_p > 0")
    xy_vel_i: np.ndarray = gain(PX4_DEFAULTS["MPC_XY_VEL_I_ACC"], 0.0, 5.0, "1/s^2",
                                "MPC_XY_VEL_I_ACC: horizontal velocity I", "PID: xy_vel_i >= 0",
                                scale="lin")
    xy_vel_d: np.ndarray = gain(PX4_DEFAULTS["MPC_XY_VEL_D_ACC"], 0.0, 2.0, "1",
                                "MPC_XY_VEL_D_ACC: horizontal velocity D (on measurement)",
                                "PID: xy_vel_d >= 0", scale="lin")
    z_p: np.ndarray = gain(PX4_DEFAULTS["MPC_Z_P"], 0.05, 5.0, "1/s",
                           "MPC_Z_P: vertical position P", "PID: z_p > 0")
    z_vel_p: np.ndarray = gain(PX4_DEFAULTS["MPC_Z_VEL_P_ACC"], 0.1, 20.0, "1/s",
                               "MPC_Z_VEL_P_ACC: vertical velocity P", "PID: z_vel_p > 0")
    z_vel_i: np.ndarray = gain(PX4_DEFAULTS["MPC_Z_VEL_I_ACC"], 0.0, 10.0, "1/s^2",
                               "MPC_Z_VEL_I_ACC: vertical velocity I", "PID: z_vel_i >= 0",
                               scale="lin")
    z_vel_d: np.ndarray = gain(PX4_DEFAULTS["MPC_Z_VEL_D_ACC"], 0.0, 2.0, "1",
                               "MPC_Z_VEL_D_ACC: vertical velocity D (on measurement)",
                               "PID: z_vel_d >= 0", scale="lin")
    att_p: np.ndarray = gain((PX4_DEFAULTS["MC_ROLL_P"], PX4_DEFAULTS["MC_PITCH_P"],
                              PX4_DEFAULTS["MC_YAW_P"]), 0.2, 20.0, "1/s",
                             "MC_ROLL_P, MC_PITCH_P, MC_YAW_P: attitude P", "PID: att_p > 0")
    rate_p: np.ndarray = gain(_px4_rate("P"), 1e-3, 1.0, "1 per rad/s",
                              "MC_*RATE_P scaled by RATE_SCALE: rate P (roll, pitch, yaw)",
                              "PID: rate_p > 0")
    rate_i: np.ndarray = gain(_px4_rate("I"), 0.0, 2.0, "1 per rad",
                              "MC_*RATE_I scaled: rate I", "PID: rate_i >= 0", scale="lin")
    rate_d: np.ndarray = gain(_px4_rate("D"), 0.0, 0.05, "1 per rad/s^2",
                              "MC_*RATE_D scaled: rate D on measurement", "PID: rate_d >= 0",
                              scale="lin")
    yaw_weight: float = _param(PX4_DEFAULTS["MC_YAW_WEIGHT"], "1",
                               "MC_YAW_WEIGHT: yaw share of the attitude error (PX4)")
    rate_int_lim: tuple[float, float, float] = _param(
        (PX4_DEFAULTS["MC_RR_INT_LIM"] * RATE_SCALE[0], PX4_DEFAULTS["MC_RR_INT_LIM"]
         * RATE_SCALE[1], PX4_DEFAULTS["MC_YR_INT_LIM"] * RATE_SCALE[2]),
        "1 (tau)", "MC_RR/PR/YR_INT_LIM scaled: rate-integrator limits (normalised torque)")
    vel_int_lim: tuple[float, float, float] = _param(
        (3.0, 3.0, 6.0), "m/s^2", "velocity-integrator limits (x, y, z) in acceleration")
    vel_max: tuple[float, float, float] = _param(
        (12.0, 12.0, 3.0), "m/s", "MPC_XY_VEL_MAX, MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP")
    rate_max: tuple[float, float, float] = _param(
        (math.radians(220.0), math.radians(220.0), math.radians(200.0)), "rad/s",
        "MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX")
    vehicle: VehicleParams = field(default=S500, metadata={"gain": False})

    _SETTING_RANGES: ClassVar[dict[str, tuple[float, float | None, bool]]] = {
        # name -> (low, high, low excluded): PX4's documented ranges, 0 excluded where the
        # controller divides by the setting or a zero limit would stop the vehicle
        "yaw_weight": (0.0, 1.0, True),
        "rate_int_lim": (0.0, None, False),
        "vel_int_lim": (0.0, None, False),
        "vel_max": (0.0, None, True),
        "rate_max": (0.0, None, True),
    }

    def _check_extra(self) -> None:
        """The fixed settings: ``yaw_weight`` in (0, 1] (PX4's MC_YAW_WEIGHT; the yaw gain is
        divided by it), ``rate_int_lim`` and ``vel_int_lim`` three finite numbers >= 0,
        ``vel_max`` and ``rate_max`` three finite numbers > 0 (ValueError or TypeError naming
        the field)."""
        if not isinstance(self.vehicle, VehicleParams):
            raise ArgumentTypeError(f"PIDGains.vehicle must be a VehicleParams, got "
                                    f"{self.vehicle!r}")
        for name, (low, high, low_open) in self._SETTING_RANGES.items():
            raw = getattr(self, name)
            label = f"PIDGains.{name}"
            if name == "yaw_weight":
                object.__setattr__(self, name, finite_float(label, raw, low, high,
                                                            low_open=low_open))
                continue
            vec = finite_vector(label, raw, (3,), low=low, low_open=low_open)
            object.__setattr__(self, name, tuple(float(v) for v in vec))
