"""numba compilation settings of the package: every per-tick computation is compiled with these.

Each concept's module (the SMC law in ``control/smc.py``, the observer in
``control/observer.py``, the plant's tick in ``plant/``, the sensors in ``world/sensors.py``, ...)
writes its per-tick arithmetic once, as plain loops over the vehicle axis N decorated with
:func:`njit`. There is no second (numpy) implementation: ``NUMBA_DISABLE_JIT=1`` in the
environment runs the same functions as plain Python, for debugging with pdb or coverage.

Settings: ``cache=True`` (compiled once per installation, in ``__pycache__``; numba keys a cached
function on its own source file, so after editing a module that others call, delete the callers'
``__pycache__`` or ``NUMBA_CACHE_DIR``), ``nogil=True``, ``error_model="numpy"`` (a division by
zero gives inf/nan, as numpy does, instead of raising), no ``fastmath`` (IEEE semantics: results
are reproducible across runs and processes).

A vehicle's numbers never depend on N or on its row in the batch: the loops run one vehicle at a
time, with no BLAS product or pairwise sum across vehicles.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import numba
import numpy as np

__all__ = ["Kernel", "inline", "njit"]

F = TypeVar("F", bound=Callable[..., Any])


def _record_views(a: Any) -> Any:
    """``a`` with every structured array (also inside tuples) viewed as an ``np.recarray``, whose
    elements read their fields as attributes (``rec[i].name``), as numba's records do."""
    if isinstance(a, np.ndarray) and a.dtype.names is not None and not isinstance(a,
                                                                             np.recarray):
        return a.view(np.recarray)
    if isinstance(a, tuple):
        return tuple(_record_views(x) for x in a)
    return a


def _python(fn: F) -> F:
    """``NUMBA_DISABLE_JIT=1``: ``fn`` runs as Python, its record arguments as recarray views
    (integer wrap-around, which the random streams rely on, without numpy's overflow warning)."""

    @functools.wraps(fn)
    def call(*args: Any) -> Any:
        with np.errstate(over="ignore"):
            return fn(*(_record_views(a) for a in args))

    call.py_func = fn  # type: ignore[attr-defined]
    return call  # type: ignore[return-value]


def njit(fn: F) -> F:
    """``numba.njit`` with this package's settings (module docstring)."""
    if numba.config.DISABLE_JIT:
        return _python(fn)
    return numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=False)(fn)


def inline(fn: F) -> F:
    """A helper inlined into its compiled callers at numba IR level (:func:`njit`'s settings plus
    ``inline="always"``): a called helper taking arrays would otherwise cost a reference-count
    pair per call, which is measurable inside a loop over vehicles."""
    if numba.config.DISABLE_JIT:
        return _python(fn)
    return numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=False,
                      inline="always")(fn)


class Kernel(NamedTuple):
    """A component's per-tick compiled function and the arrays it works on.

    The closed-loop driver (:mod:`quadsmc_gym.closed_loop`) composes the kernels of a plant, its
    wind field, its sensors and a controller into one compiled tick, calling each ``fn`` with the
    tick's inputs followed by ``*args`` (the component's own records and buffers, updated in
    place). Each component documents its kernel's input convention; ``finish`` (if any) is
    called with the last tick's outputs once the driver is done, so that the component's Python
    state (e.g. a controller's ``status()``) is what ``n`` calls of its public method would have
    left.
    """

    fn: Callable[..., Any]
    args: tuple[Any, ...]
    finish: Callable[..., None] | None = None
