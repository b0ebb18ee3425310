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

Compositions (the closed-loop driver's programs, :mod:`quadsmc_gym.closed_loop`) are closures
over the components' compiled functions. numba keys a cached closure on the pickle of its cell
contents, and a compiled function pickles with a random per-process identity, so without help
every process would compile each composition again (seconds) and add new files to the cache.
:func:`njit` therefore gives each compiled function an identity derived from its module,
qualified name, bytecode and (for a closure) its cells: the same composition has the same key
in every process and is loaded from the cache.
"""

from __future__ import annotations

import functools
import hashlib
import os
import uuid
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import numba
import numpy as np
from numba.experimental import structref

__all__ = ["Kernel", "bundle", "inline", "njit"]

F = TypeVar("F", bound=Callable[..., Any])


def _record_views(a: Any) -> Any:
    """``a`` with every structured array (also inside tuples and bundles) viewed as an
    ``np.recarray``, whose elements read their fields as attributes (``rec[i].name``), as numba's
    records do."""
    if isinstance(a, np.ndarray) and a.dtype.names is not None and not isinstance(a,
                                                                             np.recarray):
        return a.view(np.recarray)
    if isinstance(a, _PyBundle):
        return _PyBundle(_record_views(a.items))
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


_IDENTITY = uuid.UUID("5b2f7a4e-9c1d-4e8a-b6f3-2d0c8e1a7f49")  # this package's namespace


def _stable_identity(dispatcher: Any, fn: Callable[..., Any]) -> Any:
    """Give ``dispatcher`` (of ``fn``) a process-independent identity (module docstring):
    a UUID of the module, qualified name, bytecode, source file stamp (modification time and
    size, as numba stamps its cache) and pickled closure cells, so that editing a component's
    file also renews the compositions over it. Where numba offers no way to set it, the
    dispatcher keeps its random one (a cache miss, not an error)."""
    set_uuid = getattr(dispatcher, "_set_uuid", None)
    if set_uuid is None:
        return dispatcher
    code = fn.__code__
    try:
        st = os.stat(code.co_filename)
        stamp = f"{st.st_mtime_ns}:{st.st_size}"
    except OSError:
        stamp = ""
    h = hashlib.sha256(f"{fn.__module__}:{fn.__qualname__}:{stamp}".encode())
    h.update(code.co_code)
    if fn.__closure__ is not None:
        from numba.core.serialize import dumps

        h.update(dumps(tuple(c.cell_contents for c in fn.__closure__)))
    try:
        set_uuid(str(uuid.uuid5(_IDENTITY, h.hexdigest())))
    except AssertionError:  # numba already drew one
        pass
    return dispatcher


def njit(fn: F) -> F:
    """``numba.njit`` with this package's settings (module docstring)."""
    if numba.config.DISABLE_JIT:
        return _python(fn)
    return _stable_identity(
        numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=False)(fn), fn)


def inline(fn: F) -> F:
    """A helper inlined into its compiled callers at numba IR level (:func:`njit`'s settings plus
    ``inline="always"``): a called helper taking arrays would otherwise cost a reference-count
    pair per call, which is measurable inside a loop over vehicles."""
    if numba.config.DISABLE_JIT:
        return _python(fn)
    return _stable_identity(numba.njit(cache=True, nogil=True, error_model="numpy",
                                       fastmath=False, inline="always")(fn), fn)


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


# ----------------------------------------------------------------------------- bundles
# numba unboxes each array argument of a call from Python separately (about 0.1 us each), so a
# program called once per tick with its ~40 arrays spends 4-7 us in the call alone. A bundle is
# the arrays of one flight (or one env episode) boxed once, as one numba StructRef: the program
# takes the bundle and unpacks ``bundle.items`` by name on its first line, at no cost in
# compiled code. The bundle holds references to its arrays (they stay alive and are updated in
# place through it).


@structref.register
class BundleType(numba.types.StructRef):
    """numba's type of a :class:`Bundle`: the type of its ``items`` tuple."""

    def preprocess_fields(self, fields: Any) -> Any:
        return tuple((name, numba.types.unliteral(t)) for name, t in fields)


class Bundle(structref.StructRefProxy):
    """A tuple of arrays and scalars, ``items``, boxed once for compiled programs (section
    comment above). Made by :func:`bundle`."""


structref.define_proxy(Bundle, BundleType, ["items"])


class _PyBundle:
    """A bundle under ``NUMBA_DISABLE_JIT=1``: the same ``items`` attribute."""

    __slots__ = ("items",)

    def __init__(self, items: tuple[Any, ...]) -> None:
        self.items = items


@numba.njit(cache=True)
def _new_bundle(items):  # type: ignore[no-untyped-def]
    return Bundle(items)


def bundle(*items: Any) -> Any:
    """``items`` (arrays, records, scalars, tuples of them) as one argument of a compiled program,
    which reads them with ``a, b, ... = arg.items``. Build it once per flight or episode, not
    per call (a build costs about as much as passing the items one by one)."""
    if numba.config.DISABLE_JIT:
        return _PyBundle(items)
    return _new_bundle(items)
