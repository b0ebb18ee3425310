"""Controllers: the paper's SMC + disturbance observer, the PX4-style PID, mixers, gain sets.

Every controller satisfies :class:`~quadsmc_gym.control.base.Controller` (reset / act / status)
for N vehicles at the control rate.
"""

from __future__ import annotations

from quadsmc_gym.contracts import Observation
from quadsmc_gym.control.base import Controller, PolicyController
from quadsmc_gym.control.gain_sets import (
    DEFAULT_GAIN_SET,
    GAIN_SETS,
    default_gains_path,
    default_pid_gains,
    default_smc_gains,
    gains_path,
    load_gains,
)
from quadsmc_gym.control.gains import PIDGains, SMCGains
from quadsmc_gym.control.mixer import Mixer, mix_improved, mix_simple
from quadsmc_gym.control.observer import DisturbanceObserver
from quadsmc_gym.control.pid import PIDController
from quadsmc_gym.control.smc import SMCController

__all__ = ["DEFAULT_GAIN_SET", "GAIN_SETS", "Controller", "DisturbanceObserver", "Mixer",
           "Observation", "PIDController", "PIDGains", "PolicyController", "SMCController",
           "SMCGains", "default_gains_path", "default_pid_gains", "default_smc_gains",
           "gains_path", "load_gains", "mix_improved", "mix_simple"]

