"""Compiled per-tick kernels (numba) behind the batched numpy classes.

The plants, sensors, wind fields and controllers keep their vectorised numpy code as the
*reference implementation* (readable, one array operation per equation). Their hot per-tick
paths also exist as numba kernels in this package: plain loops over the vehicle axis N, one
vehicle's arithmetic at a time, so that

* N = 1 costs a few microseconds instead of hundreds of small numpy calls (the per-call
  overhead that dominated every layer, ``benchmarks/README.md``);
* a vehicle's numbers do not depend on N or on its place in the batch (no BLAS path choice,
  no pairwise-summation layout), bit for bit;
* large N runs at memory speed without temporaries.

The kernels are on by default. ``QUADSMC_KERNELS=numpy`` in the environment selects the
reference path instead (read when an object is constructed); the tests check that both paths
agree (``tests/test_kernels_*.py``: bit for bit where the operations allow, to rounding
elsewhere).

Kernels that loop over vehicles call only helpers taking plain numbers: a helper taking arrays
pays numba's reference counting on every call, which measured up to 45 % of a kernel's time.

Every kernel is compiled with :func:`njit`: ``cache=True`` (compiled once per installation, in
``__pycache__``), ``error_model="numpy"`` (a division by zero gives inf/nan as in numpy instead
of raising), no ``fastmath`` (IEEE semantics; results reproducible across runs and processes).
numba's cache keys a kernel on its own source file only: after editing a kernel module that
others call (``streams``, ``world``, ``mujoco``, ``control`` are called from ``tick``), delete
``quadsmc_gym/kernels/__pycache__`` so that the callers recompile.

Modules: ``analytic`` (the analytic plant's tick), ``mujoco`` (the MuJoCo plant around
``mj_step`` and the envs' bookkeeping), ``world`` and ``streams`` (sensors, fan, turbulence,
random streams), ``control`` (SMC + DOB, PID, mixers), ``motors`` (the command check),
``native`` (``mj_step`` and numpy's own ``exp``/``log``/``tanh`` loops called from a kernel) and
``tick`` (a whole single-env MuJoCo tick in one call, ``quadsmc_gym/envs/fused.py``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar


__all__ = ["KERNELS_ENV", "inline", "kernels_enabled", "njit"]

KERNELS_ENV = "QUADSMC_KERNELS"
"""Environment variable: ``numba`` (default) or ``numpy`` (the reference path)."""
_ALLOWED = ("numba", "numpy")

F = TypeVar("F", bound=Callable[..., Any])


def kernels_enabled() -> bool:
    """True unless ``QUADSMC_KERNELS=numpy``; any other value than the two allowed raises."""
    v = os.environ.get(KERNELS_ENV, "numba").strip().lower() or "numba"
    if v not in _ALLOWED:
        raise ValueError(f"{KERNELS_ENV}={v!r}; allowed: {', '.join(_ALLOWED)}")
    return v == "numba"


from quadsmc_gym.jit import inline, njit  # noqa: E402  (moved; this package is being dissolved)
