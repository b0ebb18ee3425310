"""Controllers: the paper's SMC + disturbance observer, the PX4-style PID, mixers, gain sets.

Every controller satisfies :class:`~quadsmc_gym.control.base.Controller` (reset / act / status)
for N vehicles at the control rate.
"""

from __future__ import annotations

from importlib import resources

from quadsmc_gym.control.base import Controller, Observation, PolicyController
from quadsmc_gym.control.gains import PIDGains, SMCGains
from quadsmc_gym.control.mixer import Mixer, mix_improved, mix_simple
from quadsmc_gym.control.observer import DisturbanceObserver
from quadsmc_gym.control.smc import SMCController

__all__ = ["Controller", "DisturbanceObserver", "Mixer", "Observation", "PIDController",
           "PIDGains", "PolicyController", "SMCController", "SMCGains", "default_gains_path",
           "default_pid_gains", "default_smc_gains", "mix_improved", "mix_simple"]


def default_gains_path(kind: str) -> str:
    """Path of the shipped default gain file ``quadsmc_gym/data/gains/<kind>_default.json``."""
    if kind not in ("smc", "pid"):
        raise ValueError(f"kind = {kind!r}; allowed: 'smc', 'pid'")
    return str(resources.files("quadsmc_gym") / "data" / "gains" / f"{kind}_default.json")


def default_smc_gains() -> SMCGains:
    """The shipped SMC gains (the JSON file if present, else the class defaults)."""
    try:
        return SMCGains.load(default_gains_path("smc"))
    except FileNotFoundError:
        return SMCGains()


def default_pid_gains() -> PIDGains:
    """The shipped PID gains (the JSON file if present, else the class defaults)."""
    try:
        return PIDGains.load(default_gains_path("pid"))
    except FileNotFoundError:
        return PIDGains()


from quadsmc_gym.control.pid import PIDController  # noqa: E402
