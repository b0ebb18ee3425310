"""Compiled kernels of the per-vehicle counter-based random streams (random_streams.py).

The same integer arithmetic and float transforms as the numpy reference, one vehicle (row) at a
time, so every word, uniform and normal is bit-identical to the reference:

* word j of the stream with key K is ``mix64(K + (j + 1) G)`` in wrap-around uint64 arithmetic
  (:func:`word`), the uniform ``((w >> 11) + 0.5) 2^-53`` (:func:`unit`);
* Box-Muller normals ``sqrt(-2 ln u1) (cos, sin)(2 pi u2)`` with the angle table of the
  reference (:func:`circle_times`: the same +, *, floor in the same order as
  ``random_streams._unit_circle``; LLVM does not contract them into fused multiply-adds without
  fastmath, and its vectorised loops do the same IEEE operations per element).

The one float transform that cannot be reproduced in a kernel is the logarithm: numpy's float64
``log`` is its own SIMD implementation on x86-64 with AVX-512 (SVML), which differs from libm's
``log`` (what a kernel calls) by one ulp in about 0.35 % of arguments. The normals are therefore
drawn in three steps: :func:`radius_uniforms` writes the radius uniforms, the caller applies
``np.log`` in place (elementwise, so a vehicle's value does not depend on the batch), and
:func:`box_muller` (or a fused per-tick kernel calling :func:`normal_block`) finishes. The
square root is IEEE-exact in both.

Row selections arrive as int64 index arrays (negative indices count from the end, as in numpy);
a row listed twice draws the same words twice and advances its counter once (numpy's fancy
assignment semantics, as in the reference).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from quadsmc_gym.kernels import inline, njit
from quadsmc_gym.random_streams import (
    _COS_TAB,
    _GOLDEN,
    _M1,
    _M2,
    _REM_SCALE,
    _S11,
    _S27,
    _S30,
    _S31,
    _SIN_TAB,
    _TABLE_SIZE,
    _U53,
)

__all__ = ["box_muller", "circle_times", "inline", "mix64", "normal_block", "radius_uniforms",
           "uniforms", "unit", "word", "words"]

F = TypeVar("F", bound=Callable[..., Any])


# module-level copies become compile-time constants of the kernels
GOLDEN, M1, M2 = _GOLDEN, _M1, _M2
S11, S27, S30, S31 = _S11, _S27, _S30, _S31
U53 = float(_U53)
TABLE = float(_TABLE_SIZE)
REM_SCALE = float(_REM_SCALE)
COS_TAB = np.ascontiguousarray(_COS_TAB, dtype=np.float64)
SIN_TAB = np.ascontiguousarray(_SIN_TAB, dtype=np.float64)
C120 = 1.0 / 120.0
C6 = 1.0 / 6.0
C24 = 1.0 / 24.0


@inline
def mix64(z):  # type: ignore[no-untyped-def]
    """SplitMix64's Mix13 finaliser of one uint64."""
    z = (z ^ (z >> S30)) * M1
    z = (z ^ (z >> S27)) * M2
    return z ^ (z >> S31)


@inline
def word(key, j):  # type: ignore[no-untyped-def]
    """Stream word with 1-based global index ``j`` (uint64): ``mix64(j G + key)``."""
    return mix64(j * GOLDEN + key)


@inline
def unit(w):  # type: ignore[no-untyped-def]
    """53-bit uniform in (0, 1) from a uint64 word."""
    u = np.float64(np.int64(w >> S11))
    u += 0.5
    u *= U53
    return u


@njit
def radius_uniforms(keys, counters, rows, u):  # type: ignore[no-untyped-def]
    """u[i, j] = uniform of word j of stream rows[i] (counters not advanced); u (R, m)."""
    n = keys.shape[0]
    for i in range(u.shape[0]):
        r = rows[i]
        if r < 0:
            r += n
        key = keys[r]
        c = counters[r]
        for j in range(u.shape[1]):
            u[i, j] = unit(word(key, c + np.uint64(j + 1)))


@inline
def circle_times(u, rad):  # type: ignore[no-untyped-def]
    """(cos, sin)(2 pi u) * rad: ``random_streams._unit_circle``'s table and polynomials, op for
    op, times the radius (in a plain loop over pairs this vectorises, with gathers)."""
    y = u * TABLE
    a = math.floor(y)
    d = (y - a) * REM_SCALE
    idx = np.int64(a)
    d2 = d * d
    sd = (((d2 * C120 - C6) * d2) + 1.0) * d
    cd = ((d2 * C24 - 0.5) * d2) + 1.0
    ca = COS_TAB[idx]
    sa = SIN_TAB[idx]
    return (ca * cd - sa * sd) * rad, (sa * cd + ca * sd) * rad


@njit
def normal_block(keys, counters, rows, log_u, zc, zs):  # type: ignore[no-untyped-def]
    """The normals of a draw of 2m words per row (counters not advanced): zc[i, j] = normal j
    (r_j cos theta_j), zs[i, j] = normal m + j (r_j sin theta_j), from log_u (R, m) = log of
    the radius uniforms. Two passes of straight-line loops, which LLVM vectorises (the
    per-pair form does not): the angle uniforms, then the table, the polynomials and sqrt."""
    n = keys.shape[0]
    nr = log_u.shape[0]
    m = log_u.shape[1]
    for i in range(nr):
        r = rows[i]
        if r < 0:
            r += n
        key = keys[r]
        base = counters[r] + np.uint64(m + 1)
        for j in range(m):
            zc[i, j] = unit(word(key, base + np.uint64(j)))
    for i in range(nr):
        for j in range(m):
            zc[i, j], zs[i, j] = circle_times(zc[i, j], math.sqrt(log_u[i, j] * -2.0))


@njit
def box_muller(keys, counters, rows, log_u, out):  # type: ignore[no-untyped-def]
    """Normals of the reference's layout into out (R, 2m) from log_u = log(radius uniforms)
    (R, m); advances the rows' counters by 2m."""
    n = keys.shape[0]
    m = log_u.shape[1]
    nr = log_u.shape[0]
    zc = np.empty((nr, m))
    zs = np.empty((nr, m))
    normal_block(keys, counters, rows, log_u, zc, zs)
    new = np.empty(nr, dtype=np.uint64)
    for i in range(nr):
        r = rows[i]
        if r < 0:
            r += n
        for j in range(m):
            out[i, j] = zc[i, j]
            out[i, m + j] = zs[i, j]
        new[i] = counters[r] + np.uint64(2 * m)
    for i in range(nr):
        r = rows[i]
        if r < 0:
            r += n
        counters[r] = new[i]


@njit
def words(keys, counters, rows, out):  # type: ignore[no-untyped-def]
    """out[i, j] = word j of stream rows[i]; advances the counters by out.shape[1]."""
    n = keys.shape[0]
    k = out.shape[1]
    nr = out.shape[0]
    new = np.empty(nr, dtype=np.uint64)
    for i in range(nr):
        r = rows[i]
        if r < 0:
            r += n
        key = keys[r]
        c = counters[r]
        for j in range(k):
            out[i, j] = word(key, c + np.uint64(j + 1))
        new[i] = c + np.uint64(k)
    for i in range(nr):
        r = rows[i]
        if r < 0:
            r += n
        counters[r] = new[i]


@njit
def uniforms(keys, counters, rows, out):  # type: ignore[no-untyped-def]
    """out[i, j] = uniform of word j of stream rows[i]; advances the counters by out.shape[1]."""
    n = keys.shape[0]
    k = out.shape[1]
    nr = out.shape[0]
    new = np.empty(nr, dtype=np.uint64)
    for i in range(nr):
        r = rows[i]
        if r < 0:
            r += n
        key = keys[r]
        c = counters[r]
        for j in range(k):
            out[i, j] = unit(word(key, c + np.uint64(j + 1)))
        new[i] = c + np.uint64(k)
    for i in range(nr):
        r = rows[i]
        if r < 0:
            r += n
        counters[r] = new[i]
