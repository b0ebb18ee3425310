"""The one controller factory: an SMC or PID controller by name."""

from __future__ import annotations

from typing import Any

__all__ = ["CONTROLLER_NAMES", "make_controller"]

CONTROLLER_NAMES = ("smc", "pid")
"""``smc``: the SMC + DOB of Appendix A; ``pid``: the PX4-style cascade."""


def make_controller(name: str, gains: Any = None, **kwargs: Any) -> Any:
    """:class:`~quadsmc_gym.control.smc.SMCController` (``"smc"``) or
    :class:`~quadsmc_gym.control.pid.PIDController` (``"pid"``) flying ``gains`` (None: the
    shipped defaults; a batched set: one row per vehicle); ``kwargs`` go to the constructor
    (e.g. ``mixer="simple"``)."""
    from quadsmc_gym.control.pid import PIDController
    from quadsmc_gym.control.smc import SMCController

    if name == "smc":
        return SMCController(gains=gains, **kwargs)
    if name == "pid":
        return PIDController(gains=gains, **kwargs)
    raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLER_NAMES)}")
