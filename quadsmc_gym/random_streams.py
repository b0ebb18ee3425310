"""Per-vehicle, counter-based random streams that do not depend on the batch they sit in.

Why. A batch of N vehicles drawing its noise from one ``np.random.Generator`` makes vehicle i's
numbers depend on N and on the other rows (row i gets the draws after rows 0..i-1). Then a
vector env of 64 sub-envs cannot equal 64 single envs with the same seeds. Here every vehicle
owns a stream: a 64-bit **key** and a 64-bit **counter**. Its j-th 64-bit word is a pure
function of (key, j), so a vehicle's numbers are the same alone, in a batch of 1024, after its
neighbours were reset, or when it is moved to another row.

Generator. Word j of the stream with key K is the SplitMix64 output ``mix64(K + (j + 1) G)``,
``G = 0x9E3779B97F4A7C15`` (the golden-ratio increment) and ``mix64`` Stafford's "Mix13"
finaliser (the output function of SplitMix64; Steele, Lea & Flood 2014, "Fast splittable
pseudorandom number generators", OOPSLA). That is exactly the SplitMix64 sequence seeded with K,
evaluated at random access, in numpy uint64 arithmetic (wrap-around modulo 2^64 is intended).
Two vehicles' streams could only overlap if their keys differed by a multiple m G with |m| below
the number of words drawn; with keys drawn uniformly from 2^64 the chance for a pair is about
2 C / 2^64 for C words per stream (C = 10^8 words, about 5.5 hours of 250 Hz flight at 20 words
per tick: ~6e-6 for all 5e5 pairs of 1024 vehicles together).

Uniforms use the top 53 bits, ``u = ((w >> 11) + 0.5) 2^-53``, strictly inside (0, 1); normals
are Box-Muller pairs ``sqrt(-2 ln u1) (cos, sin)(2 pi u2)`` (tails to 8.6 sigma), the cosine
and sine built from a table with +, * and floor only (see ``_unit_circle``): no libm call whose
result could depend on the array's layout, and 3x faster than numpy's float64 sin/cos here.

Keys. :func:`seed_keys` turns a seed into N keys: an int / ``SeedSequence`` / None through
``np.random.SeedSequence(seed).generate_state(N, uint64)`` (prefix-consistent: the first key of
N equals the key of one vehicle), a ``Generator`` by drawing N uint64, and a sequence of N seeds
one per vehicle (vehicle i's key then depends on seed i only: the vector env's per-sub-env seeds).
:meth:`VehicleStreams.spawn` derives independent child streams (e.g. the room and the jet
turbulence of one wind field) by hashing the keys with the child's index, vectorised.

Every call works on all N rows (or a row subset) at once: no per-vehicle Python loop.

Implementation: the per-draw arithmetic is written once, as compiled functions
(:func:`quadsmc_gym.jit.njit`): :func:`word`, :func:`unit`, :func:`circle` and :func:`normals`
act on one vehicle and are inlined into the per-tick kernels of the world models (turbulence,
sensors), which draw from these streams inside their own compiled loops; :class:`VehicleStreams`
calls the array kernels :func:`draw_words`, :func:`draw_uniforms` and :func:`draw_normals`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from quadsmc_gym.jit import inline, njit

__all__ = ["VehicleStreams", "as_streams", "circle", "draw_normals", "draw_uniforms", "draw_words",
           "mix64", "normals", "seed_keys", "unit", "unit_circle", "word"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_SPAWN = np.uint64(0xD1B54A32D192ED03)  # odd constant separating child indices
_S30, _S27, _S31, _S11 = (np.uint64(k) for k in (30, 27, 31, 11))
_TWO_PI = 2.0 * np.pi
_U53 = 2.0**-53


# Angles for Box-Muller without libm's sin/cos: theta = 2 pi u with u a 53-bit uniform;
# y = 4096 u splits exactly into a table index a = floor(y) and a remainder,
# d = 2 pi (y - a) / 4096 in [0, 2 pi / 4096); cos / sin of a come from a table computed once and
# cos(a + d), sin(a + d) from the angle-sum identities with cos d = 1 - d^2/2 + d^4/24 and
# sin d = d - d^3/6 + d^5/120 (|d| < 1.6e-3: truncation errors < 1e-20). Only +, *, floor:
# exact IEEE operations (no fastmath, so no fused multiply-adds). Absolute error < 1e-15.
_TABLE_SIZE = 4096
_TABLE = float(_TABLE_SIZE)
_COS_TAB = np.cos(np.arange(_TABLE_SIZE) * (_TWO_PI / _TABLE_SIZE))
_SIN_TAB = np.sin(np.arange(_TABLE_SIZE) * (_TWO_PI / _TABLE_SIZE))
_REM_SCALE = _TWO_PI / _TABLE_SIZE
_C120, _C6, _C24 = 1.0 / 120.0, 1.0 / 6.0, 1.0 / 24.0


# ---------------------------------------------------------------------- one vehicle (inlined)
@inline
def _mix(z):  # type: ignore[no-untyped-def]
    """SplitMix64's Mix13 finaliser of one uint64 (wrap-around arithmetic)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@inline
def word(key, j):  # type: ignore[no-untyped-def]
    """Word of the stream ``key`` (uint64) with 1-based global index ``j`` (uint64):
    ``mix64(j G + key)``; word j of a stream whose counter is c has index c + j + 1."""
    return _mix(j * _GOLDEN + key)


@inline
def unit(w):  # type: ignore[no-untyped-def]
    """53-bit uniform in (0, 1) from a uint64 word: ``((w >> 11) + 0.5) 2^-53``."""
    u = np.float64(np.int64(w >> _S11))
    u += 0.5
    u *= _U53
    return u


@inline
def circle(u, rad):  # type: ignore[no-untyped-def]
    """``rad (cos, sin)(2 pi u)`` for a uniform u in (0, 1), from the angle table (above)."""
    y = u * _TABLE
    a = math.floor(y)
    d = (y - a) * _REM_SCALE
    idx = np.int64(a)
    d2 = d * d
    sd = (((d2 * _C120 - _C6) * d2) + 1.0) * d
    cd = ((d2 * _C24 - 0.5) * d2) + 1.0
    ca = _COS_TAB[idx]
    sa = _SIN_TAB[idx]
    return (ca * cd - sa * sd) * rad, (sa * cd + ca * sd) * rad


@inline
def normals(key, ctr, z):  # type: ignore[no-untyped-def]
    """The next 2m standard normals of one stream (key, counter ``ctr``) into z (2m,), m =
    len(z) // 2, counter *not* advanced (the caller adds 2m). Box-Muller: words 0..m-1 give the
    radii ``sqrt(-2 ln u)``, words m..2m-1 the angles ``2 pi u``; z[j] = r_j cos(theta_j),
    z[m + j] = r_j sin(theta_j)."""
    m = z.shape[0] // 2
    for j in range(m):
        rad = math.sqrt(math.log(unit(word(key, ctr + np.uint64(j + 1)))) * -2.0)
        z[j], z[m + j] = circle(unit(word(key, ctr + np.uint64(m + j + 1))), rad)


# ---------------------------------------------------------------------- arrays (from Python)
@njit
def _mix_array(x):  # type: ignore[no-untyped-def]
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = _mix(x[i])
    return out


@njit
def unit_circle(u):  # type: ignore[no-untyped-def]
    """(cos, sin)(2 pi u) of a 1-D float64 array of uniforms in [0, 1): two new arrays."""
    c = np.empty_like(u)
    s = np.empty_like(u)
    for i in range(u.shape[0]):
        c[i], s[i] = circle(u[i], 1.0)
    return c, s


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser (Mix13), elementwise on uint64 values; returns a new array (a
    uint64 scalar for a scalar)."""
    z = np.asarray(x, dtype=np.uint64)
    out = _mix_array(np.ascontiguousarray(z.reshape(-1)))
    return out[0] if z.ndim == 0 else out.reshape(z.shape)


@njit
def draw_words(keys, counters, rows, out):  # type: ignore[no-untyped-def]
    """out[i, j] = word j of stream rows[i] (int64 indices, negative from the end); advances the
    counters of those rows by out.shape[1] (a row listed twice draws the same words twice and
    advances once, as numpy's fancy assignment would)."""
    n = keys.shape[0]
    k = out.shape[1]
    new = np.empty(rows.shape[0], dtype=np.uint64)
    for i in range(rows.shape[0]):
        r = rows[i] + n if rows[i] < 0 else rows[i]
        for j in range(k):
            out[i, j] = word(keys[r], counters[r] + np.uint64(j + 1))
        new[i] = counters[r] + np.uint64(k)
    for i in range(rows.shape[0]):
        counters[rows[i] + n if rows[i] < 0 else rows[i]] = new[i]


@njit
def draw_uniforms(keys, counters, rows, out):  # type: ignore[no-untyped-def]
    """out[i, j] = uniform of word j of stream rows[i]; as :func:`draw_words`."""
    n = keys.shape[0]
    k = out.shape[1]
    new = np.empty(rows.shape[0], dtype=np.uint64)
    for i in range(rows.shape[0]):
        r = rows[i] + n if rows[i] < 0 else rows[i]
        for j in range(k):
            out[i, j] = unit(word(keys[r], counters[r] + np.uint64(j + 1)))
        new[i] = counters[r] + np.uint64(k)
    for i in range(rows.shape[0]):
        counters[rows[i] + n if rows[i] < 0 else rows[i]] = new[i]


@njit
def draw_normals(keys, counters, rows, out):  # type: ignore[no-untyped-def]
    """out[i] = the next 2m normals of stream rows[i] (:func:`normals`), out (R, 2m); advances
    those rows' counters by 2m (as :func:`draw_words`)."""
    n = keys.shape[0]
    m2 = out.shape[1]
    new = np.empty(rows.shape[0], dtype=np.uint64)
    for i in range(rows.shape[0]):
        r = rows[i] + n if rows[i] < 0 else rows[i]
        normals(keys[r], counters[r], out[i])
        new[i] = counters[r] + np.uint64(m2)
    for i in range(rows.shape[0]):
        counters[rows[i] + n if rows[i] < 0 else rows[i]] = new[i]


def _check_count(k: int) -> None:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise ValueError(f"k = {k!r} must be an integer >= 0")


def seed_keys(seed: Any, n: int) -> np.ndarray:
    """N stream keys (uint64, (n,)) from a seed.

    Args:
        seed: None (fresh OS entropy), an int, a ``np.random.SeedSequence``, a
            ``np.random.Generator`` (draws n uint64 from it), a :class:`VehicleStreams` of n rows
            (its keys), or a sequence (list, tuple, 1-D array) of n per-vehicle seeds of those
            kinds (key i from seed i alone).
        n: number of vehicles (>= 1).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r} must be an integer >= 1")
    n = int(n)
    if isinstance(seed, VehicleStreams):
        if seed.n != n:
            raise ValueError(f"VehicleStreams has {seed.n} rows, need {n}")
        return seed.keys
    if seed is None or isinstance(seed, (int, np.integer, np.random.SeedSequence)):
        if isinstance(seed, (bool, np.bool_)):
            raise ValueError(f"seed = {seed!r} must be an int, not a bool")
        if isinstance(seed, (int, np.integer)) and seed < 0:
            raise ValueError(f"seed = {seed!r} must be >= 0")
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(
            None if seed is None else int(seed))
        return ss.generate_state(n, np.uint64)
    if isinstance(seed, np.random.Generator):
        return seed.integers(0, np.iinfo(np.uint64).max, size=n, dtype=np.uint64,
                             endpoint=True)
    if isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, (str, bytes)):
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"got {len(seeds)} per-vehicle seeds, need {n}")
        return np.array([seed_keys(s, 1)[0] for s in seeds], dtype=np.uint64)
    raise ValueError(f"seed = {seed!r}; allowed: None, an int >= 0, a SeedSequence, a Generator, "
                     f"a VehicleStreams or a sequence of {n} of those")


def _rows(n: int, rows: Any) -> np.ndarray | slice:
    """Normalise a row selection (None, bool mask (n,), or int indices) for fancy indexing."""
    if rows is None:
        return slice(None)
    r = np.asarray(rows)
    if r.dtype == bool:
        if r.shape != (n,):
            raise ValueError(f"row mask must have shape ({n},), got {r.shape}")
        return np.flatnonzero(r)
    r = r.astype(np.intp, copy=False).reshape(-1)
    if r.size and (r.min() < -n or r.max() >= n):
        raise ValueError(f"row indices {r.tolist()} out of range for {n} rows")
    return r


class VehicleStreams:
    """N independent counter-based random streams, one per vehicle (see the module doc).

    Args:
        keys: stream keys, (N,) uint64.
        counters: words already drawn per stream, (N,) uint64 (default 0).
    """

    def __init__(self, keys: np.ndarray, counters: np.ndarray | None = None) -> None:
        k = np.array(keys, dtype=np.uint64, copy=True).reshape(-1)
        if k.size < 1:
            raise ValueError("VehicleStreams needs at least one key")
        self.keys = k
        if counters is None:
            self.counters = np.zeros(k.shape, dtype=np.uint64)
        else:
            c = np.array(counters, dtype=np.uint64, copy=True).reshape(-1)
            if c.shape != k.shape:
                raise ValueError(f"counters {c.shape} must match keys {k.shape}")
            self.counters = c
        self._all: np.ndarray | None = None  # int64 0..N-1 for the kernels (lazy)

    def _krows(self, rows: Any) -> np.ndarray:
        """A row selection as a contiguous int64 index array for the kernels."""
        if rows is not None:
            r = _rows(self.n, rows)
            if not isinstance(r, slice):
                return np.ascontiguousarray(r, dtype=np.int64)
        if self._all is None or self._all.shape[0] != self.keys.shape[0]:
            self._all = np.arange(self.keys.shape[0], dtype=np.int64)
        return self._all

    @classmethod
    def from_seed(cls, seed: Any, n: int) -> VehicleStreams:
        """Streams for ``n`` vehicles from any seed :func:`seed_keys` accepts."""
        if isinstance(seed, VehicleStreams):
            if seed.n != n:
                raise ValueError(f"VehicleStreams has {seed.n} rows, need {n}")
            return seed.copy()
        return cls(seed_keys(seed, n))

    @property
    def n(self) -> int:
        """Number of streams (vehicles)."""
        return int(self.keys.shape[0])

    def copy(self) -> VehicleStreams:
        """An independent copy (same keys and counters)."""
        return VehicleStreams(self.keys, self.counters)

    def spawn(self, child: int) -> VehicleStreams:
        """Child streams number ``child`` (>= 0): new keys hashed from (key, child), counters 0.

        Children of different indices, and children vs the parent, are independent streams.
        """
        if isinstance(child, bool) or not isinstance(child, (int, np.integer)) or child < 0:
            raise ValueError(f"child = {child!r} must be an integer >= 0")
        with np.errstate(over="ignore"):
            tag = mix64(np.uint64(child + 1) * _SPAWN)
        return VehicleStreams(mix64(self.keys ^ tag))

    def select(self, ids: Any) -> VehicleStreams:
        """The streams of rows ``ids`` (indices or bool mask), copied, in that order."""
        r = _rows(self.n, ids)
        return VehicleStreams(self.keys[r], self.counters[r])

    def reseed(self, ids: Any, keys: np.ndarray | VehicleStreams) -> None:
        """Restart rows ``ids`` with new ``keys`` (len(ids),) uint64 (counters 0), or take the
        keys *and* counters of a :class:`VehicleStreams` of len(ids) rows."""
        r = _rows(self.n, ids)
        m = len(self.keys[r])
        if isinstance(keys, VehicleStreams):
            if keys.n != m:
                raise ValueError(f"reseed of {m} rows got {keys.n} streams")
            self.keys[r] = keys.keys
            self.counters[r] = keys.counters
            return
        k = np.asarray(keys, dtype=np.uint64).reshape(-1)
        if k.shape != (m,):
            raise ValueError(f"reseed of {m} rows got {k.shape[0]} keys")
        self.keys[r] = k
        self.counters[r] = 0

    # ------------------------------------------------------------------ draws
    def words(self, k: int, rows: Any = None) -> np.ndarray:
        """The next ``k`` 64-bit words of each stream (rows: None = all, indices or bool mask),
        (rows, k) uint64; advances those rows' counters by k."""
        _check_count(k)
        r = self._krows(rows)
        out = np.empty((r.shape[0], k), dtype=np.uint64)
        draw_words(self.keys, self.counters, r, out)
        return out

    def uniform(self, k: int, rows: Any = None) -> np.ndarray:
        """``k`` uniforms in (0, 1) per stream, 53-bit resolution, (rows, k) float64; uses k
        words per stream."""
        _check_count(k)
        r = self._krows(rows)
        out = np.empty((r.shape[0], k))
        draw_uniforms(self.keys, self.counters, r, out)
        return out

    def normal(self, k: int, rows: Any = None) -> np.ndarray:
        """``k`` standard normals per stream, (rows, k) float64 (Box-Muller, :func:`normals`:
        with m = ceil(k / 2), normal j < m is ``r_j cos(theta_j)``, normal m + j is
        ``r_j sin(theta_j)``). Uses 2m words per stream (an odd k discards the last sine)."""
        _check_count(k)
        m = (k + 1) // 2
        r = self._krows(rows)
        out = np.empty((r.shape[0], 2 * m))
        draw_normals(self.keys, self.counters, r, out)
        return out[:, :k] if 2 * m != k else out

    def __repr__(self) -> str:
        return f"VehicleStreams(n={self.n})"


def as_streams(seed: Any, n: int) -> VehicleStreams:
    """``seed`` as :class:`VehicleStreams` of ``n`` rows (a VehicleStreams passes through,
    copied; anything else through :func:`seed_keys`)."""
    return VehicleStreams.from_seed(seed, n)
