"""Native entry points a compiled kernel calls directly: MuJoCo's ``mj_step`` and numpy's own
float64 ``exp`` / ``log`` / ``tanh`` inner loops, plus views of arrays held by address.

Why: a kernel that runs a whole env tick (:mod:`quadsmc_gym.kernels.tick`) must step the physics
and apply numpy's transcendental functions without returning to Python. numpy's float64
``exp``, ``log`` and ``tanh`` are its own SIMD (SVML) implementations on x86-64, which differ
from libm's in the last bit for some arguments (see :mod:`quadsmc_gym.kernels.world`); calling
the very loop numpy dispatches to keeps the kernels' numbers bit-identical to the reference.

Everything here passes through plain integers (addresses), never through numba's ctypes
support: a ctypes function baked into a kernel is a per-process constant, so the kernel could
not be cached on disk (``cache=True``). The addresses are looked up at run time and travel in an
address table (:class:`AddressTable`) the caller keeps alive together with every array it names.

* :func:`mj_step_address`: ``mj_step`` of the ``libmujoco`` the ``mujoco`` package loaded;
  ``MjModel._address`` / ``MjData._address`` are the struct pointers it takes. Called this way
  it behaves as through the binding (warnings land in ``MjData.warning``), except that a fatal
  ``mju_error`` (a corrupt model, not a diverging flight) would abort the process instead of
  raising; the env only calls it on the model and data the plant built.
* :func:`unary_loop_address`: the ``d->d`` inner loop of a numpy ufunc, read from the public
  ``PyUFuncObject`` layout (``numpy/ufuncobject.h``) and checked: the type table must list
  (double, double) at that index, and the loop must reproduce the ufunc bit for bit on a probe
  set spanning its domain (:func:`native_loops`). Anything unexpected gives None, and callers
  keep to their phased path.
"""

from __future__ import annotations

import ctypes
import functools
import os
from typing import Any

import numpy as np
from llvmlite import ir
from numba import carray, types
from numba.extending import intrinsic

from quadsmc_gym.kernels import inline, njit

__all__ = [
    "AddressTable",
    "call_mj_step",
    "call_unary",
    "f64_1d",
    "f64_2d",
    "f64_3d",
    "i64_1d",
    "mj_step_address",
    "native_loops",
    "u64_1d",
    "unary_loop_address",
]

# PyUFuncObject (numpy/ufuncobject.h, stable since numpy 1.x): PyObject_HEAD, then
# int nin, nout, nargs, identity; PyUFuncGenericFunction *functions; void **data; int ntypes;
# int reserved1; const char *name; char *types; ...
_HEAD = ctypes.sizeof(ctypes.c_ssize_t) + ctypes.sizeof(ctypes.c_void_p)
_OFF_NIN = _HEAD
_OFF_NOUT = _HEAD + 4
_OFF_FUNCTIONS = _HEAD + 16
_OFF_NTYPES = _OFF_FUNCTIONS + 2 * ctypes.sizeof(ctypes.c_void_p)
_OFF_TYPES = _OFF_NTYPES + 8 + ctypes.sizeof(ctypes.c_void_p)
_NPY_DOUBLE = np.dtype(np.float64).num


def unary_loop_address(ufunc: np.ufunc) -> int | None:
    """Address of ``ufunc``'s float64 -> float64 inner loop (``void loop(char **args,
    npy_intp const *dims, npy_intp const *steps, void *data)``), or None if the object does not
    look as expected (a numpy whose ufunc struct changed)."""
    if not isinstance(ufunc, np.ufunc) or ufunc.nin != 1 or ufunc.nout != 1:
        return None
    try:
        k = ufunc.types.index("d->d")
    except ValueError:
        return None
    base = id(ufunc)
    nin = ctypes.c_int.from_address(base + _OFF_NIN).value
    nout = ctypes.c_int.from_address(base + _OFF_NOUT).value
    ntypes = ctypes.c_int.from_address(base + _OFF_NTYPES).value
    if (nin, nout, ntypes) != (1, 1, ufunc.ntypes):
        return None
    types_ptr = ctypes.c_void_p.from_address(base + _OFF_TYPES).value
    functions = ctypes.c_void_p.from_address(base + _OFF_FUNCTIONS).value
    if not types_ptr or not functions:
        return None
    sig = ctypes.string_at(types_ptr + 2 * k, 2)
    if sig != bytes([_NPY_DOUBLE, _NPY_DOUBLE]):
        return None
    fn = ctypes.c_void_p.from_address(functions + k * ctypes.sizeof(ctypes.c_void_p)).value
    return int(fn) if fn else None


@functools.cache
def mj_step_address() -> int | None:
    """Address of ``mj_step(const mjModel*, mjData*)`` in the MuJoCo library the ``mujoco``
    package loaded (the same handle: ``dlopen`` of a loaded path returns it), or None."""
    import mujoco

    folder = os.path.dirname(mujoco.__file__)
    names = sorted(f for f in os.listdir(folder)
                   if f.startswith("libmujoco.so") or (f.endswith(".dylib") and "mujoco" in f)
                   or f == "mujoco.dll")
    for name in names:
        try:
            lib = ctypes.CDLL(os.path.join(folder, name))
            return int(ctypes.cast(lib.mj_step, ctypes.c_void_p).value or 0) or None
        except (OSError, AttributeError):
            continue
    return None


# ------------------------------------------------------------------ intrinsics
_I8P = ir.IntType(8).as_pointer()


@intrinsic
def call_mj_step(typingctx: Any, fn: Any, model: Any, data: Any) -> Any:
    """``mj_step(model, data)`` through the function address ``fn`` (all int64)."""
    if not all(isinstance(a, types.Integer) for a in (fn, model, data)):
        return None
    sig = types.void(fn, model, data)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_loop(typingctx: Any, fn: Any, args: Any, dims: Any, steps: Any) -> Any:
    """A numpy inner loop ``fn(args, dims, steps, NULL)`` (all int64 addresses)."""
    if not all(isinstance(a, types.Integer) for a in (fn, args, dims, steps)):
        return None
    sig = types.void(fn, args, dims, steps)

    def codegen(context: Any, builder: Any, signature: Any, a: Any) -> Any:
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P, _I8P, _I8P])
        f = builder.inttoptr(a[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(a[1], _I8P), builder.inttoptr(a[2], _I8P),
                         builder.inttoptr(a[3], _I8P), ir.Constant(_I8P, None)])
        return context.get_dummy_value()

    return sig, codegen


def _pointer_intrinsic(dtype: Any) -> Any:
    @intrinsic
    def as_pointer(typingctx: Any, addr: Any) -> Any:
        if not isinstance(addr, types.Integer):
            return None
        sig = types.CPointer(dtype)(addr)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return as_pointer


_f64_ptr = _pointer_intrinsic(types.float64)
_i64_ptr = _pointer_intrinsic(types.int64)
_u64_ptr = _pointer_intrinsic(types.uint64)


@njit
def call_unary(fn: int, x: np.ndarray, scratch: np.ndarray) -> None:
    """Apply the inner loop ``fn`` to the C-contiguous float64 array ``x`` in place
    (``scratch``: int64 (5,) for the loop's argument, size and stride arrays)."""
    scratch[0] = x.ctypes.data
    scratch[1] = x.ctypes.data
    scratch[2] = x.size
    scratch[3] = 8
    scratch[4] = 8
    base = scratch.ctypes.data
    _call_loop(fn, base, base + 16, base + 24)


# views of table slots: the table's rows are (address, d0, d1, d2)


@inline
def f64_1d(tab: np.ndarray, k: int) -> np.ndarray:
    """Slot ``k`` as a float64 1-D C array."""
    return carray(_f64_ptr(tab[k, 0]), (tab[k, 1],))


@inline
def f64_2d(tab: np.ndarray, k: int) -> np.ndarray:
    """Slot ``k`` as a float64 2-D C array."""
    return carray(_f64_ptr(tab[k, 0]), (tab[k, 1], tab[k, 2]))


@inline
def f64_3d(tab: np.ndarray, k: int) -> np.ndarray:
    """Slot ``k`` as a float64 3-D C array."""
    return carray(_f64_ptr(tab[k, 0]), (tab[k, 1], tab[k, 2], tab[k, 3]))


@inline
def i64_1d(tab: np.ndarray, k: int) -> np.ndarray:
    """Slot ``k`` as an int64 1-D C array."""
    return carray(_i64_ptr(tab[k, 0]), (tab[k, 1],))


@inline
def u64_1d(tab: np.ndarray, k: int) -> np.ndarray:
    """Slot ``k`` as a uint64 1-D C array."""
    return carray(_u64_ptr(tab[k, 0]), (tab[k, 1],))


class AddressTable:
    """Rows ``(address, d0, d1, d2)`` (int64) naming C-contiguous arrays for a kernel, in slot
    order; the table keeps every array it names alive (so an address never dangles).

    >>> t = AddressTable(["a", "b"]); t.put("a", np.zeros(3)); t.put("b", np.zeros((2, 2)))
    """

    _KINDS: frozenset = frozenset(np.dtype(t) for t in (np.float64, np.int64, np.uint64))

    def __init__(self, slots: list[str] | tuple[str, ...]) -> None:
        self.slots = tuple(slots)
        self._index = {s: i for i, s in enumerate(self.slots)}
        self.rows = np.zeros((len(self.slots), 4), dtype=np.int64)
        self.arrays: list[Any] = [None] * len(self.slots)

    def put(self, slot: str, a: np.ndarray) -> None:
        """Name array ``a`` (C-contiguous, at most 3-D) in ``slot``."""
        if slot not in self._index:
            raise KeyError(f"unknown slot {slot!r}; allowed: {', '.join(self.slots)}")
        if not (isinstance(a, np.ndarray) and a.flags.c_contiguous and a.ndim <= 3
                and a.dtype in self._KINDS):
            raise ValueError(f"slot {slot!r} needs a C-contiguous float64/int64/uint64 "
                             f"array of at most 3 dimensions, got {type(a).__name__} "
                             f"{getattr(a, 'dtype', None)} {getattr(a, 'shape', None)}")
        k = self._index[slot]
        shape = list(a.shape) + [0] * (3 - a.ndim)
        self.rows[k] = (a.ctypes.data, *shape) if a.ndim else (a.ctypes.data, 1, 0, 0)
        self.arrays[k] = a

    def put_int(self, slot: str, value: int) -> None:
        """Store a plain integer (a function or struct address) in ``slot``'s first column."""
        k = self._index[slot]
        self.rows[k] = (int(value), 0, 0, 0)
        self.arrays[k] = value

    def missing(self) -> list[str]:
        """Slots nothing was put in."""
        return [s for s, a in zip(self.slots, self.arrays, strict=True) if a is None]


@functools.cache
def native_loops() -> tuple[int, int, int] | None:
    """The checked (exp, log, tanh) float64 loop addresses, or None where any is missing or does
    not reproduce numpy's ufunc bit for bit on a probe set (then the fused paths stay off)."""
    fns = [unary_loop_address(u) for u in (np.exp, np.log, np.tanh)]
    if any(f is None for f in fns):
        return None
    rng = np.random.default_rng(20261212)
    probes = [rng.uniform(-30.0, 5.0, 257), rng.uniform(1e-12, 1.0, 257),
              rng.uniform(-6.0, 6.0, 257)]
    scratch = np.zeros(5, dtype=np.int64)
    for fn, uf, x in zip(fns, (np.exp, np.log, np.tanh), probes, strict=True):
        for size in (1, 3, 8, 257):
            y = np.array(x[:size])
            call_unary(fn, y, scratch)
            if not np.array_equal(y, uf(x[:size])):
                return None
    return fns[0], fns[1], fns[2]
