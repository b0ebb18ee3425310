"""Keep third-party global state away from the caller: NumPy's global RNG and pyswarms' logging.

* **Global RNG.** pyswarms draws every random number from ``numpy.random``'s global state (its
  swarm initialisation and the r1, r2 of every velocity update), ``cma`` seeds the same state
  with its ``seed`` option, and stable-baselines3 seeds NumPy, Python's ``random`` and torch.
  :func:`isolated_global_rng` saves those states, seeds them from the run's seed, and restores
  them on exit (also on an exception), so a run is reproducible and the caller's streams are
  untouched. (Threads of the caller that draw from the global state while a run is in progress
  would interleave with it: isolation is per process, not per thread.)
* **pyswarms logging.** Every ``pyswarms.utils.Reporter`` -- one is built when
  ``pyswarms.backend.generators`` is imported, more in every optimiser and handler -- calls
  ``logging.config.dictConfig`` with a default configuration that attaches a console handler and
  a ``RotatingFileHandler`` on ``<cwd>/report.log`` to the *root* logger (the file is created on
  import). The Reporter first looks for a YAML configuration in the ``LOG_CFG`` environment
  variable; :func:`quiet_pyswarms` points it, for the duration of the import / construction, to
  a temporary file holding the no-op configuration ``{version: 1, incremental: true}`` (an
  incremental configuration changes no handler and no logger), then restores ``LOG_CFG``.
  Result: no ``report.log`` and the caller's logging configuration unchanged.
"""

from __future__ import annotations

import contextlib
import os
import random
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["import_pyswarms", "isolated_global_rng", "legacy_seed_state", "quiet_pyswarms",
           "stream"]

_NOOP_LOG_CONFIG = "version: 1\nincremental: true\n"


def stream(seed: int, name: str) -> np.random.Generator:
    """An optimiser's own Generator: ``default_rng([seed, crc32(name)])``, so that two methods
    run with the same seed never draw the same numbers (e.g. PSO's initial swarm and SAC's
    warm-up actions)."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def legacy_seed_state(seed: int) -> dict[str, Any]:
    """The ``np.random.get_state(legacy=False)`` dict of a MT19937 seeded through SeedSequence
    (any non-negative int, also >= 2**32)."""
    rs = np.random.RandomState(np.random.MT19937(np.random.SeedSequence(int(seed))))
    return rs.get_state(legacy=False)  # type: ignore[return-value]


@contextlib.contextmanager
def isolated_global_rng(seed: int, python: bool = False, torch: bool = False) -> Iterator[None]:
    """Seed NumPy's global RNG from ``seed`` inside the block; restore the caller's state after.

    Args:
        seed: a non-negative integer.
        python: also save/seed/restore :mod:`random` (SB3 seeds it).
        torch: also save/seed/restore torch's CPU RNG (imports torch; SB3 seeds it).
    """
    np_state = np.random.get_state()  # noqa: NPY002 (the legacy global state is the point)
    py_state = random.getstate() if python else None
    th: Any = None
    if torch:
        import torch as th
    th_state = th.random.get_rng_state() if th is not None else None
    try:
        np.random.set_state(legacy_seed_state(seed))  # noqa: NPY002
        if python:
            random.seed(int(seed))
        if th is not None:
            th.manual_seed(int(seed))
        yield
    finally:
        np.random.set_state(np_state)  # noqa: NPY002
        if py_state is not None:
            random.setstate(py_state)
        if th is not None:
            th.random.set_rng_state(th_state)


@contextlib.contextmanager
def quiet_pyswarms() -> Iterator[None]:
    """Inside the block, pyswarms Reporters configure no logging (no ``report.log``)."""
    old = os.environ.get("LOG_CFG")
    with tempfile.TemporaryDirectory(prefix="quadsmc-pyswarms-") as d:
        cfg = Path(d) / "logging.yaml"
        cfg.write_text(_NOOP_LOG_CONFIG)
        os.environ["LOG_CFG"] = str(cfg)
        try:
            yield
        finally:
            if old is None:
                os.environ.pop("LOG_CFG", None)
            else:
                os.environ["LOG_CFG"] = old


def import_pyswarms() -> Any:
    """``pyswarms.single.GlobalBestPSO``, imported without side effects (see module docstring)."""
    with quiet_pyswarms():
        from pyswarms.single import GlobalBestPSO
    return GlobalBestPSO
