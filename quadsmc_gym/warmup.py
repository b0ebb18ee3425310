"""Compile every per-tick kernel once, ahead of the first flight, with a progress bar.

The package's per-tick code is compiled by numba (:mod:`quadsmc_gym.jit`) on first use and kept
in numba's cache, so only the first flight after an install pays for it: about a minute on two
cores, two to three minutes on a loaded machine. :func:`warmup` flies every combination the
package's commands use for a few ticks (both backends; the SMC and the PID; still room air and
the fan with the payload; the single env, :func:`~quadsmc_gym.rollout`, the vector env and the
tuning flights), so that the compilation happens in one announced step. ``quadsmc warmup``
runs it; the README's install line ends with it. Once everything is cached it takes a few
seconds (building the MuJoCo scenes), and :func:`is_warm` tells a command whether the step was
done for this installation and these sources (a marker written in the kernels' cache folder,
:func:`quadsmc_gym.jit.cache_dir`, which an edit of the compiled sources renews). The marker
never fails a command: where it cannot be written the warm-up is "not recorded" (said once),
and where the kernels cannot be cached at all the warm-up is skipped (said), since nothing it
compiled would outlive the process.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numba

from quadsmc_gym import jit
from quadsmc_gym._version import __version__

__all__ = ["ensure_warm", "is_warm", "warmup", "warmup_steps"]

_BACKENDS = ("mujoco", "analytic")
_SCENARIOS = ("nominal", "wind_weight")  # room turbulence; + fan jet and payload on a string


def _marker() -> Path | None:
    """The marker file of a finished warm-up for this package and numba version, in the kernels'
    cache folder (:func:`quadsmc_gym.jit.cache_dir`, keyed by the compiled sources); None when
    the kernels are not cached."""
    folder = jit.cache_dir()
    if folder is None:
        return None
    return folder / f"quadsmc_gym-{__version__}-numba-{numba.__version__}.warm"


def is_warm() -> bool:
    """True when :func:`warmup` has completed for this installation and these sources (numba's
    cache may still have been cleared since; then the first flight compiles again). False
    where the kernels are not cached or the marker cannot be read."""
    marker = _marker()
    try:
        return marker is not None and marker.is_file()
    except OSError:
        return False


def _record(seconds: float) -> None:
    """Write the marker of a finished warm-up; where it cannot be written, say that the
    warm-up is not recorded (the next command warms up again) instead of failing."""
    marker = _marker()
    if marker is None:
        return
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(f"{seconds:.1f} s\n")
    except OSError as exc:
        warnings.warn(f"warm-up not recorded: cannot write {marker} ({exc.strerror or exc}); "
                      "the next command warms up again", stacklevel=3)


def warmup_steps(backends: tuple[str, ...] = _BACKENDS) -> list[tuple[str, Callable[[], None]]]:
    """The warm-up as (label, action) pairs, one per backend x scenario x controller (each
    action flies the single env, ``rollout``, the vector env with the controller and a tuning
    flight a few ticks)."""
    import gymnasium as gym

    from quadsmc_gym.control import PIDController, SMCController
    from quadsmc_gym.flightlog import rollout
    from quadsmc_gym.trajectories import step_test
    from quadsmc_gym.tune.batchflight import fly_batch

    def fly(backend: str, scenario: str, controller: type) -> None:
        env = gym.make("quadsmc_gym/S500Hover-v1", backend=backend, scenario=scenario)
        rollout(env, controller(), seed=0, max_steps=3)
        ctrl = controller()
        env.reset(seed=0)
        ctrl.reset(1)
        for _ in range(2):
            env.step(ctrl.act(env.unwrapped.controller_observation))
        env.close()
        vec = gym.make_vec("quadsmc_gym/S500Hover-v1", num_envs=2, backend=backend,
                           scenario=scenario, vectorization_mode="vector_entry_point")
        vec.reset(seed=0)
        batch = controller()
        batch.reset(2)
        vec.step(batch.act(vec.unwrapped.controller_observation))  # act on a plain observation
        vec.close()
        name = "smc" if controller is SMCController else "pid"
        fly_batch(ctrl.gains, [step_test("z", hold_s=0.02)], controller=name, plant=backend,
                  scenario=scenario, seed=0, duration=0.02)

    return [(f"{b}, {s}, {c.__name__[:-len('Controller')]}",
             lambda b=b, s=s, c=c: fly(b, s, c))
            for b in backends for s in _SCENARIOS for c in (SMCController, PIDController)]


def warmup(progress: bool = True, backends: tuple[str, ...] = _BACKENDS) -> float:
    """Compile (or load from numba's cache) every kernel the commands use; returns the seconds
    it took. ``progress``: a tqdm bar with an ETA (on stderr)."""
    steps = warmup_steps(backends)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(steps), desc="compiling the flight kernels (once per install)",
                   unit="combination")
    try:
        for label, action in steps:
            if bar is not None:
                bar.set_postfix_str(label)
            action()
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    if set(backends) == set(_BACKENDS):
        _record(time.perf_counter() - t0)
    return time.perf_counter() - t0


def ensure_warm() -> None:
    """Before a long command: if :func:`warmup` has not run for this installation, say so on
    stderr and run it with its progress bar (the compilation is then out of the command's own
    progress bar and ETA). Where the kernels cannot be cached (:func:`quadsmc_gym.jit.cache_dir`
    is None) it says so and skips the warm-up: each process compiles what it flies."""
    if jit.cache_dir() is None:
        print("the flight kernels cannot be cached here (no writable cache folder): each "
              "process compiles what it flies; set NUMBA_CACHE_DIR to a writable folder",
              file=sys.stderr, flush=True)
        return
    if not is_warm():
        print("first run after this install: compiling the flight kernels once (1-3 min on 2 "
              "cores; `quadsmc warmup` does it ahead of time)", file=sys.stderr, flush=True)
        warmup(progress=True)
