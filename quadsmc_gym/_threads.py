"""One object, one thread at a time: the guard of a plant's or an env's step and reset."""

from __future__ import annotations

import threading

__all__ = ["SingleThreaded"]


class SingleThreaded:
    """A non-blocking guard: a second thread entering while the first is inside gets a clear
    RuntimeError instead of corrupting (or crashing) a simulation. ``with self._busy: ...``

    Args:
        what: the guarded object's description in the error, e.g. ``"MujocoPlant"``.
    """

    __slots__ = ("_acquire", "_what", "release")

    def __init__(self, what: str) -> None:
        lock = threading.Lock()
        self._acquire = lock.acquire
        self.release = lock.release
        self._what = what

    def __enter__(self) -> None:
        if not self._acquire(False):
            raise RuntimeError(f"this {self._what} is being stepped or reset by another thread; "
                               f"a {self._what} is not thread-safe: give each thread its own")

    def __exit__(self, *exc: object) -> None:
        self.release()
