"""Process pools whose workers die with their parent: :func:`process_pool`.

Every process pool of the package (``quadsmc paper``, ``compare``, ``sweep``, ``tune
--workers``) is made here. A ``concurrent.futures.ProcessPoolExecutor`` worker whose parent is
killed (SIGKILL: no ``atexit``, no shutdown) otherwise lives on: it keeps the task it was given,
finishes it, writes its output and only then notices the broken pipe. Each worker here runs
:func:`exit_with_parent` first, which ends it within :data:`POLL_S` seconds of its parent's
death by two independent means:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills the worker the moment its
  parent dies, even while the worker is inside a long compiled call that holds the GIL. The
  kernel ties this to the parent *thread* that started the worker, so it is used only for pools
  made in the main thread (workers are started by the thread that submits; submit from the
  thread that made the pool);
* everywhere, a daemon thread polling ``os.getppid()`` every :data:`POLL_S` s, which calls
  ``os._exit`` once the parent id has changed (the worker was re-parented).

The parent's id is handed to the worker, not read in it, so a parent that died while the worker
was still starting is noticed too: such a worker exits as soon as its start-up imports (the
package, about a second) are done, before it takes a task.

**Ctrl-C.** Workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process group): the
parent decides. Leaving a pool's ``with`` block by an exception cancels the tasks not yet
started and waits only for the running ones; by a KeyboardInterrupt it also says so on stderr,
and a second Ctrl-C during that wait kills the workers at once (:meth:`Pool.kill_workers`).
:func:`kill_all` kills the workers of every pool of the process (the command line calls it on
an interrupt, so that no pool outlives it, whatever its code was doing).
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import weakref
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

__all__ = ["POLL_S", "Pool", "exit_with_parent", "kill_all", "process_pool"]

POLL_S = 0.1
"""Seconds between two checks of the parent id by a worker's watch thread."""
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _set_parent_death_signal() -> bool:
    """Ask the Linux kernel to SIGKILL this process when its parent thread dies; True if set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):  # no libc / no prctl: the watch thread remains
        return False


def exit_with_parent(parent_pid: int, death_signal: bool = True, poll_s: float = POLL_S) -> None:
    """Make this (worker) process end as soon as the process ``parent_pid`` is gone.

    Args:
        parent_pid: the id of the process that started this one (``os.getpid()`` there).
        death_signal: also use Linux's parent-death signal (module docstring).
        poll_s: seconds between two checks of the parent id by the watch thread.
    """
    if death_signal:
        _set_parent_death_signal()
    if os.getppid() != parent_pid:  # died before we were watching (checked after prctl)
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _worker_start(parent_pid: int, death_signal: bool,
                  initializer: Callable[..., Any] | None, initargs: tuple[Any, ...]) -> None:
    exit_with_parent(parent_pid, death_signal)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if initializer is not None:
        initializer(*initargs)


_LIVE: weakref.WeakSet[Pool] = weakref.WeakSet()
"""Every pool made by :func:`process_pool` and not yet garbage (for :func:`kill_all`)."""


class Pool(ProcessPoolExecutor):
    """A ``ProcessPoolExecutor`` that stops at once when asked twice (module docstring)."""

    def kill_workers(self) -> None:
        """SIGKILL every worker now, drop the tasks not started and wait (at most 2 s) for the
        workers to be gone; the tasks in flight end with ``BrokenProcessPool``."""
        procs = list((getattr(self, "_processes", None) or {}).values())
        for p in procs:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                p.kill()
        with contextlib.suppress(Exception):
            super().shutdown(wait=False, cancel_futures=True)
        deadline = time.monotonic() + 2.0
        for p in procs:
            with contextlib.suppress(OSError, ValueError, AssertionError, AttributeError):
                p.join(max(0.0, deadline - time.monotonic()))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """As ``ProcessPoolExecutor.shutdown``; a Ctrl-C while it waits kills the workers."""
        try:
            super().shutdown(wait=wait, cancel_futures=cancel_futures)
        except KeyboardInterrupt:
            self.kill_workers()
            raise

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        if exc_type is None:
            self.shutdown(wait=True)
            return False
        if issubclass(exc_type, KeyboardInterrupt):
            running = sum(p.is_alive() for p in
                          (getattr(self, "_processes", None) or {}).values())
            if running:
                print(f"interrupted: the tasks not started are dropped; waiting for the "
                      f"{running} worker process(es) to finish their task (Ctrl-C again to "
                      "stop them at once)", file=sys.stderr, flush=True)
        try:  # any exception: the queued tasks are dropped, only the running ones awaited
            super().shutdown(wait=True, cancel_futures=True)
        except KeyboardInterrupt:  # asked a second time: now
            self.kill_workers()
            if not issubclass(exc_type, KeyboardInterrupt):
                raise
        return False


def kill_all() -> int:
    """Kill the workers of every pool of this process at once; return how many pools had
    workers. The command line calls it when interrupted."""
    n = 0
    for pool in list(_LIVE):
        if getattr(pool, "_processes", None):
            n += 1
        pool.kill_workers()
    return n


def process_pool(max_workers: int, initializer: Callable[..., Any] | None = None,
                 initargs: tuple[Any, ...] = ()) -> Pool:
    """A process pool (:class:`Pool`) of ``max_workers`` spawned processes that die with this
    one and leave Ctrl-C to it.

    Args:
        max_workers: worker processes (>= 1).
        initializer, initargs: run in each worker after its parent watch is set up (a
            module-level, picklable function).
    """
    if isinstance(max_workers, bool) or not isinstance(max_workers, int) or max_workers < 1:
        raise ValueError(f"max_workers = {max_workers!r} must be an integer >= 1")
    main = threading.current_thread() is threading.main_thread()
    pool = Pool(max_workers, mp_context=mp.get_context("spawn"), initializer=_worker_start,
                initargs=(os.getpid(), main, initializer, tuple(initargs)))
    _LIVE.add(pool)
    return pool
