"""numba compilation settings of the package: every per-tick computation is compiled with these.

Each concept's module (the SMC law in ``control/smc.py``, the observer in
``control/observer.py``, the plant's tick in ``plant/``, the sensors in ``world/sensors.py``, ...)
writes its per-tick arithmetic once, as plain loops over the vehicle axis N decorated with
:func:`njit`. There is no second (numpy) implementation: ``NUMBA_DISABLE_JIT=1`` in the
environment runs the same functions as plain Python, for debugging with pdb or coverage.

Settings: compiled once per source state and kept in a cache the package chooses
(:func:`cache_dir`, below), ``nogil=True``, ``error_model="numpy"`` (a division by zero gives
inf/nan, as numpy does, instead of raising), no ``fastmath`` (IEEE semantics: results are
reproducible across runs and processes).

The cache. numba keys a cached function on its own source file only, so a kernel that inlines or
calls another module's function (or reads its constants) would be loaded stale after that module
is edited. The package's kernels are therefore cached in a folder named by :func:`source_key`,
a hash of every package file that compiles code (imports ``njit`` or ``inline``) and of every
package file those import, transitively: editing any of them gives a new folder, so every
kernel is compiled again in the next process (a minute or two, once) instead of loaded stale;
editing a command (``cli.py``, ``paper/``, ``jobs/``) does not. :func:`cache_dir` is
``<root>/src-<source_key()>`` in the first writable root of ``$NUMBA_CACHE_DIR/quadsmc_gym``
(a fallback from it is announced), the package's ``__pycache__/numba``,
``$XDG_CACHE_HOME/quadsmc_gym/numba`` (else ``~/.cache/...``) and
``<tempdir>/quadsmc_gym-numba-<uid>`` (private to the user); where none can be written the
kernels are compiled without a cache, announced once (every process then compiles them again).
A root keeps the 8 most recently used source states; older ones unused for an hour are
removed.

A vehicle's numbers never depend on N or on its row in the batch: the loops run one vehicle at a
time, with no BLAS product or pairwise sum across vehicles.

Compositions (the closed-loop driver's programs, :mod:`quadsmc_gym.closed_loop`) are closures
over the components' compiled functions. numba keys a cached closure on the pickle of its cell
contents, and a compiled function pickles with a random per-process identity, so without help
every process would compile each composition again (seconds) and add new files to the cache.
:func:`njit` therefore gives each compiled function an identity derived from its module,
qualified name, bytecode, the source key and its file's hash and (for a closure) its cells: the
same composition has the same key in every process and is loaded from the cache.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import re
import shutil
import sys
import tempfile
import time
import uuid
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import numba
import numpy as np
from numba.core import caching
from numba.experimental import structref

__all__ = ["Kernel", "bundle", "cache_dir", "inline", "njit", "source_key"]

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


# ----------------------------------------------------------------------------- the source key
_PACKAGE = __name__.rpartition(".")[0]  # "quadsmc_gym"
_PKG_DIR = Path(__file__).resolve().parent

_IMPORTS_JIT = re.compile(rb"jit[ \t]+import[^\n]*\b(?:njit|inline)\b")
_CALLS_JIT = (b"jit.njit", b"jit.inline", b"numba.njit", b"numba.jit")
"""A package file compiles code if it imports ``njit``/``inline`` from this module or names
one of these."""
_FROM_IMPORT = re.compile(rb"from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]*(\([^)]*\)|[^\n]*)")
_IMPORT = re.compile(rb"import[ \t]+([^\n]*)")
# (the statements are found by their keyword, a literal that re scans for fast, and kept where
# it starts a line: a ``^`` anchor makes re try every position, 20x slower)


def _statements(pattern: re.Pattern[bytes], text: bytes) -> list[tuple[bytes, ...]]:
    """The groups of ``pattern``'s matches that start a line of ``text``."""
    out = []
    for m in pattern.finditer(text):
        start = text.rfind(b"\n", 0, m.start()) + 1
        if not text[start:m.start()].strip():
            out.append(m.groups())
    return out


def _package_sources() -> dict[str, bytes]:
    """Every ``.py`` file of the package (``__pycache__`` and hidden folders skipped): relative
    POSIX path -> contents."""
    out: dict[str, bytes] = {}
    top = str(_PKG_DIR)
    for folder, dirs, files in os.walk(top):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__" and not d.startswith("."))
        rel = os.path.relpath(folder, top).replace(os.sep, "/")
        for name in files:
            if name.endswith(".py"):
                with open(os.path.join(folder, name), "rb") as fh:
                    out[name if rel == "." else f"{rel}/{name}"] = fh.read()
    return out


def _module_file(parts: list[str], sources: dict[str, bytes]) -> str | None:
    """The package file of the module ``parts`` (dotted name below the package, [] = the
    package itself), or None if it is not one of the package's files."""
    stem = "/".join(parts)
    for rel in ((f"{stem}.py",) if parts else ()) + (f"{stem}/__init__.py".lstrip("/"),):
        if rel in sources:
            return rel
    return None


def _imported_files(rel: str, text: bytes, sources: dict[str, bytes]) -> set[str]:
    """The package files that file ``rel`` imports (``from X import a, b`` counts module
    ``X.a`` where it is one, else ``X``; relative imports are resolved). Read with regular
    expressions, so an import in a docstring counts too (the key may be wider than needed,
    never narrower)."""
    parts = rel[:-3].split("/")
    package = parts[:-1]  # the package of a module, and of an __init__ the package itself

    def absolute(name: str) -> list[str] | None:
        if name.startswith("."):
            up = len(name) - len(name.lstrip(".")) - 1
            if up > len(package):
                return None
            rest = name.lstrip(".")
            return package[:len(package) - up] + (rest.split(".") if rest else [])
        head, _, rest = name.partition(".")
        return (rest.split(".") if rest else []) if head == _PACKAGE else None

    found: set[str] = set()
    for mod, names in _statements(_FROM_IMPORT, text):
        base = absolute(mod.decode())
        if base is None:
            continue
        for item in re.sub(rb"#[^\n]*", b"", names).strip(b"()").split(b","):
            name = item.split()[0].decode() if item.split() else ""
            sub = _module_file([*base, name], sources) if name.isidentifier() else None
            target = sub or _module_file(base, sources)
            if target is not None:
                found.add(target)
    for (names,) in _statements(_IMPORT, text):
        for item in re.sub(rb"#[^\n]*", b"", names).split(b","):
            base = absolute(item.split()[0].decode()) if item.split() else None
            target = _module_file(base, sources) if base is not None else None
            if target is not None:
                found.add(target)
    return found


def _compiled_sources() -> dict[str, bytes]:
    """The package files the compiled code is made of: those that compile code
    (:data:`_CALLS_JIT`) and, transitively, every package file they import."""
    sources = _package_sources()
    todo = [rel for rel, text in sources.items()
            if _IMPORTS_JIT.search(text) or any(name in text for name in _CALLS_JIT)]
    seen = set(todo)
    while todo:
        rel = todo.pop()
        for dep in _imported_files(rel, sources[rel], sources) - seen:
            seen.add(dep)
            todo.append(dep)
    return {rel: sources[rel] for rel in sorted(seen)}


@functools.cache
def source_key() -> str:
    """A hash (20 hex digits) of the package's compiled-source files (module docstring): it
    names the cache directory, so a kernel compiled from other sources is never loaded. Read
    once per process (a few milliseconds)."""
    h = hashlib.sha256(numba.__version__.encode())
    for rel, text in _compiled_sources().items():
        h.update(f"\0{rel}\0{len(text)}\0".encode())
        h.update(text)
    return h.hexdigest()[:20]


@functools.cache
def _file_hash(path: str, mtime_ns: int, size: int) -> str:
    """sha256 of a file's contents, read again when its modification time or size changes."""
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def _source_hash(path: str) -> str:
    """:func:`_file_hash` of ``path``, or "" where it cannot be read (a placeholder name)."""
    try:
        st = os.stat(path)
        return _file_hash(path, st.st_mtime_ns, st.st_size)
    except OSError:
        return ""


# ----------------------------------------------------------------------------- the cache
_KEEP_SOURCE_STATES = 8
"""Caches of this many source states are kept in a cache root (the most recently used)."""
_UNUSED_S = 3600.0
"""A cache of another source state is removed only when no process has used it for this long."""


class _Problem(NamedTuple):
    where: str  # a label: "NUMBA_CACHE_DIR", "next to the sources", ...
    path: Path
    why: str


def _usable(root: Path, private: bool) -> str | None:
    """None if compiled kernels can be written into ``root`` (created if need be), else why
    not. ``private``: ``root`` is in a shared folder, so it must belong to this user alone."""
    try:
        root.mkdir(parents=True, exist_ok=True, mode=0o700 if private else 0o777)
        if private and hasattr(os, "getuid"):
            st = os.lstat(root)
            if (not os.path.isdir(root) or os.path.islink(root) or st.st_uid != os.getuid()
                    or st.st_mode & 0o077):
                return "not a folder of this user's alone"
        tempfile.TemporaryFile(dir=root).close()
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _candidates() -> list[tuple[str, Path, bool]]:
    """Where the kernels may be cached, in order of preference: (label, root, private)."""
    out: list[tuple[str, Path, bool]] = []
    env = os.environ.get("NUMBA_CACHE_DIR") or numba.config.CACHE_DIR
    if env:
        out.append(("NUMBA_CACHE_DIR", Path(env) / _PACKAGE, False))
    out.append(("next to the sources", _PKG_DIR / "__pycache__" / "numba", False))
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        user = Path(xdg) if xdg else Path.home() / ".cache"
        out.append(("the user's cache", user / _PACKAGE / "numba", False))
    except RuntimeError:  # no home directory
        pass
    uid = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    try:
        out.append(("the temporary folder",
                    Path(tempfile.gettempdir()) / f"{_PACKAGE}-numba-{uid}", True))
    except OSError:  # no usable temporary folder at all
        pass
    return out


def _prune(root: Path, current: Path) -> None:
    """Remove caches of other source states in ``root``: beyond the most recently used
    :data:`_KEEP_SOURCE_STATES` and unused for :data:`_UNUSED_S` (a process still using one
    would only make its folder again)."""
    try:
        others = sorted((p for p in root.glob("src-*") if p != current and p.is_dir()),
                        key=lambda p: p.stat().st_mtime, reverse=True)
        now = time.time()
        for p in others[_KEEP_SOURCE_STATES - 1:]:
            if now - p.stat().st_mtime > _UNUSED_S:
                shutil.rmtree(p, ignore_errors=True)
    except OSError:
        pass


@functools.lru_cache(maxsize=16)
def _resolve(_env: tuple[str | None, ...]) -> Path | None:
    """The cache folder for this environment (:func:`cache_dir`); announces, once per
    environment, a fallback from an unwritable ``NUMBA_CACHE_DIR`` or no cache at all."""
    problems: list[_Problem] = []
    for where, root, private in _candidates():
        why = _usable(root, private)
        folder = root / f"src-{source_key()}"
        if why is None:
            try:
                folder.mkdir(exist_ok=True)
                os.utime(folder)  # used now (_prune)
                tempfile.TemporaryFile(dir=folder).close()
            except OSError as exc:
                why = exc.strerror or str(exc)
        if why is not None:
            problems.append(_Problem(where, root, why))
            continue
        _prune(root, folder)
        if problems and problems[0].where == "NUMBA_CACHE_DIR":
            warnings.warn(f"NUMBA_CACHE_DIR={str(problems[0].path.parent)!r} cannot be written "
                          f"({problems[0].why}); the compiled kernels are cached in {folder}",
                          stacklevel=4)
        return folder
    tried = "; ".join(f"{p.where} {str(p.path)!r} ({p.why})" for p in problems)
    warnings.warn(f"no writable folder for the compiled kernels (tried {tried}): they are "
                  "compiled without a cache, so every process compiles them again (a minute "
                  "or more); set NUMBA_CACHE_DIR to a writable folder to keep them",
                  stacklevel=4)
    return None


def cache_dir() -> Path | None:
    """The folder this process caches the package's compiled kernels in (module docstring):
    ``<root>/src-<source_key()>``, or None when no candidate root is writable (the kernels are
    then compiled in every process; announced once)."""
    return _resolve((os.environ.get("NUMBA_CACHE_DIR"), numba.config.CACHE_DIR or None,
                     os.environ.get("XDG_CACHE_HOME"), os.environ.get("HOME"),
                     tempfile.tempdir))


class _Locator(caching._CacheLocator):
    """numba's cache locator for one function: its folder below :func:`cache_dir` (the
    function's package sub-folder, or ``_outside/...`` for a file outside the package); the
    index is stamped with the hash of the function's own file, as numba does."""

    def __init__(self, py_func: Callable[..., Any], py_file: str, folder: Path) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._folder = str(folder)

    def get_cache_path(self) -> str:
        return self._folder

    def get_source_stamp(self) -> str:
        return _source_hash(self._py_file)

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: Callable[..., Any], py_file: str) -> _Locator | None:
        root = cache_dir()
        if root is None:
            return None
        src = Path(os.path.realpath(py_file)).parent
        try:
            folder = root.joinpath(*src.relative_to(_PKG_DIR).parts)
        except ValueError:
            folder = root / "_outside" / cls.get_suitable_cache_subpath(py_file)
        return cls(py_func, py_file, folder)


class _CacheImpl(caching.CompileResultCacheImpl):
    """numba's compile-result cache with :class:`_Locator` as its only locator."""

    def __init__(self, py_func: Callable[..., Any]) -> None:  # (numba's searches its list)
        source = inspect.getfile(py_func)
        locator = _Locator.from_function(py_func, source)
        if locator is None:
            raise RuntimeError(f"no cache folder for {py_func.__qualname__!r}")
        self._lineno = py_func.__code__.co_firstlineno
        self._locator = locator
        modname = os.path.splitext(os.path.basename(source))[0]
        self._filename_base = self.get_filename_base(f"{modname}.{py_func.__qualname__}",
                                                     getattr(sys, "abiflags", ""))


class _FunctionCache(caching.FunctionCache):
    _impl_class = _CacheImpl


def _compile(fn: Callable[..., Any], **options: Any) -> Any:
    """``numba.njit(**options)(fn)`` cached in :func:`cache_dir` (uncached where it is None)."""
    dispatcher = numba.njit(cache=False, **options)(fn)
    if cache_dir() is not None:
        dispatcher._cache = _FunctionCache(fn)  # as Dispatcher.enable_caching, our locator
    return dispatcher


_IDENTITY = uuid.UUID("5b2f7a4e-9c1d-4e8a-b6f3-2d0c8e1a7f49")  # this package's namespace


def _stable_identity(dispatcher: Any, fn: Callable[..., Any]) -> Any:
    """Give ``dispatcher`` (of ``fn``) a process-independent identity (module docstring):
    a UUID of the module, qualified name, bytecode, the package's :func:`source_key`, the hash
    of ``fn``'s own file and the pickled closure cells, so that editing a component's sources
    also renews the compositions over it. Where numba offers no way to set it, the dispatcher
    keeps its random one (a cache miss, not an error)."""
    set_uuid = getattr(dispatcher, "_set_uuid", None)
    if set_uuid is None:
        return dispatcher
    code = fn.__code__
    h = hashlib.sha256(f"{fn.__module__}:{fn.__qualname__}:{source_key()}:"
                       f"{_source_hash(code.co_filename)}".encode())
    h.update(code.co_code)
    if fn.__closure__ is not None:
        from numba.core.serialize import dumps

        h.update(dumps(tuple(c.cell_contents for c in fn.__closure__)))
    try:
        set_uuid(str(uuid.uuid5(_IDENTITY, h.hexdigest())))
    except AssertionError:  # numba already drew one
        pass
    return dispatcher


_SETTINGS = dict(nogil=True, error_model="numpy", fastmath=False)


def njit(fn: F) -> F:
    """``numba.njit`` with this package's settings and cache (module docstring)."""
    if numba.config.DISABLE_JIT:
        return _python(fn)
    return _stable_identity(_compile(fn, **_SETTINGS), fn)


def inline(fn: F) -> F:
    """A helper inlined into its compiled callers at numba IR level (:func:`njit`'s settings plus
    ``inline="always"``): a called helper taking arrays would otherwise cost a reference-count
    pair per call, which is measurable inside a loop over vehicles."""
    if numba.config.DISABLE_JIT:
        return _python(fn)
    return _stable_identity(_compile(fn, inline="always", **_SETTINGS), fn)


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


def _new_bundle(items):  # type: ignore[no-untyped-def]
    return Bundle(items)


if not numba.config.DISABLE_JIT:
    _new_bundle = _compile(_new_bundle)


def bundle(*items: Any) -> Any:
    """``items`` (arrays, records, scalars, tuples of them) as one argument of a compiled program,
    which reads them with ``a, b, ... = arg.items``. Build it once per flight or episode, not
    per call (a build costs about as much as passing the items one by one)."""
    if numba.config.DISABLE_JIT:
        return _PyBundle(items)
    return _new_bundle(items)
